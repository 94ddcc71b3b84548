"""Texels of UV-mapped triangles as receivers, and the margin around their islands.

An image bake lights one point per texel, as a vertex bake lights one per vertex
(docs/design.md, Image textures). A texel is baked when its square touches a triangle in UV
space (conservative coverage, so texels on seams and along thin islands get light); it is lit
at its centre when a triangle holds that, else at the nearest point of the nearest triangle
it touches. Where islands overlap, a texel takes the triangle whose edges its centre lies
deepest inside (ties to the lower index), and the overlap is counted for a warning. Texels no
triangle touches are filled from their lit neighbours over the margin, as Cycles' extend
margin does. Kernels: cl/texels.cl.
"""

from typing import NamedTuple

import numpy as np
import pyopencl as cl

from .clctx import padded, upload, LOCAL_SIZE
from .errors import VolumeGIError

BAND_TEXELS = 4096  # texels one work-item tests: big triangles are split into bands of rows
SCORE_SCALE = 256  # scores in 1/256 texel, as integers for atomic_max
INSIDE = 1.0 / 256  # a centre this far inside two triangles' edges counts as an overlap
NO_OWNER = np.iinfo(np.int32).max
DEFINES = dict(SCORE_SCALE=SCORE_SCALE, INSIDE_SCORE=int(INSIDE * SCORE_SCALE))


class Texels(NamedTuple):
    """texel: (M,) index y * width + x of each baked texel (row 0 is v = 0, as Blender
    stores pixels); triangle: (M,) the triangle it samples; weights: (M, 3) the barycentric
    weights of its sample point on that triangle; overlapping: texels whose centre lies
    inside more than one triangle."""

    texel: np.ndarray
    triangle: np.ndarray
    weights: np.ndarray
    overlapping: int
    width: int
    height: int

    def interpolate(self, corner_values):
        """(T, 3, K) values at the triangles' corners -> (M, K) at the texels' sample points."""
        values = np.asarray(corner_values)[self.triangle]
        return np.einsum('mk,mkc->mc', self.weights, values)


def bands(corners, width, height):
    """The work of texel_cover: (B, 5) int32 rows (triangle, x0, y0, x1, y1) covering each
    triangle's box of texels (clipped to the image) in bands of at most BAND_TEXELS. Triangles
    without area in UV space or outside the image get none."""
    p = np.asarray(corners, np.float64).reshape(-1, 3, 2)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    lo = np.maximum(np.floor(p.min(axis=1)), 0)
    hi = np.minimum(np.floor(p.max(axis=1)), (width - 1, height - 1))
    keep = np.flatnonzero(np.isfinite(area2) & (np.abs(area2) > 1e-12) & (lo <= hi).all(axis=1))
    lo, hi = lo[keep].astype(np.int64), hi[keep].astype(np.int64)
    columns, rows = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    per_band = np.maximum(1, BAND_TEXELS // columns)
    count = -(-rows // per_band)
    which = np.repeat(np.arange(len(keep)), count)
    first = np.arange(len(which)) - np.repeat(np.cumsum(count) - count, count)
    y0 = lo[which, 1] + first * per_band[which]
    y1 = np.minimum(y0 + per_band[which] - 1, hi[which, 1])
    return np.ascontiguousarray(np.column_stack(
        [keep[which], lo[which, 0], y0, hi[which, 0], y1]), np.int32)


def rasterise(engine, uv, width, height):
    """The texels of a ``width`` x ``height`` image that triangles with corner UVs ``uv``
    (T, 3, 2) touch, found on ``engine``'s device. Returns Texels."""
    if width < 1 or height < 1:
        raise VolumeGIError(f"An image of {width} x {height} texels has no texels")
    queue, ctx = engine.queue, engine.queue.context
    program = engine.program('texels', DEFINES)
    corners = np.ascontiguousarray(np.asarray(uv, np.float64).reshape(-1, 3, 2) *
                                   (width, height), np.float32)
    work = bands(corners, width, height)
    n = width * height
    best = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * n)
    inside = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * n)
    owner = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * n)
    cl.enqueue_fill_buffer(queue, best, np.int32(np.iinfo(np.int32).min), 0, 4 * n)
    cl.enqueue_fill_buffer(queue, inside, np.int32(0), 0, 4 * n)
    cl.enqueue_fill_buffer(queue, owner, np.int32(NO_OWNER), 0, 4 * n)
    buffers = [upload(ctx, corners), upload(ctx, work if len(work) else np.zeros(5, np.int32))]
    for step in (0, 1):
        program.texel_cover(queue, padded(len(work)), (LOCAL_SIZE,), buffers[0], buffers[1],
                            np.int32(len(work)), np.int32(width), np.int32(step), best,
                            inside, owner)
    owners, held = np.empty(n, np.int32), np.empty(n, np.int32)
    cl.enqueue_copy(queue, owners, owner)
    cl.enqueue_copy(queue, held, inside)
    texel = np.flatnonzero(owners != NO_OWNER).astype(np.int32)
    weights = np.empty((len(texel), 3), np.float32)
    if len(texel):
        listed = upload(ctx, texel)
        out = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, weights.nbytes)
        program.texel_weights(queue, padded(len(texel)), (LOCAL_SIZE,), buffers[0], listed,
                              owner, np.int32(len(texel)), np.int32(width), out)
        cl.enqueue_copy(queue, weights, out)
        buffers += [listed, out]
    for buf in buffers + [best, inside, owner]:
        buf.release()
    return Texels(texel, owners[texel], weights, int((held > 1).sum()), width, height)


def dilate(engine, rgba, filled, margin):
    """Extend the filled texels of ``rgba`` (H, W, 4) into ``margin`` rings of unfilled ones,
    each new texel the mean of its filled 8-neighbours. Returns new (rgba, filled) arrays."""
    rgba = np.ascontiguousarray(rgba, np.float32)
    filled = np.ascontiguousarray(filled, np.int32)
    h, w = filled.shape
    if margin < 1 or not filled.any() or filled.all():
        return rgba.copy(), filled.astype(bool)
    queue, ctx = engine.queue, engine.queue.context
    program = engine.program('texels', DEFINES)
    flags = cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR
    colour = [cl.Buffer(ctx, flags, hostbuf=rgba), cl.Buffer(ctx, cl.mem_flags.READ_WRITE,
                                                             rgba.nbytes)]
    mask = [cl.Buffer(ctx, flags, hostbuf=filled), cl.Buffer(ctx, cl.mem_flags.READ_WRITE,
                                                             filled.nbytes)]
    for ring in range(int(margin)):
        a, b = ring % 2, 1 - ring % 2
        program.texel_dilate(queue, padded(h * w), (LOCAL_SIZE,), colour[a], mask[a],
                             np.int32(w), np.int32(h), colour[b], mask[b])
    last = int(margin) % 2
    cl.enqueue_copy(queue, rgba, colour[last])
    cl.enqueue_copy(queue, filled, mask[last])
    for buf in colour + mask:
        buf.release()
    return rgba, filled.astype(bool)
