"""The voxel grid that holds a scene: fitted to the occluders, cubic voxels."""

import math
from dataclasses import dataclass

import numpy as np

from .clctx import float4, int4
from .errors import VolumeGIError

# Device bytes per finest voxel: seed float4 + triangle id + flood label + SDF float4, plus
# the coarser pyramid levels (1/8 + 1/64 + ... of a float4).
BYTES_PER_VOXEL = 16 + 4 + 1 + 16 + 16 / 7


def bounds(points):
    """(lo, hi): the per-axis least and greatest of ``points`` (..., 3), float64 (3,) each.
    Column by column: numpy reduces a three-wide axis over rows some twenty times slower
    (2.2 against 0.1 ms for 80k points), and the live preview does this every update."""
    p = np.asarray(points).reshape(-1, 3)
    return (np.array([p[:, k].min() for k in range(3)], np.float64),
            np.array([p[:, k].max() for k in range(3)], np.float64))


@dataclass(frozen=True)
class Grid:
    """origin: (3,) world position of the grid's min corner, metres; h: voxel edge, metres;
    dims: voxel counts (nx, ny, nz). Voxel (i, j, k) is centred at origin + (i+.5, j+.5, k+.5) h."""

    origin: tuple
    h: float
    dims: tuple

    @property
    def voxels(self):
        return int(np.prod(self.dims))

    @property
    def upper(self):
        return tuple(o + n * self.h for o, n in zip(self.origin, self.dims))

    def centres(self):
        """(nz, ny, nx, 3) float64 voxel centres; for tests and references."""
        axes = [o + (np.arange(n) + 0.5) * self.h for o, n in zip(self.origin, self.dims)]
        z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing='ij')
        return np.stack([x, y, z], axis=-1)


def margin_voxels(resolution, reach_voxels):
    """Empty voxels kept around the occluders: as far as a trace reaches, at most 1/16 of the
    resolution (samples beyond the grid are extrapolated as empty space), never under 2 (the
    flood fill starts from an empty border)."""
    return int(max(2, math.ceil(min(reach_voxels, resolution / 16))))


def fit_grid(lo, hi, resolution, margin):
    """Grid over the box [lo, hi] (metres) plus ``margin`` voxels on every side, with
    ``resolution`` voxels along the longest axis; shorter axes get only what they need."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    extent = hi - lo
    longest = float(extent.max())
    inner = resolution - 2 * margin
    if inner < 4:
        raise VolumeGIError(f"Resolution {resolution} leaves no room inside a {margin}-voxel margin")
    if not longest > 0:
        raise VolumeGIError("The occluders have no extent (all geometry is in one point)")
    h = longest / inner
    dims = np.minimum(np.ceil(extent / h - 1e-9).astype(int), inner) + 2 * margin
    dims = np.maximum(dims, 2 * margin + 1)
    origin = (lo + hi) / 2 - dims * h / 2
    return Grid(tuple(float(o) for o in origin), float(h), tuple(int(n) for n in dims))


def grid_at(lo, hi, h, margin=2):
    """Grid of voxel edge ``h`` (metres) over the box [lo, hi] plus ``margin`` voxels on
    every side (at least one voxel inside on each axis)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    dims = np.maximum(np.ceil((hi - lo) / h - 1e-9).astype(int), 1) + 2 * margin
    origin = (lo + hi) / 2 - dims * h / 2
    return Grid(tuple(float(o) for o in origin), float(h), tuple(int(n) for n in dims))


def estimate_bytes(grid, extra_bytes=0):
    """Device bytes of an SDF pyramid over ``grid`` plus ``extra_bytes`` (per-triangle data)."""
    return int(grid.voxels * BYTES_PER_VOXEL + extra_bytes)


def cell_box(points, size, max_cells, pad=0.0):
    """Cubic cells over ``points`` ((P, 3) metres) and ``pad`` metres around them, ``size``
    metres or, past ``max_cells`` cells, larger: (lo (3,) float64, cell size, dims (3,)
    int64)."""
    lo, hi = bounds(points)
    lo = lo - pad
    ext = hi + pad - lo
    size = float(size)
    while np.prod(np.maximum(np.ceil(ext / size), 1)) > max_cells:
        size *= 1.25
    return lo, size, np.maximum(np.ceil(ext / size), 1).astype(np.int64)


def hash_grid(points, size, max_cells, pad=0.0):
    """The points binned in the cells of cell_box: (origin xyz and cell size as a float4,
    dims int4, cell start (cells + 1,) int32 CSR, point indices (P,) int32 sorted by cell,
    stable)."""
    pos = np.asarray(points, np.float64).reshape(-1, 3)
    lo, size, dims = cell_box(pos, size, max_cells, pad)
    idx = np.minimum(((pos - lo) / size).astype(np.int64), dims - 1)
    cell = idx[:, 0] + dims[0] * (idx[:, 1] + dims[1] * idx[:, 2])
    order = np.argsort(cell, kind='stable')
    start = np.zeros(int(np.prod(dims)) + 1, np.int64)
    np.cumsum(np.bincount(cell, minlength=int(np.prod(dims))), out=start[1:])
    return float4(*lo, size), int4(*dims), start.astype(np.int32), order.astype(np.int32)
