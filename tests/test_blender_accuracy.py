"""Accuracy against Cycles: the demo scene baked by Volume GI and by Cycles' DIFFUSE direct
bake (colour off, uniform white world, adaptive sampling and denoising off)."""

import numpy as np

from tools.cycles import bake_diffuse_direct
from blender_scenes import read_color

# Measured on this scene (2026-12, defaults): relative RMSE 0.259 against Cycles at 128 and
# at 512 samples alike. The bound leaves room for the reference's own noise.
RELATIVE_RMSE_BOUND = 0.29


def test_demo_scene_matches_cycles_within_measured_bound(bpy):
    bpy.ops.volume_gi.demo_scene()
    # The sky light is compared with the sky alone: the demo's area light is for SLICES.
    for obj in [obj for obj in bpy.context.scene.objects if obj.type == 'LIGHT']:
        bpy.data.objects.remove(obj)
    meshes = [obj for obj in bpy.context.scene.objects if obj.type == 'MESH']
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    name = bpy.context.scene.volume_gi.attribute_name
    ours = np.concatenate([read_color(obj.data, name)[:, :3] for obj in meshes])
    reference, _ = bake_diffuse_direct(bpy, meshes, samples=128)
    cycles = np.concatenate([reference[obj.name] for obj in meshes])
    scale = cycles.mean()
    rmse = np.sqrt(np.mean((ours - cycles) ** 2)) / scale
    # The sky is white, so without bleeding all three channels agree.
    assert np.allclose(ours[:, 0], ours[:, 2])
    assert rmse <= RELATIVE_RMSE_BOUND, f"relative RMSE {rmse:.3f}"
    # And the volume carries real occlusion: far better than calling everything unoccluded.
    unoccluded = np.sqrt(np.mean((1.0 - cycles) ** 2)) / scale
    assert rmse < 0.6 * unoccluded, (rmse, unoccluded)
    print(f"relative RMSE against Cycles: {rmse:.3f} (unoccluded guess: {unoccluded:.3f})")
