"""A bounding volume hierarchy over triangles for exact ray queries (docs/design.md, Traced
sky): a linear BVH (Karras 2012, "Maximizing parallelism in the construction of BVHs,
octrees and k-d trees"), its keys sorted on the host and its nodes built by the kernels of
cl/bvh.cl, traversed by those of cl/bvh.h (bvh_ray_blocked, bvh_next_overlap).

Triangles are sorted by the Morton code of their centroids (30 bits, ties broken by index);
internal node i of the n - 1 splits the sorted run at the highest bit where its codes
differ. Each node keeps both children's boxes, so a traversal tests the two at once and
reads no leaf node: a child index c >= 0 is internal node c, c < 0 the triangle ~c of the
sorted order.
"""

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .clctx import LOCAL_SIZE, padded, upload, xyz0
from .grid import bounds

MORTON_BITS = 10  # per axis
BOX_PAD = 1e-6  # node boxes grow by this times the scene's diagonal (cl/bvh.cl, bvh_boxes)
BYTES_PER_TRIANGLE = 128  # device bytes a triangle costs: its node (64) and frame (64)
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


def morton_keys(centres):
    """Sorted-order keys: the 30-bit Morton code of each centre in their box, above its
    index (so every key differs). Returns (keys sorted, the order that sorts them)."""
    lo, hi = bounds(centres)
    cells = np.clip((centres - lo) / np.maximum(hi - lo, 1e-30) * (1 << MORTON_BITS), 0,
                    (1 << MORTON_BITS) - 1).astype(np.uint64)
    code = _spread(cells[:, 0]) << np.uint64(2) | _spread(cells[:, 1]) << np.uint64(1) | \
        _spread(cells[:, 2])
    keys = code << np.uint64(32) | np.arange(len(centres), dtype=np.uint64)
    order = np.argsort(keys, kind='stable')
    return keys[order], order


def triangle_frames(triangles):
    """Per triangle ((T, 3, 3)) its corner, two edges and unit normal (0 for a degenerate
    one) as (T, 4, 4) float32 rows of float4s, the layout the triangle tests read."""
    a, b, c = (np.asarray(triangles[:, k], np.float32) for k in range(3))
    e1, e2 = b - a, c - a
    normal = np.cross(e1, e2)
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(length > 0, normal / np.maximum(length, 1e-30), 0.0)
    return np.stack([xyz0(v) for v in (a, e1, e2, normal)], axis=1)


def build(queue, program, triangles):
    """The BVH of ``triangles`` ((T, 3, 3), T >= 1) on ``queue``'s device, for
    bvh_ray_blocked (cl/bvh.h); ``program``: the built cl/bvh.cl. Kernels bvh_splits and
    bvh_boxes. One triangle is built as two copies of it (a root needs two children)."""
    triangles = np.asarray(triangles, np.float32)
    count = len(triangles)
    if count == 1:
        triangles = np.concatenate([triangles, triangles])
    n = len(triangles)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    keys, order = morton_keys((a + b + c) / 3)
    lo, hi = np.minimum(np.minimum(a, b), c)[order], np.maximum(np.maximum(a, b), c)[order]
    tris, order = triangles[order], order % count
    scene_lo, scene_hi = bounds(triangles)
    pad = BOX_PAD * float(np.linalg.norm(scene_hi - scene_lo))
    ctx, mf = queue.context, cl.mem_flags
    kept = [cl.Buffer(ctx, mf.READ_WRITE, 64 * (n - 1))]
    scratch = [upload(ctx, keys), cl.Buffer(ctx, mf.READ_WRITE, 16 * (n - 1)),
               upload(ctx, xyz0(lo)), upload(ctx, xyz0(hi))]
    try:
        program.bvh_splits(queue, padded(n - 1), (LOCAL_SIZE,), scratch[0], np.int32(n),
                           scratch[1])
        program.bvh_boxes(queue, padded(n - 1), (LOCAL_SIZE,), scratch[1], np.int32(n),
                          scratch[2], scratch[3], np.float32(pad), kept[0])
        queue.finish()
        for buf in scratch:  # before the frames: the peak stays 128 bytes a triangle
            buf.release()
        scratch = []
        kept.append(upload(ctx, triangle_frames(tris)))
    except BaseException:
        for buf in kept + scratch:
            buf.release()
        raise
    return Hierarchy(*kept, order)
