"""ops.writeback: colours into a per-vertex FLOAT_COLOR attribute, nothing else touched."""

import numpy as np
import pytest

from blender_scenes import mesh_object, read_color


@pytest.fixture
def write(volume_gi):
    return volume_gi.ops.writeback.write_colors


@pytest.fixture
def mesh(bpy):
    return mesh_object(bpy, 'Box').data


def _colors(n, seed=0):
    return np.random.default_rng(seed).random((n, 3), dtype=np.float32)


def test_creates_active_float_colour_point_attribute(mesh, write):
    colors = _colors(8)
    write(mesh, 'VolumeGI', colors)
    attr = mesh.attributes['VolumeGI']
    assert (attr.data_type, attr.domain) == ('FLOAT_COLOR', 'POINT')
    rgba = read_color(mesh, 'VolumeGI')
    assert np.allclose(rgba[:, :3], colors) and np.all(rgba[:, 3] == 1.0)
    assert mesh.color_attributes.active_color_name == 'VolumeGI'
    assert mesh.color_attributes.default_color_name == 'VolumeGI'
    assert mesh.color_attributes[mesh.color_attributes.render_color_index].name == 'VolumeGI'


def test_other_attributes_are_left_alone(mesh, write):
    weights = np.arange(8, dtype=np.float32)
    mesh.attributes.new('weight', 'FLOAT', 'POINT').data.foreach_set('value', weights)
    paint = mesh.color_attributes.new('Paint', 'BYTE_COLOR', 'CORNER')
    paint_rgba = np.tile(np.float32([0.5, 0.25, 1.0, 1.0]), len(mesh.loops))
    paint.data.foreach_set('color', paint_rgba)
    before = sorted(mesh.attributes.keys())

    write(mesh, 'VolumeGI', _colors(8))
    write(mesh, 'VolumeGI', _colors(8, seed=1))  # again: reused, not 'VolumeGI.001'

    assert sorted(mesh.attributes.keys()) == sorted(before + ['VolumeGI'])
    got = np.empty(8, dtype=np.float32)
    mesh.attributes['weight'].data.foreach_get('value', got)
    assert np.array_equal(got, weights)
    got = np.empty(len(mesh.loops) * 4, dtype=np.float32)
    mesh.attributes['Paint'].data.foreach_get('color', got)
    assert np.allclose(got, paint_rgba, atol=1 / 255)
    assert np.allclose(read_color(mesh, 'VolumeGI')[:, :3], _colors(8, seed=1))


def test_our_attribute_of_another_type_is_replaced(mesh, write):
    write(mesh, 'VolumeGI', _colors(len(mesh.loops)), domain='CORNER')
    mesh.attributes.new('keep', 'INT', 'FACE')
    write(mesh, 'VolumeGI', _colors(8))
    attr = mesh.attributes['VolumeGI']
    assert (attr.data_type, attr.domain) == ('FLOAT_COLOR', 'POINT')
    assert 'keep' in mesh.attributes and 'VolumeGI.001' not in mesh.attributes


def test_a_colour_attribute_we_did_not_make_is_kept_unless_overwrite(mesh, write, volume_gi):
    painted = mesh.color_attributes.new('Col', 'FLOAT_COLOR', 'POINT')
    paint = np.tile(np.float32([0.2, 0.4, 0.6, 1.0]), 8)
    painted.data.foreach_set('color', paint)
    with pytest.raises(volume_gi.volume_gi_addon.VolumeGIError, match="did not make.*Overwrite"):
        write(mesh, 'Col', _colors(8))
    assert np.allclose(read_color(mesh, 'Col').ravel(), paint)
    write(mesh, 'Col', _colors(8), overwrite=True)
    assert np.allclose(read_color(mesh, 'Col')[:, :3], _colors(8))


@pytest.mark.parametrize('overwrite', [False, True])
def test_uv_maps_and_other_attributes_are_never_replaced(mesh, write, volume_gi, overwrite):
    mesh.uv_layers.new(name='UVMap')
    mesh.attributes.new('weight', 'FLOAT', 'POINT')
    keys = sorted(mesh.attributes.keys())
    error = volume_gi.volume_gi_addon.VolumeGIError
    with pytest.raises(error, match="UV map"):
        write(mesh, 'UVMap', _colors(8), overwrite=overwrite)
    with pytest.raises(error, match="float attribute"):
        write(mesh, 'weight', _colors(8), overwrite=overwrite)
    assert sorted(mesh.attributes.keys()) == keys and 'UVMap' in mesh.uv_layers


@pytest.mark.parametrize('name', ['position', '.hidden', '', 'material_index', 'sharp_face',
                                  'x' * 68])
def test_unusable_names_are_refused_before_anything_changes(mesh, write, volume_gi, name):
    keys = sorted(mesh.attributes.keys())
    with pytest.raises(volume_gi.volume_gi_addon.VolumeGIError):
        write(mesh, name, _colors(8))
    assert sorted(mesh.attributes.keys()) == keys


def test_the_longest_name_blender_keeps_is_accepted(mesh, write):
    write(mesh, 'x' * 67, _colors(8))
    assert np.allclose(read_color(mesh, 'x' * 67)[:, :3], _colors(8))


def test_wrong_colour_count_is_refused(mesh, write, volume_gi):
    with pytest.raises(volume_gi.volume_gi_addon.VolumeGIError, match="7 colours for 8"):
        write(mesh, 'VolumeGI', _colors(7))
    assert 'VolumeGI' not in mesh.attributes
