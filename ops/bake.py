"""The Bake operator: settings -> capture -> engine -> write back, all or nothing."""

import threading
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


_warming = None  # the thread compiling the kernels after the extension was enabled


def _the_engine():
    global _engine
    if _engine is None:
        _engine = Engine()
    return _engine


def get_engine():
    """The session's engine, once the kernels' warm-up (if one runs) is done with it."""
    if _warming is not None:
        _warming.join()
    return _the_engine()


def warm_up_in_background(device=''):
    """Compile the kernels on ``device`` in a worker thread, so that the first bake does not
    wait for the compiler (docs/design.md, Blender platform facts); a bake started meanwhile
    waits for it. Without OpenCL it does nothing: the first bake says what is missing."""
    global _warming

    def work():
        try:
            _the_engine().warm_up(device)
        except VolumeGIError:
            pass
    _warming = threading.Thread(target=work, name='Volume GI warm-up', daemon=True)
    _warming.start()


def release_engine():
    """Free every device buffer the session's engine keeps (the extension is disabled)."""
    global _engine
    if _warming is not None:
        _warming.join()
    if _engine is not None:
        _engine.release()
    _engine = None


class Cancelled(Exception):
    """Raised from the engine's progress callback when the user pressed Esc."""


class _Progress:
    """Engine progress callback of a bake in execute(): the window manager's progress cursor,
    or stdout when headless."""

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


def _reported(operator, context, captured, result, timings):
    """A finished bake's warnings and summary as ``operator``'s reports; {'FINISHED'}."""
    for warning in captured.warnings:
        operator.report({'WARNING'}, warning)
    if result.info.get('auto'):
        operator.report({'INFO'}, f"Volume GI Auto quality: {'; '.join(result.info['auto'])}")
    unit = last_bake(context.scene)['unit']
    operator.report({'INFO'}, f"Volume GI: baked {len(result.colors)} {unit} of "
                              f"{len(captured.receivers)} objects ({_format_timings(timings)})")
    return {'FINISHED'}


class VOLUME_GI_OT_bake(bpy.types.Operator):
    """Bake global illumination into a colour attribute or image textures of the visible (or
    selected) meshes. From the UI the bake runs in the background, with its progress in the
    status bar; Esc stops it and changes nothing"""

    bl_idname = "volume_gi.bake"
    bl_label = "Bake Volume GI"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.mode == 'EDIT_MESH':
            cls.poll_message_set("Leave Edit Mode to bake")
            return False
        if running():
            cls.poll_message_set("A bake is running: wait for it, or press Esc to stop it")
            return False
        return context.scene is not None

    def execute(self, context):
        try:
            with _Progress(context) as progress:
                job = Bake(context.scene, context.evaluated_depsgraph_get())
                job.light(progress)
                captured, result, timings = job.write()
        except VolumeGIError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        return _reported(self, context, captured, result, timings)

    def invoke(self, context, event):
        """From the UI: capture now, light in a worker thread (the engine needs no bpy), write
        when it is done, unless Esc was pressed."""
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._job = Bake(context.scene, context.evaluated_depsgraph_get())
        except VolumeGIError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self._job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            job.cancel()
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}  # the scene stays as captured until the bake is written
        fraction, text = job.status
        if job.running:
            context.window_manager.progress_update(int(round(fraction * 1000)))
            context.workspace.status_text_set(
                f"Volume GI: {'cancelling' if job.cancelled else text} ({fraction:.0%}) "
                "- Esc to stop")
            return {'RUNNING_MODAL'}
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        context.workspace.status_text_set(None)
        try:
            captured, result, timings = job.write()
        except Cancelled:
            self.report({'INFO'}, "Volume GI: bake stopped; nothing was changed")
            return {'CANCELLED'}
        except VolumeGIError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        return _reported(self, context, captured, result, timings)


_running = []  # the Bake whose lighting is under way in a worker thread, if any


def running():
    """True while a bake started from the UI is lighting in its worker thread (the engine is
    busy: the live preview and a second bake wait)."""
    return any(job.running for job in _running)


