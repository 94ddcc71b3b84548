"""Image-texture bakes through the operator: coverage of the UV islands and their margin, the
same light as a vertex bake at the vertices, Cycles' image bake of the same object and UVs,
the material's active Image Texture node, and nothing changed on a failure."""

import os

import numpy as np
import pytest

from blender_scenes import read_color, uniform_world
from tools.cycles import bake_diffuse_direct, bake_diffuse_direct_image


def _scene(bpy, size=128, margin=4):
    """A floor, a cube resting on it and a UV sphere beside it (Blender's own UV maps), under
    a uniform sky, set to bake sky light into images."""
    uniform_world(bpy, strength=1.0)
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.5))
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(1.2, 0.0, 0.5))
    props = bpy.context.scene.volume_gi
    props.target, props.image_size, props.margin = 'IMAGE_TEXTURES', size, margin
    return props


def _pixels(image):
    w, h = image.size
    rgba = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(rgba)
    return rgba.reshape(h, w, 4)


def _uv_triangles(obj):
    mesh = obj.data
    mesh.calc_loop_triangles()
    loops = np.empty(len(mesh.loop_triangles) * 3, np.int32)
    mesh.loop_triangles.foreach_get('loops', loops)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers.active.uv.foreach_get('vector', uv)
    return uv.reshape(-1, 2)[loops].reshape(-1, 3, 2)


