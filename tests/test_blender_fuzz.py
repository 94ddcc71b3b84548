"""The Bake operator on random small Blender scenes: it finishes or cancels with a message,
writes finite colours into the target attribute (or images) only, and changes no other data
(UV maps, painted colours, other attributes, vertex positions) of any mesh.

The tests run 12 scenes; the long run is the same test with more:
    VOLUME_GI_FUZZ_CASES=500 .venv/bin/python -m pytest -q tests/test_blender_fuzz.py
"""

import os

import numpy as np
import pytest

from blender_scenes import mesh_object, plane, uniform_world

CASES = int(os.environ.get('VOLUME_GI_FUZZ_CASES', 12))


# data_type -> (the field foreach_get reads, values per element, numpy type)
FIELDS = {'FLOAT_COLOR': ('color', 4, np.float32), 'BYTE_COLOR': ('color', 4, np.float32),
          'FLOAT2': ('vector', 2, np.float32), 'FLOAT_VECTOR': ('vector', 3, np.float32),
          'FLOAT': ('value', 1, np.float32), 'INT': ('value', 1, np.int32),
          'INT8': ('value', 1, np.int32), 'BOOLEAN': ('value', 1, bool)}


def _fingerprint(mesh):
    """Every attribute but the target (positions, UV maps, painted colours, weights, Blender's
    own) as bytes, keyed by name, domain and type."""
    out = {}
    for attr in mesh.attributes:
        if attr.name == 'VolumeGI' or attr.data_type not in FIELDS:
            continue
        field, width, dtype = FIELDS[attr.data_type]
        values = np.empty(len(attr.data) * width, dtype)
        attr.data.foreach_get(field, values)
        out[(attr.name, attr.domain, attr.data_type)] = values.tobytes()
    return out


def _random_scene(bpy, rng):
    objects = [plane(bpy, 'Floor', size=float(rng.uniform(2, 6)))]
    for i in range(int(rng.integers(1, 4))):
        obj = mesh_object(bpy, f'Box {i}', location=tuple(rng.normal(0, 1, 3)),
                          rotation=tuple(rng.uniform(0, 3, 3)),
                          scale=tuple(rng.choice([-1, 1], 3) * rng.uniform(0.1, 1.5, 3)))
        if rng.random() < 0.5:
            obj.modifiers.new('Subdivision', 'SUBSURF')
        objects.append(obj)
    for obj in objects:
        mesh = obj.data
        mesh.uv_layers.new(name='UVMap')
        paint = mesh.color_attributes.new('Col', 'BYTE_COLOR', 'CORNER')
        paint.data.foreach_set('color', rng.random(len(mesh.loops) * 4).astype(np.float32))
        weight = mesh.attributes.new('weight', 'FLOAT', 'POINT')
        weight.data.foreach_set('value', rng.random(len(mesh.vertices)).astype(np.float32))
    if rng.random() < 0.8:
        uniform_world(bpy, tuple(rng.random(3)), float(rng.uniform(0.5, 2)))
    for i in range(int(rng.integers(0, 3))):
        kind = ('AREA', 'POINT', 'SPOT', 'SUN')[rng.integers(4)]
        light = bpy.data.lights.new(f'Light {i}', kind)
        light.energy = float(rng.choice([0.0, 50.0, 300.0]))
        obj = bpy.data.objects.new(f'Light {i}', light)
        bpy.context.scene.collection.objects.link(obj)
        obj.location = tuple(rng.normal(0, 1, 3) + [0, 0, 2])
    if rng.random() < 0.6:
        camera = bpy.data.objects.new('Camera', bpy.data.cameras.new('Camera'))
        bpy.context.scene.collection.objects.link(camera)
        camera.location = (0.0, -6.0, 3.0)
        camera.rotation_euler = (1.1, 0.0, 0.0)
        bpy.context.scene.camera = camera
    bpy.context.view_layer.update()
    return objects


@pytest.mark.parametrize('case', range(CASES))
def test_random_scene_bakes_or_cancels_and_changes_nothing_else(bpy, case):
    rng = np.random.default_rng([7, case])
    objects = _random_scene(bpy, rng)
    props = bpy.context.scene.volume_gi
    props.method = ('SKY', 'SLICES', 'VIEW_VOLUME')[case % 3]
    props.domain = ('POINT', 'CORNER')[rng.integers(2)]
    props.resolution, props.slice_count, props.slice_resolution = 32, 8, 48
    images = rng.random() < 0.25
    if images:
        props.target, props.image_size, props.margin = 'IMAGE_TEXTURES', 32, 2
        for obj in objects:  # some meshes unwrapped, the others' UVs all at one point
            if rng.random() < 0.7:
                uv = obj.data.uv_layers['UVMap'].uv
                uv.foreach_set('vector', rng.random(len(uv) * 2).astype(np.float32))
    before = {obj.name: _fingerprint(obj.data) for obj in objects}
    try:
        assert bpy.ops.volume_gi.bake() == {'FINISHED'}
        baked = True
    except RuntimeError as error:  # cancelled: the operator reported an error
        assert str(error).strip(), "a cancelled bake says why"
        baked = False
    for obj in objects:
        assert _fingerprint(obj.data) == before[obj.name], obj.name
        attr = obj.data.attributes.get('VolumeGI')
        assert (attr is not None) == (baked and not images)
        if attr is not None:
            rgba = np.empty(len(attr.data) * 4, np.float32)
            attr.data.foreach_get('color', rgba)
            assert np.isfinite(rgba).all() and rgba.min() >= 0
    made = [image for image in bpy.data.images if image.get('volume_gi_image')]
    assert bool(made) == (baked and images)
    for image in made:
        rgba = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(rgba)
        assert np.isfinite(rgba).all() and rgba.min() >= 0
