"""Live preview: re-bakes when lighting changes (depsgraph handler), follows a viewport view."""

import math

import numpy as np
import pytest

from blender_scenes import box_under_area_light, read_color, uniform_world


@pytest.fixture
def preview(bpy):
    yield bpy
    if running():
        bpy.ops.volume_gi.preview()  # stop, so no handler outlives the test


def running():
    import bl_ext.user_default.volume_gi.ops.preview as preview
    return preview.is_running()


def test_moving_a_light_rebakes_and_stopping_ends_it(preview, volume_gi):
    bpy = preview
    floor, light = box_under_area_light(bpy)
    bpy.context.scene.volume_gi.method = 'SLICES'
    handlers = bpy.app.handlers.depsgraph_update_post
    assert bpy.ops.volume_gi.preview() == {'FINISHED'}
    assert running() and len(handlers) == 1
    first = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    light.location.x += 0.8
    bpy.context.view_layer.update()  # in background mode this is when handlers run
    moved = read_color(floor.data, 'VolumeGI')[:, 0]
    assert np.abs(moved - first).max() > 0.05, "the bake followed the light"
    # Our own attribute writes do not set off another bake: a plain update changes nothing.
    bpy.context.view_layer.update()
    assert np.array_equal(read_color(floor.data, 'VolumeGI')[:, 0], moved)
    bpy.ops.volume_gi.preview()
    assert not running() and len(handlers) == 0
    light.location.x -= 0.8
    bpy.context.view_layer.update()
    assert np.array_equal(read_color(floor.data, 'VolumeGI')[:, 0], moved)


def test_each_method_rebakes_only_for_what_it_sees(preview, volume_gi, monkeypatch):
    """The sky light ignores lights but suns, and the camera; the slices the camera and the
    world; every method follows a moved object."""
    bpy = preview
    floor, light = box_under_area_light(bpy)
    bpy.ops.object.camera_add(location=(0.0, -5.0, 3.0))
    camera = bpy.context.object
    bpy.context.scene.camera = camera
    sun = bpy.data.objects.new('Sun', bpy.data.lights.new('Sun', 'SUN'))
    bpy.context.scene.collection.objects.link(sun)
    module = volume_gi.ops.preview
    bakes = []
    real = module.bake_scene
    monkeypatch.setattr(module, 'bake_scene', lambda *a, **k: (bakes.append(1), real(*a, **k)))
    box = next(o for o in bpy.context.scene.objects if o.type == 'MESH' and o is not floor)
    sees = {'SKY': {'object', 'sun'}, 'SLICES': {'object', 'light', 'sun'},
            'VIEW_VOLUME': {'object', 'light', 'camera', 'sun'}}
    for method, seen in sees.items():
        bpy.context.scene.volume_gi.method = method
        assert bpy.ops.volume_gi.preview() == {'FINISHED'}
        for what, thing in (('light', light), ('camera', camera), ('object', box), ('sun', sun)):
            before = len(bakes)
            thing.rotation_euler.x += 0.05
            bpy.context.view_layer.update()
            assert (len(bakes) > before) == (what in seen), (method, what)
        bpy.ops.volume_gi.preview()  # stop


class _Region:
    """A 3D Viewport's region data as viewport_camera reads it."""

    def __init__(self, view, fov, aspect, perspective=True):
        self.view_matrix, self.is_perspective = view, perspective
        t = math.tan(fov / 2)
        self.window_matrix = np.diag([1 / t, aspect / t, -1.0, 0.0])


def test_viewport_view_becomes_the_volume_camera(preview, volume_gi):
    world = np.eye(4)
    world[:3, 3] = (1.0, -2.0, 3.0)
    region = _Region(np.linalg.inv(world), math.radians(50), 1.6)
    cam = volume_gi.ops.preview.viewport_camera(region)
    assert np.allclose(cam.matrix, world)
    assert cam.fov == pytest.approx(math.radians(50)) and cam.aspect == pytest.approx(1.6)
    region.is_perspective = False
    assert volume_gi.ops.preview.viewport_camera(region) is None


def test_preview_failure_is_kept_for_the_panel_not_raised(preview, volume_gi):
    bpy = preview
    box_under_area_light(bpy, kind='POINT')
    bpy.context.scene.volume_gi.method = 'SLICES'
    bpy.ops.volume_gi.preview()
    assert 'none is chosen' in volume_gi.ops.preview.last_error()


def test_toggling_a_lights_use_or_a_setting_rebakes(preview, volume_gi):
    bpy = preview
    floor, light = box_under_area_light(bpy)
    props = bpy.context.scene.volume_gi
    props.method = 'SLICES'
    bpy.ops.volume_gi.preview()
    assert volume_gi.ops.preview.last_error() == ''
    # A Python property sends the depsgraph nothing; the preview's timer (run here by hand:
    # background mode has no timers) sees the change.
    light.volume_gi.use = False
    volume_gi.ops.preview.poll()
    assert 'none is chosen' in volume_gi.ops.preview.last_error()
    light.volume_gi.use = True
    volume_gi.ops.preview.poll()
    assert volume_gi.ops.preview.last_error() == ''
    before = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    props.light_regions, props.rays = 1, 1  # one point: a hard shadow
    volume_gi.ops.preview.poll()
    assert np.abs(read_color(floor.data, 'VolumeGI')[:, 0] - before).max() > 0.01


