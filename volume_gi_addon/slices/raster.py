"""The stack's geometry on the device: occluders rasterised into per-slab depth intervals
(kernels 'raster', 'raster_finish') and one occupancy bit per texel (kernel 'occupancy')."""

import numpy as np
import pyopencl as cl

from ..clctx import padded, upload, LOCAL_SIZE
from .stack import BAND, EMPTY, MAX_CROSSINGS, SliceStack, fit_stack


def _slab_buffers(queue, program, pool, light_tris, depths, origin, texel, dims, slab_stride=1,
                  slab_phase=0, zr=None, want_inside=False):
    """Rasterise on the device into zr (a zrange buffer (S, ny, nx) float2, made when None):
    only slabs k % slab_stride == slab_phase (a partial update; the others keep what zr
    held). Returns (zr, inside buffer (S, ny, nx) uint8 or None). light_tris: (T, 3, 3)
    light-space corners (u, v, w), metres."""
    ctx = queue.context
    nx, ny = dims
    s_count = len(depths)
    plane = nx * ny
    slab_stride = max(1, int(slab_stride))
    slab_phase = int(slab_phase) % slab_stride
    tris = np.asarray(light_tris, np.float64).reshape(-1, 3, 3)
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    facing = np.where(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0, 1.0, -1.0)  # +1: faces the light
    corners = np.empty((len(tris), 3, 4), np.float32)
    corners[..., 0] = (tris[..., 0] - origin[0]) / texel
    corners[..., 1] = (tris[..., 1] - origin[1]) / texel
    corners[..., 2] = tris[..., 2]
    corners[..., 3] = facing[:, None]
    # Texel boxes, widened past the kernel's 1e-4-texel tolerance, clipped to the grid.
    lo = np.floor(corners[..., :2].min(axis=1) - 1e-3).astype(np.int64)
    hi = np.floor(corners[..., :2].max(axis=1) + 1e-3).astype(np.int64)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [nx - 1, ny - 1])
    keep = np.all(lo <= hi, axis=1) & (tris[..., 2].max(axis=1) >= depths[0]) & \
        (tris[..., 2].min(axis=1) <= depths[-1])
    corners, lo, hi = corners[keep], lo[keep], hi[keep]
    tiles = ((hi - lo) // 8 + 1).prod(axis=1)
    count = int(tiles.sum())
    empty = np.array([EMPTY, -EMPTY], np.float32)
    if zr is None:
        zr = pool.buffer(ctx, 8 * s_count * plane)
    if slab_stride == 1:
        cl.enqueue_fill_buffer(queue, zr, empty, 0, 8 * s_count * plane)
    else:
        for k in range(slab_phase, s_count, slab_stride):
            cl.enqueue_fill_buffer(queue, zr, empty, 8 * plane * k, 8 * plane)
    counts = pool.buffer(ctx, 4 * plane)
    cl.enqueue_fill_buffer(queue, counts, np.int32(0), 0, 4 * plane)
    keys = pool.buffer(ctx, 4 * MAX_CROSSINGS * plane)
    depth_buf = upload(ctx, np.asarray(depths, np.float32))
    pooled, temps = [counts, keys], [depth_buf]
    slabs = (np.int32(slab_stride), np.int32(slab_phase))
    if count:
        owner = np.repeat(np.arange(len(tiles)), tiles)
        local = np.arange(count) - np.repeat(np.cumsum(tiles) - tiles, tiles)
        pairs = np.stack([owner, local], axis=1).astype(np.int32)
        boxes = np.concatenate([lo, hi], axis=1).astype(np.int32)
        bufs = [upload(ctx, corners), upload(ctx, boxes), upload(ctx, pairs)]
        temps += bufs
        program.raster(queue, padded(count), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2],
                       np.int32(count), depth_buf, np.int32(s_count), np.int32(nx),
                       np.int32(ny), *slabs, zr, counts, keys)
    if want_inside:
        inside = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, s_count * plane)
        cl.enqueue_fill_buffer(queue, inside, np.uint8(0), 0, s_count * plane)
    else:
        inside = pool.buffer(ctx, 1)
        pooled.append(inside)
    program.raster_finish(queue, padded(plane), (LOCAL_SIZE,), zr, counts, keys, depth_buf,
                          np.int32(s_count), np.int32(nx), np.int32(ny), *slabs, inside,
                          np.int32(want_inside))
    queue.finish()
    for buf in temps:
        buf.release()
    for buf in pooled:
        pool.recycle(buf)
    return zr, (inside if want_inside else None)


