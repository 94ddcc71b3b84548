"""The BVH of exact ray queries: its build against locally-ordered clustering in numpy, its
boxes, and its traversal against every triangle."""

import numpy as np
import pyopencl as cl
import pytest

from volume_gi_addon import bvh, clctx, primitives, sky
from volume_gi_addon.clctx import float4

import reference as ref


def nodes_of(hierarchy, queue):
    """The device nodes as (n - 1, 16) float32 and the child indices as (n - 1, 2) int."""
    count = max(len(hierarchy.order) - 1, 1)
    nodes = np.empty((count, 16), np.float32)
    cl.enqueue_copy(queue, nodes, hierarchy.nodes)
    return nodes, nodes.view(np.int32)[:, [3, 11]]


def clustered(count, seed):
    """Random small triangles, half of them packed into a corner 1 % wide."""
    rng = np.random.default_rng(seed)
    centres = rng.random((count, 1, 3))
    centres[: count // 2] *= 0.01
    return (centres + rng.normal(0, 0.002, (count, 3, 3))).astype(np.float32)


def test_nearest_clusters_match_numpy():
    """Boxes from a few distinct ones, so that many unions tie: the lowest index wins."""
    rng = np.random.default_rng(3)
    corner = rng.random((7, 3)).astype(np.float32)
    lo = corner[rng.integers(0, 7, 300)]
    hi = lo + rng.random((300, 3)).astype(np.float32) * 0.1
    e = ref.engine()
    ctx = e.queue.context
    out = np.empty(300, np.int32)
    buffers = [clctx.upload(ctx, clctx.xyz0(lo)), clctx.upload(ctx, clctx.xyz0(hi)),
               cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)]
    e.program('bvh').ploc_nearest(e.queue, clctx.padded(300), (clctx.LOCAL_SIZE,), buffers[0],
                                  buffers[1], np.int32(300), np.int32(bvh.PLOC_RADIUS),
                                  buffers[2])
    cl.enqueue_copy(e.queue, out, buffers[2])
    assert (out == ref.nearest_clusters(lo, hi, bvh.PLOC_RADIUS)).all()


@pytest.mark.parametrize('count, finish', [(2, 4096), (3, 4096), (17, 4096), (400, 4096),
                                           (400, 64), (3000, 256)])
def test_the_tree_is_clustered_as_in_numpy(count, finish, monkeypatch):
    """Node for node, in one launch (ploc_finish) and over rounds of ploc_merge first."""
    monkeypatch.setattr(bvh, 'FINISH_CLUSTERS', finish)
    tris = clustered(count, count)
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    nodes, _ = nodes_of(hierarchy, e.queue)
    hierarchy.release()
    assert (hierarchy.order == bvh.morton_order((tris[:, 0] + tris[:, 1] + tris[:, 2]) / 3)).all()
    leaves = tris[hierarchy.order]
    pad = np.float32(bvh.BOX_PAD * np.linalg.norm(tris.max(axis=(0, 1)) - tris.min(axis=(0, 1))))
    expected = ref.clustered_nodes(leaves.min(axis=1), leaves.max(axis=1), bvh.PLOC_RADIUS, pad)
    ids = [3, 11]  # each lo's w: float bits, some of them NaNs
    assert (nodes.view(np.int32)[:, ids] == expected.view(np.int32)[:, ids]).all()
    boxes = [k for k in range(16) if k not in ids]
    # relaxed maths: a box edge 3.5e-6 from the origin was once an ulp off
    assert np.allclose(nodes[:, boxes], expected[:, boxes], rtol=1e-6, atol=0)