def test_preview_refreshes_part_of_the_slices_and_bake_all_of_them(preview, volume_gi):
    bpy = preview
    floor, light = box_under_area_light(bpy)
    props = bpy.context.scene.volume_gi
    props.method, props.slice_refresh, props.slice_count = 'SLICES', 'QUARTER', 8
    props.slices_model = 'SLICES'  # the talk's stack: what a partial refresh refreshes
    bpy.ops.volume_gi.preview()
    light.location.x += 0.8
    bpy.context.view_layer.update()  # a preview update: a quarter of the slices
    lagging = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    bpy.ops.volume_gi.preview()  # stop
    bpy.ops.volume_gi.bake()  # the button, right after the preview's partial updates
    after_preview = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    volume_gi.ops.bake.get_engine().clear_cache('SLICES')
    bpy.ops.volume_gi.bake()  # the same, from nothing kept: certainly every slice
    fresh = read_color(floor.data, 'VolumeGI')[:, 0]
    assert np.abs(lagging - fresh).max() > 1e-3, "the preview's shadow lags the light"
    assert np.allclose(after_preview, fresh, rtol=0, atol=1e-7), "the button redoes every slice"


def test_loading_a_file_stops_the_preview(preview, volume_gi, tmp_path):
    # The running state belongs to this Blender process: a file saved while the preview ran
    # opens with it stopped and no handler left behind.
    bpy = preview
    box_under_area_light(bpy)
    bpy.context.scene.volume_gi.method = 'SLICES'
    bpy.ops.volume_gi.preview()
    assert running()
    path = str(tmp_path / 'previewing.blend')
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert not running()
    assert volume_gi.ops.preview.on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post


def test_the_preview_follows_its_own_scene_only(preview, volume_gi):
    bpy = preview
    floor, light = box_under_area_light(bpy)
    here = bpy.context.scene
    here.volume_gi.method = 'SLICES'
    other = bpy.data.scenes.new('Other')
    other.volume_gi.method = 'SLICES'
    mesh = bpy.data.meshes.new('Elsewhere')
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    other.collection.objects.link(bpy.data.objects.new('Elsewhere', mesh))
    other_light = bpy.data.objects.new('Lamp', bpy.data.lights.new('Lamp', 'AREA'))
    other_light.location = (0, 0, 2)
    other.collection.objects.link(other_light)
    bpy.ops.volume_gi.preview()
    assert volume_gi.ops.preview.is_running(here) and not volume_gi.ops.preview.is_running(other)
    other_light.location.x += 0.5
    other.view_layers[0].update()  # runs the depsgraph handler for the other scene
    assert 'VolumeGI' not in mesh.color_attributes, "the other scene is left alone"
    light.location.x += 0.5
    bpy.context.view_layer.update()
    assert 'VolumeGI' in floor.data.color_attributes


def test_other_load_handlers_still_run(preview, volume_gi, tmp_path):
    # Our load_post handler stays registered while it runs, so Blender's walk over the
    # handler list skips none of those after it.
    bpy = preview
    handlers = bpy.app.handlers.load_post
    assert volume_gi.ops.preview.on_load_post in handlers, "kept through the fixture's load"
    seen = []

    @bpy.app.handlers.persistent
    def after(*args):
        seen.append(True)
    bpy.app.handlers.load_post.append(after)
    try:
        path = str(tmp_path / 'empty.blend')
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.open_mainfile(filepath=path)
    finally:
        handlers.remove(after)
    assert seen and volume_gi.ops.preview.on_load_post in handlers


def test_the_traced_preview_lags_then_catches_up_to_the_bake(preview, volume_gi):
    bpy = preview
    floor, light = box_under_area_light(bpy)
    props = bpy.context.scene.volume_gi
    props.method, props.preview_budget_ms = 'SLICES', 1e-6  # one vertex's shadow per update
    module = volume_gi.ops.preview
    bpy.ops.volume_gi.preview()
    light.location.x += 0.8
    bpy.context.view_layer.update()
    assert module.catching_up(bpy.context.scene), "the shadows of most vertices wait"
    lagging = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    props.preview_budget_ms = 1.0  # the timer (run here by hand) catches up
    for ticks in range(1, 5000):
        module.poll()
        if not module.catching_up(bpy.context.scene):
            break
    assert ticks > 1
    caught = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    bpy.ops.volume_gi.preview()  # stop
    volume_gi.ops.bake.get_engine().clear_cache('SLICES')
    bpy.ops.volume_gi.bake()
    full = read_color(floor.data, 'VolumeGI')[:, 0]
    assert np.abs(lagging - full).max() > 0.05, "the shadow lagged behind the light"
    assert np.allclose(caught, full, rtol=0, atol=1e-6), "and caught up to the bake"


