"""A bounding volume hierarchy over triangles for exact ray queries (docs/design.md, Traced
sky), built by locally-ordered clustering (Meister and Bittner 2018, "Parallel
Locally-Ordered Clustering for Bounding Volume Hierarchy Construction") and traversed by
the kernels of cl/bvh.h (bvh_ray_blocked, bvh_next_overlap).

Triangles are sorted by the Morton code of their centroids (30 bits, ties broken by index)
and start as one cluster each. Each round, every cluster finds, among the PLOC_RADIUS
before and after it in that order, the one whose union with it has the least surface area
(kernel ploc_nearest); each pair that chose each other becomes a node, which keeps its
place in the order; until one cluster is left. Nodes are numbered from the last made: the
root is node 0. Each node keeps both children's boxes, so a traversal tests the two at
once and reads no leaf node: a child index c >= 0 is internal node c, c < 0 the triangle
~c of the sorted order. A tree too deep for the traversal's stack is built balanced
instead; the live preview refits a kept tree to moved triangles (refit).
"""

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .clctx import LOCAL_SIZE, padded, upload, xyz0
from .grid import bounds

MORTON_BITS = 10  # per axis
BOX_PAD = 1e-6  # node boxes grow by this times the scene's diagonal: a ray with a zero
# direction component starting on a box's face would otherwise leave it as it enters, and
# miss the triangles in that face (the triangle test allows BARY_EPS past their edges)
PLOC_RADIUS = 16  # the clusters either side a cluster looks among for its nearest
FINISH_CLUSTERS = 4096  # this many clusters or fewer are clustered in one launch
BVH_STACK = 64  # the deepest tree a traversal's stack holds (cl/bvh.h); a deeper one is
# built balanced instead (a chain of triangles each smaller than the last clusters one by one)
# Device bytes a triangle costs at the peak, while building: its node (64) and frame (64),
# and the clusters' scratch (two sets of boxes and ids, its nearest and its move: 84)
BYTES_PER_TRIANGLE = 212
# A receiver's sides, the ways into its own faces its rays start along (cl/bvh.h): one per
# eighth of a turn about its normal; its record is FACES floats (a flag, the count, sides).
SIDES = 8
FACES = 4 * (1 + SIDES)


@dataclass
class Hierarchy:
    """Device buffers ``nodes`` (per internal node its children's boxes as (lo.xyz, child
    index as int32 bits, hi.xyz, 0) twice, left then right: 16 floats) and ``frames`` (per
    triangle in leaf order its corner, two edges and unit normal, float4s); ``order``: the
    triangles in leaf order (leaf ~k is triangle order[k])."""

    nodes: object
    frames: object
    order: np.ndarray
    key: str = ''  # what it was built from, for those who keep it (slices)

    def release(self):
        self.nodes.release()
        self.frames.release()


def _spread(v):
    """The low 10 bits of each uint64 spread to every third bit."""
    v = v & 0x3FF
    v = (v | (v << 16)) & 0x030000FF
    v = (v | (v << 8)) & 0x0300F00F
    v = (v | (v << 4)) & 0x030C30C3
    return (v | (v << 2)) & 0x09249249


def morton_order(centres, shift=0.0):
    """The order that sorts ``centres`` by the 30-bit Morton code of each in their box, ties
    by index; with ``shift``, the cells offset by that share of the box along every axis
    (their positions wrapped round it)."""
    lo, hi = bounds(centres)
    unit = (centres - lo) / np.maximum(hi - lo, 1e-30)
    if shift:
        unit = (unit + shift) % 1.0
    cells = np.clip(unit * (1 << MORTON_BITS), 0, (1 << MORTON_BITS) - 1).astype(np.uint64)
    code = _spread(cells[:, 0]) << np.uint64(2) | _spread(cells[:, 1]) << np.uint64(1) | \
        _spread(cells[:, 2])
    return np.argsort(code, kind='stable')


def _leaves(queue, program, triangles, order, frames):
    """The leaves' boxes (two device buffers of n float4s, lo and hi) of ``triangles`` in
    leaf order ``order``, their frames written into the device buffer ``frames`` (kernel
    bvh_leaves)."""
    n = len(triangles)
    corners = np.zeros((n, 3, 4), np.float32)
    corners[..., :3] = triangles
    ctx, flags = queue.context, cl.mem_flags
    boxes = [cl.Buffer(ctx, flags.READ_WRITE, 16 * n), cl.Buffer(ctx, flags.READ_WRITE, 16 * n)]
    sources = [upload(ctx, corners), upload(ctx, order.astype(np.int32))]
    try:
        program.bvh_leaves(queue, padded(n), (LOCAL_SIZE,), *sources, np.int32(n), *boxes,
                           frames)
        queue.finish()
    except BaseException:
        for buf in boxes:
            buf.release()
        raise
    finally:
        for buf in sources:
            buf.release()
    return boxes