def rasterise_slabs(queue, program, pool, light_tris, depths, origin, texel, dims):
    """Front and back depth of the occluders in every slab, per texel, from the triangles
    (OpenCL kernels 'raster' and 'raster_finish'; tests/reference.py has them in numpy).

    light_tris: (T, 3, 3) light-space corners (u, v, w). Returns host arrays (zrange
    (S, ny, nx, 2) float32, inside (S, ny, nx) bool: texel centre of slice s inside a solid).

    Conservative: a triangle touching a texel anywhere (within 1e-4 texel) counts there, with
    the exact depth range it has over the texel's square, so every surface point lies in its
    texel's [zmin, zmax] of the slab it is in, edge-on walls included.

    Why triangles and not the SDF volume: slices are aligned to the light, not the world grid,
    and a 128^3 voxel volume is 2-4x coarser than a 256^2 slice, which would blur exactly the
    sharp contact shadows this technique is for; triangles give every slice its own exact,
    conservative footprint, edge-on walls and occluders thinner than a slab included.

    Slices inside geometry (the talk's warning): a slab wholly inside a solid has no surface in
    it, so surfaces alone would let light through. Each texel column's crossings (at texel
    centres; the first MAX_CROSSINGS of them) are sorted by depth; a slice plane is inside when the nearest crossing before it
    faces the light (an entry) and the nearest after it faces away (an exit). Unlike a winding
    count this stays right with open meshes (a floor plane, a table top) in the column; a slab
    that starts or ends inside then extends its interval to that slice.
    """
    zr, inside = _slab_buffers(queue, program, pool, light_tris, depths, origin, texel, dims,
                               want_inside=True)
    nx, ny = dims
    zrange = np.empty((len(depths), ny, nx, 2), np.float32)
    flags = np.empty((len(depths), ny, nx), np.uint8)
    cl.enqueue_copy(queue, zrange, zr)
    cl.enqueue_copy(queue, flags, inside)
    pool.recycle(zr)
    inside.release()
    return zrange, flags.astype(bool)


def build_stack(queue, program, pool, frame, light_tris, lit_points, slice_count, slice_res,
                old=None, stride=1, phase=0):
    """The geometry of one light's stack (slabs on the device; ``propagate`` makes ``vis``).

    frame: LightFrame; light_tris: (T, 3, 3) light-space occluder corners (T may be 0);
    lit_points: (M, 3) light-space lookup points of the receivers the light reaches.
    old: the light's previous SliceStack or None. When it has the same grid and slice count,
    its visibility and slab buffers move to the new stack (no new allocation); then with
    ``stride`` > 1 (a partial update) only the slabs s % stride == phase % stride are
    rasterised again, the ones the partial propagate reads. Returns the stack.
    """
    if slice_count < 2 or slice_res < 4:
        raise ValueError("Irradiance slices need at least 2 slices of 4 x 4 texels")
    tris = np.asarray(light_tris, np.float64).reshape(-1, 3, 3)
    depths, origin, texel, dims = fit_stack(frame, tris, lit_points, slice_count, slice_res)
    poly = frame.to_light(frame.polygon)[:, :2]
    pierce = (tris[..., 2].min(axis=1) < 0) & (tris[..., 2].max(axis=1) > 0) & \
        np.all(tris[..., :2].max(axis=1) >= poly.min(axis=0), axis=1) & \
        np.all(tris[..., :2].min(axis=1) <= poly.max(axis=0), axis=1)
    stack = SliceStack(frame, depths, origin, texel, dims, None, crosses_light=bool(pierce.any()),
                       pool=pool)
    reuse = (old is not None and old.dims == dims and len(old.depths) == len(depths) and
             isinstance(old.zrange, cl.MemoryObjectHolder) and old.occupancy is not None)
    partial = reuse and stride > 1 and old.vis is not None
    zr = None
    if reuse:  # the buffers are the right size: keep them (no allocation, no page faults)
        stack.vis, stack.regions, stack.starts = old.vis, old.regions, old.starts
        stack.samples = old.samples
        stack.occupancy, zr = old.occupancy, old.zrange
        old.vis = old.occupancy = old.zrange = None
    if not partial:
        stride, phase = 1, 0
    stack.zrange, _ = _slab_buffers(queue, program, pool, tris, depths, origin, texel, dims, stride,
                                    phase, zr)
    occupancy_bits(queue, program, stack, stride, phase, always=True)
    return stack


def occupancy_bits(queue, program, stack, stride=1, phase=0, always=False):
    """Upload a host zrange if need be, and make the slabs' occupancy bits (one per texel,
    then one per column of BAND rows, then one per column and per row of the slab: the
    coarser ones let a segment skip empty space) if there are none (or ``always``): slabs
    s % stride == phase only, when there were."""
    ctx, pool = queue.context, stack.pool
    nx, ny = stack.dims
    s_count = len(stack.depths)
    if isinstance(stack.zrange, np.ndarray):  # new slabs: their bits are made anew
        stack.zrange = upload(ctx, np.asarray(stack.zrange, np.float32))
        always = True
    words = s_count * ny * (-(-nx // 32))
    bands = s_count * -(-ny // BAND) * (-(-nx // 32))
    projections = s_count * (-(-nx // 32) + -(-ny // 32))
    if stack.occupancy is None:
        stack.occupancy = pool.buffer(ctx, 4 * (words + bands + projections))
        stride, phase = 1, 0
    elif not always:
        return
    program.occupancy(queue, padded(words), (LOCAL_SIZE,), stack.zrange, np.int32(nx),
                      np.int32(ny), np.int32(s_count), np.int32(stride),
                      np.int32(phase % stride), stack.occupancy)
    program.occupancy_bands(queue, padded(bands), (LOCAL_SIZE,), stack.occupancy, np.int32(nx),
                            np.int32(ny), np.int32(s_count), np.int32(stride),
                            np.int32(phase % stride))
    program.occupancy_projections(queue, padded(s_count), (LOCAL_SIZE,), stack.occupancy,
                                  np.int32(nx), np.int32(ny), np.int32(s_count),
                                  np.int32(stride), np.int32(phase % stride))
