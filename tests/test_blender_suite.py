"""Accuracy on suite scenes, CI-sized: a few scenes of the suite (suite/) baked at the default
settings but for a lower resolution, scored against their stored references. The bounds are
the errors measured on this machine with a small margin (noted per case), so a change that
makes a method less accurate on scenes it was not tuned on goes red here."""

import pytest

from suite import SCENES, metrics
from suite.harness import Harness, load_reference

# (scene, method, settings changed from the defaults, bound on relative RMSE, bound on p95):
# measured on this machine by the same harness at these settings, the larger of Blender 5.0
# and the 4.2 / 4.5 LTS releases (their scenes differ a little), plus 3 %.
CASES = [
    # (sky rays traced against the triangles and filtered over the surface; with cones
    # through the SDF these were 0.382, 0.032 and 0.151, and unfiltered 0.2175, 0.0515 and
    # 0.0716)
    ('open_box', 'SKY', dict(resolution=64), 0.1005 * 1.03, 0.2054 * 1.03),
    ('window_room', 'SKY', dict(resolution=64), 0.0202 * 1.03, 0.0381 * 1.03),
    # (an environment image for a world: its colour per direction)
    ('gradient_sky', 'SKY', dict(resolution=64), 0.0336 * 1.03, 0.0552 * 1.03),
    # (area lights, rays traced to each light point, each from inside one of its vertex's
    # faces, each vertex's points its own; read through coarse slices these were 0.112,
    # 0.059 and 0.083, traced from the vertex itself 0.0555, 0.0142 and 0.1138 (a vertex on
    # a contact line saw the light on both sides of it), and with the same points for every
    # vertex 0.0142, 0.0142 and 0.0730, p95 0.0280, 0.0296 and 0.0371)
    ('resting_objects', 'SLICES', {}, 0.0125 * 1.03, 0.0240 * 1.03),
    ('ceiling_light_box', 'SLICES', {}, 0.0128 * 1.03, 0.0268 * 1.03),
    # (a wall through the light)
    ('light_crossing_wall', 'SLICES', {}, 0.0731 * 1.03, 0.0402 * 1.03),
    # (the talk's stack, coarse; a wall through the light was at 0.82 at the default settings
    # while each texel kept a share of the light per region, which the wall cut again at
    # every slab; the ways started from the vertices themselves, 0.0989 and 0.0830)
    ('resting_objects', 'SLICES', dict(slices_model='SLICES', slice_count=16,
                                       slice_resolution=128), 0.1019 * 1.03, 0.1223 * 1.03),
    ('light_crossing_wall', 'SLICES', dict(slices_model='SLICES', slice_count=16,
                                           slice_resolution=128), 0.0766 * 1.03, 0.0442 * 1.03),
    # (1,000 lights: past where the exact sum is cheaper, so the volume is what is measured)
    ('points_1000', 'VIEW_VOLUME', dict(view_resolution=80, view_slice_count=8), 0.0997 * 1.03,
     0.2022 * 1.03),
]


@pytest.fixture(scope='module')
def harness(volume_gi):
    import suite.scenes  # noqa: F401  (registers the scenes)
    return Harness(volume_gi)


@pytest.mark.parametrize('name,method,change,rmse_bound,p95_bound', CASES,
                         ids=[f"{c[0]}-{c[2].get('slices_model', c[1]).lower()}"
                              for c in CASES])
def test_suite_scene_within_its_measured_error(harness, name, method, change, rmse_bound,
                                               p95_bound):
    harness.build(SCENES[name], method)
    captured = harness.capture()
    stored = load_reference(name, method, captured, SCENES[name].reference_samples(method))
    assert stored is not None, (f"the stored reference of {name} / {method} is missing or "
                                f"stale: python -m suite.reference {name}")
    scored = SCENES[name].scored(captured.to_domain(captured.scene.receiver_points))
    settings = harness.addon.BakeSettings(method=method, **change)
    result = harness.engine.bake(captured.scene, settings)
    norm = metrics.luminance(stored[0]).mean()
    got = metrics.errors(captured.to_domain(result.colors)[scored], stored[0][scored], norm)
    # The reference's own noise is far below the bound, so the bound measures us, not it.
    assert metrics.noise(stored[0], stored[1]) < 0.1 * rmse_bound
    assert got['relative_rmse'] <= rmse_bound and got['p95'] <= p95_bound, got
