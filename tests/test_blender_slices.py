"""Irradiance slices through the Bake operator: area light shadows, against the analytic
irradiance and against a Cycles DIFFUSE direct bake of the same light."""

import numpy as np
import pytest

import reference as ref
from blender_scenes import box_under_area_light, read_color
from tools.cycles import bake_diffuse_direct

# Measured (2026-12, defaults 64 slices x 256 texels, 32 light points in 4 x 4 regions, each
# region's points weighted by the light it gives the receiver): relative RMSE 0.017 against
# Cycles at 256 samples on this scene (most of the floor is unshadowed and exact); in the
# shade the visibility is within 0.036 (mean, most of it a +0.02-0.03 bias: the stack is read
# 2 texels up the normal) and 0.113 (max) of a ray-traced one (0.041 and 0.123 with another
# draw of the rounding hash). Before a bit per light point
# replaced a share of the light per region (docs/design.md, Irradiance slices) it was 0.013,
# 0.031 and 0.053: this scene, outside the suite, shows the bits' sampling noise (each ray
# rounds its landing point at random, slab after slab), which 64 points bring to a max of
# 0.093 and 128 to 0.065, at 30-80 % more time; the suite's light through a wall gained
# 0.64 -> 0.09 and its other area-light scenes held.
RELATIVE_RMSE_BOUND = 0.02
SHADOW_MEAN_BOUND = 0.045
SHADOW_MAX_BOUND = 0.14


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