def _centres_inside(uv, w, h):
    """(h, w) bool: texels whose centre lies inside a UV triangle (the plain, not the
    conservative, rule), by brute force."""
    y, x = np.mgrid[0:h, 0:w]
    q = np.stack([(x + 0.5) / w, (y + 0.5) / h], axis=-1).reshape(-1, 2)
    inside = np.zeros(len(q), bool)
    for a, b, c in uv.astype(np.float64):
        den = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
        if abs(den) < 1e-12:
            continue
        w1 = ((q[:, 0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (q[:, 1] - a[1])) / den
        w2 = ((b[0] - a[0]) * (q[:, 1] - a[1]) - (q[:, 0] - a[0]) * (b[1] - a[1])) / den
        inside |= (w1 >= 0) & (w2 >= 0) & (w1 + w2 <= 1)
    return inside.reshape(h, w)


def _grow(mask, rings):
    """``mask`` grown by ``rings`` texels (Chebyshev distance)."""
    out = mask.copy()
    for _ in range(rings):
        pad = np.pad(out, 1)
        out = np.logical_or.reduce([pad[dy:dy + mask.shape[0], dx:dx + mask.shape[1]]
                                    for dy in range(3) for dx in range(3)])
    return out


def test_islands_and_their_margin_are_lit_and_nothing_beyond(bpy):
    props = _scene(bpy, size=128, margin=4)
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    for name in ('Cube', 'Sphere', 'Plane'):
        image = bpy.data.images[f'{name}_VolumeGI_Sky']
        assert tuple(image.size) == (128, 128) and image.is_float
        rgba = _pixels(image)
        inside = _centres_inside(_uv_triangles(bpy.data.objects[name]), 128, 128)
        lit = _grow(inside, props.margin)
        assert (rgba[lit, 3] == 1).all(), name
        assert (rgba[lit, :3] >= 0).all() and np.isfinite(rgba).all(), name
        far = ~_grow(inside, props.margin + 1)  # conservative coverage adds one ring at most
        assert (rgba[far] == 0).all(), name


def test_texels_at_the_vertices_match_a_vertex_bake(bpy):
    props = _scene(bpy, size=256, margin=2)
    # 3 cm voxels (resolution 128 over the 4 m floor), where this was measured: with 4 cm
    # ones (96, the default) the sky near the sphere's contact changes over fewer texels and
    # the worst texel is 0.30 of the mean from its corner. Custom: Auto would size the
    # texels' bake and the corners' differently (they are not as many).
    props.quality, props.resolution = 'CUSTOM', 128
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    props.target, props.domain = 'VERTEX_COLORS', 'CORNER'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    ours, theirs = [], []
    for name in ('Cube', 'Sphere'):
        mesh = bpy.data.objects[name].data
        corner = np.empty(len(mesh.loops) * 4, np.float32)
        mesh.attributes[props.attribute_name].data.foreach_get('color', corner)
        uv = np.empty(len(mesh.loops) * 2, np.float32)
        mesh.uv_layers.active.uv.foreach_get('vector', uv)
        uv = uv.reshape(-1, 2)
        # The texel 1.5 texels from the corner into its own face: a corner's UV is shared by
        # the faces around it, flat-shaded ones each lit with its own normal.
        face = np.repeat(np.arange(len(mesh.polygons)), [p.loop_total for p in mesh.polygons])
        centre = np.array([uv[face == f].mean(axis=0) for f in range(len(mesh.polygons))])
        towards = centre[face] - uv
        step = 1.5 / 256 / np.linalg.norm(towards, axis=1, keepdims=True)
        texel = np.floor((uv + towards * np.minimum(step, 1)) * 256).astype(int)
        image = _pixels(bpy.data.images[f'{name}_VolumeGI_Sky'])
        # Not the corners within 5 cm of the floor, the sphere's two lowest rings: texels
        # between its pole, which touches the floor, and the lowest ring (1 cm up) are
        # covered by the floor where the ring's corners are not (docs/design.md, Covered
        # receivers), and on the next ring (4 cm up) the sky doubles within the 2 cm
        # between a corner and its texel.
        z = np.array([bpy.data.objects[name].matrix_world @ mesh.vertices[loop.vertex_index].co
                      for loop in mesh.loops])[:, 2]
        ours.append(image[texel[:, 1], texel[:, 0], 0][z > 0.05])
        theirs.append(corner.reshape(-1, 4)[:, 0][z > 0.05])
    ours, theirs = np.concatenate(ours), np.concatenate(theirs)
    # Each texel is lit within two texels (1/128 of the UV square) of its corner: close, but
    # not the same point where the light changes fast, nor the same rays (each receiver
    # turns its spiral by its own hash: measured median 0.018, 95 % 0.074, worst 0.14).
    gap = np.abs(ours - theirs) / theirs.mean()
    print(f"texel - corner over the mean: median {np.median(gap):.4f}, "
          f"95 % {np.percentile(gap, 95):.4f}, worst {gap.max():.4f}")
    # Measured: median 0, 95 % 0.096, worst 0.29, the worst on the sphere's lowest rings
    # left in, where the light changes fast: each of the sky's 16 rays is seen or not, and
    # a texel 2 cm from its corner sees a few of them differently (with soft cones through
    # the SDF these were 0.0009, 0.014 and 0.125).
    assert np.median(gap) < 0.03 and np.percentile(gap, 95) < 0.12 and gap.max() < 0.35


def _image_material(bpy, obj, size):
    """A material on ``obj`` whose active node is an Image Texture with a new float image."""
    image = bpy.data.images.new(f'{obj.name}Bake', size, size, float_buffer=True)
    material = bpy.data.materials.new(f'{obj.name}Material')
    if material.node_tree is None:  # Blender 4.x
        material.use_nodes = True
    node = material.node_tree.nodes.new('ShaderNodeTexImage')
    node.image = image
    material.node_tree.nodes.active = node
    obj.data.materials.append(material)
    return image


def test_image_bake_matches_cycles_within_measured_bound(bpy):
    """As close to Cycles' image bake as the vertex bake is to Cycles' vertex bake: the
    texture target adds no error of its own to the sky light's."""
    props = _scene(bpy, size=128, margin=0)
    props.quality = 'CUSTOM'  # the same settings for the texels and the vertices
    sphere = bpy.data.objects['Sphere']
    image = _image_material(bpy, sphere, 64)
    seconds = bake_diffuse_direct_image(bpy, sphere, samples=256)
    cycles = _pixels(image).copy()
    reference = bake_diffuse_direct(bpy, [sphere], samples=256)[0]['Sphere']
    props.target = 'VERTEX_COLORS'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    vertex = read_color(sphere.data, props.attribute_name)[:, :3]
    vertex_rmse = np.sqrt(np.mean((vertex - reference) ** 2)) / reference.mean()
    props.target = 'IMAGE_TEXTURES'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    assert tuple(image.size) == (64, 64)  # the material's image keeps its size
    ours = _pixels(image)
    inside = _centres_inside(_uv_triangles(sphere), 64, 64)
    a, b = ours[inside, :3].ravel(), cycles[inside, :3].ravel()
    rmse = np.sqrt(np.mean((a - b) ** 2)) / b.mean()
    scale = (a @ b) / (a @ a)
    fitted = np.sqrt(np.mean((scale * a - b) ** 2)) / b.mean()
    print(f"sphere on a floor, sky, image: relative RMSE {rmse:.3f} ({fitted:.3f} after scale "
          f"{scale:.3f}; vertices {vertex_rmse:.3f}); Cycles 256 spp took {seconds:.2f} s")
    # Measured: image 0.300 (0.298 after scale 0.968), vertices 0.314 (Blender 5.0).
    assert rmse < 0.33 and rmse < vertex_rmse + 0.03


def test_missing_uv_maps_are_named_and_nothing_is_written(bpy):
    props = _scene(bpy, size=32)
    cube = bpy.data.objects['Cube']
    cube.data.uv_layers.remove(cube.data.uv_layers[0])
    with pytest.raises(RuntimeError, match="1 meshes have no UV map: Cube. Unwrap them"):
        bpy.ops.volume_gi.bake()
    assert not bpy.data.images
    props.uv_map = 'Lightmap'
    with pytest.raises(RuntimeError, match="3 meshes have no UV map 'Lightmap'"):
        bpy.ops.volume_gi.bake()
    props.uv_map, props.save_images = '', 'OPEN_EXR'
    assert bpy.ops.volume_gi.lightmap_uvs() == {'FINISHED'}
    with pytest.raises(RuntimeError, match="Save the .blend file first"):
        bpy.ops.volume_gi.bake()
    assert not bpy.data.images


@pytest.mark.parametrize('stage', ['dilate', '_save'])
def test_a_failure_while_writing_puts_every_image_back(bpy, volume_gi, monkeypatch, tmp_path,
                                                       stage):
    props = _scene(bpy, size=32)
    props.save_images = 'PNG'
    image = _image_material(bpy, bpy.data.objects['Sphere'], 32)
    before = np.random.default_rng(0).random(32 * 32 * 4).astype(np.float32)
    image.pixels.foreach_set(before)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / 'scene.blend'))
    textures = volume_gi.ops.textures
    real, calls = getattr(textures, stage), []

    def failing(*args):
        calls.append(1)
        if len(calls) == 2:
            raise MemoryError("out of memory")
        return real(*args)
    monkeypatch.setattr(textures, stage, failing)
    with pytest.raises(RuntimeError, match="out of memory"):
        bpy.ops.volume_gi.bake()
    assert len(calls) == 2
    assert [i.name for i in bpy.data.images] == ['SphereBake']  # the images made are gone
    assert np.array_equal(_pixels(image).ravel(), before)
    assert image.source == 'GENERATED' and not image.filepath_raw
    assert not (tmp_path / 'volume_gi').exists()  # nor the file saved before the failure


