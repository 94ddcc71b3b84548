"""The viewport overlay: what it draws comes from the last bake, only while Show Volumes is
on; background mode adds no draw handler."""

import numpy as np

from blender_scenes import box_under_area_light


def test_the_overlay_draws_the_last_bakes_outline_when_shown(bpy, volume_gi):
    overlay = volume_gi.ops.overlay
    assert overlay._handler == [], "background mode draws nothing: no handler"
    box_under_area_light(bpy)
    props = bpy.context.scene.volume_gi
    props.method = 'SKY'
    assert overlay.segments(bpy.context.scene) is None, "nothing baked yet"
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    assert overlay.segments(bpy.context.scene) is None, "Show Volumes is off"
    props.show_overlay = True
    box = overlay.segments(bpy.context.scene)
    assert box.shape == (12, 2, 3)
    floor = next(o for o in bpy.context.scene.objects if o.name == 'Floor')
    corners = np.array([floor.matrix_world @ v.co for v in floor.data.vertices])
    assert (box.reshape(-1, 3).min(axis=0) <= corners.min(axis=0)).all(), "it holds the scene"
    props.method = 'SLICES'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    regions = overlay.segments(bpy.context.scene)
    assert len(regions) == 16 * 4, "the traced light's 4 x 4 regions"
