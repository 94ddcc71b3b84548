"""Sky light: the trace kernel against numpy, and what a bake must get right."""

from dataclasses import replace

import numpy as np
import pytest

from volume_gi_addon import (BakeSettings, Engine, Light, SceneData, SceneObject,
                             VolumeGIError, bvh, primitives, sdf, sky, solids)
from volume_gi_addon.clctx import FAR_AWAY
from volume_gi_addon.grid import BYTES_PER_VOXEL, fit_grid
from volume_gi_addon.scene import equirect_directions

import reference as ref


def face_points(tris):
    """Centroids and unit normals of triangles."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return tris.mean(axis=1), n / np.linalg.norm(n, axis=1, keepdims=True)


def bake(tris, points, normals, albedo=None, world=(1, 1, 1), strength=1.0, **settings):
    albedo = np.full((len(tris), 3), 0.8) if albedo is None else albedo
    scene = SceneData(tris, albedo, points, normals, world_color=world, world_strength=strength)
    return ref.engine().bake(scene, BakeSettings(**settings))


def box_on_floor():
    return np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 4)])


def pyramid_over(tris, resolution, albedo=None, bleed=False):
    """``tris`` voxelised at ``resolution`` (grey unless ``albedo``): (grid, device pyramid)."""
    albedo = np.full((len(tris), 3), 0.8) if albedo is None else albedo
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), resolution, 3)
    e = ref.engine()
    return grid, sdf.build_pyramid(e.queue, e.program('sdf'), tris.astype(np.float32),
                                   albedo.astype(np.float32), grid, bleed * grid.h)


def box_pyramid(resolution, bleed):
    """The box on the floor (its box red) voxelised at ``resolution``: (triangles, grid,
    device pyramid)."""
    tris = box_on_floor()
    albedo = np.where(np.arange(len(tris))[:, None] < 128, [0.9, 0.9, 0.9], [0.8, 0.1, 0.1])
    return (tris, *pyramid_over(tris, resolution, albedo, bleed))


@pytest.mark.parametrize('cones,bleed,skew', [(1, False, 0.5), (5, True, 0.3), (9, False, 0.0)])
def test_trace_kernel_matches_numpy(cones, bleed, skew):
    tris, grid, pyr = box_pyramid(48, bleed)
    e = ref.engine()
    levels = [pyr.level_array(e.queue, lv).astype(np.float64) for lv in range(len(pyr.levels))]
    rng = np.random.default_rng(3)
    pts, nrm = face_points(tris)
    pick = rng.choice(len(pts), 300)
    # Jitter the normals so cone frames of every orientation are exercised, some facing down.
    nrm = nrm[pick] + rng.normal(0, 0.4, (300, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    s = BakeSettings(cones=cones, bleeding=bleed, sky_skew=skew, steps=6, k=0.2)
    got = sky.sky_visibility(e.queue, e.program('sky', sky.DEFINES), pyr, pts[pick].astype(np.float32),
                             nrm.astype(np.float32), s)
    expected = ref.sky_visibility(levels, grid, pts[pick], nrm, s)
    # float32 and -cl-fast-relaxed-math against float64 numpy: measured max 1e-6.
    ref.compare(f'sky_trace_{cones}', got, expected, max_abs=1e-4)
    assert expected.min() < 0.7 and expected.max() > 0.99  # the points see both shade and sky


def test_traced_kernel_matches_numpy():
    """Per ray, from its start into one of its receiver's sides, against every triangle in
    numpy; then the weighing of a textured world."""
    tris = box_on_floor()
    e = ref.engine()
    rng = np.random.default_rng(5)
    pts, nrm = face_points(tris)
    pick = rng.choice(len(pts), 60)
    pts = np.concatenate([pts[pick], tris[:8, 0]])  # and floor vertices, with sides
    nrm = np.concatenate([nrm[pick] + rng.normal(0, 0.3, (60, 3)), np.tile([0, 0, 1.0], (8, 1))])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    faces, _ = covered_by(tris, pts, nrm, 0.01, 1e-5, 32)
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    trace = sky.trace_cones(e.queue, e.program('sky', sky.DEFINES), hierarchy,
                            pts.astype(np.float32), nrm.astype(np.float32), np.arange(len(pts)),
                            faces, 1e-3, 8, 1e-5)
    hierarchy.release()
    got = trace.visibility
    sides = sides_of(faces)
    assert sum(len(own) > 0 for own in sides) >= 8
    expected, distance = ref.sky_traced(tris, pts, nrm, sides, 1e-3, 8, 1e-5)
    # Binary per ray; float32 against float64 could flip a ray grazing an edge: none did.
    ref.compare('sky_traced', got, expected, max_abs=0.0)
    ref.compare('sky_seen', trace.seen, expected.mean(axis=1), max_abs=1e-6)
    assert 0.1 < expected.mean() < 0.9  # shade and open sky both
    # The nearest blockers' harmonic mean distance (float32: measured within 4e-5).
    blocked = np.isfinite(distance)
    assert ((trace.distance >= FAR_AWAY) == ~blocked).all() and blocked.mean() > 0.5
    ref.compare('sky_traced_distance', trace.distance[blocked] / distance[blocked],
                np.ones(blocked.sum()), max_abs=1e-4)
    # The weighing against a world brighter toward +Z and +X, 5 x 7 texels (wrapping in u).
    rows, columns = np.meshgrid(np.arange(5), np.arange(7), indexing='ij')
    env = np.stack([1.0 + rows, 0.5 + 0.2 * columns, 0.3 + rows * columns / 10], axis=-1)
    weighed = sky.weigh(e.queue, e.program('sky', sky.DEFINES), trace, nrm.astype(np.float32),
                        env.astype(np.float32))
    ref.compare('sky_weigh', weighed, ref.sky_weigh(nrm, expected, env), max_abs=1e-4)


def test_world_map_is_averaged_over_a_cone_and_lights_an_open_floor():
    """A world whose radiance is a + b cos(theta) above the horizon (64 x 32 texels): an
    open up-facing floor bakes its cosine-weighted mean, a + 2b/3, from 16 cones."""
    dirs, area = equirect_directions(32, 64)
    a, b = np.array([0.2, 0.3, 0.5]), np.array([1.0, 0.6, 0.2])
    world = (a + b * dirs[:, 2:3].clip(0)).reshape(32, 64, 3)
    tris = primitives.plane((0, 0, 0), (3, 2), (6, 4))
    pts = np.random.default_rng(0).uniform([-1.5, -1, 0], [1.5, 1, 0], (50, 3))
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, np.tile([0.0, 0, 1], (50, 1)),
                      world_strength=2.0, world_map=world)
    got = ref.engine().bake(scene, BakeSettings(resolution=32, cones=16)).colors
    cosine = np.clip(dirs[:, 2], 0, None)
    exact = 2.0 * (world.reshape(-1, 3) * (cosine * area)[:, None]).sum(0) / np.pi
    # measured 0.022 of the brightest: each point's spiral is turned by its own hash
    ref.compare('world_map_floor', got, np.tile(exact, (50, 1)), max_abs=0.03 * exact.max())
    assert np.allclose(exact, 2.0 * (a + 2 * b / 3), rtol=2e-3)  # the integral itself


def test_world_map_directions_are_blenders():
    """Walls facing the four compass points over an open floor, under a world bright only
    toward +X (east) and a little toward +Y, black below the horizon: each bakes the
    cosine-weighted integral of the map over its hemisphere (64 cones: within 5 % of the
    brightest), so a map read mirrored or turned would go red."""
    dirs, area = equirect_directions(32, 64)
    above = dirs[:, 2] > 0
    world = np.where(above[:, None], 0.05 + 1.0 * (dirs[:, :1] > 0.3) + 0.4 * (dirs[:, 1:2] > 0.3),
                     0.0) * np.ones(3)
    tris = primitives.plane((0, 0, 0), (6, 6), (6, 6))
    normals = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    pts = np.array([[0.0, 0, 0.5]] * 4)
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, normals,
                      world_map=world.reshape(32, 64, 3))
    got = ref.engine().bake(scene, BakeSettings(resolution=32, cones=64)).colors[:, 0]
    expected = [(world[:, 0] * np.clip(dirs @ n, 0, None) * area).sum() / np.pi for n in normals]
    ref.compare('world_map_compass', got, np.array(expected), max_abs=0.05 * max(expected))
    assert expected[0] > 3 * expected[1] and expected[2] > 1.5 * expected[3]


def test_open_plane_bakes_to_the_world_colour():
    tris = primitives.plane((0, 0, 0), (3, 2), (6, 4))
    pts = np.random.default_rng(0).uniform([-1.5, -1, 0], [1.5, 1, 0], (500, 3))
    nrm = np.tile([0.0, 0, 1], (500, 1))
    r = bake(tris, pts, nrm, cones=9)
    ref.compare('plane_white', r.colors, np.ones((500, 3)), max_abs=1e-5)
    r = bake(tris, pts, nrm, world=(0.2, 0.5, 1.0), strength=2.0)
    ref.compare('plane_blue', r.colors, np.tile([0.4, 1.0, 2.0], (500, 1)), max_abs=1e-5)
    assert r.info['dims'][2] < 20, "a flat scene gets a flat grid"


def test_crease_is_darker_than_open_floor():
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-2, -2, 0), (2, -1.8, 1.5), 4)])  # a wall along y=-1.8
    pts = np.array([[0, -1.78, 0.0], [0, -1.5, 0.0], [0, -1.0, 0], [0, 1.5, 0.0]])
    nrm = np.tile([0.0, 0, 1], (4, 1))
    # Five steps reach 16 voxels: the crease is inside that reach, the open point outside it.
    c = bake(tris, pts, nrm, sky_model='CONES', cones=9, steps=5).colors[:, 0]
    assert c[0] < c[1] < c[2] <= c[3] + 1e-6, c
    assert c[0] < 0.75 * c[3]
    assert c[3] > 0.98


def test_faces_pressed_onto_another_object_see_no_sky():
    floor = primitives.box((-2, -2, -0.3), (2, 2, 0), 6)  # a slab, so its top is a thin wall
    cube = primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 4)
    tris = np.concatenate([floor, cube])
    pts = np.array([[0.0, 0, 0], [0.25, 0.25, 0], [0, 0, 1.0]])  # cube bottom x2, cube top
    nrm = np.array([[0.0, 0, -1], [0, 0, -1], [0, 0, 1]])
    c = bake(tris, pts, nrm).colors[:, 0]
    assert c[0] < 0.02 and c[1] < 0.02, c
    assert c[2] > 0.9, c


def covering_scene(wound='outward'):
    """A box on an open floor, a plate 5 mm over the floor beside it, a sheet with a reversed
    twin, and receivers of every kind: the box's base and the floor under it (face to face),
    under the plate (a gap), beside both, on the box's sides and top, on the twinned sheet
    (not covered), and random points and normals. ``wound='inward'`` reverses the box's and
    the plate's faces, and the normals of the box's side and top as a mesh's would turn."""
    plate = primitives.box((1.0, -0.5, 0.005), (1.6, 0.5, 0.03), 2)
    sheet = primitives.plane((-1.2, 1.2, 0.5), (0.6, 0.6), (2, 2))
    solids = np.concatenate([box_on_floor()[128:], plate])
    solids = solids if wound == 'outward' else solids[:, ::-1]
    tris = np.concatenate([box_on_floor()[:128], solids, sheet, sheet[:, ::-1]])
    pts = np.array([[0.1, 0.2, 0.0], [0.3, -0.1, 0.0], [0.1, 0.2, 0.0], [1.3, 0.0, 0.0],
                    [-1.2, 0.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0], [1.3, 0.0, 0.03],
                    [-1.05, 1.0, 0.5]])
    nrm = np.array([[0, 0, -1.0], [0, 0, -1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 1, 0],
                    [0, 0, 1], [0, 0, 1], [0, 0, 1]])
    rng = np.random.default_rng(11)
    fp, fn = face_points(tris)
    pick = rng.choice(len(fp), 400)
    jitter = fn[pick] + rng.normal(0, 0.5, (400, 3))
    if wound == 'inward':
        nrm[5:7] *= -1
    pts = np.concatenate([pts, fp[pick] + rng.normal(0, 0.01, (400, 3))])
    nrm = np.concatenate([nrm, jitter / np.linalg.norm(jitter, axis=1, keepdims=True)])
    return tris, pts, nrm


