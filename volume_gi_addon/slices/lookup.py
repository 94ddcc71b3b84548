"""Receivers read the stack: where each one looks (clear of its own surface) and the
trilinear, optionally box-filtered, visibility there (kernel 'lookup')."""

import numpy as np
import pyopencl as cl

from ..clctx import padded, upload, LOCAL_SIZE


def lookup_points(frame, points, normals, texel, delta, normal_bias, depth_bias, toward=None):
    """Where each receiver reads the stack, in light space (N, 3) float64.

    A receiver's own surface lies in the slab it sits in, so the slice just behind it is dark;
    read ``normal_bias`` texels out along the normal (clear of the conservatively rasterised
    texel of its own surface) and then ``depth_bias`` slice spacings back along the line to
    ``toward`` (N, 3), the light-space point its light comes from (the regions' centres
    weighted by its shares of them; default the light's centre), clear of its own slab. Toward
    the centre, a receiver beside an occluder that reaches the light (a wall's face under a
    light it splits) would step into the occluder. This ignores occluders nearer than about
    that to the receiver: contact shadows start a slice or two from the contact.
    """
    q = frame.to_light(np.asarray(points, np.float64) +
                       normal_bias * texel * np.asarray(normals, np.float64))
    alpha = np.clip(depth_bias * delta / np.maximum(q[:, 2], 1e-12), 0.0, 1.0)[:, None]
    if toward is None:
        return q * (1.0 - alpha)
    return q + alpha * (np.asarray(toward, np.float64) - q)


def stack_visibility(queue, program, stack, coords, receivers, scale=None, blur=0.0,
                     weights=None):
    """Trilinear visibility of the stack at (N, 3) float32 ``coords`` (from texel_coords): at
    each texel around a point the share of each region's light points it sees, among those
    above the horizon of its receiver (``receivers``: (points, normals) (N, 3) in light
    space), summed with ``weights`` (N, C), each receiver's share of the light from each
    region (default: equal), times ``scale`` (N,) if given; ``blur`` > 0 box-filters it over
    that many texels (four taps). Returns (N,) float32."""
    ctx = queue.context
    n = len(coords)
    nx, ny = stack.dims
    packed = np.empty((max(n, 1), 4), np.float32)
    packed[:n, :3] = coords
    packed[:n, 3] = 1.0 if scale is None else scale
    # The receivers in texel units, so that the light's points sit at depth 0 as stored.
    where, normal = (np.zeros((max(n, 1), 4), np.float32) for _ in range(2))
    where[:n, :2] = (receivers[0][:, :2] - stack.origin) / stack.texel
    where[:n, 2] = receivers[0][:, 2] / stack.texel
    normal[:n, :3] = receivers[1]
    weighted = weights is not None and n > 0
    bufs = [upload(ctx, a) for a in (packed, np.asarray(stack.starts, np.int32),
                                     np.asarray(stack.samples, np.float32), where, normal,
                                     np.asarray(weights, np.float32) if weighted
                                     else np.zeros(1, np.float32))]
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * max(n, 1))
    program.lookup(queue, padded(n), (LOCAL_SIZE,), stack.vis, bufs[0], np.int32(n),
                   np.int32(nx), np.int32(ny), np.int32(len(stack.depths)), bufs[1], bufs[2],
                   bufs[3], bufs[4], np.int32(stack.regions ** 2), np.float32(blur), bufs[5],
                   np.int32(weighted), out_buf)
    out = np.empty(n, np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in bufs + [out_buf]:
        buf.release()
    return out
