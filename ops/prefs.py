"""Per-machine settings in the extension's preferences (not saved in .blend files): which
OpenCL device bakes and how much device memory a bake may take."""

import bpy
from bpy.props import IntProperty, StringProperty

from ..volume_gi_addon import BakeSettings
from .props import DEFAULT

# The extension's root module (bl_ext.<repo>.volume_gi): what Blender keys preferences by.
ADDON = __package__.rpartition('.')[0]
# BakeSettings fields that come from the preferences rather than from the scene.
MACHINE_SETTINGS = ('memory_mb', 'device')


class VolumeGIPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    memory_mb: IntProperty(
        name="Memory Limit (MB)",
        description="Refuse to bake when the volumes would need more device memory than this",
        default=DEFAULT.memory_mb, min=64, soft_max=16384,
    )
    device: StringProperty(
        name="OpenCL Device",
        description="Part of an OpenCL device name; empty uses PoCL's CPU device",
        default=DEFAULT.device,
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for name in MACHINE_SETTINGS:
            layout.prop(self, name)


def preferences(context=None):
    """This extension's VolumeGIPreferences, or None when it was registered by a script's own
    ``register()`` rather than enabled as an extension (then there are none)."""
    addon = (context or bpy.context).preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else None


def bake_settings(scene):
    """The BakeSettings of a bake of ``scene``: its ``scene.volume_gi``, and the machine's
    device and memory limit from the preferences (the defaults without them)."""
    prefs = preferences() or DEFAULT
    settings = BakeSettings.from_object(scene.volume_gi)
    return settings.replace(**{name: getattr(prefs, name) for name in MACHINE_SETTINGS})
