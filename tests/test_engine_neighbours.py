"""The surface filter's kernels (cl/neighbours.cl) against numpy: the neighbour search,
the free ways along a receiver's surface and the filter's weighted sums."""

import numpy as np

from volume_gi_addon import bvh, neighbours, primitives
from volume_gi_addon.clctx import FAR_AWAY

import reference as ref

SIDE_TURN = 0.1234  # cl/bvh.h's
LIFT, PAST, EDGE = 0.25, 1.1, np.exp(-2.0)  # cl/neighbours.cl's


def program(e):
    return e.program('neighbours', neighbours.DEFINES)


def test_neighbours_are_near_sorted_and_mostly_the_nearest():
    # A plane's grid of vertices (ties everywhere) and a random cloud on a sphere.
    g = np.linspace(-1, 1, 30)
    x, y = np.meshgrid(g, g)
    rng = np.random.default_rng(2)
    sphere = rng.normal(size=(900, 3))
    sphere = sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + [3.0, 0, 0]
    points = np.concatenate([np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]),
                             sphere]).astype(np.float32)
    e = ref.engine()
    lists, dist2 = neighbours.nearest(e.queue, program(e), points)
    n, k = len(points), neighbours.NEIGHBOURS
    assert lists.shape == (n, k) and (lists >= 0).all()  # 1,800 points: every list full
    assert (lists != np.arange(n)[:, None]).all()
    assert all(len(set(row)) == k for row in lists)
    truth = ((points[lists] - points[:, None]) ** 2).sum(axis=2)
    ref.compare('neighbour_dist2', dist2, truth, max_abs=1e-6)
    assert (np.diff(dist2, axis=1) >= 0).all()
    # Against the exact 32 nearest, each set apart. The spacing (the 8th's distance) is
    # never below the exact one and within 1.5 times it for 95 % of the points; the lists
    # share most of theirs. Measured: the grid 0.89 of the entries, the spacing exact for
    # 87 % of the points and 1.41x at the 95th percentile (5.7x at the worst, a point
    # whose neighbours fall across both orders' cell boundaries); the sphere 0.81, 78 %,
    # 1.19x (1.68x).
    rank = neighbours.SPACING_RANK - 1
    for part in (slice(0, 900), slice(900, n)):
        own = points[part]
        all2 = ((own[:, None] - own[None]) ** 2).sum(axis=2)
        np.fill_diagonal(all2, np.inf)
        exact = np.sort(all2, axis=1)[:, rank]
        found = dist2[part, rank]
        assert (found >= exact * (1 - 1e-6)).all()
        assert np.percentile(np.sqrt(found / exact), 95) < 1.5
        nearest = np.argsort(all2, axis=1)[:, :k] + part.start
        same = np.mean([len(set(a) & set(b)) / k for a, b in zip(lists[part], nearest)])
        assert same > 0.75, same
    # The empty entries of a short list: -1 at the finite FAR_AWAY.
    few_lists, few_dist2 = neighbours.nearest(e.queue, program(e), points[:5])
    assert (few_lists[:, 4:] == -1).all() and (few_dist2[:, 4:] == np.float32(FAR_AWAY)).all()


def free_ways_numpy(points, normals, width, tris, touch):
    out = np.zeros((len(points), neighbours.SECTORS))
    for i, (p, n, s) in enumerate(zip(points, normals, width)):
        t_axis, b_axis = ref.cone_frame(n)
        reach = 2 * s * PAST
        start = p + LIFT * reach * n
        for k in range(neighbours.SECTORS):
            a = k * 2 * np.pi / neighbours.SECTORS + SIDE_TURN
            d = np.cos(a) * t_axis + np.sin(a) * b_axis
            out[i, k] = min(ref.ray_nearest(start, d, tris, touch), reach) if reach > 0 else 0
    return out


def test_free_ways_match_numpy():
    # A floor with a wall standing on it: receivers on the floor near the wall see it in
    # the sectors that face it.
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (4, 4)),
                           primitives.box((-0.02, -1, 0), (0.02, 1, 1), 2)]).astype(np.float32)
    rng = np.random.default_rng(4)
    points = np.column_stack([rng.uniform(-0.6, 0.6, 40), rng.uniform(-0.5, 0.5, 40),
                              np.zeros(40)]).astype(np.float32)
    points[np.abs(points[:, 0]) < 0.05, 0] += 0.1  # not inside the wall
    normals = np.tile(np.float32([0, 0, 1]), (40, 1))
    width = rng.uniform(0.0, 0.3, 40).astype(np.float32)
    width[:3] = 0.0
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    got = neighbours.free_ways(e.queue, program(e), points, normals, width, hierarchy, 1e-5)
    hierarchy.release()
    expected = free_ways_numpy(points, normals, width, tris, 1e-5)
    ref.compare('free_ways', got, expected, max_abs=1e-5)  # measured 6e-8
    assert (expected < 2 * width[:, None] * PAST - 1e-4).any()  # the wall stops some


def surface_filter_numpy(points, normals, values, source, lists, width, free):
    out = np.array(values, np.float64)
    for i, (p, n, s) in enumerate(zip(points, normals, width)):
        if not s > 0:
            continue
        t_axis, b_axis = ref.cone_frame(n)
        total, acc = 1.0, np.array(values[i], np.float64)
        for j in lists[i]:
            if j < 0:
                break
            e = points[j] - p
            d, z, facing = e @ e, e @ n, n @ normals[j]
            if d > 4 * s * s or facing <= 0 or source[j] == 0:
                continue
            x, y = e @ t_axis, e @ b_axis
            along = PAST * np.hypot(x, y)
            sector = (np.arctan2(y, x) - SIDE_TURN) / np.pi * neighbours.SECTORS / 2
            k0 = int(np.floor(sector)) % neighbours.SECTORS
            if along >= min(free[i, k0], free[i, (k0 + 1) % neighbours.SECTORS]):
                continue
            w = source[j] * facing ** 8 * (np.exp(-d / (2 * s * s)) - EDGE) * \
                np.exp(-z * z * 8 / (s * s))
            acc += w * values[j]
            total += w
        out[i] = acc / total
    return out


def test_filter_matches_numpy():
    # A bumpy sheet (normals and heights vary), random values, sources and widths; free
    # ways short in some sectors, so neighbours are left out by direction too.
    rng = np.random.default_rng(6)
    n = 400
    xy = rng.uniform(-1, 1, (n, 2))
    points = np.column_stack([xy, 0.05 * np.sin(4 * xy[:, 0])]).astype(np.float32)
    normals = rng.normal([0, 0, 1], 0.3, (n, 3))
    normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    values = rng.uniform(0, 1, (n, 4)).astype(np.float32)
    source = (rng.uniform(size=n) > 0.1).astype(np.float32)
    e = ref.engine()
    near = neighbours.nearest(e.queue, program(e), points)
    width = neighbours.widths(near, rng.uniform(0.02, 0.3, n), 1.0)
    free = rng.uniform(0.0, 0.8, (n, neighbours.SECTORS)).astype(np.float32)
    got = neighbours.surface_filter(e.queue, program(e), points, normals, values, source, near,
                                    width, free)
    expected = surface_filter_numpy(points.astype(np.float64), normals.astype(np.float64),
                                    values, source, near[0], width, free)
    # float32 sums of up to 33 weights against float64 (measured 2.3e-7).
    ref.compare('surface_filter', got, expected, max_abs=1e-5)
    assert np.abs(expected - values).max() > 0.1  # it does average
