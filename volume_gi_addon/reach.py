"""Which receivers a light can reach through free space (docs/design.md, Reach).

Direct light needs a straight path, and a straight path runs through free space: a receiver
whose side of its surface is not connected to the light through voxels clear of every surface
(inside another closed mesh, under an object resting on it, on a face pressed into another)
gets none, whatever a coarser shadow method says. Connectivity, not a winding count or a ray
parity, so it does not care how faces are wound or whether meshes are closed: an open sheet
encloses nothing and a closed room with a light inside is reached from that light.
"""

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import grid as gridmod, sdf
from .clctx import float4, int4, padded, upload, xyz0, LOCAL_SIZE

MARGIN = 2  # free voxels around everything: the border is one component, the "outside"
BYTES_PER_VOXEL = 8 + 4  # the band key and the component label while labelling


@dataclass
class FreeSpace:
    """grid: the voxel Grid; labels: (nz, ny, nx) int32, per free voxel the id of its
    connected component, -1 where a surface passes within sdf.CLEARANCE voxels; buffer: the
    same labels on the device (kernel reach_share); key: what it was made from (any value
    the caller compares)."""

    grid: gridmod.Grid
    labels: np.ndarray
    buffer: object
    key: object = None

    def components(self, points):
        """The set of component ids of the free voxels around ``points`` (M, 3)."""
        g = self.grid
        base = np.floor((np.asarray(points, np.float64) - g.origin) / g.h - 0.5)
        found = set()
        for corner in np.ndindex(2, 2, 2):
            idx = np.clip(base + corner, 0, np.array(g.dims) - 1).astype(np.intp)
            found.update(np.unique(self.labels[idx[:, 2], idx[:, 1], idx[:, 0]]).tolist())
        return found - {-1}

    def reached(self, queue, program, points, normals, components):
        """(N,) float32 in [0, 1]: the share of each receiver's side of its surface in
        ``components`` (kernel reach_share of ``program``, the built 'sdf')."""
        ctx, n, g = queue.context, len(points), self.grid
        wanted = np.array(sorted(components) or [-2], np.int32)
        bufs = [upload(ctx, xyz0(points)), upload(ctx, xyz0(normals)), upload(ctx, wanted),
                cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * max(n, 1))]
        program.reach_share(queue, padded(n), (LOCAL_SIZE,), self.buffer, int4(*g.dims),
                            float4(*g.origin, g.h), bufs[0], bufs[1], np.int32(n), bufs[2],
                            np.int32(len(wanted)), bufs[3])
        out = np.empty(n, np.float32)
        cl.enqueue_copy(queue, out, bufs[3])
        for buf in bufs:
            buf.release()
        return out

    def release(self):
        self.buffer.release()


def fit(triangles, points, voxels):
    """The grid of a FreeSpace over ``triangles`` (T, 3, 3) and ``points`` (N, 3): cubic
    voxels, as fine as keeps their count within ``voxels`` (so a flat yard gets finer voxels
    than a cubic room of the same width, at the same cost)."""
    (tri_lo, tri_hi), (point_lo, point_hi) = gridmod.bounds(triangles), gridmod.bounds(points)
    lo, hi = np.minimum(tri_lo, point_lo), np.maximum(tri_hi, point_hi)
    low, high = 4 * MARGIN + 4, 4096  # voxels along the longest axis
    while high - low > 1:
        middle = (low + high) // 2
        if gridmod.fit_grid(lo, hi, middle, MARGIN).voxels <= voxels:
            low = middle
        else:
            high = middle
    return gridmod.fit_grid(lo, hi, low, MARGIN)


def free_space(queue, program, triangles, points, voxels, key=None):
    """The FreeSpace of ``triangles`` in a grid of at most ``voxels`` voxels over the box
    around them and ``points``; ``program`` is the built 'sdf' program."""
    grid = fit(triangles, points, voxels)
    buffer, labels = sdf.free_components(queue, program, np.asarray(triangles, np.float32),
                                         grid)
    return FreeSpace(grid, labels, buffer, key)


def estimate_bytes(voxels):
    """Device bytes while labelling at most ``voxels`` voxels (the triangles aside)."""
    return voxels * BYTES_PER_VOXEL
