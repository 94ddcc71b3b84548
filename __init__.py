"""Volume GI: global illumination approximated from volumes, baked to colour attributes.

This file only registers; the engine is in volume_gi_addon/, Blender glue in ops/ and panels/.
"""

import bpy

from . import ops, panels

# Panels reference operators and the settings type, so they register after ops.
_PACKAGES = (ops, panels)


def register():
    for package in _PACKAGES:
        for cls in package.CLASSES:
            bpy.utils.register_class(cls)
    bpy.types.Scene.volume_gi = bpy.props.PointerProperty(type=ops.VolumeGISceneSettings)
    bpy.types.Object.volume_gi = bpy.props.PointerProperty(type=ops.VolumeGILightSettings)
    bpy.app.handlers.load_post.append(ops.preview.on_load_post)
    ops.overlay.enable()
    if not bpy.app.background:  # a script bakes at once; the UI has time to compile first
        prefs = ops.prefs.preferences()
        ops.bake.warm_up_in_background(prefs.device if prefs is not None else '')


def unregister():
    if ops.preview.on_load_post in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(ops.preview.on_load_post)
    ops.preview.stop()
    ops.overlay.disable()
    ops.bake.release_engine()
    del bpy.types.Object.volume_gi
    del bpy.types.Scene.volume_gi
    for package in reversed(_PACKAGES):
        for cls in reversed(package.CLASSES):
            bpy.utils.unregister_class(cls)
