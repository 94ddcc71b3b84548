"""ops.world: worlds whose nodes must be evaluated are rendered by Cycles into a map, a Sky
Texture's sun disc measured as a sun light, and nothing of the artist's file changes."""

import math
import os
import sys

import numpy as np
import pytest

from blender_scenes import mapped_world, mesh_object, uniform_world


@pytest.fixture
def capture(volume_gi, bpy):
    volume_gi.ops.world._kept.clear()

    def run():
        return volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    return run


def _datablocks(bpy):
    return {kind: sorted(x.name for x in getattr(bpy.data, kind))
            for kind in ('scenes', 'objects', 'cameras', 'worlds', 'images', 'node_groups')}


def _sky_world(bpy, elevation, rotation):
    world = uniform_world(bpy)
    tree = world.node_tree
    sky = tree.nodes.new('ShaderNodeTexSky')  # its default type has a sun disc
    sky.sun_disc = True
    sky.sun_elevation, sky.sun_rotation = math.radians(elevation), math.radians(rotation)
    tree.links.new(sky.outputs['Color'], tree.nodes['Background'].inputs['Color'])
    return sky


def test_a_mapped_environment_is_rendered_as_cycles_sees_it(bpy, capture):
    """An Environment Texture behind a Mapping node (turned 90 degrees about Z) cannot be read
    from its image: the rendered map is the image turned a quarter round, Background
    strength included."""
    mesh_object(bpy, 'Box')
    rows, columns = np.meshgrid(np.arange(64), np.arange(128), indexing='ij')
    rgb = np.stack([rows / 63.0, columns / 127.0, np.full(rows.shape, 0.25)], axis=-1)
    world = mapped_world(bpy, rgb, 3.0)
    tree = world.node_tree
    texture = tree.nodes['Environment Texture']
    texture.interpolation = 'Closest'  # a rendered texel is then the mean of 2 x 2 pixels
    mapping = tree.nodes.new('ShaderNodeMapping')
    mapping.inputs['Rotation'].default_value = (0.0, 0.0, math.pi / 2)
    coordinates = tree.nodes.new('ShaderNodeTexCoord')
    tree.links.new(coordinates.outputs['Generated'], mapping.inputs['Vector'])
    tree.links.new(mapping.outputs['Vector'], texture.inputs['Vector'])
    before = _datablocks(bpy)
    got = capture()
    assert _datablocks(bpy) == before
    assert got.warnings == []
    assert got.scene.world_strength == 1.0 and got.scene.world_map.shape == (32, 64, 3)
    texels = 3.0 * rgb.reshape(32, 2, 64, 2, 3).mean(axis=(1, 3))
    # Looking along phi, the texture is read at phi + 90 degrees: a quarter of the columns on.
    expected = np.roll(texels, 16, axis=1)
    error = np.abs(got.scene.world_map - expected)
    # 16 samples a texel; at the poles, where a texel's directions meet, a texture row off.
    assert error[1:-1].max() < 0.01 and error.max() < 0.2
    assert np.abs(got.scene.world_map - texels).max() > 1.0  # not the unturned image


CROP = 128  # pixels across the crop: at 64 Cycles' disc, drawn per pixel footprint, is 8 % off


