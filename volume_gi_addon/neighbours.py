"""Receivers' nearest neighbours, and the surface filter that averages a traced quantity over
them (docs/design.md, Filtered sky).

The neighbours are found among the receivers near each in Morton order, in two orders whose
cells are offset from each other by a third of the points' box: a pair split by a cell
boundary in one is rarely split in both. Neither order's cells start at the box's corner, so
the points of a grid aligned with it (a plane's vertices) do not lie on cell boundaries,
where float rounding (the same scene at another scale) would choose their cells. An
approximation of the nearest (a neighbour can be missed), which the filter's weights do not
need exact.
"""

import numpy as np
import pyopencl as cl

from .bvh import BVH_STACK, morton_order
from .clctx import padded, per_receiver, upload, xyz0, LOCAL_SIZE

NEIGHBOURS = 32  # the list's length: the filter's widest support holds about this many
SPACING_RANK = 8  # a receiver's spacing: the distance to its 8th nearest neighbour
SECTORS = 8  # cl/neighbours.cl's: the free ways round a receiver's normal
WINDOW = 32  # receivers either side in each Morton order
SHIFTS = (0.1234, 0.1234 + 1 / 3)  # of the points' box, the two orders' cells' offsets
DEFINES = {'NEIGHBOURS': NEIGHBOURS, 'SECTORS': SECTORS,  # cl/neighbours.cl's
           'BVH_STACK': BVH_STACK}
BYTES_PER_RECEIVER = 8 * NEIGHBOURS + 4 * SECTORS + 52  # the lists and distances, the free
# ways, points, normals, values and widths


def nearest(queue, program, points):
    """(N, NEIGHBOURS) int32 indices of each of ``points``' ((N, 3)) nearest others found,
    nearest first (-1 where fewer were), and their (N, NEIGHBOURS) float32 squared
    distances (kernel nearest_in_window)."""
    n = len(points)
    ctx = queue.context
    bufs = [upload(ctx, xyz0(points)),
            cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * NEIGHBOURS * max(n, 1)),
            cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * NEIGHBOURS * max(n, 1))]
    try:
        for i, shift in enumerate(SHIFTS):
            order = morton_order(points, shift).astype(np.int32)
            rank = np.empty(n, np.int32)
            rank[order] = np.arange(n, dtype=np.int32)
            order_buf, rank_buf = upload(ctx, order), upload(ctx, rank)
            try:
                program.nearest_in_window(queue, padded(n), (LOCAL_SIZE,), bufs[0], np.int32(n),
                                          order_buf, rank_buf, np.int32(WINDOW), np.int32(i == 0),
                                          bufs[1], bufs[2])
                queue.finish()
            finally:
                order_buf.release()
                rank_buf.release()
        lists = np.empty((n, NEIGHBOURS), np.int32)
        dist2 = np.empty((n, NEIGHBOURS), np.float32)
        cl.enqueue_copy(queue, lists, bufs[1])
        cl.enqueue_copy(queue, dist2, bufs[2])
    finally:
        for buf in bufs:
            buf.release()
    return lists, dist2


def widths(near, radius, spacing):
    """(N,) float32: each receiver's filter width, the lesser of ``radius`` ((N,) metres) and
    ``spacing`` times its distance to its SPACING_RANK-th neighbour in ``near``
    (nearest()'s lists and squared distances); 0 where it has fewer neighbours."""
    lists, dist2 = near
    rank = SPACING_RANK - 1
    spaced = np.where(lists[:, rank] >= 0, spacing * np.sqrt(dist2[:, rank]), 0.0)
    return np.minimum(radius, spaced).astype(np.float32)


def free_ways(queue, program, points, normals, width, hierarchy, touch):
    """(N, SECTORS) float32: how far each receiver sees along its surface past the
    triangles of ``hierarchy`` (a bvh.Hierarchy; surfaces within ``touch`` metres of a ray's
    start do not block it), SECTORS ways round its normal, for a filter ``width`` ((N,)
    metres) wide (kernel free_ways)."""
    width_buf = upload(queue.context, np.ascontiguousarray(width, np.float32))
    try:
        return per_receiver(queue, program.free_ways, points, normals, width_buf,
                            hierarchy.nodes, hierarchy.frames, np.float32(touch),
                            channels=SECTORS)
    finally:
        width_buf.release()


def surface_filter(queue, program, points, normals, values, source, near, width, free):
    """(N, 4) float32: ``values`` ((N, 4)) each averaged with those of its neighbours
    ``near`` (nearest()'s lists and distances) on its own surface, within its ``free`` ways
    (free_ways()'s), neighbours weighted by ``source`` ((N,), 0: not a source), the
    filter's ``width`` ((N,) metres) per receiver (kernel surface_filter)."""
    n = len(points)
    ctx = queue.context
    arrays = (xyz0(points), xyz0(normals), np.ascontiguousarray(values, np.float32),
              np.ascontiguousarray(source, np.float32), near[0],
              np.ascontiguousarray(width, np.float32), np.ascontiguousarray(free, np.float32))
    bufs = [upload(ctx, a) for a in arrays]
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 16 * max(n, 1))
    try:
        program.surface_filter(queue, padded(n), (LOCAL_SIZE,), bufs[0], bufs[1], np.int32(n),
                               *bufs[2:], out_buf)
        out = np.empty((n, 4), np.float32)
        cl.enqueue_copy(queue, out, out_buf)
    finally:
        for buf in bufs + [out_buf]:
            buf.release()
    return out
