"""The built-in demo scene."""

import numpy as np


def test_demo_scene_is_ready_to_bake(bpy, volume_gi):
    assert bpy.ops.volume_gi.demo_scene() == {'FINISHED'}
    scene = bpy.context.scene
    meshes = [obj for obj in scene.objects if obj.type == 'MESH']
    vertices = sum(len(obj.data.vertices) for obj in meshes)
    assert 10_000 <= vertices <= 20_000
    assert scene.camera is not None and scene.camera.type == 'CAMERA'
    captured = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    assert captured.scene.world_color == (1.0, 1.0, 1.0) and captured.scene.world_strength == 1.0
    assert not captured.warnings
    assert [light.kind for light in captured.scene.lights] == ['AREA']
    # A red wall next to white ones, for colour bleeding.
    albedo = np.unique(captured.scene.triangle_albedo.round(3), axis=0)
    assert len(albedo) == 2 and any(a[0] > 0.5 and a[1] < 0.1 for a in albedo)
    # Closed slabs and solids: every edge borders exactly two faces (the SDF needs an inside).
    for obj in meshes:
        counts = np.zeros(len(obj.data.edges), dtype=np.int64)
        edge_keys = {key: i for i, key in enumerate(obj.data.edge_keys)}
        for polygon in obj.data.polygons:
            for key in polygon.edge_keys:
                counts[edge_keys[key]] += 1
        assert (counts == 2).all(), obj.name