def test_a_rigid_object_moved_under_the_sky_is_not_voxelised_again(preview, volume_gi):
    """The sky keeps each object's inside in its own space (docs/design.md, Covered
    receivers): moving the box builds no volume, and the preview catches up to a full bake
    of the moved scene."""
    bpy = preview
    floor, _ = box_under_area_light(bpy)
    uniform_world(bpy)
    props = bpy.context.scene.volume_gi
    props.method = 'SKY'
    module = volume_gi.ops.preview
    volume_gi.ops.bake.get_engine().clear_cache('SKY')  # (an earlier test's box is kept)
    bpy.ops.volume_gi.preview()
    assert 'voxelise' in volume_gi.ops.bake.last_bake(bpy.context.scene)['timings']
    bpy.data.objects['Box'].location.x += 0.4
    bpy.context.view_layer.update()
    moved = volume_gi.ops.bake.last_bake(bpy.context.scene)['timings']
    assert 'voxelise' not in moved and 'sdf' not in moved and 'trace' in moved
    for _ in range(5000):
        module.poll()
        if not module.catching_up(bpy.context.scene):
            break
    caught = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    bpy.ops.volume_gi.preview()  # stop
    volume_gi.ops.bake.get_engine().clear_cache('SKY')
    bpy.ops.volume_gi.bake()
    full = read_color(floor.data, 'VolumeGI')[:, 0]
    assert np.allclose(caught, full, rtol=0, atol=1e-6)
    assert full.min() < 0.05 and full.max() > 0.5  # the box's shadow, and open floor


def test_a_new_frame_rebakes_with_the_animated_mesh(preview, volume_gi):
    # A keyframed modifier deforms the floor; frame_set sends no depsgraph update, and the
    # preview must not bake the deformed floor from the mesh it read on the first frame.
    bpy = preview
    floor, light = box_under_area_light(bpy)
    bpy.context.scene.volume_gi.method = 'SLICES'
    displace = floor.modifiers.new('Lift', 'DISPLACE')
    displace.strength = 0.0
    displace.keyframe_insert('strength', frame=1)
    displace.strength = 1.5
    displace.keyframe_insert('strength', frame=10)
    bpy.context.scene.frame_set(1)
    bpy.ops.volume_gi.preview()
    first = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    bpy.context.scene.frame_set(10)  # the floor rises 1.5 m toward the light
    while volume_gi.ops.preview.catching_up(bpy.context.scene):
        volume_gi.ops.preview.poll()  # the timer's catch-up, by hand
    raised = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    assert raised.mean() > 1.3 * first.mean(), "baked at frame 10, closer to the light"
    bpy.ops.volume_gi.preview()  # stop
    bpy.ops.volume_gi.bake()
    assert np.allclose(raised, read_color(floor.data, 'VolumeGI')[:, 0], rtol=0, atol=1e-5)


def test_undo_forgets_the_meshes_read_and_rebakes(preview, volume_gi, monkeypatch):
    # Undo and redo swap data-blocks; Blender runs the handler (here by hand: background
    # mode has no undo stack), which reads every mesh again and bakes.
    bpy = preview
    box_under_area_light(bpy)
    bpy.context.scene.volume_gi.method = 'SLICES'
    bpy.ops.volume_gi.preview()
    capture = volume_gi.ops.capture
    reads = []
    real = capture._read_local
    monkeypatch.setattr(capture, '_read_local', lambda *a: (reads.append(a[0].name), real(*a))[1])
    bpy.context.view_layer.update()
    assert reads == [], "nothing changed, nothing read"
    volume_gi.ops.preview.on_undo()
    assert sorted(reads) == ['Box', 'Floor']


def test_a_new_sky_texture_sun_rebakes_the_sky(preview, volume_gi):
    """A world change reaches the sky's preview: the Sky Texture is rendered again (inside the
    depsgraph handler, in background mode) and its disc's sun follows."""
    bpy = preview
    floor, _ = box_under_area_light(bpy)
    tree = uniform_world(bpy).node_tree
    sky = tree.nodes.new('ShaderNodeTexSky')
    sky.sun_disc = True
    sky.sun_elevation, sky.sun_rotation = math.radians(60.0), 0.0
    tree.links.new(sky.outputs['Color'], tree.nodes['Background'].inputs['Color'])
    bpy.context.scene.volume_gi.method = 'SKY'
    assert bpy.ops.volume_gi.preview() == {'FINISHED'}
    assert volume_gi.ops.preview.last_error() == ''
    high = read_color(floor.data, 'VolumeGI')[:, 0].copy()
    sky.sun_elevation = math.radians(10.0)
    bpy.context.view_layer.update()
    assert volume_gi.ops.preview.last_error() == ''
    low = read_color(floor.data, 'VolumeGI')[:, 0]
    # The floor's sun light falls with sin(elevation); the sky's own light changes less.
    assert np.median(low) < 0.5 * np.median(high)
