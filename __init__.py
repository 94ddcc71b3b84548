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


def unregister():
    ops.preview.stop()
    ops.bake.release_engine()
    del bpy.types.Object.volume_gi
    del bpy.types.Scene.volume_gi
    for package in reversed(_PACKAGES):
        for cls in reversed(package.CLASSES):
            bpy.utils.unregister_class(cls)
