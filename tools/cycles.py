"""Cycles reference bakes: what Volume GI's results are measured against.

DIFFUSE bake, direct light only, colour pass off, adaptive sampling and denoising off, into a
FLOAT_COLOR point attribute of each object: the irradiance of docs/design.md, Units.
"""

import time

import numpy as np

REFERENCE_ATTRIBUTE = 'CyclesReference'


def bake_diffuse_direct(bpy, objects, samples=256, attribute=REFERENCE_ATTRIBUTE, seed=0):
    """Bake every mesh in ``objects``; return ({object name: (V, 3) float32}, seconds)."""
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    bake = scene.render.bake
    bake.target = 'VERTEX_COLORS'
    bake.use_pass_direct, bake.use_pass_indirect, bake.use_pass_color = True, False, False
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for obj in objects:
        mesh = obj.data
        attr = mesh.color_attributes.get(attribute)
        if attr is None:
            attr = mesh.color_attributes.new(attribute, 'FLOAT_COLOR', 'POINT')
        mesh.color_attributes.active_color = attr
        obj.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    start = time.perf_counter()
    bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT'}, target='VERTEX_COLORS')
    seconds = time.perf_counter() - start
    out = {}
    for obj in objects:
        rgba = np.empty(len(obj.data.vertices) * 4, np.float32)
        obj.data.color_attributes[attribute].data.foreach_get('color', rgba)
        out[obj.name] = rgba.reshape(-1, 4)[:, :3].copy()
    return out, seconds