def test_overlapping_uvs_are_warned_and_saved_images_link_to_their_files(bpy, volume_gi,
                                                                         tmp_path):
    """Saved beside the .blend or packed into it, the baked light is there when the file is
    opened again."""
    props = _scene(bpy, size=32)
    props.save_images = 'OPEN_EXR'
    cube = bpy.data.objects['Cube'].data
    uv = cube.uv_layers.active.uv
    first = [tuple(uv[i].vector) for i in range(4)]
    for face in cube.polygons:  # every face on the first one's square
        for k, loop in enumerate(face.loop_indices):
            uv[loop].vector = first[k]
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / 'scene.blend'))
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    last = volume_gi.ops.bake.last_bake(bpy.context.scene)
    assert last['unit'] == 'texels' and 'texels' in last['timings']
    warnings = last['warnings']
    assert any("Image 'Cube_VolumeGI_Sky'" in w and 'overlapping UVs' in w for w in warnings)
    assert not any("Sphere" in w for w in warnings)
    image = bpy.data.images['Cube_VolumeGI_Sky']
    path = tmp_path / 'volume_gi' / 'Cube_VolumeGI_Sky.exr'
    assert image.filepath_raw == '//volume_gi/Cube_VolumeGI_Sky.exr' and path.exists()
    baked = _pixels(image).copy()
    assert baked[..., 3].any()
    assert np.allclose(_pixels(bpy.data.images.load(str(path))), baked, atol=1e-6)
    assert os.path.exists(tmp_path / 'volume_gi' / 'Plane_VolumeGI_Sky.exr')
    props.save_images, props.image_size = 'PNG', 16
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    png = bpy.data.images.load(str(tmp_path / 'volume_gi' / 'Cube_VolumeGI_Sky.png'))
    assert png.size[:] == (16, 16)
    assert np.allclose(_pixels(png), _pixels(image), atol=2e-3)  # 16 bits, sRGB encoded
    baked = _pixels(image).copy()
    props.save_images, props.method = 'NONE', 'VIEW_VOLUME'
    bpy.ops.object.light_add(type='POINT', location=(0.0, 0.0, 2.0))
    bpy.ops.object.camera_add(location=(0.0, -6.0, 2.0), rotation=(1.3, 0.0, 0.0))
    bpy.context.scene.camera = bpy.context.object
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    packed = _pixels(bpy.data.images['Cube_VolumeGI_View']).copy()
    assert bpy.data.images['Cube_VolumeGI_View'].packed_file is not None
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / 'scene.blend'))
    assert np.allclose(_pixels(bpy.data.images['Cube_VolumeGI_Sky']), baked, atol=2e-3)  # PNG
    assert np.allclose(_pixels(bpy.data.images['Cube_VolumeGI_View']), packed, atol=1e-6)
