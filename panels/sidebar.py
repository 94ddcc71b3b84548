"""The Volume GI tab of the 3D View sidebar."""

import bpy

from ..ops import preview
from ..ops.bake import last_bake
from ..ops.prefs import MACHINE_SETTINGS, preferences
from ..ops.textures import meshes_without_uvs
from ..volume_gi_addon.quality import chosen


class VolumeGIPanelMixin:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = 'Volume GI'

    def split_layout(self, context):
        """(scene.volume_gi, layout) with labels split from values, as every panel here draws."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return context.scene.volume_gi, layout


class VIEW3D_PT_volume_gi(VolumeGIPanelMixin, bpy.types.Panel):
    bl_label = "Volume GI"

    def draw(self, context):
        props, layout = self.split_layout(context)
        layout.prop(props, "method")
        layout.prop(props, "quality")
        layout.prop(props, "target")
        col = layout.column()
        if props.target == 'IMAGE_TEXTURES':
            col.prop(props, "image_size")
            col.prop(props, "margin")
            obj = context.active_object
            if obj is not None and obj.type == 'MESH':
                col.prop_search(props, "uv_map", obj.data, "uv_layers")
            else:
                col.prop(props, "uv_map")
            col.prop(props, "save_images")
        else:
            col.prop(props, "attribute_name")
            col.prop(props, "domain")
        col.prop(props, "overwrite_attribute")
        col.prop(props, "only_selected")
        layout.use_property_split = False
        if props.target == 'IMAGE_TEXTURES' and meshes_without_uvs(context):
            layout.label(text="Some meshes have no UV map to bake into", icon='ERROR')
            layout.operator("volume_gi.lightmap_uvs", icon='UV')
        layout.operator("volume_gi.bake", icon='RENDER_STILL')
        running = preview.is_running(context.scene)
        layout.operator("volume_gi.preview", icon='PAUSE' if running else 'PLAY',
                        text="Stop Live Preview" if running else "Live Preview", depress=running)
        col = layout.column()
        col.use_property_split = True
        col.active = props.method != 'VIEW_VOLUME'  # it traces nothing
        col.prop(props, "preview_budget_ms")
        layout.prop(props, "show_overlay")
        error = preview.last_error() if running else ''
        if error:
            layout.label(text=error, icon='ERROR')
        layout.operator("volume_gi.demo_scene", icon='SCENE_DATA')


class _MethodPanel(VolumeGIPanelMixin):
    """A sub-panel shown only for the methods in ``methods``; by default it draws the
    scene settings named in ``settings``, one per row."""

    bl_parent_id = "VIEW3D_PT_volume_gi"
    methods = ()
    settings = ()

    @classmethod
    def poll(cls, context):
        return context.scene.volume_gi.method in cls.methods

    def draw(self, context):
        props, layout = self.split_layout(context)
        for name in self.settings:
            layout.prop(props, name)
        return layout


class VIEW3D_PT_volume_gi_sky(_MethodPanel, bpy.types.Panel):
    bl_label = "Sky Light"
    methods = ('SKY',)

    def draw(self, context):
        props, layout = self.split_layout(context)
        auto = chosen(props)  # Auto's sizes, greyed (the Last Bake says what and why)
        row = layout.row()
        row.active = 'resolution' not in auto
        row.prop(props, "resolution")
        layout.prop(props, "sky_model")
        row = layout.row()
        row.active = 'cones' not in auto
        row.prop(props, "cones")
        row = layout.row()
        row.active = props.sky_model == 'TRACED'
        row.prop(props, "sky_filter")
        layout.prop(props, "normal_offset")
        col = layout.column()
        col.active = props.sky_model == 'CONES'  # the talk's knobs
        col.prop(props, "k")
        col.prop(props, "d0")
        col.prop(props, "steps")
        col.prop(props, "sky_skew")
        sub = col.column()
        sub.active = props.cones > 1
        sub.prop(props, "cone_angle")
        col = layout.column(heading="Bleeding")
        col.prop(props, "bleeding", text="Colour")
        sub = col.column()
        sub.active = props.bleeding
        sub.prop(props, "bleed_strength", text="Strength")


class VIEW3D_PT_volume_gi_slices(_MethodPanel, bpy.types.Panel):
    bl_label = "Slices"
    methods = ('SLICES',)

    def draw(self, context):
        props, layout = self.split_layout(context)
        layout.prop(props, "slices_model")
        row = layout.row()
        row.active = 'rays' not in chosen(props)  # Auto's
        row.prop(props, "rays")
        for name in ('light_regions', 'ray_pattern'):
            layout.prop(props, name)
        col = layout.column()
        col.active = props.slices_model == 'SLICES'  # the talk's stack
        for name in ('slice_count', 'slice_resolution', 'shadow_filter', 'slice_refresh'):
            col.prop(props, name)


class VIEW3D_PT_volume_gi_view(_MethodPanel, bpy.types.Panel):
    bl_label = "View Volume"
    methods = ('VIEW_VOLUME',)
    settings = ('view_slice_count', 'view_resolution', 'view_filter', 'view_outside')

    def draw(self, context):
        layout = _MethodPanel.draw(self, context)  # explicit: panels are drawn on stand-ins too
        if context.scene.camera is None:
            layout.label(text="Needs a scene camera", icon='ERROR')


class VIEW3D_PT_volume_gi_lights(_MethodPanel, bpy.types.Panel):
    bl_label = "Lights"
    methods = ('SLICES', 'VIEW_VOLUME')

    def draw(self, context):
        props, layout = self.split_layout(context)
        layout.prop(props, "only_selected_lights")
        lights = [obj for obj in context.scene.objects if obj.type == 'LIGHT']
        col = layout.column(align=True)
        for obj in lights:
            col.prop(obj.volume_gi, "use", text=obj.name, icon=f"LIGHT_{obj.data.type}")
        chosen = [obj for obj in lights if obj.volume_gi.use]
        if props.method == 'SLICES' and not any(obj.data.type == 'AREA' for obj in chosen):
            # Slices model planar lights only; say so before the bake refuses.
            layout.label(text="Slices use area lights: none is chosen", icon='ERROR')
        elif not chosen:
            layout.label(text="No light is chosen", icon='ERROR')


class VIEW3D_PT_volume_gi_advanced(VolumeGIPanelMixin, bpy.types.Panel):
    bl_label = "Advanced"
    bl_parent_id = "VIEW3D_PT_volume_gi"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        _, layout = self.split_layout(context)
        prefs = preferences(context)
        if prefs is None:
            layout.label(text="Not enabled as an extension: default device and limit",
                         icon='INFO')
            return
        for name in MACHINE_SETTINGS:
            layout.prop(prefs, name)
        layout.label(text="Kept in the preferences, for every file", icon='PREFERENCES')


def _info_text(key, value):
    """One line of a bake's info for the results box, or '' for what it cannot show."""
    if isinstance(value, bool):
        return f"{key.replace('_', ' ')}: {'yes' if value else 'no'}"
    if isinstance(value, (int, float)):
        return f"{key.replace('_', ' ')}: {value:.4g}"
    if isinstance(value, tuple) and all(isinstance(v, (int, float)) for v in value):
        return f"{key.replace('_', ' ')}: {' x '.join(f'{v:.4g}' for v in value)}"
    return ''