def covered_by(tris, pts, nrm, reach, touch, resolution=64, objects=()):
    """sky.covered's records over a BVH of ``tris`` and their solids (``objects``, or one of
    them all) for a scene grid of ``resolution``, both made for the call; and the
    reference's ``solid`` for those solids."""
    e = ref.engine()
    scene = SceneData(tris, np.zeros((len(tris), 3)), pts, nrm, objects=objects).validated()
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), resolution, 3)
    hierarchy = bvh.build(e.queue, e.program('bvh'), scene.triangles)
    kept = solids.Solids()
    try:
        packed = kept.update(e.queue, e.program('sdf'), scene, 'all', grid, {})
        volumes = [kept.volumes[(o.key, solids.own_voxel(o.matrix, grid.h))
                                if objects else ('all', grid)]
                   for o in solids.objects_of(scene, 'all')]
        solid = ref.inside_solids([(v.level_array(e.queue, 0), v.grid, o.matrix) for v, o in
                                   zip(volumes, solids.objects_of(scene, 'all'))])
        return sky.covered(e.queue, e.program('sky', sky.DEFINES), packed, hierarchy,
                           pts.astype(np.float32), nrm.astype(np.float32), reach, touch,
                           grid.h), (solid, grid.h)
    finally:
        hierarchy.release()
        kept.release()


