"""The volume_gi.bake operator end to end, with the real engine."""

import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from blender_scenes import CUBE_VERTS, grid_plane, mesh_object, plane, read_color, uniform_world

NAME = 'VolumeGI'


def _box_on_floor(bpy):
    floor = plane(bpy, 'Floor', size=3.0)
    floor.modifiers.new('Solidify', 'SOLIDIFY').thickness = 0.1  # a closed slab for the SDF
    box = mesh_object(bpy, 'Box', location=(0.0, 0.0, 0.5))
    uniform_world(bpy)
    return floor, box


def _bake_module(volume_gi):
    # Re-enabling the add-on (the registration test does) may re-import its modules.
    return sys.modules[volume_gi.__name__ + '.ops.bake']


def test_bake_without_meshes_is_cancelled_with_an_error(bpy):
    # An operator that reports an ERROR and returns CANCELLED makes bpy.ops raise RuntimeError.
    with pytest.raises(RuntimeError, match="Nothing to bake"):
        bpy.ops.volume_gi.bake()


def _execute(volume_gi, bpy):
    """Run the operator's execute() with a stand-in self, to see its return value and reports."""
    reports = []
    stand_in = SimpleNamespace(report=lambda kinds, text: reports.append((kinds, text)))
    return _bake_module(volume_gi).VOLUME_GI_OT_bake.execute(stand_in, bpy.context), reports


def test_error_is_reported_and_cancels(bpy, volume_gi):
    result, reports = _execute(volume_gi, bpy)
    assert result == {'CANCELLED'}
    assert len(reports) == 1 and reports[0][0] == {'ERROR'} and 'Nothing to bake' in reports[0][1]


def test_warnings_and_timings_are_reported(bpy, volume_gi):
    _, box = _box_on_floor(bpy)
    box.modifiers.new('Subdivision', 'SUBSURF')
    result, reports = _execute(volume_gi, bpy)
    assert result == {'FINISHED'}
    assert any(kinds == {'WARNING'} and "vertex count" in text for kinds, text in reports)
    kinds, text = reports[-1]
    assert kinds == {'INFO'} and 'capture' in text and 'total' in text
    assert NAME in box.data.attributes
    # A new scene bakes on Auto quality, which says what it chose
    assert any(kinds == {'INFO'} and text.startswith('Volume GI Auto quality: resolution ') and
               'cones' in text for kinds, text in reports)
    bpy.context.scene.volume_gi.quality = 'CUSTOM'
    _, reports = _execute(volume_gi, bpy)
    assert not any('Auto' in text for _, text in reports)


def test_bake_writes_plausible_sky_light(bpy, volume_gi):
    floor, box = _box_on_floor(bpy)
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    box_rgb = read_color(box.data, NAME)[:, :3]
    floor_rgb = read_color(floor.data, NAME)[:, :3]
    assert np.isfinite(box_rgb).all() and np.isfinite(floor_rgb).all()
    assert (box_rgb >= 0).all() and (box_rgb <= 1.05).all()
    # White world: the three channels match. Open top corners see most of the sky; the
    # box's bottom corners sit on the floor and see far less.
    assert np.allclose(box_rgb, box_rgb[:, :1], atol=1e-4)
    top = CUBE_VERTS[:, 2] > 0
    assert box_rgb[top, 0].min() > box_rgb[~top, 0].max()
    assert floor.data.color_attributes.active_color_name == NAME


