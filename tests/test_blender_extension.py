"""Packaging and registration of the extension as Blender installs it."""

import re
import subprocess
import sys
import zipfile
from dataclasses import fields
from pathlib import Path

import pytest

from tools.build_extension import ROOT, build, extension_cli
from volume_gi_addon import BakeSettings

UI_ONLY_PROPS = {'attribute_name', 'overwrite_attribute', 'domain', 'only_selected',
                 'only_selected_lights', 'target', 'image_size', 'margin', 'uv_map',
                 'save_images', 'preview_budget_ms', 'show_overlay'}
ENGINE_ONLY = {'trace_budget_ms'}  # the preview's budget, from preview_budget_ms
MACHINE_SETTINGS = {'memory_mb', 'device'}  # in the preferences, not the scene


def test_manifest_validates_with_blender_cli():
    result = subprocess.run([sys.executable, str(extension_cli()), 'validate', str(ROOT)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_validation_rejects_a_bad_manifest(tmp_path):
    # The check above must be able to fail: Blender refuses a tagline ending in a period.
    text = (ROOT / 'blender_manifest.toml').read_text(encoding='utf-8')
    text = re.sub(r'^tagline = "(.*)"$', r'tagline = "\1."', text, count=1, flags=re.M)
    (tmp_path / 'blender_manifest.toml').write_text(text, encoding='utf-8')
    (tmp_path / '__init__.py').write_text('')
    result = subprocess.run([sys.executable, str(extension_cli()), 'validate', str(tmp_path)],
                            capture_output=True, text=True)
    assert result.returncode != 0
    assert 'tagline' in result.stdout + result.stderr


def test_zip_holds_the_addon_and_nothing_else(tmp_path):
    names = zipfile.ZipFile(build(tmp_path)).namelist()
    tops = {Path(name).parts[0] for name in names}
    assert {'__init__.py', 'blender_manifest.toml', 'ops', 'panels', 'volume_gi_addon'} <= tops
    assert not tops & {'tests', 'tools', 'bench', 'suite', 'build', 'out', '.venv', '.git', '.ci',
                       'pytest.ini', 'README.md'}
    assert not [n for n in names if '__pycache__' in n or n.endswith(('.pyc', '.whl'))]
    assert any(n.startswith('volume_gi_addon/cl/') and n.endswith('.cl') for n in names)


def test_registration_exposes_settings_and_operators(bpy, volume_gi):
    assert volume_gi.__name__ == 'bl_ext.user_default.volume_gi'
    props = bpy.context.scene.volume_gi
    names = set(props.bl_rna.properties.keys()) - {'rna_type', 'name'}
    assert names == ({f.name for f in fields(BakeSettings)} - MACHINE_SETTINGS - ENGINE_ONLY |
                     UI_ONLY_PROPS)
    prefs = volume_gi.ops.prefs.preferences()
    assert set(prefs.bl_rna.properties.keys()) - {'rna_type', 'bl_idname'} == MACHINE_SETTINGS
    # Blender's defaults are the engine's defaults, so an untouched scene bakes as documented,
    # but for the quality: a user starts on Auto, a script's BakeSettings on Custom.
    # (Float properties hold float32, so compare those to float32 precision.)
    got, want = (volume_gi.ops.prefs.bake_settings(bpy.context.scene),
                 BakeSettings(quality='AUTO'))
    for f in fields(BakeSettings):
        value = getattr(want, f.name)
        expected = pytest.approx(value, rel=1e-6) if isinstance(value, float) else value
        assert getattr(got, f.name) == expected, f.name
    assert props.attribute_name == 'VolumeGI' and props.only_selected is False
    assert [item.identifier for item in props.bl_rna.properties['method'].enum_items] == \
        ['SKY', 'SLICES', 'VIEW_VOLUME']
    for op in (bpy.ops.volume_gi.bake, bpy.ops.volume_gi.demo_scene, bpy.ops.volume_gi.preview,
               bpy.ops.volume_gi.lightmap_uvs):
        op.get_rna_type()  # KeyError when the operator is not registered
    assert bpy.ops.volume_gi.bake.get_rna_type().bl_rna.identifier == 'VOLUME_GI_OT_bake'
    assert bpy.types.VIEW3D_PT_volume_gi_advanced.bl_parent_id == 'VIEW3D_PT_volume_gi'


def test_unregister_removes_everything_and_register_restores(bpy, volume_gi):
    module = volume_gi.__name__
    plane = bpy.data.objects.new('Floor', bpy.data.meshes.new('Floor'))
    plane.data.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    bpy.context.scene.collection.objects.link(plane)
    bpy.ops.volume_gi.bake()
    engine = volume_gi.ops.bake._engine
    assert engine.memory.kept('SKY').items, "the bake keeps its volume for the next one"
    bpy.ops.preferences.addon_disable(module=module)
    try:
        assert volume_gi.ops.bake._engine is None and not engine.memory.kept('SKY').items
        assert not hasattr(bpy.types.Scene, 'volume_gi')
        assert not hasattr(bpy.types, 'VIEW3D_PT_volume_gi')
        with pytest.raises(KeyError):
            bpy.ops.volume_gi.bake.get_rna_type()
    finally:
        bpy.ops.preferences.addon_enable(module=module)
    assert hasattr(bpy.types.Scene, 'volume_gi')
    bpy.ops.volume_gi.bake.get_rna_type()


class _LayoutRecorder:
    """Stands in for a UILayout (none exists headless) and records what a panel draws."""

    def __init__(self, log):
        self.log = log

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, name
        self.log.append(('prop', name))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        assert search_name in search_data.bl_rna.properties, search_name
        self.prop(data, name)

    def operator(self, idname, **kwargs):
        self.log.append(('operator', idname))

    def column(self, **kwargs):
        return _LayoutRecorder(self.log)

    row = column

    def label(self, text='', **kwargs):
        self.log.append(('label', text))


def test_panels_draw_every_setting_once_and_the_operators(bpy):
    panels = ('VIEW3D_PT_volume_gi', 'VIEW3D_PT_volume_gi_sky', 'VIEW3D_PT_volume_gi_slices',
              'VIEW3D_PT_volume_gi_view', 'VIEW3D_PT_volume_gi_lights',
              'VIEW3D_PT_volume_gi_advanced')

    def draw(*names):
        log = []
        for panel in (getattr(bpy.types, name) for name in names):
            assert (panel.bl_space_type, panel.bl_region_type, panel.bl_category) == \
                ('VIEW_3D', 'UI', 'Volume GI')
            stand_in = type('Panel', (), {'layout': _LayoutRecorder(log),
                                          'split_layout': panel.split_layout,
                                          'settings': getattr(panel, 'settings', ())})()
            panel.draw(stand_in, bpy.context)
        return log
    log = draw(*panels)
    props = [name for kind, name in log if kind == 'prop']
    assert len(props) == len(set(props))
    assert [name for kind, name in log if kind == 'operator'] == [
        'volume_gi.bake', 'volume_gi.preview', 'volume_gi.demo_scene']
    bpy.context.scene.volume_gi.target = 'IMAGE_TEXTURES'
    image_props = [name for kind, name in draw(panels[0]) if kind == 'prop']
    assert len(image_props) == len(set(image_props))
    assert {'image_size', 'margin', 'uv_map', 'save_images'} <= set(image_props)
    assert 'attribute_name' not in image_props and 'image_size' not in props
    assert set(props) | set(image_props) == ({f.name for f in fields(BakeSettings)} -
                                             ENGINE_ONLY | UI_ONLY_PROPS)
    # A mesh without a UV map: the panel says so and offers Lightmap Pack.
    mesh = bpy.data.meshes.new('Bare')
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    bpy.context.scene.collection.objects.link(bpy.data.objects.new('Bare', mesh))
    log = draw(panels[0])
    assert any('no UV map' in text for kind, text in log if kind == 'label')
    assert ('operator', 'volume_gi.lightmap_uvs') in log
    assert bpy.ops.volume_gi.lightmap_uvs() == {'FINISHED'}
    assert [layer.name for layer in mesh.uv_layers] == ['UVMap']
    assert ('operator', 'volume_gi.lightmap_uvs') not in draw(panels[0])


def test_method_panels_follow_the_method_and_lights_list_each_light(bpy):
    scene = bpy.context.scene
    for name, kind in (('Key', 'AREA'), ('Bulb', 'POINT')):
        scene.collection.objects.link(bpy.data.objects.new(name, bpy.data.lights.new(name, kind)))
    sky, slices, lights = (getattr(bpy.types, f'VIEW3D_PT_volume_gi_{n}')
                           for n in ('sky', 'slices', 'lights'))
    assert sky.poll(bpy.context) and not slices.poll(bpy.context) and not lights.poll(bpy.context)
    scene.volume_gi.method = 'SLICES'
    assert not sky.poll(bpy.context) and slices.poll(bpy.context) and lights.poll(bpy.context)

    def draw():
        log = []
        lights.draw(type('Panel', (), {'layout': _LayoutRecorder(log),
                                       'split_layout': lights.split_layout})(), bpy.context)
        return log
    log = draw()
    assert [entry for entry in log if entry[1] == 'use'] == [('prop', 'use')] * 2
    assert not [entry for entry in log if entry[0] == 'label']
    scene.objects['Key'].volume_gi.use = False
    assert any('none is chosen' in text for kind, text in draw() if kind == 'label')
    scene.volume_gi.method = 'VIEW_VOLUME'  # the point light is enough here
    assert not [entry for entry in draw() if entry[0] == 'label']
    scene.objects['Bulb'].volume_gi.use = False
    assert any('No light' in text for kind, text in draw() if kind == 'label')


def test_the_last_bake_is_shown_with_its_stages_sizes_and_warnings(bpy):
    result = bpy.types.VIEW3D_PT_volume_gi_result
    assert not result.poll(bpy.context)  # nothing baked in this scene yet
    floor = bpy.data.meshes.new('Floor')
    floor.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0), (0, -1, 0)], [],
                      [(0, 1, 2, 3), (0, 4, 1)])  # a zero-area face: a warning
    bpy.context.scene.collection.objects.link(bpy.data.objects.new('Floor', floor))
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    assert result.poll(bpy.context)
    log = []
    result.draw(type('Panel', (), {'layout': _LayoutRecorder(log)})(), bpy.context)
    labels = [text for kind, text in log if kind == 'label']
    assert labels[0].startswith('Sky: 5 receivers of 1 objects')
    assert any(text.startswith('voxelise: ') and text.endswith(' ms') for text in labels)
    assert any(text.startswith('dims: ') for text in labels)
    assert any(text.startswith('device memory mb: ') for text in labels)
    assert any('zero-area faces were ignored' in text for text in labels)
    assert any('The world is black' in text for text in labels)  # there is none
