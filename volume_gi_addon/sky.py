"""SDF sky light: cone traces through the blurred SDF pyramid (technique 2 of the talk)."""

import math

import numpy as np
import pyopencl as cl

from .clctx import float4, padded, upload, xyz0, LOCAL_SIZE


def trace_reach(settings):
    """How far the farthest sample lies from the surface, in voxels."""
    return settings.normal_offset + settings.d0 * 2 ** (settings.steps - 1)


def sky_visibility(queue, program, pyramid, points, normals, settings):
    """Per-channel sky visibility in [0, 1] of each receiver.

    points, normals: (N, 3) float32 world positions (metres) and unit normals. Channels are
    red, green, blue; they differ only with colour bleeding. Returns (N, 3) float32.
    """
    ctx = queue.context
    n = len(points)
    points_buf, normals_buf = upload(ctx, xyz0(points)), upload(ctx, xyz0(normals))
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 16 * max(n, 1))
    grid = pyramid.grid
    program.sky_trace(queue, padded(n), (LOCAL_SIZE,), points_buf, normals_buf, np.int32(n),
                      pyramid.buffer, pyramid.levels_buffer, np.int32(len(pyramid.levels)),
                      float4(*grid.origin, grid.h), float4(*grid.upper), np.float32(settings.k),
                      np.float32(settings.d0), np.int32(settings.steps),
                      np.float32(settings.sky_skew), np.int32(settings.cones),
                      np.float32(math.cos(math.radians(settings.cone_angle))),
                      np.float32(settings.normal_offset), out_buf)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in (points_buf, normals_buf, out_buf):
        buf.release()
    return out[:, :3]
