"""Sidebar UI."""

from .sidebar import VIEW3D_PT_volume_gi, VIEW3D_PT_volume_gi_advanced

# Parent before child: a sub-panel's bl_parent_id must already be registered.
CLASSES = (
    VIEW3D_PT_volume_gi,
    VIEW3D_PT_volume_gi_advanced,
)
