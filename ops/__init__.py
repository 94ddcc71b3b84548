"""Operators and the Blender <-> engine bridge (capture, write-back)."""

from . import overlay
from .bake import VOLUME_GI_OT_bake
from .demo import VOLUME_GI_OT_demo_scene
from .prefs import VolumeGIPreferences
from .preview import VOLUME_GI_OT_preview
from .props import VolumeGILightSettings, VolumeGISceneSettings
from .textures import VOLUME_GI_OT_lightmap_uvs

# The PropertyGroups first: Scene.volume_gi and Object.volume_gi point at them.
CLASSES = (
    VolumeGIPreferences,
    VolumeGILightSettings,
    VolumeGISceneSettings,
    VOLUME_GI_OT_bake,
    VOLUME_GI_OT_demo_scene,
    VOLUME_GI_OT_lightmap_uvs,
    VOLUME_GI_OT_preview,
)
