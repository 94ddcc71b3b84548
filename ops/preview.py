"""Live preview: re-bake whenever what the method sees changes (a light, the camera, the
world or an object's transform), so an artist sees the lighting follow while dragging
things in the viewport.

A thin UI layer over ``bake_scene`` (docs/design.md, Blender platform facts: background mode
has no timers, but does run depsgraph handlers). A timer polls what the depsgraph does not
report: the lights' Use toggles, and with the View Volume method the 3D Viewport's view,
which the volume follows instead of the scene camera. Whether the preview runs is state of this Blender process, never saved in
a .blend: loading a file stops it.
"""

import math

import bpy
import numpy as np

from ..volume_gi_addon import ViewCamera, VolumeGIError
from .bake import bake_scene, running

POLL_SECONDS = 0.25
_state = {'scene': None, 'busy': False, 'error': '', 'view': None}  # scene: session_uid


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
    try:
        bake_scene(scene, depsgraph, camera=camera, preview=True)
        _state['error'] = ''
    except VolumeGIError as error:
        _state['error'] = str(error)
    finally:
        _state['busy'] = False


def _lighting_changed(depsgraph, method):
    """Whether an update changes what ``method`` bakes. The sky light sees the world, the
    objects and sun lights, never other lights or the camera; the slices see lights and
    objects; the view volume lights, objects and the camera it follows. Mesh edits (and our
    own attribute writes) come as geometry updates and change nothing here."""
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
    if (is_running(scene) and not _state['busy']
            and _lighting_changed(depsgraph, scene.volume_gi.method)):
        rebake(scene, depsgraph, _state['view'])


def _light_uses(scene):
    """Which lights are switched on for Volume GI: a Python property changes no Blender data,
    so toggling it sends the depsgraph handler nothing; the timer compares this instead."""
    return tuple(sorted((obj.name, obj.volume_gi.use) for obj in scene.objects
                        if obj.type == 'LIGHT'))


def poll():
    """Timer: re-bake when a light's Use changed, and follow the viewport's view with the
    View Volume method."""
    scene = bpy.context.scene
    if scene is None or not is_running(scene):
        return None  # unregisters the timer
    uses = _light_uses(scene)
    changed = uses != _state.get('uses') or _state.get('pending', False)
    _state['uses'] = uses
    region = _viewport_region()
    if region is not None and scene.volume_gi.method == 'VIEW_VOLUME':
        key = tuple(map(tuple, region.view_matrix)) + (region.is_perspective,)
        if key != _state.get('view_key'):
            _state['view_key'], _state['view'] = key, viewport_camera(region)
            changed = True
    if changed:
        rebake(scene, bpy.context.evaluated_depsgraph_get(), _state['view'])
    return POLL_SECONDS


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


def start(scene, depsgraph):
    _state['scene'] = scene.session_uid
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)
    if not bpy.app.timers.is_registered(poll):
        bpy.app.timers.register(poll, first_interval=POLL_SECONDS)
    _state['uses'] = _light_uses(scene)
    rebake(scene, depsgraph)


def stop():
    _state['scene'] = None
    if on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(on_depsgraph_update)
    if bpy.app.timers.is_registered(poll):
        bpy.app.timers.unregister(poll)
    _state.update(view=None, view_key=None, uses=None, error='', pending=False)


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
