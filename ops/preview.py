"""Live preview: re-bake whenever what the method sees changes (a light, the camera, the
world or an object's transform), so an artist sees the lighting follow while dragging
things in the viewport.

A thin UI layer over ``bake_scene`` (docs/design.md, Blender platform facts: background mode
has no timers, but does run depsgraph handlers; Live preview). The depsgraph handler sees
what changed; in background mode it bakes at once, in the UI a timer bakes what waits, so
that a drag's burst of updates bakes once, and keeps baking while the last bake's trace
budget left receivers to catch up on. The timer also compares the settings and the
lights' Use toggles, which the depsgraph does not report (a script calls ``poll()``), and
with the View Volume method follows the 3D Viewport's view, which the volume then uses
instead of the scene camera. Captures go
through a MeshCache, so that only edited meshes are read again. Whether the preview runs is
state of this Blender process, never saved in a .blend: loading a file stops it.
"""

import math

import bpy
import numpy as np

from ..volume_gi_addon import ViewCamera, VolumeGIError
from .bake import bake_scene, last_bake, running
from .capture import MeshCache

POLL_SECONDS = 0.25  # how often the timer looks for what the depsgraph does not report
BUSY_SECONDS = 0.01  # how soon it bakes again while changes wait or traces catch up
# scene: session_uid; cache: what the preview's captures read from the meshes
_state = {'scene': None, 'busy': False, 'error': '', 'view': None, 'cache': MeshCache()}


def viewport_camera(region_3d, aspect=None):
    """The ViewCamera of a 3D Viewport's perspective view, from its view and projection
    matrices (window_matrix[0][0] = 1 / tan(fov_x / 2)); None for an orthographic view."""
    if not region_3d.is_perspective:
        return None
    proj = np.array(region_3d.window_matrix, np.float64)
    matrix = np.linalg.inv(np.array(region_3d.view_matrix, np.float64))
    fov = 2 * math.atan(1.0 / proj[0, 0])
    return ViewCamera(matrix, fov, aspect or proj[1, 1] / proj[0, 0])


def _viewport_region():
    for window in getattr(bpy.context.window_manager, 'windows', ()):
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                return area.spaces.active.region_3d
    return None


def rebake(scene, depsgraph, camera=None):
    """One preview bake; a failure is kept for the panel instead of raised. While a bake from
    the Bake button lights the scene the engine is busy: the timer re-bakes after it."""
    if running():
        _state['pending'] = True
        return
    _state['busy'], _state['pending'] = True, False
    _state['settings'] = _settings(scene)
    try:
        bake_scene(scene, depsgraph, camera=camera, preview=True, cache=_state['cache'])
        _state['error'] = ''
    except VolumeGIError as error:
        _state['error'] = str(error)
    finally:
        _state['busy'] = False


def catching_up(scene):
    """Whether the last preview bake left receivers to trace again (its trace budget ran
    out): the timer bakes again until none are left."""
    last = last_bake(scene)
    return bool(last and last['info'].get('pending')) and not _state['error']


def _settings(scene):
    """What the preview's bakes read that the depsgraph does not report (a Python property
    changes no Blender data): every Volume GI setting of ``scene`` and which lights are on
    for it, to compare with those of the last bake. No property has an update callback to
    tag its scene instead: with one, the bpy 4.2 module crashes as Python exits (checked with
    4.2.23, a one-property script; 5.0 does not)."""
    props = scene.volume_gi
    values = tuple(getattr(props, name) for name in props.bl_rna.properties.keys()
                   if name not in ('rna_type', 'show_overlay'))  # the overlay bakes nothing
    return values + tuple(sorted((obj.name, obj.volume_gi.use) for obj in scene.objects
                                 if obj.type == 'LIGHT'))


def _edited(depsgraph):
    """Whether an object's geometry changed (an edit, a modifier, a deformation): the mesh
    cache compares each object with a geometry update, which our own colour writes send
    too, with what it last read, and forgets the changed ones."""
    return _state['cache'].edited([update.id for update in depsgraph.updates
                                   if isinstance(update.id, bpy.types.Object)
                                   and update.is_updated_geometry])


def _lighting_changed(depsgraph, method):
    """Whether an update changes what ``method`` bakes. The sky light sees the world, the
    objects and sun lights, never other lights or the camera; the slices see lights and
    objects; the view volume lights, objects and the camera it follows. Mesh edits come as
    geometry updates (_edited)."""
    for update in depsgraph.updates:
        data = update.id
        if isinstance(data, bpy.types.World):
            if method == 'SKY':
                return True
        elif isinstance(data, bpy.types.Light):
            if method != 'SKY' or data.type == 'SUN':
                return True
        elif isinstance(data, bpy.types.Camera):
            if method == 'VIEW_VOLUME':
                return True
        elif isinstance(data, bpy.types.Object):
            if data.type == 'LIGHT':  # moved, or its own settings (render visibility)
                if method != 'SKY' or data.data.type == 'SUN':
                    return True
            elif data.type == 'CAMERA':
                if method == 'VIEW_VOLUME' and update.is_updated_transform:
                    return True
            elif update.is_updated_transform:
                return True
    return False