def _pad(triangles):
    lo, hi = bounds(triangles)
    return np.float32(BOX_PAD * float(np.linalg.norm(hi - lo)))


def _doubled(triangles):
    """``triangles`` as float32, one triangle as two copies of it (a root needs two
    children)."""
    triangles = np.asarray(triangles, np.float32)
    return np.concatenate([triangles, triangles]) if len(triangles) == 1 else triangles


def refit(queue, program, hierarchy, triangles):
    """``hierarchy`` made over ``triangles`` (as many as it was built for, moved: a rigid
    object in the live preview; ``fits``) by making its boxes and frames again, its tree kept
    (kernel bvh_refit): about a sixth of a build, but its rays walk further the further the
    triangles moved from where they were clustered. Returns ``hierarchy``."""
    triangles = np.asarray(triangles, np.float32)
    n = len(triangles)
    if not fits(hierarchy, n):
        raise ValueError(f"a hierarchy of {len(hierarchy.order)} leaves refit to {n} triangles")
    boxes = _leaves(queue, program, triangles, hierarchy.order, hierarchy.frames)
    try:
        program.bvh_refit(queue, (1,), (1,), hierarchy.nodes, np.int32(n), *boxes,
                          _pad(triangles))
        queue.finish()
    finally:
        for buf in boxes:
            buf.release()
    return hierarchy


def fits(hierarchy, count):
    """Whether ``hierarchy`` has a leaf for each of ``count`` triangles (one triangle was
    built as two leaves of it, and refits to no other count)."""
    return count >= 2 and len(hierarchy.order) == count and hierarchy.order.max() == count - 1


def remade(queue, program, old, triangles):
    """A hierarchy over ``triangles``: ``old`` (a Hierarchy, or None) refit when it has as
    many leaves (refit), else a new build, ``old`` released."""
    if old is not None and fits(old, len(triangles)):
        try:
            return refit(queue, program, old, triangles)
        except BaseException:
            old.release()
            raise
    if old is not None:
        old.release()
    return build(queue, program, triangles)


def build(queue, program, triangles):
    """The BVH of ``triangles`` ((T, 3, 3), T >= 1) on ``queue``'s device, for
    bvh_ray_blocked (cl/bvh.h); ``program``: the built cl/bvh.cl. One triangle is built as
    two copies of it (a root needs two children)."""
    count = len(triangles)
    triangles = _doubled(triangles)
    n = len(triangles)
    order = morton_order((triangles[:, 0] + triangles[:, 1] + triangles[:, 2]) / 3)
    pad = _pad(triangles)
    ctx, flags = queue.context, cl.mem_flags
    kept = [cl.Buffer(ctx, flags.READ_WRITE, 64 * (n - 1)),
            cl.Buffer(ctx, flags.READ_WRITE, 64 * n)]  # the nodes, the frames
    try:
        boxes = _leaves(queue, program, triangles, order, kept[1])
        try:
            if cluster(queue, program, *boxes, n, pad, kept[0]) > BVH_STACK:
                corners = triangles[order]
                cl.enqueue_copy(queue, kept[0], balanced(corners.min(axis=1),
                                                         corners.max(axis=1), pad))
        finally:
            for buf in boxes:
                buf.release()
    except BaseException:
        for buf in kept:
            buf.release()
        raise
    return Hierarchy(*kept, order % count)