def test_a_sun_in_sky_mode_casts_its_shadow_through_the_operator(bpy):
    """A 1 m box on a 4 m floor under a black world and a 3 W/m^2 sun 45 degrees up toward
    -X: the floor bakes 3 cos 45 / pi where the sun reaches it and 0 in the box's shadow."""
    floor = grid_plane(bpy, 'Floor', 4.0, 40)
    mesh_object(bpy, 'Box', location=(0, 0, 0.5))
    uniform_world(bpy, (1.0, 1.0, 1.0), 0.0)
    sun = bpy.data.lights.new('Sun', 'SUN')
    sun.energy = 3.0
    sun_obj = bpy.data.objects.new('Sun', sun)
    bpy.context.scene.collection.objects.link(sun_obj)
    sun_obj.rotation_euler = (0.0, np.radians(-45.0), 0.0)  # shines toward +X, from -X up
    bpy.context.scene.volume_gi.method = 'SKY'
    bpy.context.view_layer.update()
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    lit = read_color(floor.data, NAME)[:, 0]
    co = np.array([v.co[:] for v in floor.data.vertices])
    # The shadow of the box's top edge falls 1 m beyond its +X face: x in (0.5, 1.5).
    shadow = (co[:, 0] > 0.55) & (co[:, 0] < 1.45) & (np.abs(co[:, 1]) < 0.45)
    open_floor = (co[:, 0] < -0.6) | (np.abs(co[:, 1]) > 0.6) | (co[:, 0] > 1.6)
    assert shadow.sum() > 50 and open_floor.sum() > 500
    assert lit[shadow].max() < 1e-6
    assert np.allclose(lit[open_floor], 3.0 * np.cos(np.radians(45)) / np.pi, rtol=1e-4)


def test_bake_scales_with_world_strength(bpy):
    _, box = _box_on_floor(bpy)
    bpy.ops.volume_gi.bake()
    once = read_color(box.data, NAME)[:, :3]
    bpy.context.scene.world.node_tree.nodes['Background'].inputs['Strength'].default_value = 0.5
    bpy.ops.volume_gi.bake()
    assert np.allclose(read_color(box.data, NAME)[:, :3], once * 0.5, rtol=1e-4, atol=1e-6)


def test_engine_is_kept_between_bakes_and_follows_the_device_preference(bpy, volume_gi):
    _box_on_floor(bpy)
    bake = _bake_module(volume_gi)
    bpy.ops.volume_gi.bake()
    first = bake._engine
    bpy.ops.volume_gi.bake()
    assert bake._engine is first
    prefs = volume_gi.ops.prefs.preferences()
    prefs.device = 'no such device anywhere'
    try:
        with pytest.raises(RuntimeError, match="No OpenCL device"):
            bpy.ops.volume_gi.bake()
        assert bake._engine is first and first.device == 'no such device anywhere'
    finally:
        prefs.device = ''
    assert bpy.ops.volume_gi.bake() == {'FINISHED'} and first.device == ''


def _existing_colors(mesh):
    colors = np.random.default_rng(3).random((len(mesh.vertices), 4), dtype=np.float32)
    mesh.attributes.new(NAME, 'FLOAT_COLOR', 'POINT').data.foreach_set('color', colors.ravel())
    return colors


@pytest.mark.parametrize('value,problem', [(np.nan, 'NaN or infinite'),
                                           (3.4e38, r'coordinates over 1e\+07 m')])
def test_bad_coordinates_are_refused_naming_the_object(bpy, value, problem):
    floor, box = _box_on_floor(bpy)
    before = _existing_colors(box.data)
    co = np.empty(len(floor.data.vertices) * 3, dtype=np.float32)
    floor.data.vertices.foreach_get('co', co)
    co[0] = value  # 3.4e38: what Blender keeps of a vertex moved to infinity
    floor.data.vertices.foreach_set('co', co)
    floor.data.update()
    with pytest.raises(RuntimeError, match=f"Object 'Floor' has vertices at {problem}"):
        bpy.ops.volume_gi.bake()
    assert np.array_equal(read_color(box.data, NAME), before)
    assert NAME not in floor.data.attributes


def test_unusable_attribute_name_is_refused_before_baking(bpy):
    floor, box = _box_on_floor(bpy)
    before = _existing_colors(box.data)
    bpy.context.scene.volume_gi.attribute_name = 'position'
    with pytest.raises(RuntimeError, match="built-in attribute"):
        bpy.ops.volume_gi.bake()
    assert np.array_equal(read_color(box.data, NAME), before)
    assert NAME not in floor.data.attributes


