"""The Bake operator: settings -> capture -> engine -> write back, all or nothing."""

import time
from dataclasses import replace

import bpy

from ..volume_gi_addon import Engine, VolumeGIError
from .capture import capture
from . import textures
from .prefs import bake_settings
from .writeback import check_target, write_all

# One engine for the session: it keeps the OpenCL context, compiled programs and the last
# volumes, so a second bake of an unchanged scene skips voxelisation. It follows the
# device setting of each bake itself.
_engine = None
# The last bake of each scene, for the sidebar's results box; this process only. Keyed by
# session_uid, which Blender never reuses in a session (a freed scene's pointer can be).
_last = {}


def last_bake(scene):
    """The last successful bake of ``scene`` in this Blender: a dict with 'method',
    'receivers' (how many), 'unit' (what they were: 'receivers' or 'texels'), 'objects',
    'timings' (stage -> seconds), 'info' and 'warnings', or None."""
    return _last.get(scene.session_uid)


def get_engine():
    global _engine
    if _engine is None:
        _engine = Engine()
    return _engine


def release_engine():
    """Free every device buffer the session's engine keeps (the extension is disabled)."""
    global _engine
    if _engine is not None:
        _engine.release()
    _engine = None


class _Progress:
    """Engine progress callback: the window manager's progress cursor, or stdout when headless."""

    def __init__(self, context):
        self.wm = context.window_manager if context.window is not None else None

    def __enter__(self):
        if self.wm is not None:
            self.wm.progress_begin(0, 1000)
        return self

    def __call__(self, fraction, text):
        if self.wm is not None:
            self.wm.progress_update(int(round(fraction * 1000)))
        else:
            print(f"Volume GI: {fraction:4.0%} {text}", flush=True)

    def __exit__(self, *exc):
        if self.wm is not None:
            self.wm.progress_end()


def _format_timings(timings):
    return ", ".join(f"{stage} {seconds:.2f} s" for stage, seconds in timings.items())


class VOLUME_GI_OT_bake(bpy.types.Operator):
    """Bake global illumination into a colour attribute of the visible (or selected) meshes"""

    bl_idname = "volume_gi.bake"
    bl_label = "Bake Volume GI"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.mode == 'EDIT_MESH':
            cls.poll_message_set("Leave Edit Mode to bake")
            return False
        return context.scene is not None

    def execute(self, context):
        try:
            with _Progress(context) as progress:
                captured, result, timings = bake_scene(context.scene,
                                                       context.evaluated_depsgraph_get(), progress)
        except VolumeGIError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        for warning in captured.warnings:
            self.report({'WARNING'}, warning)
        unit = last_bake(context.scene)['unit']
        self.report({'INFO'}, f"Volume GI: baked {len(result.colors)} {unit} of "
                              f"{len(captured.receivers)} objects ({_format_timings(timings)})")
        return {'FINISHED'}


def bake_scene(scene, depsgraph, progress=None, camera=None, preview=False):
    """Capture, bake with ``scene.volume_gi`` and write the light back into colour attributes
    or image textures (its ``target``): all or nothing.

    ``camera`` (a ViewCamera) stands in for the scene camera, as the live preview does with
    the viewport's view; only a ``preview`` bake refreshes part of the slices. Returns
    (capture, BakeResult, timings); raises VolumeGIError before anything is written, and on
    any failure while writing leaves every mesh and image as it was.
    """
    props = scene.volume_gi
    settings = bake_settings(scene)
    if not preview:
        settings = settings.replace(slice_refresh='ALL')
    images = props.target == 'IMAGE_TEXTURES'
    engine = get_engine()
    start = time.perf_counter()
    captured = capture(depsgraph, props.only_selected, props.only_selected_lights,
                       surfaces=images)
    data = captured.scene if camera is None else replace(captured.scene, camera=camera)
    timings = {'capture': time.perf_counter() - start}
    if images:
        start = time.perf_counter()
        engine.use_device(settings.device)
        targets = textures.plan(captured, props, settings.method)
        points, normals, texelled = textures.receivers(engine, captured, targets)
        data = replace(data, receiver_points=points, receiver_normals=normals)
        timings['texels'] = time.perf_counter() - start
    else:
        for receiver in captured.receivers:
            check_target(receiver.object.data, props.attribute_name, props.overwrite_attribute)
    result = engine.bake(data, settings, progress)
    colors = result.colors.reshape(-1, 3)
    if len(colors) != len(data.receiver_points):
        raise VolumeGIError(f"The engine returned {len(colors)} colours for "
                            f"{len(data.receiver_points)} receivers")
    start = time.perf_counter()
    warnings = captured.warnings + list(result.warnings)
    if images:
        warnings += textures.write_images(engine, texelled, colors, props.margin,
                                          props.save_images, scene)
    else:
        write_all([(r.object.data, r.corners.to_domain(colors[r.start:r.start + r.count],
                                                       props.domain))
                   for r in captured.receivers],
                  props.attribute_name, props.domain, props.overwrite_attribute)
    timings.update(result.timings, write=time.perf_counter() - start)
    _last[scene.session_uid] = dict(method=settings.method, receivers=len(colors),
                                     unit='texels' if images else 'receivers',
                                     objects=len(captured.receivers), timings=timings,
                                     info=dict(result.info), warnings=warnings)
    return captured._replace(warnings=warnings), result, timings
