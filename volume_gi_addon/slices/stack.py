"""The slice stack of one light: its light-space grid, the per-slab depth intervals of the
occluders, and the visibility planes propagate fills. Constants shared with cl/slices.cl live
here and reach the kernels as build options (DEFINES)."""

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .area_light import LightFrame

EMPTY = 1e30  # zmin of a texel with nothing in its slab (zmax is -EMPTY)
MAX_CROSSINGS = 16  # surfaces kept per texel column for inside/outside (more: ignored)
W = 16  # texels of a row per propagate work-item: one float16 (cl/slices.cl checks it)
PADX = 16  # replicated edge columns on each side of a stored visibility row
DEFINES = {'EMPTY_Z': f'{EMPTY:g}f', 'MAX_CROSSINGS': MAX_CROSSINGS, 'W': W, 'PADX': PADX}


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
    vis:     device buffer of S*C planes of visibility in [0, 1] (C = regions^2 channels, one
             per part of the light), each ny rows of ``row_stride`` float32 with the texels at
             PADX.. (see cl/slices.cl), or None before propagate; ``stack_array`` reads it
    """

    frame: LightFrame
    depths: np.ndarray
    origin: np.ndarray
    texel: float
    dims: tuple
    zrange: object
    vis: object = None
    crosses_light: bool = False  # some occluder pierces the light's plane inside its footprint
    regions: int = 1  # the light is split into regions x regions parts, a channel each
    occupancy: object = None  # device bits, one per texel per slab: occupied (propagate makes it)
    pool: object = None  # the BufferPool its device buffers come from and go back to

    @property
    def delta(self):
        return float(self.depths[1] - self.depths[0])

    @property
    def row_stride(self):
        return row_stride(self.dims[0])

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


def row_stride(nx):
    """Floats per stored row of a visibility plane: the texels rounded up to whole W-blocks,
    and PADX replicated edge columns on each side (cl/slices.cl)."""
    return PADX + W * (-(-int(nx) // W)) + PADX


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
    """The stack's visibility as an (S, C, ny, nx) float32 host array, C = regions^2
    channels (tests, debugging)."""
    nx, ny = stack.dims
    c = stack.regions ** 2
    out = np.empty((len(stack.depths), c, ny, stack.row_stride), np.float32)
    cl.enqueue_copy(queue, out, stack.vis)
    return np.ascontiguousarray(out[..., PADX:PADX + nx])
