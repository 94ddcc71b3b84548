"""Irradiance slices through the Bake operator: area light shadows, against the analytic
irradiance and against a Cycles DIFFUSE direct bake of the same light."""

import math

import numpy as np
import pytest

from blender_scenes import mesh_object, read_color
from tools.cycles import bake_diffuse_direct

# Measured (2026-12, defaults 32 slices x 128 texels x 16 rays): relative RMSE 0.012 against
# Cycles at 256 samples on this scene; most of the floor is unshadowed and exact.
RELATIVE_RMSE_BOUND = 0.03


def grid_plane(bpy, name, size, cuts, z=0.0):
    """A size x size floor of cuts x cuts quads at height z, facing +Z."""
    u = np.linspace(-size / 2, size / 2, cuts + 1)
    xs, ys = np.meshgrid(u, u, indexing='ij')
    verts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], axis=1)
    idx = np.arange(verts.shape[0]).reshape(cuts + 1, cuts + 1)
    faces = [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1])
             for i in range(cuts) for j in range(cuts)]
    return mesh_object(bpy, name, verts, faces)


def box_under_area_light(bpy, light_size=1.0, kind='AREA'):
    floor = grid_plane(bpy, 'Floor', 4.0, 40)
    mesh_object(bpy, 'Box', location=(0, 0, 0.25), scale=(0.5, 0.5, 0.5))
    light = bpy.data.lights.new('Key', kind)
    light.energy = 200.0
    if kind == 'AREA':
        light.size = light_size
    obj = bpy.data.objects.new('Key', light)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (0.3, 0.2, 2.0)
    bpy.context.view_layer.update()
    return floor, obj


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
    # Under the box's shadow (away from the light's offset) the floor is dark.
    shadow = (np.abs(co[:, 0] + 0.35) < 0.05) & (np.abs(co[:, 1] + 0.3) < 0.05)
    assert shadow.any() and (ours[shadow, 0] < 0.3 * exact[shadow]).all()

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
