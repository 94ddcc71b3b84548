"""The view-aligned irradiance volume through the Bake operator: the camera capture, the
bake against the exact unshadowed sum over lights and against Cycles, and what it refuses."""

import math

import numpy as np
import pytest

from blender_scenes import grid_plane, read_color
from tools.cycles import bake_diffuse_direct
from reference import exact_irradiance

# Measured (2026-12, defaults 160 x 90 x 16, three point lights and a wide-blend spot):
# relative RMSE 0.097 against the exact sum and against Cycles at 256 samples (shadows off);
# the exact sum itself is 0.003 from Cycles.
RELATIVE_RMSE_BOUND = 0.12


def camera(bpy, location=(0.0, -7.0, 6.0), lens=30.0):
    cam = bpy.data.objects.new('Camera', bpy.data.cameras.new('Camera'))
    bpy.context.scene.collection.objects.link(cam)
    cam.location, cam.data.lens = location, lens
    cam.rotation_euler = (math.radians(50), 0.0, 0.0)
    bpy.context.scene.camera = cam
    return cam


def test_camera_field_of_view_follows_sensor_fit_and_aspect(bpy, volume_gi):
    grid_plane(bpy, 'Floor', 2.0, 2)
    cam = camera(bpy, location=(1.0, 2.0, 3.0), lens=35.0)
    render = bpy.context.scene.render
    capture = lambda: volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    render.resolution_x, render.resolution_y = 1920, 1080
    got = capture().scene.camera
    assert np.allclose(got.matrix[:3, 3], (1.0, 2.0, 3.0))
    assert got.aspect == pytest.approx(16 / 9)
    assert got.fov == pytest.approx(2 * math.atan(36 / 70))
    render.resolution_x, render.resolution_y = 1080, 1920  # portrait: the width fits the height
    assert capture().scene.camera.fov == pytest.approx(2 * math.atan(9 / 16 * 36 / 70))
    cam.data.type = 'ORTHO'
    assert capture().scene.camera is None


def lights_over_floor(bpy):
    floor = grid_plane(bpy, 'Floor', 6.0, 60)
    specs = [('POINT', (-1.5, 0.5, 1.0), 60.0, (1.0, 0.4, 0.2)),
             ('POINT', (1.0, 1.5, 0.7), 30.0, (0.2, 0.5, 1.0)),
             ('POINT', (0.5, -1.5, 1.5), 80.0, (1.0, 1.0, 1.0)),
             ('SPOT', (-0.5, -0.5, 2.0), 150.0, (1.0, 0.9, 0.6))]
    for i, (kind, location, power, color) in enumerate(specs):
        light = bpy.data.lights.new(f'L{i}', kind)
        light.energy, light.color, light.shadow_soft_size = power, color, 0.0
        light.use_shadow = False  # the view volume is unshadowed
        if kind == 'SPOT':
            light.spot_size, light.spot_blend = math.radians(70), 0.3
        obj = bpy.data.objects.new(f'L{i}', light)
        bpy.context.scene.collection.objects.link(obj)
        obj.location = location
    camera(bpy)
    bpy.context.view_layer.update()
    return floor


def test_many_lights_match_the_exact_sum_and_cycles(bpy, volume_gi):
    floor = lights_over_floor(bpy)
    bpy.context.scene.volume_gi.method = 'VIEW_VOLUME'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    ours = read_color(floor.data, 'VolumeGI')[:, :3]
    captured = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    exact = exact_irradiance(captured.scene.receiver_points, captured.scene.receiver_normals,
                             captured.scene.lights)
    reference, _ = bake_diffuse_direct(bpy, [floor], samples=256)
    cycles = reference['Floor']
    rel = lambda a, b: float(np.sqrt(np.mean((a - b) ** 2)) / b.mean())
    print(f"view volume: vs exact {rel(ours, exact):.3f}, vs Cycles {rel(ours, cycles):.3f}, "
          f"exact vs Cycles {rel(exact, cycles):.3f}")
    assert rel(exact, cycles) < 0.01, "the exact sum is in Cycles' units"
    assert rel(ours, exact) <= RELATIVE_RMSE_BOUND
    assert rel(ours, cycles) <= RELATIVE_RMSE_BOUND


def test_view_volume_without_a_camera_refuses_and_writes_nothing(bpy):
    floor = lights_over_floor(bpy)
    bpy.context.scene.camera = None
    bpy.context.scene.volume_gi.method = 'VIEW_VOLUME'
    with pytest.raises(RuntimeError, match='perspective camera, and the scene has no camera'):
        bpy.ops.volume_gi.bake()
    assert 'VolumeGI' not in floor.data.attributes
    ortho = camera(bpy)
    ortho.data.type = 'ORTHO'
    with pytest.raises(RuntimeError, match=f"'{ortho.name}' is orthographic.*Perspective"):
        bpy.ops.volume_gi.bake()
    assert 'VolumeGI' not in floor.data.attributes
