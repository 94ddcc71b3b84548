"""Sidebar UI."""

from .sidebar import (VIEW3D_PT_volume_gi, VIEW3D_PT_volume_gi_advanced,
                      VIEW3D_PT_volume_gi_lights, VIEW3D_PT_volume_gi_result,
                      VIEW3D_PT_volume_gi_sky, VIEW3D_PT_volume_gi_slices,
                      VIEW3D_PT_volume_gi_view)

# Parent before child: a sub-panel's bl_parent_id must already be registered.
CLASSES = (
    VIEW3D_PT_volume_gi,
    VIEW3D_PT_volume_gi_sky,
    VIEW3D_PT_volume_gi_slices,
    VIEW3D_PT_volume_gi_view,
    VIEW3D_PT_volume_gi_lights,
    VIEW3D_PT_volume_gi_advanced,
    VIEW3D_PT_volume_gi_result,
)