class Bake:
    """One bake of ``scene.volume_gi`` in three steps: the capture (here, bpy, main thread),
    ``light`` (the engine alone: may run in another thread) and ``write`` (bpy, all or
    nothing).

    ``camera`` (a ViewCamera) stands in for the scene camera, as the live preview does with
    the viewport's view; only a ``preview`` bake refreshes part of the slices, and reads the
    meshes through its ``cache`` (capture.MeshCache). Each step raises VolumeGIError before
    anything is written.
    """

    def __init__(self, scene, depsgraph, camera=None, preview=False, cache=None):
        self.scene, props = scene, scene.volume_gi
        settings = bake_settings(scene)
        self.settings = (settings.replace(trace_budget_ms=props.preview_budget_ms) if preview
                         else settings.replace(slice_refresh='ALL'))
        self.images = props.target == 'IMAGE_TEXTURES'
        self.engine = get_engine()
        start = time.perf_counter()
        self.captured = capture(depsgraph, props.only_selected, props.only_selected_lights,
                                surfaces=self.images, cache=cache,
                                read_world=settings.method == 'SKY')
        data = self.captured.scene if camera is None else replace(self.captured.scene,
                                                                  camera=camera)
        self.timings = {'capture': time.perf_counter() - start}
        if self.images:
            start = time.perf_counter()
            self.engine.use_device(self.settings.device)
            targets = textures.plan(self.captured, props, self.settings.method)
            points, normals, self.texelled = textures.receivers(self.engine, self.captured,
                                                                targets)
            data = replace(data, receiver_points=points, receiver_normals=normals)
            self.timings['texels'] = time.perf_counter() - start
        else:
            for receiver in self.captured.receivers:
                check_target(receiver.object.data, props.attribute_name,
                             props.overwrite_attribute)
        self.data = data
        self.result = self.error = None
        self.status = (0.0, 'Capturing')
        self._cancel = threading.Event()
        self._thread = None

    def light(self, progress=None):
        """Run the engine; ``progress(fraction, text)`` between its stages. On any failure
        (a cancel included) the engine forgets what this method keeps, which may be half
        made."""
        report = progress or (lambda fraction, text: None)

        def checked(fraction, text):
            if self._cancel.is_set():
                raise Cancelled()
            self.status = (fraction, text)
            report(fraction, text)
        try:
            self.result = self.engine.bake(self.data, self.settings, checked)
        except BaseException:
            self.engine.clear_cache(self.settings.method)
            raise

    def start(self):
        """Light in a worker thread; ``running`` until it is done."""
        def work():
            try:
                self.light()
            except BaseException as error:  # handed to write(), on the main thread
                self.error = error
        self._thread = threading.Thread(target=work, name='Volume GI bake', daemon=True)
        _running[:] = [self]
        self._thread.start()

    @property
    def running(self):
        return self._thread is not None and self._thread.is_alive()

    def cancel(self):
        """Stop at the engine's next stage; write() then raises Cancelled."""
        self._cancel.set()

    @property
    def cancelled(self):
        return self._cancel.is_set()

    def write(self):
        """Write the light into the colour attributes or images: all or nothing. Returns
        (capture, BakeResult, timings); raises Cancelled after cancel(), or what lighting
        raised."""
        if self._thread is not None:
            self._thread.join()
            _running[:] = []
        if self.cancelled:
            raise Cancelled()
        if self.error is not None:
            raise self.error
        props, result = self.scene.volume_gi, self.result
        colors = result.colors.reshape(-1, 3)
        if len(colors) != len(self.data.receiver_points):
            raise VolumeGIError(f"The engine returned {len(colors)} colours for "
                                f"{len(self.data.receiver_points)} receivers")
        start = time.perf_counter()
        captured = self.captured
        warnings = captured.warnings + list(result.warnings)
        if self.images:
            warnings += textures.write_images(self.engine, self.texelled, colors, props.margin,
                                              props.save_images, self.scene)
        else:
            write_all([(r.object.data, r.corners.to_domain(colors[r.start:r.start + r.count],
                                                           props.domain))
                       for r in captured.receivers],
                      props.attribute_name, props.domain, props.overwrite_attribute)
        timings = dict(self.timings, **result.timings, write=time.perf_counter() - start)
        _last[self.scene.session_uid] = dict(
            method=self.settings.method, receivers=len(colors),
            unit='texels' if self.images else 'receivers', objects=len(captured.receivers),
            timings=timings, info=dict(result.info), warnings=warnings)
        return captured._replace(warnings=warnings), result, timings


def bake_scene(scene, depsgraph, progress=None, camera=None, preview=False, cache=None):
    """Capture, bake with ``scene.volume_gi`` and write the light back into colour attributes
    or image textures (its ``target``), in this thread: all or nothing (Bake has the steps).
    Returns (capture, BakeResult, timings); raises VolumeGIError before anything is written,
    and on any failure while writing leaves every mesh and image as it was."""
    job = Bake(scene, depsgraph, camera, preview, cache)
    job.light(progress)
    return job.write()
