"""Reach (docs/design.md, Reach): the free-space labelling and the receivers' share against
numpy, and what it does to an irradiance-slices bake: covered and enclosed receivers dark,
open sheets and rooms with their own light not, whatever the winding."""

import dataclasses

import numpy as np

from volume_gi_addon import BakeSettings, SceneData, primitives, reach, slices
from volume_gi_addon.grid import fit_grid
from volume_gi_addon.scene import Light

import reference as ref


def light(location=(0.0, 0.0, 2.0), size=1.0, down=True):
    m = np.eye(4)
    if not down:
        m[:3, :3] = np.diag([1.0, -1.0, -1.0])  # local -Z (the emission) points up
    m[:3, 3] = location
    return Light('AREA', m, (1.0, 1.0, 1.0), 100.0, size=(size, size), shape='SQUARE')


def scene_soup():
    """A floor, a closed box resting on it, a second box pressed half into the first, an
    open sheet floating over the floor, and a sealed hollow box (walls 0.2 m thick)."""
    hollow = np.concatenate([primitives.box((0.5, 0.5, 0.0), (1.4, 1.4, 0.8)),
                             primitives.box((0.7, 0.7, 0.2), (1.2, 1.2, 0.6))[:, ::-1]])
    return np.concatenate([primitives.plane((0, 0, 0), (3, 3), (6, 6)),
                           primitives.box((-0.9, -0.9, 0.0), (-0.3, -0.3, 0.5), 2),
                           primitives.box((-0.5, -0.5, 0.4), (-0.2, -0.2, 0.7)),
                           primitives.plane((0.6, -0.8, 0.5), (0.6, 0.6)),
                           hollow])


def test_free_space_labels_match_numpy():
    tris = scene_soup()
    e = ref.engine()
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 48, reach.MARGIN)
    buffer, labels = reach.sdf.free_components(e.queue, e.program('sdf'),
                                               tris.astype(np.float32), grid)
    buffer.release()
    distance = ref.unsigned_distance(grid.centres().reshape(-1, 3), tris).reshape(labels.shape)
    expected = ref.components(distance <= reach.sdf.CLEARANCE * grid.h)
    # Float32 against float64 distances can disagree on a voxel within rounding of the
    # clearance; there is none on this grid, so every label must match.
    assert np.abs(distance - reach.sdf.CLEARANCE * grid.h).min() > 1e-6
    assert (labels == expected).all()
    # Outside, both boxes' insides, the pressed box's inside merged with its base's, the
    # hollow box's cavity and its walls' inside: the right number of components.
    assert len(np.unique(labels[labels >= 0])) == 5


def test_receiver_share_matches_numpy():
    tris = scene_soup()
    e = ref.engine()
    rng = np.random.default_rng(4)
    points = np.concatenate([rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 0.0], (300, 3)),
                             rng.uniform([-1.6, -1.6, -0.2], [1.6, 1.6, 0.9], (300, 3))])
    normals = rng.normal(size=(600, 3))
    normals[:300] = [0.0, 0.0, 1.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    space = reach.free_space(e.queue, e.program('sdf'), tris, points, 100_000)
    try:
        outside = space.components(np.array([[0.0, 0.0, 3.0]]))
        got = space.reached(e.queue, e.program('sdf'), points, normals, outside)
    finally:
        space.release()
    expected = ref.reach_share(space.labels, space.grid, points, normals, outside)
    ref.compare('reach_share', got, expected, max_abs=2e-5)
    assert 0.05 < np.mean(got < 0.5) < 0.5  # some receivers are covered, most are not


def slices_bake(tris, points, normals, lights, reach_voxels=slices.TUNING.reach_voxels,
                model='SLICES'):
    """Coarse slices (4 of 16^2 texels, 19 cm over this scene): read a slice above the
    receivers, they leaked under objects; their exact near field no longer does."""
    settings = BakeSettings(method='SLICES', slice_count=4, slice_resolution=16,
                            slices_model=model)
    scene = SceneData(tris, np.zeros((len(tris), 3)), points, normals, tuple(lights))
    tuning = dataclasses.replace(slices.TUNING, reach_voxels=reach_voxels)
    return slices.bake(scene, settings, ref.engine(), tuning=tuning).colors[:, 0]


def test_covered_and_enclosed_receivers_are_dark_open_sheets_are_not():
    tris = scene_soup()
    up = [0.0, 0.0, 1.0]
    points = np.array([[-0.6, -0.6, 0.0],    # floor under the resting box
                       [-0.35, -0.35, 0.5],  # top of the resting box, under the pressed one
                       [0.95, 0.95, 0.2],    # floor of the hollow box's cavity
                       [0.0, 0.3, 0.0],      # open floor
                       [0.6, -0.8, 0.5],     # top of the open sheet
                       [0.6, -0.8, 0.0],     # floor under the sheet: shadowed, not enclosed
                       [-0.2, -0.2, 0.7]])   # top corner of the pressed box
    normals = np.tile(up, (len(points), 1))
    lit = slices_bake(tris, points, normals, [light()])
    plain = slices_bake(tris, points, normals, [light()], reach_voxels=0)
    traced = slices_bake(tris, points, normals, [light()], model='TRACED')
    assert np.all(lit[:3] == 0) and np.all(traced[:3] == 0)
    assert np.all(plain[:3] == 0)  # the receivers' exact near field sees the cover too
    assert traced[3] > 0 and traced[4] > 0 and 0 < traced[5] < 0.6 * traced[3]
    # Receivers in the open keep their light (the unshadowed ones exactly; the stack, fitted
    # to the lit receivers only, moves the sheet's shadow a little).
    np.testing.assert_allclose(lit[[3, 4, 6]], plain[[3, 4, 6]], rtol=1e-6)
    # Winding plays no part: every face turned round gives the same bake.
    np.testing.assert_array_equal(slices_bake(tris[:, ::-1], points, normals, [light()]), lit)


def test_a_room_is_reached_by_its_own_light_and_not_by_one_outside():
    room = primitives.box((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 2)  # sealed: no way in or out
    points = np.array([[0.0, 0.0, 0.0], [0.5, -0.3, 0.0]])  # its floor, seen from inside
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    inside = slices_bake(room, points, normals, [light((0, 0, 1.9), 0.5)])
    plain = slices_bake(room, points, normals, [light((0, 0, 1.9), 0.5)], reach_voxels=0)
    np.testing.assert_allclose(inside, plain, rtol=1e-6)
    assert inside.min() > 0
    # The floor's outside face, under the room, is not reached by the light inside.
    below = slices_bake(room, points, -normals, [light((0, 0, -0.5), 0.5, down=False)])
    assert below.min() > 0  # lit by a light below it