def sides_of(faces):
    """covered()'s records as per receiver an (m, 3) array of its sides."""
    sides = faces[:, 4:].reshape(len(faces), sky.SIDES, 4)[:, :, :3]
    return [own[:int(m)] for own, m in zip(sides, faces[:, 1])]


@pytest.mark.parametrize('wound', ['outward', 'inward'])
def test_covered_kernel_matches_numpy(wound):
    tris, pts, nrm = covering_scene(wound)
    fp, fn = face_points(tris)  # and the triangles' first corners, which have sides
    pts, nrm = np.concatenate([pts, tris[::5, 0]]), np.concatenate([nrm, fn[::5]])
    reach, touch = 0.01, 1e-4
    faces, (solid, h) = covered_by(tris, pts, nrm, reach, touch)
    got = faces[:, 0] > 0.5
    expected, expected_sides = ref.covered(pts, nrm, tris, reach, touch, solid, h, sky.SIDES)
    assert list(got[:9]) == [True, True, True, True, False, False, False, False, False]
    assert expected[9:409].sum() > 100 and (~expected[9:409]).sum() > 100  # both kinds
    assert (got != expected).sum() == 0, np.flatnonzero(got != expected)
    # The sides (a covered receiver's stop at the covering face): the same count, and the
    # directions float32 against float64, measured max 1e-7.
    open_ = np.flatnonzero(~expected)
    sides = sides_of(faces)
    assert [len(sides[i]) for i in open_] == [len(expected_sides[i]) for i in open_]
    assert sum(len(expected_sides[i]) for i in open_) > 50
    for i in open_:
        ref.compare('covered_sides', sides[i], expected_sides[i], max_abs=1e-5)


