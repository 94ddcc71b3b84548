"""Receivers read the stack: where each one reads it from (clear of its own surface) and
its visibility of the light, traced exactly through the triangles near it and read from the
stack beyond (kernel 'lookup')."""

import numpy as np
import pyopencl as cl

from ..bvh import FACES
from ..clctx import LOCAL_SIZE, float4, padded, upload, xyz0
from .sampling import axes_uv


def lookup_points(frame, points, normals, texel, normal_bias):
    """Where each receiver reads the stack from, in light space (N, 3) float64: ``normal_bias``
    texels out along its normal, clear of the conservatively rasterised texels of its own
    surface (the way there is traced, so a crease still darkens it)."""
    return frame.to_light(np.asarray(points, np.float64) +
                          normal_bias * texel * np.asarray(normals, np.float64))


def stack_visibility(queue, program, stack, receivers, hierarchy, hop, near, touch,
                     scale=None, blur=0.0, weights=None, sides=None):
    """Each receiver's visibility of the stack's light (kernel 'lookup'): per light point,
    the way from the receiver toward it traced exactly through ``hierarchy`` (a
    bvh.Hierarchy of the scene's triangles) up to the last slice at least ``near`` slice
    spacings nearer the light than its read point (``hop`` metres out along its normal),
    then that point's bit read there (bilinear; ``blur`` > 0 box-filters it over that many
    texels). Hits within ``touch`` metres of a receiver are its own surface. A region's share
    is the mean over its points above the receiver's horizon, summed with ``weights`` (N, C),
    each receiver's share of the light from each region (default: equal), times ``scale``
    (N,) if given. receivers: (points, normals) (N, 3), world; ``sides``: their records of
    their sides ((N, bvh.FACES)) and how far into them the ways start (metres), or None:
    from the points. Returns (N,) float32."""
    grid = float4(stack.origin[0], stack.origin[1], stack.texel, stack.depths[0])
    return _lookup(queue, program, stack.frame, (stack.vis, stack.dims, len(stack.depths)),
                   grid, stack.delta, stack.samples, stack.starts, receivers, hierarchy, hop,
                   near, touch, scale, blur, weights, sides)


def traced_visibility(queue, program, frame, points, receivers, ids, hierarchy, touch,
                      scale=None, weights=None, sides=None):
    """The traced model's visibility (the lookup with no stack): per light point, the way
    from each receiver to it traced exactly through ``hierarchy``, each receiver aiming at
    the points moved its own way within their cells (kernel light_point, by a hash of its
    index in ``ids`` (N,)); ``points``: (the points in cell units, (K, 2) float32, as
    sampling.cell_points gives them, the cells a side, the start of each region's points).
    Otherwise as stack_visibility."""
    cells_uv, cells, starts = points
    stackless = (cl.Buffer(queue.context, cl.mem_flags.READ_ONLY, 4), (1, 1), 0)
    light = (np.asarray(ids, np.int32), cells, axes_uv(frame), frame.disk)
    try:
        return _lookup(queue, program, frame, stackless, float4(0.0, 0.0, 1.0, 0.0), 1.0,
                       cells_uv, starts, receivers, hierarchy, 0.0, 0.0, touch, scale, 0.0,
                       weights, sides, light)
    finally:
        stackless[0].release()


def _lookup(queue, program, frame, stack, grid, delta, samples, starts, receivers, hierarchy,
            hop, near, touch, scale, blur, weights, sides, light=None):
    """Kernel 'lookup': stack = (visibility buffer, (nx, ny), slice count; 0: none), grid =
    (origin u, v, texel, depth of slice 0) and ``samples`` the light points in its texel
    units, or with ``light`` = (receiver indices, cells, axes_uv, disk) in cell units, moved
    per receiver (the traced model)."""
    ctx = queue.context
    vis, (nx, ny), count = stack
    points, normals = receivers
    n = len(points)
    weighted = weights is not None and n > 0
    bufs = [upload(ctx, a) for a in (
        xyz0(points if n else np.zeros((1, 3))), xyz0(normals if n else np.zeros((1, 3))),
        np.ones(max(n, 1), np.float32) if scale is None or not n else
        np.asarray(scale, np.float32).reshape(-1),
        np.asarray(starts, np.int32), np.asarray(samples, np.float32),
        np.asarray(weights, np.float32) if weighted else np.zeros(1, np.float32),
        np.zeros((max(n, 1), FACES), np.float32) if sides is None or not n else
        np.ascontiguousarray(sides[0], np.float32),
        np.zeros(1, np.int32) if light is None or not n else light[0])]
    cells, axes, disk = (0, np.zeros((2, 2)), False) if light is None else light[1:]
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * max(n, 1))
    try:
        program.lookup(queue, padded(n), (LOCAL_SIZE,), vis, np.int32(nx), np.int32(ny),
                       np.int32(count), bufs[0], bufs[1], np.int32(n), bufs[2], bufs[3],
                       bufs[4], np.int32(len(starts) - 1), float4(*frame.centre),
                       float4(*frame.u), float4(*frame.v), float4(*frame.n), grid,
                       np.float32(delta), np.float32(hop), np.float32(near), np.float32(blur),
                       hierarchy.nodes, hierarchy.frames, np.float32(touch), bufs[6],
                       np.float32(0.0 if sides is None else sides[1]), bufs[5],
                       np.int32(weighted), bufs[7], np.int32(cells),
                       float4(*np.asarray(axes, np.float64).reshape(-1)), np.int32(disk), out_buf)
        out = np.empty(n, np.float32)
        cl.enqueue_copy(queue, out, out_buf)
    finally:
        for buf in bufs + [out_buf]:
            buf.release()
    return out
