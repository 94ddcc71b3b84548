"""Automatic quality (volume_gi_addon/quality.py): the sizes it chooses from the scene, the
reasons it gives, and a bake that uses them."""

import numpy as np
import pytest

from volume_gi_addon import BakeSettings, SceneData, VolumeGIError, primitives, quality

import reference as ref


def floor_and_box(cells, receivers):
    """A 4 m floor of ``cells`` x ``cells`` quads with a box on it, and ``receivers`` points
    on the floor."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (cells, cells)),
                           primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1), 2)])
    g = np.linspace(-1.9, 1.9, int(np.sqrt(receivers)))
    x, y = np.meshgrid(g, g)
    points = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    return SceneData(tris, np.full((len(tris), 3), 0.8), points,
                     np.tile([0.0, 0, 1], (len(points), 1))).validated()


def test_custom_bakes_the_settings_as_they_are():
    settings = BakeSettings(resolution=40, cones=8)
    assert quality.choose(floor_and_box(4, 64), settings) == (settings, [])


def test_coarse_triangles_and_few_receivers_get_the_coarse_volume_and_more_cones():
    chosen, reasons = quality.choose(floor_and_box(4, 64), BakeSettings(quality='AUTO'))
    assert (chosen.resolution, chosen.cones) == (quality.SKY_RESOLUTION[0], 64)
    assert any('resolution 64' in r for r in reasons) and any('64 cones' in r for r in reasons)


def test_fine_triangles_get_the_fine_volume_and_many_receivers_the_default_cones():
    # 1 cm quads over 4 m: 4 / (3 x 0.01) voxels wanted, more than the upper bound
    chosen, _ = quality.choose(floor_and_box(400, 20000), BakeSettings(quality='AUTO'))
    assert (chosen.resolution, chosen.cones) == (quality.SKY_RESOLUTION[1], 16)
    # between the bounds: 5 cm quads want 4 / 0.15 = 27, 2 cm ones 67 (rounded up to 8s)
    assert quality.choose(floor_and_box(200, 20000),
                          BakeSettings(quality='AUTO'))[0].resolution == 72


def test_the_traced_slices_get_more_rays_only_for_few_receivers():
    auto = BakeSettings(method='SLICES', quality='AUTO')
    assert quality.choose(floor_and_box(4, 400), auto)[0].rays == 128
    assert quality.choose(floor_and_box(4, 20000), auto)[0].rays == 32
    talks = auto.replace(slices_model='SLICES')  # the talk's stack: its own sizes
    assert quality.choose(floor_and_box(4, 400), talks) == (talks, [])


def test_what_auto_chooses_is_named_for_the_panel():
    assert quality.chosen(BakeSettings(quality='AUTO')) == ('resolution', 'cones')
    assert quality.chosen(BakeSettings(quality='AUTO', method='SLICES')) == ('rays',)
    for none in (BakeSettings(), BakeSettings(quality='AUTO', sky_model='CONES'),
                 BakeSettings(quality='AUTO', method='SLICES', slices_model='SLICES'),
                 BakeSettings(quality='AUTO', method='VIEW_VOLUME')):
        assert quality.chosen(none) == ()


def test_the_talks_sky_keeps_its_sizes():
    # its trace distances are in voxels: the resolution is part of its look
    cones = BakeSettings(quality='AUTO', sky_model='CONES')
    assert quality.choose(floor_and_box(4, 64), cones) == (cones, [])


def test_an_auto_bake_is_the_custom_bake_of_what_it_chose_and_says_so():
    scene = floor_and_box(4, 64)
    e = ref.engine()
    auto = e.bake(scene, BakeSettings(quality='AUTO'))
    chosen, reasons = quality.choose(scene, BakeSettings(quality='AUTO'))
    custom = e.bake(scene, chosen.replace(quality='CUSTOM'))
    assert auto.info['auto'] == reasons and 'auto' not in custom.info
    assert auto.info['dims'] == custom.info['dims'] and max(auto.info['dims']) < 96
    assert np.array_equal(auto.colors, custom.colors)
    e.release()


def test_an_unknown_quality_is_refused():
    with pytest.raises(VolumeGIError, match='Quality'):
        BakeSettings(quality='BEST')