def cluster(queue, program, lo, hi, n, pad, nodes):
    """Write the n - 1 internal nodes over n >= 2 leaves, whose boxes are the device
    buffers lo..hi (n float4s each, in Morton order; used up), each box grown by ``pad``,
    into the device buffer ``nodes`` (Hierarchy.nodes' layout); returns the tree's height.
    Each round: every cluster's nearest (kernel ploc_nearest); a pair that chose each other
    is a node, the one earlier in the order its left child, numbered down from n - 2 as
    they are made (the root, made last, is node 0); the clusters that stay keep their order
    (kernel ploc_merge). By its lowest index, a choice is mutual for at least the pair of
    least union and lowest indices, so every round makes one node or more. The rounds from
    FINISH_CLUSTERS clusters on run in one launch (kernel ploc_finish): each round costs
    launches and copies, and the last few dozen have a few clusters."""
    ctx, flags = queue.context, cl.mem_flags
    scratch = []

    def buffer(size):
        scratch.append(cl.Buffer(ctx, flags.READ_WRITE, size))
        return scratch[-1]
    try:
        who = np.zeros((n, 2), np.int32)  # each cluster's node (or ~leaf) and height
        who[:, 0] = ~np.arange(n)
        scratch.append(cl.Buffer(ctx, flags.READ_WRITE | flags.COPY_HOST_PTR, hostbuf=who))
        now = [lo, hi, scratch[-1]]
        then = [buffer(16 * n), buffer(16 * n), buffer(8 * n)]
        nearest, moves = buffer(4 * n), buffer(8 * n)
        m, free = n, n - 2
        while m > FINISH_CLUSTERS:
            program.ploc_nearest(queue, padded(m), (LOCAL_SIZE,), now[0], now[1], np.int32(m),
                                 np.int32(PLOC_RADIUS), nearest)
            chosen = np.empty(m, np.int32)
            cl.enqueue_copy(queue, chosen, nearest)
            index = np.arange(m)
            mutual = chosen[chosen] == index
            stays, makes = ~(mutual & (chosen < index)), mutual & (index < chosen)
            kept, made = int(np.count_nonzero(stays)), int(np.count_nonzero(makes))
            move = np.full((m, 2), -1, np.int32)
            move[stays, 0] = np.arange(kept)
            move[makes, 1] = free - np.arange(made)
            free -= made
            cl.enqueue_copy(queue, moves, move)
            program.ploc_merge(queue, padded(m), (LOCAL_SIZE,), *now, nearest, moves,
                               np.int32(m), pad, *then, nodes)
            now, then, m = then, now, kept
        if m > 1:
            program.ploc_finish(queue, (LOCAL_SIZE,), (LOCAL_SIZE,), *now, *then, nearest,
                                moves, np.int32(m), np.int32(PLOC_RADIUS), np.int32(free),
                                pad, nodes)
        root = np.empty(2, np.int32)
        cl.enqueue_copy(queue, root, now[2])
        return int(root[1])
    finally:
        for buf in scratch:
            buf.release()


def balanced(lo, hi, pad):
    """The nodes ((n - 1) * 4, 4) float32, Hierarchy.nodes' layout, of a balanced tree over
    n >= 2 leaves of boxes lo..hi ((n, 3), in order), each box grown by ``pad``: node k
    splits its run of leaves in halves, its children numbered on in breadth-first order."""
    n = len(lo)
    levels, first, end, made = [], np.array([0]), np.array([n]), 1
    while len(first):  # each level's nodes: their runs, their children's runs and indices
        middle = (first + end) // 2
        runs = np.stack([first, middle, middle, end], axis=1).reshape(-1, 2)
        inner = runs[:, 1] - runs[:, 0] > 1
        child = np.where(inner, made + np.cumsum(inner) - 1, ~runs[:, 0])
        levels.append((made - len(first) + np.arange(len(first)), child.reshape(-1, 2)))
        made += int(inner.sum())
        first, end = runs[inner, 0], runs[inner, 1]
    nodes = np.zeros((n - 1, 4, 4), np.float32)
    box_lo, box_hi = np.zeros((n - 1, 3), np.float32), np.zeros((n - 1, 3), np.float32)
    for index, child in reversed(levels):  # the deepest first: each box from its children's
        leaf = child < 0
        leaf_index, node_index = np.where(leaf, ~child, 0), np.maximum(child, 0)
        child_lo = np.where(leaf[..., None], lo[leaf_index], box_lo[node_index])
        child_hi = np.where(leaf[..., None], hi[leaf_index], box_hi[node_index])
        box_lo[index], box_hi[index] = child_lo.min(axis=1), child_hi.max(axis=1)
        for side in (0, 1):
            nodes[index, 2 * side, :3] = child_lo[:, side] - pad
            nodes[index, 2 * side, 3] = child[:, side].astype(np.int32).view(np.float32)
            nodes[index, 2 * side + 1, :3] = child_hi[:, side] + pad
    return nodes.reshape(-1, 4)
