"""Cycles reference bakes: what Volume GI's results are measured against.

DIFFUSE bake, direct light only, colour pass off, adaptive sampling and denoising off, into a
FLOAT_COLOR point attribute of each object: the irradiance of docs/design.md, Units.
"""

import time

import numpy as np

REFERENCE_ATTRIBUTE = 'CyclesReference'


def _set_up(bpy, samples, seed, target, indirect=False):
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    bake = scene.render.bake
    bake.target = target
    bake.use_pass_direct, bake.use_pass_indirect, bake.use_pass_color = True, indirect, False
    return bake


def bake_diffuse_direct(bpy, objects, samples=256, attribute=REFERENCE_ATTRIBUTE, seed=0,
                        indirect=False):
    """Bake every mesh in ``objects``; return ({object name: (V, 3) float32}, seconds).
    ``indirect``: the light bounced off other surfaces too (Cycles' indirect pass)."""
    _set_up(bpy, samples, seed, 'VERTEX_COLORS', indirect)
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
    bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT', 'INDIRECT'} if indirect
                        else {'DIRECT'}, target='VERTEX_COLORS')
    seconds = time.perf_counter() - start
    out = {}
    for obj in objects:
        rgba = np.empty(len(obj.data.vertices) * 4, np.float32)
        obj.data.color_attributes[attribute].data.foreach_get('color', rgba)
        out[obj.name] = rgba.reshape(-1, 4)[:, :3].copy()
    return out, seconds


def bake_diffuse_direct_image(bpy, obj, samples=256, margin=0, seed=0):
    """Bake ``obj`` into the image of each of its materials' active Image Texture node, as a
    user's Cycles image bake does (its active render UV map); returns the seconds it took."""
    bake = _set_up(bpy, samples, seed, 'IMAGE_TEXTURES')
    bake.margin = margin
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    start = time.perf_counter()
    bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT'}, target='IMAGE_TEXTURES',
                        margin=margin)
    return time.perf_counter() - start