def _crop_irradiance(bpy, world, toward, half):
    """The irradiance along ``toward`` of what ``world`` shows within ``half`` radians of it
    in latitude and longitude, less its median there: an equirectangular camera cropped to
    that window, summed by each pixel's cos(latitude) dlat dlon (an integration apart from
    the one ops.world does through a perspective frame)."""
    scene = bpy.data.scenes.new('Crop')
    scene.world = world
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 16
    scene.cycles.pixel_filter_type = 'BOX'
    scene.render.resolution_x = scene.render.resolution_y = CROP
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'OPEN_EXR'
    data = bpy.data.cameras.new('Crop')
    data.type = 'PANO'
    holder = data if hasattr(data, 'panorama_type') else data.cycles
    holder.panorama_type = 'EQUIRECTANGULAR'
    latitude, phi = math.asin(toward[2]), math.atan2(toward[1], toward[0])
    holder.latitude_min, holder.latitude_max = latitude - half, latitude + half
    holder.longitude_min, holder.longitude_max = -phi - half, -phi + half
    camera = bpy.data.objects.new('Crop', data)
    camera.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
    scene.collection.objects.link(camera)
    scene.camera = camera
    path = os.path.join(bpy.app.tempdir or '/tmp', 'volume_gi_crop.exr')
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True, scene=scene.name)
    image = bpy.data.images.load(path)
    pixels = np.empty(CROP * CROP * image.channels, np.float32)
    image.pixels.foreach_get(pixels)
    for remove, item in ((bpy.data.images, image), (bpy.data.objects, camera),
                         (bpy.data.cameras, data), (bpy.data.scenes, scene)):
        remove.remove(item)
    os.remove(path)
    light = pixels.reshape(CROP, CROP, -1)[..., :3].astype(np.float64)
    light = np.maximum(light - np.median(light.reshape(-1, 3), axis=0), 0.0)
    step = 2 * half / CROP
    lat = latitude - half + (np.arange(CROP) + 0.5) * step  # row 0 at the bottom
    lon = -phi - half + (np.arange(CROP) + 0.5) * step
    lat, lon = np.meshgrid(lat, lon, indexing='ij')
    directions = np.stack([np.cos(lat) * np.cos(-lon), np.cos(lat) * np.sin(-lon), np.sin(lat)],
                          axis=-1)
    weight = np.cos(lat) * step * step * (directions @ toward)
    return (light * weight[..., None]).sum(axis=(0, 1))


def test_the_sun_disc_of_a_sky_texture_is_a_sun(bpy, capture, volume_gi):
    mesh_object(bpy, 'Box')
    sky = _sky_world(bpy, 40.0, 30.0)
    before = _datablocks(bpy)
    got = capture()
    assert _datablocks(bpy) == before
    suns = [light for light in got.scene.lights if light.kind == 'SUN']
    assert len(suns) == 1
    sun = suns[0]
    aim = volume_gi.ops.world.sun_disc_direction(sky)
    assert np.allclose(aim, (math.cos(math.radians(40)) * math.sin(math.radians(30)),
                             math.cos(math.radians(40)) * math.cos(math.radians(30)),
                             math.sin(math.radians(40))))
    assert math.degrees(math.acos(min(1.0, float(sun.toward @ aim)))) < 0.05
    assert sun.angle == pytest.approx(sky.sun_size)
    measured = _crop_irradiance(bpy, bpy.context.scene.world, sun.toward, 2 * sky.sun_size)
    assert sun.power * np.asarray(sun.color) == pytest.approx(measured, rel=0.01)
    # The map is the sky without its disc: no texel holds a hundredth of the disc's light.
    texel = (math.pi / 32) * (2 * math.pi / 64)
    assert got.scene.world_map.max() * texel < 0.01 * sun.power
    assert got.scene.world_map[16:].mean() > 2 * got.scene.world_map[:16].mean()  # sky, ground


def test_a_rendered_world_is_kept_until_its_nodes_change(bpy, capture, volume_gi, monkeypatch):
    mesh_object(bpy, 'Box')
    sky = _sky_world(bpy, 30.0, 0.0)
    module = volume_gi.ops.world
    renders = []
    real = module._rendered
    monkeypatch.setattr(module, '_rendered', lambda *a: (renders.append(1), real(*a))[1])
    first = capture().scene.lights[0].toward
    capture()
    sky.location.x += 100.0  # its place in the node editor changes no light
    capture()
    assert len(renders) == 1
    sky.sun_elevation = math.radians(60.0)
    moved = capture().scene.lights[0].toward
    assert len(renders) == 2
    assert math.degrees(math.asin(moved[2])) == pytest.approx(60.0, abs=0.1)
    assert math.degrees(math.asin(first[2])) == pytest.approx(30.0, abs=0.1)


