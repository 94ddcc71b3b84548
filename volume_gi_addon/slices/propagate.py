"""Visibility carried slice by slice from the light outward (kernel 'propagate'): the talk's
"repeated zoom and blur", each ray traced only as far as the previous slice, one bit per
texel and point of the light."""

import numpy as np
import pyopencl as cl

from ..clctx import padded, upload, LOCAL_SIZE
from .raster import occupancy_bits
from .sampling import light_samples


def propagate(queue, program, stack, rays, regions, pattern, phase=0, stride=1):
    """Carry visibility through ``stack`` from the light outward, on the device.

    rays: points on the light (light_samples' ``pattern``), the same for every slice, sorted
    into regions x regions equal parts of it (``stack.starts``). Each texel keeps one bit
    per point: whether that point is seen from it. A ray toward point k is blocked when it
    touches an occupied texel of the slab at a depth inside that texel's [zmin, zmax] (every
    texel it crosses is tested once, exactly), else it takes point k's bit where it lands on
    the previous slice. One bit per point, not a share of the light per region: a ray that
    passes an occluder reads what its own point sees, so an occluder that runs along the rays
    (a wall through the light, a box's side) blocks each ray once, where a share, cut again
    by the same occluder at every slab, compounds to black. The regions only weigh the points
    at the lookup (each receiver's share of the light from each: region_shares).

    Refreshes slices s >= 1 with s % stride == phase % stride (stride 1: all), in order, each
    reading slice s-1 as it is now; a stale stack (another light position) can thus be brought
    up to date a fraction per call, as the talk's demo does a quarter per frame. A stack with
    no ``vis`` of this shape gets one (slice 0 sees every point) and a full update. Returns the
    stack.
    """
    ctx, pool = queue.context, stack.pool
    nx, ny = stack.dims
    s_count = len(stack.depths)
    samples, starts = light_samples(stack.frame, stack, rays, regions, pattern)
    points = len(samples)
    plane = 4 * ny * -(-nx // 32)
    size = s_count * points * plane
    if (stack.vis is None or stack.vis.size != size or stack.regions != regions or
            not np.array_equal(stack.starts, starts)):
        if stack.vis is not None:
            pool.recycle(stack.vis)
        stack.vis = pool.buffer(ctx, size)
        # Slice 0 sees the whole light; a full update writes every other slice.
        cl.enqueue_fill_buffer(queue, stack.vis, np.uint32(0xFFFFFFFF), 0, points * plane)
        stride, phase = 1, 0
    stack.regions, stack.starts, stack.samples = regions, starts, samples
    stride = max(1, int(stride))
    todo = [s for s in range(1, s_count) if s % stride == phase % stride]
    if not todo:
        return stack
    occupancy_bits(queue, program, stack)
    bounds = np.concatenate([samples.min(axis=0), samples.max(axis=0)]).astype(np.float32)
    samples_buf = upload(ctx, samples)
    depths_buf = upload(ctx, np.asarray(stack.depths, np.float32))
    for s in todo:
        program.propagate(queue, padded(ny * -(-nx // 32)), (LOCAL_SIZE,), stack.vis,
                          stack.zrange, stack.occupancy, samples_buf, bounds, np.int32(points),
                          np.int32(s), depths_buf, np.int32(s_count), np.int32(nx),
                          np.int32(ny))
    queue.finish()
    samples_buf.release()
    depths_buf.release()
    return stack
