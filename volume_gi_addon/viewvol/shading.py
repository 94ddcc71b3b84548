"""Receivers' light: read from the view volume, taking each light's direction from the
splatted gradient (formulas (1) and (2) of docs/design.md, View-aligned irradiance volume);
and the exact sum over every light in OpenCL, for receivers the volume does not cover."""

import numpy as np
import pyopencl as cl

from ..clctx import LOCAL_SIZE, float4, int4, padded, upload, xyz0
from ..errors import VolumeGIError

MODES = ('gradient', 'coherence')  # the kernel's mode is the index: the talk's formula (1), (2)
DEPTH_MARGIN = 1e-4  # a receiver is inside within this fraction of the depth range's ends


def shade(queue, program, volume, points, normals, mode, taps):
    """Per-receiver value from the built ViewVolume ``volume``.

    points, normals: (N, 3) world positions (metres) and unit normals. mode: one of MODES.
    taps > 1 averages that many lookups spread over one slice spacing along the view ray.
    Returns (colors (N, 3) float32 in docs/design.md units (Units), outside (N,) bool:
    receivers beyond the volume, whose value is the clamped lookup).
    """
    if mode not in MODES:
        raise VolumeGIError(f"Unknown view volume shading mode '{mode}'; use one of {MODES}")
    ctx = queue.context
    mf = cl.mem_flags
    n = len(points)
    view = volume.camera.view_matrix().astype(np.float32)
    points_buf = upload(ctx, xyz0(points))
    normals_buf = upload(ctx, xyz0(normals))
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 16 * max(n, 1))
    if volume.far_cube is not None:  # the far field's ambient cube
        far, cube, far_dims, far_map = volume.far_cube
        spare = []
    else:
        spare = [cl.Buffer(ctx, mf.READ_ONLY, 32)]
        far, cube, far_dims, far_map = spare[0], spare[0], int4(1, 1, 1), float4(0, 0, 0, 0)
    program.shade(queue, padded(n), (LOCAL_SIZE,), points_buf, normals_buf, np.int32(n),
                  view[0].copy(), view[1].copy(), view[2].copy(), volume.buffer,
                  int4(*volume.dims), volume.frustum(),
                  float4(1.0 / volume.far, DEPTH_MARGIN), np.int32(MODES.index(mode)),
                  np.int32(max(1, taps)), far, cube, far_dims, far_map, out_buf)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in [points_buf, normals_buf, out_buf] + spare:
        buf.release()
    return out[:, :3], out[:, 3] > 0.5


def exact_sum(queue, program, points, normals, records, index=None):
    """The exact unshadowed sum over all world-space light ``records`` (L, 4, 4, from
    lights.pack_lights) at points[index] (all points by default), in OpenCL.

    points, normals: (N, 3) world positions (metres) and unit normals. Returns
    (len(index), 3) float32 in docs/design.md units (Units).
    """
    index = np.arange(len(points)) if index is None else np.asarray(index)
    n = len(index)
    if n == 0 or len(records) == 0:
        return np.zeros((n, 3), np.float32)
    ctx = queue.context
    mf = cl.mem_flags
    bufs = [upload(ctx, a) for a in
            (xyz0(points), xyz0(normals), np.ascontiguousarray(index, np.int32),
             np.ascontiguousarray(records, np.float32))]
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 16 * n)
    program.exact(queue, padded(n), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2], np.int32(n),
                  bufs[3], np.int32(len(records)), out_buf)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in bufs + [out_buf]:
        buf.release()
    return out[:, :3]