def test_an_artists_render_result_stays(bpy, capture, tmp_path):
    """The world renders a scene of its own: the Render Result shows the artist's last render
    of theirs, in the slots it had; without one, none is left behind."""
    mesh_object(bpy, 'Box')
    sky = _sky_world(bpy, 30.0, 0.0)
    assert capture().scene.world_map is not None
    assert not [image for image in bpy.data.images if image.type == 'RENDER_RESULT']
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 1
    scene.render.resolution_x, scene.render.resolution_y = 16, 8
    scene.render.resolution_percentage = 100
    bpy.ops.object.camera_add(location=(0.0, -4.0, 0.0), rotation=(math.pi / 2, 0.0, 0.0))
    scene.camera = bpy.context.object
    bpy.ops.render.render()
    result = next(image for image in bpy.data.images if image.type == 'RENDER_RESULT')
    slots, active = len(result.render_slots), result.render_slots.active_index
    kept = str(tmp_path / 'before.png')
    result.save_render(kept)
    for elevation in (40.0, 50.0):
        sky.sun_elevation = math.radians(elevation)
        assert capture().scene.world_map is not None
    assert (len(result.render_slots), result.render_slots.active_index) == (slots, active)
    after = str(tmp_path / 'after.png')
    result.save_render(after)
    assert open(kept, 'rb').read() == open(after, 'rb').read()


def test_a_world_that_cannot_be_rendered_bakes_its_viewport_colour(bpy, capture, volume_gi,
                                                                   monkeypatch):
    mesh_object(bpy, 'Box')
    _sky_world(bpy, 30.0, 0.0)
    bpy.context.scene.world.color = (0.1, 0.2, 0.3)

    def busy(*args):  # what bpy.ops.render.render raises while another render runs
        raise RuntimeError("Error: Render already in progress")
    monkeypatch.setattr(volume_gi.ops.world, '_shoot', busy)
    got = capture()
    assert got.scene.world_map is None and got.scene.lights == ()
    assert np.allclose(got.scene.world_color, (0.1, 0.2, 0.3))
    assert any('Render already in progress' in w and 'viewport colour' in w
               for w in got.warnings)


def test_the_bake_operator_lights_a_floor_by_a_sky_texture_and_its_sun(bpy, volume_gi):
    """Through the operator, as a user bakes: an open floor under a Sky Texture gets its
    disc's sun (strength x sin(elevation) / pi) and the sky; the slices, which bake lights
    alone, read no world."""
    from blender_scenes import grid_plane, read_color
    floor = grid_plane(bpy, 'Floor', 4.0, 8)
    _sky_world(bpy, 30.0, 0.0)
    volume_gi.ops.world._kept.clear()
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    lit = read_color(floor.data, 'VolumeGI')[:, :3]
    captured = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    sun = next(light for light in captured.scene.lights if light.kind == 'SUN')
    from_sun = sun.power * np.asarray(sun.color) * math.sin(math.radians(30.0)) / math.pi
    # The sky's share: the upper half's cosine-weighted mean, above the whole sphere's mean
    # (the ground below is darker) and below the brightest texel of the upper half
    sky = lit - from_sun
    upper = captured.scene.world_map[16:].reshape(-1, 3)
    assert (sky > np.asarray(captured.scene.world_color)).all() and (sky < upper.max(axis=0)).all()
    assert lit.std(axis=0).max() < 0.02 * lit.mean()  # open: every vertex alike
    bpy.context.scene.volume_gi.method = 'SLICES'
    job = sys.modules[volume_gi.__name__ + '.ops.bake'].Bake(
        bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    assert job.captured.scene.world_map is None and job.captured.scene.lights == ()