def placed(tris, matrix):
    return tris @ np.asarray(matrix)[:3, :3].T + np.asarray(matrix)[:3, 3]


def boxes_on_a_floor(matrix):
    """A floor and two instances of one box (its own space (-0.5, -0.5, 0) .. (0.5, 0.5, 1)),
    the first placed by ``matrix``, the second 1.6 m further along x: (triangles,
    SceneObjects: the floor's and the two boxes', which share a key)."""
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    box = primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 4)
    second = np.array(matrix, np.float64)
    second[0, 3] += 1.6
    tris = np.concatenate([floor, placed(box, matrix), placed(box, second)])
    n, m = len(floor), len(box)
    return tris, (SceneObject(0, n, np.eye(4), 'floor'), SceneObject(n, m, matrix, 'box'),
                  SceneObject(n + m, m, second, 'box'))


def turned(angle, scale=(1.0, 1.0, 1.0), at=(0.0, 0.0, 0.0)):
    """(4, 4): a stretch by ``scale``, a turn of ``angle`` about z, then a move to ``at``."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag(scale)
    m[:3, 3] = at
    return m


def test_covered_reads_each_objects_solid_in_its_own_space():
    """Turned, stretched instances of a box on a floor, each object's solid kept in its own
    space (the instances share one): the kernel against numpy through the same solids;
    the boxes' bases and the floor under them are covered, the floor beside them is not."""
    tris, objects = boxes_on_a_floor(turned(0.4, (0.7, 0.9, 1.3), (-0.8, 0.1, 0.0)))
    rng = np.random.default_rng(3)
    fp, fn = face_points(tris)
    pick = rng.choice(len(fp), 400)
    jitter = fn[pick] + rng.normal(0, 0.5, (400, 3))
    pts = np.concatenate([[[-0.8, 0.1, 0.0], [0.8, 0.1, 0.0], [0.0, 1.5, 0.0]],
                          fp[pick] + rng.normal(0, 0.01, (400, 3))])
    nrm = np.concatenate([[[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0]],
                          jitter / np.linalg.norm(jitter, axis=1, keepdims=True)])
    reach, touch = 0.01, 1e-4
    faces, (solid, h) = covered_by(tris, pts, nrm, reach, touch, 64, objects)
    got = faces[:, 0] > 0.5
    expected, _ = ref.covered(pts, nrm, tris, reach, touch, solid, h, sky.SIDES)
    assert list(got[:3]) == [True, True, False]
    assert expected[3:].sum() > 50 and (~expected[3:]).sum() > 100
    assert (got != expected).sum() == 0, np.flatnonzero(got != expected)
    e = ref.engine()
    kept = solids.Solids()
    scene = SceneData(tris, np.zeros((len(tris), 3)), pts, nrm, objects=objects).validated()
    kept.update(e.queue, e.program('sdf'), scene, 'all', fit_grid(
        tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 64, 3), {})
    assert sorted(key for key, _ in kept.volumes) == ['box', 'floor']  # one for both boxes
    kept.release()