class VIEW3D_PT_volume_gi_result(VolumeGIPanelMixin, bpy.types.Panel):
    """The last bake of this scene in this Blender: what it baked, how long each stage took,
    the sizes it chose, and its warnings."""

    bl_label = "Last Bake"
    bl_parent_id = "VIEW3D_PT_volume_gi"

    @classmethod
    def poll(cls, context):
        return last_bake(context.scene) is not None

    def draw(self, context):
        last = last_bake(context.scene)
        layout = self.layout
        timings = dict(last['timings'])
        total = timings.pop('total', sum(timings.values()))
        layout.label(text=f"{last['method'].replace('_', ' ').title()}: {last['receivers']:,} "
                          f"{last['unit']} of {last['objects']} objects, {total:.2f} s",
                     icon='TIME')
        col = layout.column(align=True)
        for stage, seconds in timings.items():
            col.label(text=f"{stage.replace('_', ' ')}: {seconds * 1e3:.0f} ms")
        col = layout.column(align=True)
        for key, value in last['info'].items():
            text = _info_text(key, value)
            if text:
                col.label(text=text)
        for reason in last['info'].get('auto', ()):
            layout.label(text=f"Auto: {reason}", icon='AUTO')
        for warning in last['warnings']:
            layout.label(text=warning, icon='ERROR')