def test_without_preferences_the_bake_takes_the_default_device_and_limit(bpy, volume_gi,
                                                                          monkeypatch):
    # A script that calls register() itself has no add-on preferences to read.
    monkeypatch.setattr(volume_gi.ops.prefs, 'ADDON', 'not_an_enabled_addon')
    assert volume_gi.ops.prefs.preferences() is None
    settings = volume_gi.ops.prefs.bake_settings(bpy.context.scene)
    assert (settings.device, settings.memory_mb) == ('', 2048)


def _cube_under_a_sun(bpy, strength=1.0):
    cube = mesh_object(bpy, 'Cube')  # flat-shaded unit cube
    sun = bpy.data.objects.new('Sun', bpy.data.lights.new('Sun', 'SUN'))
    sun.data.energy, sun.data.angle = strength, 0.0  # straight down (local -Z)
    bpy.context.scene.collection.objects.link(sun)
    cam = bpy.data.objects.new('Camera', bpy.data.cameras.new('Camera'))
    cam.location, cam.rotation_euler = (0.0, -6.0, 2.0), (1.3, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    bpy.context.view_layer.update()
    return cube


def test_hard_edges_are_lit_per_face_corner_as_cycles_bakes_them(bpy, volume_gi):
    # A sun from straight above a flat-shaded cube: each top vertex has one lit corner (the
    # top face, 1/pi) and two unlit ones (the sides), so Cycles gives it 1/(3 pi) = 0.106;
    # lighting the vertex once with its averaged normal would give cos(54.7 deg)/pi = 0.184.
    from tools.cycles import bake_diffuse_direct
    cube = _cube_under_a_sun(bpy)
    props = bpy.context.scene.volume_gi
    props.method = 'VIEW_VOLUME'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    ours = read_color(cube.data, NAME)[:, :3]
    top = CUBE_VERTS[:, 2] > 0
    assert np.allclose(ours[top], 1 / (3 * np.pi), rtol=1e-4) and np.allclose(ours[~top], 0)
    cycles, _ = bake_diffuse_direct(bpy, [cube], samples=4)
    assert np.allclose(cycles['Cube'], ours, atol=2e-3), (cycles['Cube'], ours)
    # Per face corner, the hard edges stay hard: the top face's corners 1/pi, the others 0.
    props.domain = 'CORNER'
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    attr = cube.data.attributes[NAME]
    assert attr.domain == 'CORNER'
    rgba = np.empty(len(cube.data.loops) * 4, np.float32)
    attr.data.foreach_get('color', rgba)
    corner = rgba.reshape(-1, 4)[:, 0]
    top_face = np.array([p.normal[2] > 0.5 for p in cube.data.polygons
                         for _ in p.loop_indices])
    assert np.allclose(corner[top_face], 1 / np.pi, rtol=1e-4) and np.allclose(corner[~top_face], 0)


def test_a_failure_while_writing_leaves_every_mesh_as_it_was(bpy, volume_gi, monkeypatch):
    floor, box = _box_on_floor(bpy)
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    extra = plane(bpy, 'Extra', size=0.5, location=(1.0, 1.0, 0.01))  # nothing baked on it yet

    def state(obj):
        mesh = obj.data
        attr = mesh.attributes.get(NAME)
        return (None if attr is None else (attr.domain, read_color(mesh, NAME).tobytes()),
                mesh.color_attributes.active_color_name, tuple(mesh.get('volume_gi_attributes', ())))
    before = [state(obj) for obj in (floor, box, extra)]
    # The second bake writes face corners: the first mesh written has its attribute replaced
    # (another domain) before the injected failure on the second.
    bpy.context.scene.volume_gi.domain = 'CORNER'
    writeback = sys.modules[volume_gi.__name__ + '.ops.writeback']
    real, written = writeback.write_colors, []

    def fail_on_second(mesh, *args, **kwargs):
        written.append(mesh.name)
        if len(written) == 2:
            raise RuntimeError("injected failure")
        return real(mesh, *args, **kwargs)
    monkeypatch.setattr(writeback, 'write_colors', fail_on_second)
    with pytest.raises(RuntimeError, match="injected failure"):
        bpy.ops.volume_gi.bake()
    assert len(written) == 2
    assert [state(obj) for obj in (floor, box, extra)] == before


class _Event:
    def __init__(self, type, value='NOTHING'):
        self.type, self.value = type, value


def _modal_bake(volume_gi, bpy, monkeypatch):
    """A bake as invoke() starts it from the UI, on a stand-in operator, its engine held at
    a gate until the test opens it. Returns (stand-in, the gate, the reports)."""
    module = _bake_module(volume_gi)
    engine = module.get_engine()
    gate, real = threading.Event(), engine.bake

    def held(*args):
        assert gate.wait(60)
        return real(*args)
    monkeypatch.setattr(engine, 'bake', held)
    reports = []
    job = module.Bake(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    job.start()
    stand_in = SimpleNamespace(_job=job, _timer=bpy.context.window_manager.event_timer_add(0.1),
                               report=lambda kinds, text: reports.append((kinds, text)))
    return stand_in, gate, reports


def _until_done(module, stand_in, bpy):
    for _ in range(600):
        state = module.VOLUME_GI_OT_bake.modal(stand_in, bpy.context, _Event('TIMER'))
        if state != {'RUNNING_MODAL'}:
            return state
        time.sleep(0.05)
    raise AssertionError("the bake never ended")


def test_a_bake_from_the_ui_runs_in_the_background_and_writes_when_done(bpy, volume_gi,
                                                                        monkeypatch):
    _, box = _box_on_floor(bpy)
    module = _bake_module(volume_gi)
    stand_in, gate, reports = _modal_bake(volume_gi, bpy, monkeypatch)
    assert module.running() and not bpy.ops.volume_gi.bake.poll()  # one bake at a time
    assert module.VOLUME_GI_OT_bake.modal(stand_in, bpy.context, _Event('TIMER')) == \
        {'RUNNING_MODAL'}
    assert NAME not in box.data.attributes  # nothing is written while it lights
    gate.set()
    assert _until_done(module, stand_in, bpy) == {'FINISHED'}
    assert not module.running() and bpy.ops.volume_gi.bake.poll()
    assert reports[-1][0] == {'INFO'} and 'total' in reports[-1][1]
    assert read_color(box.data, NAME)[:, 0].max() > 0.1


def test_esc_stops_a_bake_and_changes_nothing(bpy, volume_gi, monkeypatch):
    _, box = _box_on_floor(bpy)
    module = _bake_module(volume_gi)
    stand_in, gate, reports = _modal_bake(volume_gi, bpy, monkeypatch)
    assert module.VOLUME_GI_OT_bake.modal(stand_in, bpy.context, _Event('ESC', 'PRESS')) == \
        {'RUNNING_MODAL'}  # it stops at the engine's next stage
    gate.set()
    assert _until_done(module, stand_in, bpy) == {'CANCELLED'}
    assert reports == [({'INFO'}, "Volume GI: bake stopped; nothing was changed")]
    assert NAME not in box.data.attributes and not module.running()
    monkeypatch.undo()
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}  # the engine is not left half made
    assert read_color(box.data, NAME)[:, 0].max() > 0.1


def test_an_engine_error_in_the_background_is_reported(bpy, volume_gi, monkeypatch):
    _, box = _box_on_floor(bpy)
    bpy.context.scene.volume_gi.method = 'SLICES'  # and no area light
    module = _bake_module(volume_gi)
    stand_in, gate, reports = _modal_bake(volume_gi, bpy, monkeypatch)
    gate.set()
    assert _until_done(module, stand_in, bpy) == {'CANCELLED'}
    assert len(reports) == 1 and reports[0][0] == {'ERROR'} and 'area light' in reports[0][1]
    assert NAME not in box.data.attributes


def test_kernels_compile_in_the_background_and_a_bake_waits_for_them(bpy, volume_gi):
    module = _bake_module(volume_gi)
    assert bpy.app.background and module._warming is None  # a script bakes at once: no warm-up
    _, box = _box_on_floor(bpy)
    module.warm_up_in_background()
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}
    assert not module._warming.is_alive()
    assert read_color(box.data, NAME)[:, 0].max() > 0.1