def test_a_moved_object_is_not_voxelised_again_and_bakes_as_a_full_bake():
    """A rigid box moved and turned on a floor: the next bake builds no volume (its solid is
    kept in its own space) and gives what a new engine's bake of the moved scene gives; its
    old place is open sky again and its new one covered."""
    floor_points = np.column_stack([np.linspace(-1.8, 1.8, 400), np.full(400, 0.05),
                                    np.zeros(400)])
    up = np.tile([0.0, 0, 1], (400, 1))

    def scene(matrix):
        tris, objects = boxes_on_a_floor(matrix)
        return SceneData(tris, np.full((len(tris), 3), 0.8), floor_points, up,
                         objects=objects)

    settings = BakeSettings(resolution=48, cones=32)
    e = Engine()
    first = e.bake(scene(turned(0.0, at=(-1.0, 0.0, 0.0))), settings)
    assert 'voxelise' in first.timings
    moved = scene(turned(0.5, at=(-0.4, 0.1, 0.0)))  # within the floor: the same grid
    again = e.bake(moved, settings)
    assert 'voxelise' not in again.timings and 'sdf' not in again.timings
    fresh = Engine().bake(moved, settings)
    ref.compare('moved_object', again.colors, fresh.colors, max_abs=1e-6)
    x = floor_points[:, 0]
    old, new = np.abs(x + 1.35) < 0.1, np.abs(x + 0.4) < 0.3
    assert first.colors[old, 0].max() < 1e-6 and again.colors[old, 0].min() > 0.2
    assert again.colors[new, 0].max() < 1e-6


def test_sides_point_from_an_edge_into_its_own_faces_and_both_ways_under_a_wall():
    """A corner of a floor where it meets a wall: its faces, and so its sides, lie on one
    side of it; the floor's middle has faces all round."""
    floor = primitives.plane((0, 0, 0), (2, 2), (2, 2))
    wall = primitives.plane((0, 0, 0), (2, 2), (2, 2))[:, :, [2, 1, 0]] + [-1.0, 0, 1.0]
    tris = np.concatenate([floor, wall])
    pts = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32)  # edge, middle
    nrm = np.array([[0, 0, 1.0], [0, 0, 1.0]], np.float32)
    edge, middle = sides_of(covered_by(tris, pts, nrm, 0.01, 1e-4, 32)[0])
    assert len(edge) >= 2 and edge[:, 0].min() > 0.1 and np.abs(edge[:, 2]).max() < 1e-5
    assert len(middle) >= 4 and middle[:, 0].min() < -0.5 and middle[:, 0].max() > 0.5


def test_a_floor_vertex_a_thin_wall_stands_on_sees_the_sky_of_both_sides():
    """A Cycles bake lights each corner of a vertex from inside its face: a floor vertex
    under a zero-thickness wall has corners on both sides, each seeing half the sky past the
    wall (0.5 cosine-weighted), where one ray start on the wall's line saw all of it."""
    floor = primitives.plane((0, 0, 0), (8, 8), (8, 8))
    wall = primitives.plane((0, 0, 0), (2, 8), (2, 8))[:, :, [2, 1, 0]] + [0.0, 0, 1.0]
    tris = np.concatenate([floor, wall, wall[:, ::-1]])
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [3.0, 0.0, 0.0]])
    nrm = np.tile([0.0, 0, 1], (3, 1))
    c = bake(tris, pts, nrm, cones=64).colors[:, 0]
    assert np.abs(c[:2] - 0.5).max() < 0.06, c  # at the foot (was 1.0)
    assert 0.85 < c[2] < 0.97, c  # 3 m off the 2 m wall: its sky but the wall's 0.08


def test_covered_finds_a_large_tilted_triangle_among_fine_ones():
    """A fine floor (8 mm triangles) and one 8 m triangle tilted through the scene, whose box
    holds every other one."""
    fine = primitives.plane((0, 0, 0), (2, 2), (256, 256))
    roof = np.array([[[-4.0, -4.0, 0.0], [4.0, -4.0, 4.0], [0.0, 4.0, 8.0]]])
    tris = np.concatenate([fine, roof])
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(-1, 1, (40, 2)), np.zeros(40)])
    pts[:5, 2] = 0.5 * pts[:5, 0] + 0.75 * pts[:5, 1] + 5.0 - 0.02  # 2 cm under the roof
    nrm = np.tile([0.0, 0, 1], (40, 1))
    reach = 0.04
    faces, (solid, h) = covered_by(tris, pts, nrm, reach, 1e-4)
    got = faces[:, 0] > 0.5
    expected, _ = ref.covered(pts, nrm, tris, reach, 1e-4, solid, h, sky.SIDES)
    assert expected[:5].all() and not expected[5:].any()
    assert (got == expected).all(), np.flatnonzero(got != expected)


@pytest.mark.parametrize('model, wound', [('CONES', 'outward'), ('TRACED', 'outward'),
                                          ('TRACED', 'inward')])
def test_covered_faces_see_no_sky(model, wound):
    """A box resting on an open floor: distances cannot tell its base from the floor it
    touches, so both read as open sky but for the covered test."""
    tris, pts, nrm = covering_scene(wound)
    c = bake(tris, pts[:8], nrm[:8], sky_model=model, cones=16).colors[:, 0]
    assert c[:4].max() < 1e-6, c  # the base, the floor under the box and under the plate
    assert c[4] > 0.75, c  # the floor beside them
    if wound == 'outward':
        assert c[6] > 0.9 and 0.2 < c[5] < 0.8, c
    else:  # normals into the box's inside: dark, as Cycles bakes them
        assert c[5:7].max() < 0.05, c