def tree_height(hierarchy, tris, queue):
    """The height of the tree, checking that every box holds its subtree's triangles (their
    bounds grown by the pad) and every triangle is one leaf."""
    nodes, children = nodes_of(hierarchy, queue)
    leaves = np.zeros(max(len(tris), 2), int)
    pad = bvh.BOX_PAD * np.linalg.norm(tris.max(axis=(0, 1)) - tris.min(axis=(0, 1)))

    def check(node, lo, hi):
        """(the corners of the triangles under ``node``, inside lo..hi, its height); counts
        the leaves."""
        under, height = [], 0
        for side in (0, 1):
            box_lo = nodes[node, 8 * side:8 * side + 3]
            box_hi = nodes[node, 8 * side + 4:8 * side + 7]
            assert (box_lo >= lo).all() and (box_hi <= hi).all()
            child = children[node, side]
            if child < 0:
                leaves[~child] += 1
                corners, below = tris[hierarchy.order[~child]], 0
            else:
                corners, below = check(child, box_lo, box_hi)
            assert np.allclose(box_lo, corners.min(axis=0) - pad, rtol=0, atol=1e-6)
            assert np.allclose(box_hi, corners.max(axis=0) + pad, rtol=0, atol=1e-6)
            under.append(corners)
            height = max(height, below + 1)
        return np.concatenate(under).reshape(-1, 3), height
    _, height = check(0, np.full(3, -np.inf), np.full(3, np.inf))
    assert (leaves[:len(hierarchy.order)] == 1).all()
    return height


@pytest.mark.parametrize('count', [1, 2, 5000])
def test_every_box_holds_its_subtree_and_every_triangle_is_one_leaf(count):
    tris = clustered(count, 1)
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    assert tree_height(hierarchy, tris, e.queue) <= bvh.BVH_STACK
    hierarchy.release()


def test_a_tree_too_deep_for_the_stack_is_built_balanced():
    """Triangles nested in a corner, each 0.8 the size of the last, cluster one at a time:
    99 levels, over the traversal's stack; built balanced instead, 7 levels, traced right."""
    corner = np.float32([[0, 0, 0], [1, 0, 0], [0, 0, 1]])
    tris = (corner * 0.8 ** np.arange(100)[:, None, None]).astype(np.float32)
    e = ref.engine()
    program = e.program('bvh')
    scene_lo, scene_hi = tris.min(axis=(0, 1)), tris.max(axis=(0, 1))
    pad = np.float32(bvh.BOX_PAD * np.linalg.norm(scene_hi - scene_lo))
    leaves = tris[bvh.morton_order((tris[:, 0] + tris[:, 1] + tris[:, 2]) / 3)]
    ctx, flags = e.queue.context, cl.mem_flags
    boxes = [cl.Buffer(ctx, flags.READ_WRITE | flags.COPY_HOST_PTR, hostbuf=clctx.xyz0(b))
             for b in (leaves.min(axis=1), leaves.max(axis=1))]
    nodes = cl.Buffer(ctx, flags.READ_WRITE, 64 * 99)
    assert bvh.cluster(e.queue, program, *boxes, 100, pad, nodes) == 99
    hierarchy = bvh.build(e.queue, program, tris)
    assert tree_height(hierarchy, tris, e.queue) == 7
    starts = np.float32([[x, -0.2, 0.3 * x] for x in np.linspace(0.01, 1.2, 40)])
    toward = np.tile(np.float32([0.0, 1.0, 0.0]), (40, 1))
    trace = sky.trace_cones(e.queue, e.program('sky', sky.DEFINES), hierarchy, starts, toward,
                            np.arange(40), np.zeros((40, sky.FACES), np.float32), 0.0, 16, 1e-6)
    hierarchy.release()
    expected, _ = ref.sky_traced(tris, starts, toward, [()] * 40, 0.0, 16, 1e-6)
    assert 0 < expected.mean() < 1 and (trace.visibility == expected).all()