@bpy.app.handlers.persistent
def on_depsgraph_update(scene, depsgraph):
    """A change the preview's method sees, or a new setting, re-bakes: at once in background
    mode (there are no timers), else on the timer's next tick, so that a burst of updates
    while dragging bakes once."""
    if not is_running(scene) or _state['busy']:
        return
    if (_edited(depsgraph) or _lighting_changed(depsgraph, scene.volume_gi.method)
            or _settings(scene) != _state.get('settings')):
        _changed(scene, depsgraph)


def _changed(scene, depsgraph):
    """Bake now in background mode; in the UI wake the timer to bake on its next tick."""
    if bpy.app.background:
        rebake(scene, depsgraph, _state['view'])
        return
    if not _state.get('pending'):
        _state['pending'] = True
        if bpy.app.timers.is_registered(poll):  # it may sleep for POLL_SECONDS
            bpy.app.timers.unregister(poll)
            bpy.app.timers.register(poll, first_interval=BUSY_SECONDS)


@bpy.app.handlers.persistent
def on_frame_change(scene, depsgraph):
    """A new frame may have moved, deformed or animated anything, and sends no depsgraph
    update: every mesh read is compared again (animated modifiers, shape keys, armatures),
    then the preview bakes."""
    if not is_running(scene) or _state['busy']:
        return
    _state['cache'].edited([obj.evaluated_get(depsgraph) for obj in scene.objects])
    _changed(scene, depsgraph)


@bpy.app.handlers.persistent
def on_undo(*args):
    """Undo and redo swap data-blocks: what was read from the meshes may be gone."""
    _state['cache'].clear()
    scene = bpy.context.scene
    if scene is not None and is_running(scene) and not _state['busy']:
        _changed(scene, bpy.context.evaluated_depsgraph_get())


def poll():
    """Timer: re-bake when a change waits (from the depsgraph handler), a setting or a
    light's Use changed, or the last bake left receivers to catch up on; follow the
    viewport's view with the View Volume method."""
    scene = bpy.context.scene
    if scene is None or not is_running(scene):
        return None  # unregisters the timer
    changed = (_state.get('pending', False) or _settings(scene) != _state.get('settings')
               or catching_up(scene))
    region = _viewport_region()
    if region is not None and scene.volume_gi.method == 'VIEW_VOLUME':
        key = tuple(map(tuple, region.view_matrix)) + (region.is_perspective,)
        if key != _state.get('view_key'):
            _state['view_key'], _state['view'] = key, viewport_camera(region)
            changed = True
    if changed:
        rebake(scene, bpy.context.evaluated_depsgraph_get(), _state['view'])
    return BUSY_SECONDS if _state.get('pending') or catching_up(scene) else POLL_SECONDS


@bpy.app.handlers.persistent
def on_load_post(*args):
    """A file was loaded: its scenes are not the one the preview followed. Registered for as
    long as the extension is (it must not remove itself while Blender runs the handlers)."""
    stop()


def is_running(scene=None):
    """Whether the preview runs (for ``scene``, when given)."""
    if scene is None:
        return _state['scene'] is not None
    return _state['scene'] == scene.session_uid


HANDLERS = (('depsgraph_update_post', on_depsgraph_update),
            ('frame_change_post', on_frame_change), ('undo_post', on_undo),
            ('redo_post', on_undo))  # Blender's handler lists the preview adds itself to


def start(scene, depsgraph):
    _state['scene'] = scene.session_uid
    for kind, handler in HANDLERS:
        if handler not in getattr(bpy.app.handlers, kind):
            getattr(bpy.app.handlers, kind).append(handler)
    if not bpy.app.timers.is_registered(poll):
        bpy.app.timers.register(poll, first_interval=POLL_SECONDS)
    rebake(scene, depsgraph)


def stop():
    _state['scene'] = None
    _state['cache'].clear()
    for kind, handler in HANDLERS:
        if handler in getattr(bpy.app.handlers, kind):
            getattr(bpy.app.handlers, kind).remove(handler)
    if bpy.app.timers.is_registered(poll):
        bpy.app.timers.unregister(poll)
    _state.update(view=None, view_key=None, error='', pending=False, settings=None)


def last_error():
    return _state['error']


class VOLUME_GI_OT_preview(bpy.types.Operator):
    """Start or stop the live preview: re-bake as lights, camera, world or objects move"""

    bl_idname = "volume_gi.preview"
    bl_label = "Live Preview"

    def execute(self, context):
        was_here = is_running(context.scene)
        stop()  # the preview follows one scene: pressed in another, it moves there
        if not was_here:
            start(context.scene, context.evaluated_depsgraph_get())
            if last_error():
                self.report({'WARNING'}, last_error())
        return {'FINISHED'}