def red_and_white_walls():
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    red = primitives.box((-0.1, -2, 0), (0.1, 2, 2), 4) + [-1.0, 0, 0]
    tris = np.concatenate([floor, red])
    albedo = np.concatenate([np.full((len(floor), 3), 0.9), np.tile([0.9, 0.05, 0.05], (len(red), 1))])
    pts = np.array([[-0.85, 0, 0.0], [-0.6, 0, 0.0], [1.5, 0, 0.0]])
    return tris, albedo, pts, np.tile([0.0, 0, 1], (3, 1))


@pytest.mark.parametrize('model', ['CONES', 'TRACED'])
def test_white_floor_beside_red_wall_turns_red_with_bleeding(model):
    tris, albedo, pts, nrm = red_and_white_walls()
    # Resolution 128: the talk's trace (which gives the tint) reaches 2 m, short of the far
    # point 2.5 m from the wall.
    plain = bake(tris, pts, nrm, albedo, sky_model=model, cones=5, resolution=128).colors
    assert np.allclose(plain[:, 0], plain[:, 1]) and np.allclose(plain[:, 1], plain[:, 2])
    bled = bake(tris, pts, nrm, albedo, sky_model=model, cones=5, resolution=128,
                bleeding=True).colors
    near = bled[0]
    assert near[0] > near[1] + 0.05 and near[0] > near[2] + 0.05, near
    assert near[0] - near[1] > bled[1, 0] - bled[1, 1] >= 0, "the tint fades away from the wall"
    assert abs(bled[2, 0] - bled[2, 1]) < 1e-3, "far from the red wall there is no tint"


def test_changing_trace_settings_reuses_the_volume():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    e = Engine()
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm)
    talk = BakeSettings(resolution=40, sky_model='CONES', cones=9)
    first = e.bake(scene, talk)
    assert not first.info['cached'] and 'voxelise' in first.timings
    for change in (dict(k=0.3), dict(sky_skew=0.1), dict(steps=4), dict(cones=1),
                   dict(sky_model='TRACED'), dict(sky_model='TRACED', cones=4)):
        again = e.bake(scene, talk.replace(**change))
        # The traced model reads its solids (solids.py), voxelised once, not the pyramid.
        made = change == dict(sky_model='TRACED')
        assert again.info['cached'] != made and ('voxelise' in again.timings) == made, change
        assert not np.allclose(again.colors, first.colors), change
    moved = SceneData(tris + [0, 0, 0.01], scene.triangle_albedo, pts, nrm)
    assert not e.bake(moved, BakeSettings(resolution=40)).info['cached']


def test_a_new_world_or_an_unread_knob_reuses_the_trace():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    e = Engine()
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm)
    first = e.bake(scene, BakeSettings(resolution=40))  # the traced model
    assert 'trace' in first.timings
    blue = SceneData(tris, scene.triangle_albedo, pts, nrm, world_color=(0.2, 0.4, 1.0),
                     world_strength=2.0)
    for again, scale in ((e.bake(blue, BakeSettings(resolution=40)), [0.4, 0.8, 2.0]),
                         (e.bake(scene, BakeSettings(resolution=40, k=0.2)), [1.0, 1.0, 1.0])):
        assert 'trace' not in again.timings
        ref.compare('reused_trace', again.colors, first.colors * scale, max_abs=1e-6)
    assert 'trace' in e.bake(scene, BakeSettings(resolution=40, cones=8)).timings
    moved = SceneData(tris, scene.triangle_albedo, pts + [0.01, 0, 0], nrm)
    assert 'trace' in e.bake(moved, BakeSettings(resolution=40)).timings


def test_bad_input_gets_a_clear_error():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    albedo = np.full((len(tris), 3), 0.8)
    e = ref.engine()
    with pytest.raises(VolumeGIError, match='no mesh vertices'):
        e.bake(SceneData(tris, albedo, pts[:0], nrm[:0]), BakeSettings())
    with pytest.raises(VolumeGIError, match='no mesh faces'):
        e.bake(SceneData(tris[:0], albedo[:0], pts, nrm), BakeSettings())
    bad = tris.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(VolumeGIError, match='1 triangles have NaN'):
        e.bake(SceneData(bad, albedo, pts, nrm), BakeSettings())
    bad[3, 1, 2] = 3.4e38  # what Blender stores for a vertex moved to infinity
    with pytest.raises(VolumeGIError, match=r'1 triangles have coordinates over 1e\+07 m'):
        e.bake(SceneData(bad, albedo, pts, nrm), BakeSettings())
    far = pts.copy()
    far[0, 0] = -2e7
    with pytest.raises(VolumeGIError, match=r'Receiver positions .* over 1e\+07 m'):
        e.bake(SceneData(tris, albedo, far, nrm), BakeSettings())
    with pytest.raises(VolumeGIError, match=r'over the 64 MB limit; Resolution \d+ fits'):
        e.bake(SceneData(tris, albedo, pts, nrm), BakeSettings(resolution=512, memory_mb=64))
    with pytest.raises(VolumeGIError, match='No OpenCL device matches'):
        Engine().bake(SceneData(tris, albedo, pts, nrm), BakeSettings(device='no such device'))
    with pytest.raises(VolumeGIError, match='Resolution 4 is outside'):
        BakeSettings(resolution=4)


