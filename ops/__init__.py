"""Operators and the Blender <-> engine bridge (capture, write-back)."""

from .bake import VOLUME_GI_OT_bake
from .demo import VOLUME_GI_OT_demo_scene
from .props import VolumeGISceneSettings

# The PropertyGroup first: Scene.volume_gi points at it once everything is registered.
CLASSES = (
    VolumeGISceneSettings,
    VOLUME_GI_OT_bake,
    VOLUME_GI_OT_demo_scene,
)
