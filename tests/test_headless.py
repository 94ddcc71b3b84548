"""tools/bake_file.py: a saved .blend baked by a separate process with the bpy module, and
its clear failures."""

import subprocess
import sys

import numpy as np

from blender_scenes import mesh_object, plane, read_color, uniform_world
from tools.build_extension import ROOT

SCRIPT = ROOT / 'tools' / 'bake_file.py'


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


def test_a_saved_file_is_baked_and_saved(bpy, tmp_path):
    plane(bpy, 'Floor', size=3.0)
    mesh_object(bpy, 'Box', location=(0.0, 0.0, 0.5))
    uniform_world(bpy)
    source, baked = tmp_path / 'scene.blend', tmp_path / 'out' / 'baked.blend'
    bpy.ops.wm.save_as_mainfile(filepath=str(source))
    done = run(source, '--method', 'sky', '--resolution', '32', '--attribute', 'Headless',
               '--output', baked)
    assert done.returncode == 0, done.stderr + done.stdout
    assert 'capture' in done.stdout and 'total' in done.stdout  # the per-stage timings
    bpy.ops.wm.open_mainfile(filepath=str(baked))
    box = bpy.data.objects['Box'].data
    assert 'Headless' in box.attributes and 0.05 < read_color(box, 'Headless')[:, 0].mean() < 1
    # A size given bakes as given: Custom quality, which Auto would have overridden
    props = bpy.context.scene.volume_gi
    assert (props.quality, props.resolution) == ('CUSTOM', 32)
    bpy.ops.wm.open_mainfile(filepath=str(source))  # the input is untouched
    assert 'Headless' not in bpy.data.objects['Box'].data.attributes


def test_image_textures_are_baked_into_the_saved_file(bpy, tmp_path):
    plane(bpy, 'Floor', size=3.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))  # has UVs
    uniform_world(bpy)
    source = tmp_path / 'scene.blend'
    bpy.ops.wm.save_as_mainfile(filepath=str(source))
    done = run(source, '--target', 'image_textures', '--image-size', '64', '--margin', '2',
               '--save-images', 'open_exr', '--only-selected', 'on')
    assert done.returncode == 0, done.stderr + done.stdout
    assert (tmp_path / 'volume_gi' / 'Cube_VolumeGI_Sky.exr').exists()
    bpy.ops.wm.open_mainfile(filepath=str(source))
    image = bpy.data.images['Cube_VolumeGI_Sky']
    assert tuple(image.size) == (64, 64) and 'Floor_VolumeGI_Sky' not in bpy.data.images
    rgba = np.empty(64 * 64 * 4, np.float32)
    image.pixels.foreach_get(rgba)
    assert rgba[3::4].max() == 1.0 and rgba[0::4].max() > 0.05
    missing_uvs = run(source, '--target', 'image_textures', '--uv-map', 'Lightmap')
    assert missing_uvs.returncode == 1 and "have no UV map 'Lightmap'" in missing_uvs.stderr


def test_a_missing_file_a_bad_flag_and_a_failed_bake_exit_non_zero(bpy, tmp_path):
    missing = run(tmp_path / 'nothing.blend')
    assert missing.returncode == 1 and 'no such file' in missing.stderr
    bad = run(tmp_path / 'nothing.blend', '--resolution', 'high')
    assert bad.returncode == 2 and "invalid int value: 'high'" in bad.stderr
    empty = tmp_path / 'empty.blend'
    bpy.ops.wm.save_as_mainfile(filepath=str(empty))
    failed = run(empty, '--method', 'sky')
    assert failed.returncode == 1 and 'Nothing to bake' in failed.stderr
    enum = run(empty, '--method', 'raytrace')
    assert enum.returncode == 1 and "--method raytrace" in enum.stderr
