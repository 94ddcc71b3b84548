"""Irradiance slices through the Bake operator: area light shadows, against the analytic
irradiance and against a Cycles DIFFUSE direct bake of the same light."""

import numpy as np
import pytest

import reference as ref
from blender_scenes import box_under_area_light, read_color
from tools.cycles import bake_diffuse_direct

# Measured (2026-12, defaults 64 slices x 256 texels x 16 rays, 3 x 3 light regions, each
# region's visibility weighted by the light it gives the receiver): relative RMSE 0.013
# against Cycles at 256 samples on this scene (most of the floor is unshadowed and exact);
# in the shade the visibility is within 0.031 (mean, all of it a +0.03 bias) and 0.053
# (max) of a ray-traced one. With the regions weighted equally it was 0.008, 0.010 and
# 0.037: this scene, outside the suite, is where the weighting loses, because the
# regions' visibility, read 2 texels up the normal, is itself 0.01-0.05 too bright here and
# equal weights' own error hid it (docs/design.md, Irradiance slices, Region weights); the
# suite's area-light scenes all gain.
RELATIVE_RMSE_BOUND = 0.02
SHADOW_MEAN_BOUND = 0.04
SHADOW_MAX_BOUND = 0.08


def test_area_light_shadow_matches_analytic_light_and_cycles(bpy, volume_gi):
    floor, light = box_under_area_light(bpy)
    scene = bpy.context.scene
    scene.volume_gi.method = 'SLICES'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    ours = read_color(floor.data, 'VolumeGI')[:, :3]
    co = np.array([v.co for v in floor.data.vertices])
    captured = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    exact = volume_gi.volume_gi_addon.slices.rect_irradiance(
        co, np.tile([0.0, 0, 1], (len(co), 1)), captured.scene.lights[0])
    # Far from the box nothing occludes: the bake is the analytic irradiance.
    open_floor = np.linalg.norm(co[:, :2], axis=1) > 1.2
    assert np.allclose(ours[open_floor, 0], exact[open_floor], rtol=1e-3, atol=1e-6)
    # In the box's shadow the slices' visibility follows a ray-traced one.
    visibility = ours[:, 0] / np.maximum(exact, 1e-12)
    traced = ref.box_visibility(co, light_centre=(0.3, 0.2, 2.0), size=1.0,
                               box=((-0.25, -0.25, 0.0), (0.25, 0.25, 0.5)))
    shade = (traced < 0.95) & (np.abs(co[:, :2]).max(axis=1) > 0.3)  # off the box's foot
    assert shade.sum() > 20
    err = np.abs(visibility[shade] - traced[shade])
    print(f"shadow visibility vs ray traced: mean {err.mean():.3f}, max {err.max():.3f}")
    assert err.mean() < SHADOW_MEAN_BOUND and err.max() < SHADOW_MAX_BOUND
    assert (visibility[traced < 0.1] < 0.2).all(), "the umbra is dark"

    floor.data.color_attributes.active_color = floor.data.color_attributes['VolumeGI']
    reference, _ = bake_diffuse_direct(bpy, [floor], samples=256)
    cycles = reference['Floor']
    rmse = np.sqrt(np.mean((ours - cycles) ** 2)) / cycles.mean()
    print(f"slices vs Cycles: relative RMSE {rmse:.3f}")
    assert rmse <= RELATIVE_RMSE_BOUND, rmse
    unshadowed = np.sqrt(np.mean((exact[:, None] - cycles) ** 2)) / cycles.mean()
    assert rmse < 0.5 * unshadowed, (rmse, unshadowed)


def test_slices_without_an_area_light_refuse_and_write_nothing(bpy):
    floor, _ = box_under_area_light(bpy, kind='POINT')
    bpy.context.scene.volume_gi.method = 'SLICES'
    with pytest.raises(RuntimeError, match='none is chosen'):
        bpy.ops.volume_gi.bake()
    assert 'VolumeGI' not in floor.data.attributes
