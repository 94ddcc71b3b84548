"""The slice stack of one light: its light-space grid, the per-slab depth intervals of the
occluders, and the visibility planes propagate fills. Constants shared with cl/slices.cl live
here and reach the kernels as build options (DEFINES)."""

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from ..bvh import BVH_STACK, SIDES
from .area_light import LightFrame

EMPTY = 1e30  # zmin of a texel with nothing in its slab (zmax is -EMPTY)
MAX_CROSSINGS = 16  # surfaces kept per texel column for inside/outside (more: ignored)
BAND = 8  # rows of texels per band bit of the occupancy (segment_blocked's coarse walk)
DEFINES = {'EMPTY_Z': f'{EMPTY:g}f', 'MAX_CROSSINGS': MAX_CROSSINGS, 'BAND': BAND,
           'SIDES': SIDES, 'BVH_STACK': BVH_STACK}


@dataclass
class SliceStack:
    """One light's slices. Light space is ``frame``'s (u, v, w); the grid is square texels.

    depths:  (S,) float64 light-space depth w_s of each slice, metres, increasing; slab s
             (s >= 1) is [w_{s-1}, w_s]; slice 0 sees the whole light (nothing lies before it)
    origin:  (2,) light-space (u, v) of texel (0, 0)'s low corner, metres
    texel:   texel edge, metres; dims: (nx, ny)
    zrange:  the (zmin, zmax) of the occluders in each slab per texel, (EMPTY, -EMPTY) where
             there are none (slab 0 always): an (S, ny, nx, 2) float32 host array, or the device
             buffer of one (what ``build_stack`` makes; ``slab_array`` reads it back)
    vis:     device buffer of S*K bit planes (K points on the light, region-major, ``starts``):
             each ny rows of ceil(nx / 32) uint32, bit i % 32 of word i // 32 the visibility
             of that point from texel i (see cl/slices.cl), or None before propagate;
             ``stack_array`` reads it
    """

    frame: LightFrame
    depths: np.ndarray
    origin: np.ndarray
    texel: float
    dims: tuple
    zrange: object
    vis: object = None
    crosses_light: bool = False  # some occluder pierces the light's plane inside its footprint
    regions: int = 1  # the light is split into regions x regions parts, weighed at the lookup
    starts: object = None  # (regions^2 + 1,) first light point of each region (propagate)
    samples: object = None  # (K, 2) the light points, texel units (propagate)
    occupancy: object = None  # device bits per slab: per texel (occupied), per column of BAND
    #                           rows, per column and per row (raster.occupancy_bits)
    pool: object = None  # the BufferPool its device buffers come from and go back to

    @property
    def delta(self):
        return float(self.depths[1] - self.depths[0])

    def texel_coords(self, light_points):
        """(N, 3) light-space points -> (N, 3) float32 (x, y, slice) as the lookup kernel reads
        them: centre-based texel coordinates and a fractional slice index."""
        q = np.asarray(light_points, np.float64)
        x = (q[:, 0] - self.origin[0]) / self.texel - 0.5
        y = (q[:, 1] - self.origin[1]) / self.texel - 0.5
        z = (q[:, 2] - self.depths[0]) / self.delta
        return np.stack([x, y, z], axis=1).astype(np.float32)

    def release(self):
        """Give back the device buffers (visibility, slabs, occupancy) to the buffer pool."""
        for name in ('vis', 'occupancy', 'zrange'):
            buf = getattr(self, name)
            if isinstance(buf, cl.MemoryObjectHolder):
                self.pool.recycle(buf)
                setattr(self, name, None)


def fit_stack(frame, light_tris, lit_points, slice_count, slice_res):
    """Depths and grid of a stack. light_tris: (T, 3, 3) light-space occluder corners;
    lit_points: (M, 3) light-space points that must lie inside (lookups of lit receivers).
    Returns (depths (S,), origin (2,), texel, (nx, ny)).

    Laterally the grid covers the lit points and the light itself: every ray from a receiver
    to the light stays within their convex hull, so that is all the occluders that matter, and
    the widest penumbra is inside it. In depth the slices run from the nearest occluder (there
    is nothing to trace before it) to the farthest occluder or lit point.
    """
    poly = frame.to_light(frame.polygon)
    uv = np.concatenate([lit_points[:, :2], poly[:, :2]])
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    extent = float((hi - lo).max())
    scale = max(extent, float(np.abs(lit_points[:, 2]).max(initial=0.0)), 1e-6)
    texel = max(extent, 1e-6 * scale) / (slice_res - 2)  # one texel of margin on each side
    dims = np.minimum(np.ceil((hi - lo) / texel - 1e-9).astype(int) + 2, slice_res)
    dims = np.maximum(dims, 2)
    origin = (lo + hi) / 2 - dims * texel / 2
    w = light_tris[..., 2].reshape(-1)
    in_front = light_tris[..., 2].max(axis=1) > 0
    w0 = max(0.0, float(light_tris[in_front][..., 2].min(initial=np.inf))) if in_front.any() else 0.0
    w1 = max(float(w.max(initial=0.0)), float(lit_points[:, 2].max(initial=0.0)))
    w0 = min(w0, w1)
    span = max(w1 - w0, 1e-6 * scale)
    depths = w0 + span * np.arange(slice_count) / (slice_count - 1)
    return depths, origin, float(texel), (int(dims[0]), int(dims[1]))


def slab_array(queue, stack):
    """The stack's slabs as an (S, ny, nx, 2) float32 host array (tests, debugging)."""
    if isinstance(stack.zrange, np.ndarray):
        return stack.zrange
    nx, ny = stack.dims
    out = np.empty((len(stack.depths), ny, nx, 2), np.float32)
    cl.enqueue_copy(queue, out, stack.zrange)
    return out


def stack_array(queue, stack):
    """The stack's visibility as an (S, K, ny, nx) bool host array, K = its light points,
    region-major (``stack.starts``; tests, debugging)."""
    nx, ny = stack.dims
    words = -(-nx // 32)
    out = np.empty((len(stack.depths), stack.starts[-1], ny, words), np.uint32)
    cl.enqueue_copy(queue, out, stack.vis)
    bits = (out[..., None] >> np.arange(32, dtype=np.uint32)) & 1
    return bits.reshape(out.shape[:3] + (32 * words,))[..., :nx].astype(bool)
