"""Viewport overlay: the last bake's volumes drawn as lines over every 3D Viewport (a ``gpu``
draw handler), while the scene's Show Volumes is on: the sky's voxel grid, each area light's
slices (the talk's stack) or regions (traced), the view volume's slices. The engine outlines
them (volume_gi_addon/outline.py, a bake's ``info['outline']``). Background mode draws
nothing, so no handler is added there."""

import bpy

from .bake import last_bake

COLOR = (1.0, 0.55, 0.1, 0.6)
_handler = []  # the SpaceView3D draw handler while one is added
_batch = {}  # the outline's id -> its batch, so a redraw does not rebuild it


def segments(scene):
    """(M, 2, 3) world line segments the overlay draws for ``scene``, or None (Show Volumes
    off, no bake yet, or a bake that built no volume)."""
    last = last_bake(scene)
    if not scene.volume_gi.show_overlay or last is None:
        return None
    outline = last['info'].get('outline')
    return outline if outline is not None and len(outline) else None


def _draw():
    import gpu
    from gpu_extras.batch import batch_for_shader
    outline = segments(bpy.context.scene)
    if outline is None:
        return
    shader = gpu.shader.from_builtin('UNIFORM_COLOR')
    if id(outline) not in _batch:
        _batch.clear()
        _batch[id(outline)] = (outline, batch_for_shader(shader, 'LINES',
                                                         {'pos': outline.reshape(-1, 3)}))
    gpu.state.blend_set('ALPHA')
    shader.uniform_float('color', COLOR)
    _batch[id(outline)][1].draw(shader)
    gpu.state.blend_set('NONE')


def enable():
    """Add the draw handler (not in background mode, which draws nothing)."""
    if not bpy.app.background and not _handler:
        _handler.append(bpy.types.SpaceView3D.draw_handler_add(_draw, (), 'WINDOW',
                                                               'POST_VIEW'))


def disable():
    if _handler:
        bpy.types.SpaceView3D.draw_handler_remove(_handler.pop(), 'WINDOW')
    _batch.clear()