def test_rays_agree_with_every_triangle():
    """16 rays each from points on and off a box on a floor and near a clustered cloud,
    about random normals (the sky's trace), against a brute-force test of every triangle."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 4),
                           clustered(300, 2) + np.float32([1.0, 1.0, 0.2])]).astype(np.float32)
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    rng = np.random.default_rng(4)
    n = 120
    starts = np.concatenate([tris[rng.integers(0, len(tris), n // 2)].mean(axis=1),
                             rng.uniform([-2, -2, -0.5], [2, 2, 1.5], (n - n // 2, 3))])
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    no_sides = np.zeros((n, sky.FACES), np.float32)  # rays from the points themselves
    trace = sky.trace_cones(e.queue, e.program('sky', sky.DEFINES), hierarchy,
                            starts.astype(np.float32), normals.astype(np.float32), np.arange(n),
                            no_sides, 0.0, 16, 1e-5)
    hierarchy.release()
    got = trace.visibility
    expected, _ = ref.sky_traced(tris, starts.astype(np.float32), normals, [()] * n, 0.0, 16,
                              1e-5)
    assert 0.2 < expected.mean() < 0.8  # blocked and free rays both
    assert (got == expected).all(), np.argwhere(got != expected)


def test_axis_aligned_rays_from_box_faces_agree_with_every_triangle():
    """Rays along the axes (direction components exactly 0, a sun straight down) from a
    lattice of points on the floor's and the boxes' planes: a ray starting on a node box's
    face must not leave the box as it enters (the boxes are padded for it)."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 4),
                           primitives.box((1.0, 1.0, 0.5), (1.5, 1.5, 1.5), 2)]).astype(np.float32)
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    g = np.arange(-2, 2.01, 0.25)
    pts = np.array([[x, y, z] for x in g for y in g for z in (0.0, 0.5, 1.0, 1.5)], np.float32)
    no_sides = clctx.upload(e.queue.context, np.zeros((len(pts), sky.FACES), np.float32))
    wrong, blocked = 0, 0
    for axis in np.vstack([np.eye(3), -np.eye(3)]).astype(np.float32):
        normals = np.tile(axis, (len(pts), 1))  # rays from the points themselves:
        got = clctx.per_receiver(e.queue, e.program('sky', sky.DEFINES).sun_shadow, pts, normals,
                                 no_sides, np.float32(0.0), hierarchy.nodes, hierarchy.frames,
                                 float4(*axis, 0.0), np.int32(1), np.float32(1e-5))[:, 0]
        expected = np.array([0.0 if ref.ray_hits(p, axis.astype(np.float64), tris, 1e-5)
                             else 1.0 for p in pts.astype(np.float64)])
        wrong += int((got != expected).sum())
        blocked += int((expected == 0).sum())
    hierarchy.release()
    no_sides.release()
    assert blocked > 1000  # (measured 582 of 6,936 rays wrong with unpadded boxes)
    assert wrong == 0


@pytest.mark.parametrize('count', [2, 400])
def test_a_refit_hierarchy_holds_moved_triangles(count):
    """Half the triangles moved 0.3 away (a rigid object in the live preview): the refit
    tree's boxes are their bounds again, and rays agree with every triangle."""
    tris = clustered(count, 5)
    e = ref.engine()
    program = e.program('bvh')
    hierarchy = bvh.build(e.queue, program, tris)
    moved = tris.copy()
    moved[: max(count // 2, 1)] += np.float32([0.3, -0.2, 0.1])
    assert bvh.remade(e.queue, program, hierarchy, moved) is hierarchy
    assert tree_height(hierarchy, moved, e.queue) >= 1
    rng = np.random.default_rng(6)
    starts = rng.uniform(-0.3, 0.6, (60, 3)).astype(np.float32)
    normals = rng.normal(size=(60, 3)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    trace = sky.trace_cones(e.queue, e.program('sky', sky.DEFINES), hierarchy, starts, normals,
                            np.arange(60), np.zeros((60, sky.FACES), np.float32), 0.0, 16, 1e-6)
    expected, _ = ref.sky_traced(moved, starts, normals, [()] * 60, 0.0, 16, 1e-6)
    assert (trace.visibility == expected).all()
    fewer = moved[:-1]  # another count (for 2, one triangle: two leaves of it), built anew
    other = bvh.remade(e.queue, program, hierarchy, fewer)
    assert other is not hierarchy and tree_height(other, fewer, e.queue) >= 1
    other.release()