def test_memory_refusal_names_a_resolution_that_fits():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm)
    with pytest.raises(VolumeGIError) as err:
        ref.engine().bake(scene, BakeSettings(resolution=512, memory_mb=64))
    fits = int(str(err.value).split("Resolution ")[1].split()[0])
    r = ref.engine().bake(scene, BakeSettings(resolution=fits, memory_mb=64))
    need = lambda res: sky.estimate_bytes(scene.validated(), BakeSettings(resolution=res))
    assert fits >= 100 and np.prod(r.info['dims']) * BYTES_PER_VOXEL <= need(fits) <= 64 * 2**20
    assert need(fits + 1) > 64 * 2**20, "the message names the largest resolution that fits"


def test_zero_area_faces_are_dropped_with_a_warning():
    tris = box_on_floor()
    degenerate = np.repeat(tris[:5, :1], 3, axis=1)
    pts, nrm = face_points(tris)
    r = bake(np.concatenate([tris, degenerate]), pts, nrm, resolution=32)
    assert any('5 zero-area faces' in w for w in r.warnings)
    assert np.isfinite(r.colors).all()


def test_no_opencl_device_says_how_to_get_pocl(monkeypatch):
    import pyopencl
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm)
    monkeypatch.setattr(pyopencl, 'get_platforms', lambda: [])
    with pytest.raises(VolumeGIError, match='pip install pyopencl pocl-binary-distribution'):
        Engine().bake(scene, BakeSettings())
    monkeypatch.setitem(__import__('sys').modules, 'pyopencl', None)  # not installed at all
    with pytest.raises(VolumeGIError, match='pip install pyopencl pocl-binary-distribution'):
        Engine().bake(scene, BakeSettings())


def test_memory_other_methods_keep_is_given_up_when_a_bake_needs_it():
    from volume_gi_addon import Light
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    m = np.eye(4)
    m[:3, 3] = (0, 0, 3)
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm,
                      lights=(Light('AREA', m, (1, 1, 1), 100.0, size=(1, 1)),))
    e = Engine()
    e.bake(scene, BakeSettings(resolution=96))
    sky_bytes = e.memory.kept('SKY').bytes
    assert e.memory.kept('SKY').items and sky_bytes > 10 * 2**20
    slices = BakeSettings(method='SLICES', slice_count=8, slice_resolution=64)
    e.bake(scene, slices)
    assert e.memory.kept('SKY').items, "room for both: the pyramid stays for the next sky bake"
    need = e.memory.kept('SLICES').bytes
    e.bake(scene, slices.replace(memory_mb=-(-(need + sky_bytes) // 2**20) - 1))
    assert not e.memory.kept('SKY').items and e.memory.kept('SLICES').items


def test_a_black_world_bakes_black_and_says_so():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    result = bake(tris, pts, nrm, world=(0, 0, 0), strength=1.0, resolution=32)
    assert not result.colors.any() and any('world is black' in w for w in result.warnings)
    assert not any('world' in w for w in bake(tris, pts, nrm, resolution=32).warnings)


def sun(elevation, azimuth, strength, angle=0.0, color=(1.0, 1.0, 1.0)):
    """A sun light shining from ``elevation`` above the horizon at ``azimuth`` (radians)."""
    toward = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                       np.sin(elevation)])
    z = toward
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return Light('SUN', m, color, strength, angle=angle)


def test_a_sun_casts_the_shadow_of_a_box_and_lights_the_rest():
    """A box on a floor under a sun 40 degrees up and no sky: the floor is lit by S cos/pi
    but where the box hides the sun, exactly but within 1 mm of the shadow's edge."""
    tris = box_on_floor()
    light = sun(np.radians(40), np.radians(30), 3.0, np.radians(0.5))
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-1.9, 1.9, (3000, 2)), np.zeros(3000)])
    up = np.tile([0.0, 0, 1], (3000, 1))
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, up, (light,),
                      world_strength=0.0)
    result = ref.engine().bake(scene, BakeSettings(resolution=64))
    lit = result.colors[:, 0]
    full = 3.0 * np.sin(np.radians(40)) / np.pi
    shadowed = ref.box_blocks(pts, light.toward, (-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))
    under = np.all(np.abs(pts[:, :2]) < 0.5, axis=1)
    edge = np.zeros(len(pts), bool)
    for dx in (-1e-3, 0.0, 1e-3):
        for dy in (-1e-3, 0.0, 1e-3):
            edge |= ref.box_blocks(pts + [dx, dy, 0.0], light.toward, (-0.5, -0.5, 0.0),
                                 (0.5, 0.5, 1.0)) != shadowed
    clear = ~edge & ~under
    assert clear.sum() > 2500 and (shadowed & clear).sum() > 200
    ref.compare('sun_lit', lit[clear & ~shadowed], np.full((clear & ~shadowed).sum(), full),
                max_abs=1e-5)
    assert lit[clear & shadowed].max() == 0.0
    assert lit[under].max() < 1e-6  # covered by the box


