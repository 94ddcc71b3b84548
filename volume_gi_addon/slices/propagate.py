"""Visibility carried slice by slice from the light outward (kernel 'propagate'): the talk's
"repeated zoom and blur", each ray traced only as far as the previous slice."""

import numpy as np
import pyopencl as cl

from ..clctx import padded, upload, LOCAL_SIZE
from .raster import occupancy_bits
from .sampling import light_samples
from .stack import W


def propagate(queue, program, stack, rays, regions, pattern, phase=0, stride=1):
    """Carry visibility through ``stack`` from the light outward, on the device.

    rays: rays per texel, spread over regions x regions equal parts of the light (rounded up
    to a multiple of their count); each part keeps its own visibility channel, because
    averaging a ray's continuation over the whole light ("zoom and blur" with one channel)
    turns each penumbra's linear ramp into a narrower bell-shaped one (it convolves many small
    boxes, whose widths add only in quadrature); per-part channels keep which side of the light
    a ray came from. regions=1 is the talk's single channel.

    A ray is blocked when it touches an occupied texel of the slab at a depth inside that
    texel's [zmin, zmax]; every texel it crosses is tested once, exactly. Where a block of texels
    has no occupied texel within reach of any of its rays (most of a slab), each region's
    rays are all unblocked and land close together: one read where their mean lands stands
    for them (cl/slices.cl, propagate_fast).

    Refreshes slices s >= 1 with s % stride == phase % stride (stride 1: all), in order, each
    reading slice s-1 as it is now; a stale stack (another light position) can thus be brought
    up to date a fraction per call, as the talk's demo does a quarter per frame. A stack with
    no ``vis`` of this shape gets one (all ones) and a full update. Returns the stack.
    """
    ctx, pool = queue.context, stack.pool
    nx, ny = stack.dims
    s_count = len(stack.depths)
    plane = stack.row_stride * ny
    channels = regions * regions
    per_region = max(1, -(-int(rays) // channels))
    size = 4 * s_count * channels * plane
    if stack.vis is None or stack.vis.size != size or stack.regions != regions:
        if stack.vis is not None:
            pool.recycle(stack.vis)
        stack.vis = pool.buffer(ctx, size)
        # Slice 0 sees the whole light; a full update writes every other slice.
        cl.enqueue_fill_buffer(queue, stack.vis, np.float32(1.0), 0, 4 * channels * plane)
        stride, phase = 1, 0
    stack.regions = regions
    stride = max(1, int(stride))
    todo = [s for s in range(1, s_count) if s % stride == phase % stride]
    if not todo:
        return stack
    occupancy_bits(queue, program, stack)
    samples = light_samples(stack.frame, stack, per_region, regions, np.array(todo), pattern)
    bounds = np.concatenate([samples.min(axis=1), samples.max(axis=1)], axis=1)
    means = samples.reshape(len(todo), channels, per_region, 2).mean(axis=2)
    samples_buf, bounds_buf = upload(ctx, samples), upload(ctx, bounds.astype(np.float32))
    means_buf = upload(ctx, means.astype(np.float32))
    blocks = -(-nx // W)
    items = padded(-(-blocks // 2) * ny)  # pairs of blocks
    for n, s in enumerate(todo):
        program.propagate(queue, items, (LOCAL_SIZE,), stack.vis, stack.zrange,
                          stack.occupancy, samples_buf, means_buf, bounds_buf, np.int32(channels),
                          np.int32(per_region), np.int32(n * channels * per_region),
                          np.int32(n), np.int32(s), np.int32(nx), np.int32(ny),
                          np.int32(stack.row_stride), np.float32(stack.depths[s]),
                          np.float32(stack.delta))
    queue.finish()
    for buf in (samples_buf, means_buf, bounds_buf):
        buf.release()
    return stack
