"""The near field: each light's field close to it, where the volume cannot resolve its 1/r^2
peak, summed exactly at each receiver instead of splatted (docs/design.md, View-aligned
irradiance volume, Near field).

Light i hands its field to the receivers through the window v_i = (1 - q^2)^2, q = r^2 / Rn_i^2
(1 at the light, 0 with a flat slope at Rn_i), and the splat carries the rest of its near
field, w_i - v_i, w_i being its cut-off window; Rn_i <= R_i keeps that share >= 0. Nothing is
counted twice or dropped: v + (w - v) + (1 - w) = 1 at every point.
"""

import numpy as np
import pyopencl as cl

from ..clctx import LOCAL_SIZE, float4, int4, padded, upload, xyz0
from ..grid import hash_grid
from .lights import NO_NEAR

MAX_CELLS = 1 << 20  # the lights' hash grid has at most this many cells


def near_radii(records, radii, camera, near, far, dims, voxels, spacing):
    """(L,) near radius Rn_i of each camera-space light record: ``voxels`` times the coarser
    of the voxel width and the slice spacing at the light's depth (clamped to the volume's
    depth range), so the field the volume must carry is smooth at its own scale; at most
    ``spacing`` times the lights' mean spacing (the cube root of their box's volume per
    light, each side at least their median voxel radius), so the exact part stays a few
    lights per receiver however many there are; and at most the cut-off radius R_i. 0
    everywhere when ``voxels`` is 0."""
    n = len(records)
    if voxels <= 0 or n == 0:
        return np.zeros(n)
    nx, _, nz = dims
    tx, _ = camera.tangents
    z = np.clip(-records[:, 0, 2].astype(np.float64), near, far)
    dw = abs(1.0 / far - 1.0 / near) / max(nz - 1, 1)
    cell = np.maximum(2.0 * z * tx / nx, z * z * dw)
    wanted = voxels * cell
    # The lights' box, each side at least a typical near radius: one light, or lights in a
    # row or a plane, are not dense.
    ext = np.maximum(np.ptp(records[:, 0, :3].astype(np.float64), axis=0), np.median(wanted))
    mean_spacing = (float(np.prod(ext)) / n) ** (1 / 3)
    return np.minimum(np.minimum(wanted, spacing * mean_spacing), radii)


def inverse_square(rn):
    """The 1/Rn^2 records carry (p3.w): NO_NEAR where Rn is 0."""
    return np.where(rn > 0, 1.0 / np.maximum(rn, 1e-30) ** 2, NO_NEAR)


def light_grid(records, rn):
    """A uniform hash grid over the lights with a near field, cells no smaller than the
    largest Rn (so a receiver's near lights lie in its cell and the 26 around it): (origin
    xyz and cell size as a float4, dims int4, cell start (cells + 1,) int32 CSR, lights
    (M,) int32 sorted by cell)."""
    has = np.flatnonzero(rn > 0)
    if not len(has):
        return float4(0, 0, 0, 1), int4(1, 1, 1), np.zeros(2, np.int32), np.zeros(1, np.int32)
    reach = float(rn[has].max())
    origin, dims, start, order = hash_grid(records[has, 0, :3], reach, MAX_CELLS, pad=reach)
    return origin, dims, start, has[order].astype(np.int32)


def device_bytes(lights, receivers):
    """Device bytes near_sum allocates, at most: the hash grid (MAX_CELLS cells at most), the
    records, and the receivers' points, normals and output."""
    return 4 * (MAX_CELLS + 2 + lights) + 64 * lights + 48 * receivers


def near_sum(queue, program, volume, points, normals):
    """(colors (N, 3) float32, near lights per receiver (N,) int32): the exact near-field
    light of ``volume``'s records (their windows v_i) at world-space ``points`` with unit
    ``normals``, through the kernel near_sum of cl/viewvol.cl."""
    n = len(points)
    records = volume.records
    origin, dims, start, lights = light_grid(records, volume.near_radii)
    view = volume.camera.view_matrix().astype(np.float32)
    ctx = queue.context
    bufs = [upload(ctx, a) for a in (xyz0(points), xyz0(normals), records, start, lights)]
    out = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 16 * max(n, 1))
    program.near_sum(queue, padded(n), (LOCAL_SIZE,), bufs[0], bufs[1], np.int32(n),
                     view[0].copy(), view[1].copy(), view[2].copy(), bufs[2], bufs[3],
                     bufs[4], origin, dims, out)
    colors = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, colors, out)
    for buf in bufs + [out]:
        buf.release()
    return colors[:, :3], colors[:, 3].astype(np.int32)