def test_a_wide_sun_casts_a_penumbra_as_its_disc_is_hidden():
    """A 10-degree sun: in the penumbra the share of its disc the box hides, against 1,024
    rays per receiver in numpy (ours: 16 per receiver); exact outside it."""
    tris = box_on_floor()
    light = sun(np.radians(40), np.radians(30), 3.0, np.radians(10))
    x, y = np.meshgrid(np.linspace(-1.9, 0.6, 40), np.linspace(-1.9, 0.6, 40))
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    pts = pts[~np.all(np.abs(pts[:, :2]) < 0.5, axis=1)]  # not under the box
    up = np.tile([0.0, 0, 1], (len(pts), 1))
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, up, (light,), world_strength=0.0)
    got = ref.engine().bake(scene, BakeSettings(resolution=64)).colors[:, 0]
    rng = np.random.default_rng(1)
    u, phi = rng.uniform(0, 1, 1024), rng.uniform(0, 2 * np.pi, 1024)
    toward = light.toward
    side = np.cross([0.0, 0, 1], toward)
    side /= np.linalg.norm(side)
    up_disc = np.cross(toward, side)
    tan = np.tan(np.radians(5))
    share = np.zeros(len(pts))
    for uu, pp in zip(u, phi):
        d = toward + tan * np.sqrt(uu) * (np.cos(pp) * side + np.sin(pp) * up_disc)
        d /= np.linalg.norm(d)
        share += ~ref.box_blocks(pts, d, (-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))
    expected = share / len(u) * 3.0 * toward[2] / np.pi
    penumbra = (share > 0) & (share < len(u))
    assert penumbra.sum() > 40
    assert np.abs(got - expected)[~penumbra].max() < 1e-5
    # measured: 0.10 and 0.03 of the full sun
    ref.compare('sun_penumbra', got[penumbra], expected[penumbra], max_abs=0.2 * expected.max(),
                mean_abs=0.05 * expected.max())


def test_a_sun_change_retraces_only_its_shadow_and_other_lights_are_reported():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    e = Engine()
    noon = sun(np.radians(60), 0.0, 2.0)

    def bake_with(*lights):
        return e.bake(SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm, lights,
                                world_strength=0.0), BakeSettings(resolution=40))
    first = bake_with(noon)
    assert 'suns' in first.timings and first.colors.max() > 0.3
    again = bake_with(replace(noon, power=4.0, color=(1.0, 0.5, 0.25)))
    assert 'suns' not in again.timings and 'trace' not in again.timings
    ref.compare('sun_recoloured', again.colors, first.colors * [2.0, 1.0, 0.5], max_abs=1e-6)
    moved = bake_with(sun(np.radians(20), 1.0, 2.0))
    assert 'suns' in moved.timings and 'trace' not in moved.timings
    assert np.abs(moved.colors - first.colors).max() > 0.1
    with_lamp = bake_with(noon, Light('POINT', np.eye(4), (1.0, 1.0, 1.0), 10.0))
    assert any(w.startswith('1 point light(s) ignored') for w in with_lamp.warnings)
    ref.compare('lamp_ignored', with_lamp.colors, first.colors, max_abs=0.0)


def test_the_traced_model_builds_level_0_alone_and_the_talks_gets_every_level():
    tris = box_on_floor()
    pts, nrm = face_points(tris)
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm)
    e = Engine()
    e.bake(scene, BakeSettings(resolution=40))
    kept = e.memory.kept('SKY')
    assert 'pyramid' not in kept.items, "the rays read the solids"
    (volume,) = kept.items['solids'].volumes.values()  # the scene's, in its grid
    grid = kept.state['grid']
    assert volume.grid == grid and len(volume.levels) == 1, "the covered test reads level 0"
    talk = BakeSettings(resolution=40, sky_model='CONES')
    after = e.bake(scene, talk)
    assert not after.info['cached'], "the blurred levels are built for the talk's cones"
    assert len(e.memory.kept('SKY').items['pyramid'].levels) == len(sdf.pyramid_levels(grid.dims))
    assert np.array_equal(after.colors, Engine().bake(scene, talk).colors)
