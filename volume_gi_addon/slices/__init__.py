"""Irradiance slices: direct light of planar area lights with soft shadows (technique 1 of
the talk, "repeated zoom and blur"; docs/design.md, Irradiance slices).

Per area light: its frame and exact unoccluded irradiance (area_light), a stack of slices
parallel to it with the occluders' depth intervals per slab (stack, raster), visibility
carried slice by slice from the light outward (sampling, propagate), and each receiver's
visibility read back from the stack (lookup). The entry point is ``bake``.
"""

import functools
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .. import bvh, outline, reach
from ..grid import bounds
from ..clctx import LOCAL_SIZE, float4, padded, per_receiver, upload, xyz0
from ..errors import VolumeGIError
from ..refresh import Refresh
from ..result import BakeResult, silent
from ..settings import SLICE_REFRESH
from .area_light import LightFrame, light_frame, polygon_form_factor, rect_irradiance
from .lookup import lookup_points, stack_visibility, traced_visibility
from .propagate import propagate
from .raster import build_stack, rasterise_slabs
from .sampling import cell_points, light_samples, mirrored, region_corners, region_polygons
from .stack import BAND, DEFINES, EMPTY, MAX_CROSSINGS, SliceStack, fit_stack, slab_array, \
    stack_array

__all__ = ['BAND', 'DEFINES', 'EMPTY', 'LightFrame', 'SliceStack', 'Tuning', 'bake',
           'build_stack', 'cell_points', 'estimate_bytes', 'fit_stack', 'light_frame',
           'light_irradiance', 'light_samples',
           'lookup_points', 'polygon_form_factor', 'propagate', 'rasterise_slabs',
           'rect_irradiance', 'region_polygons', 'region_shares', 'slab_array',
           'stack_array', 'stack_visibility', 'traced_visibility']

SIZE_SETTING, SIZE_LABEL = 'slice_resolution', 'Slice Resolution'


@dataclass(frozen=True)
class Tuning:
    """Internal knobs, not user settings. normal_bias (texels): how far out along its normal
    a receiver reads the stack from, clear of its own surface's texels; depth_bias (slices):
    how far toward the light its ways to the light's points are traced exactly before they
    read the stack (lookup.stack_visibility); touch (of the scene's diagonal): hits this near
    a receiver are its own surface; side_into (of the scene's diagonal): how far into one of
    its own faces each of a receiver's rays starts (its sides, cl/bvh.h). reach_voxels: the
    voxel budget of the free-space grid that darkens receivers no light reaches (reach.py;
    0: none). All chosen on the suite (docs/design.md, Irradiance slices, and Reach)."""

    normal_bias: float = 2.0
    depth_bias: float = 1.0
    touch: float = 1e-6
    side_into: float = 1e-5
    reach_voxels: int = 2_000_000


TUNING = Tuning()


def estimate_bytes(scene, settings, tuning=TUNING):
    """Device bytes at most: the BVH and the receivers' buffers; with the talk's stack also a
    stack of square slices (a visibility bit per texel and light point; slab intervals;
    occupancy bits) per area light when a partial refresh keeps them between bakes, else one
    that the lights take in turn, plus the rasteriser's per-texel scratch and its
    per-triangle records, or the free-space grid's while it is labelled, whichever is more."""
    areas = sum(light.kind == 'AREA' for light in scene.lights)
    if not areas:
        return 0  # bake refuses the scene, and says why
    # the lookup's points, normals, irradiance and output, and each one's region shares
    receivers = (48 + 4 * settings.light_regions ** 2) * len(scene.receiver_points)
    traced = receivers + bvh.BYTES_PER_TRIANGLE * len(scene.triangles)
    if settings.slices_model == 'TRACED':
        return traced
    if SLICE_REFRESH[settings.slice_refresh] == 1:
        areas = 1
    res, count = settings.slice_resolution, settings.slice_count
    plane, words = res * res, -(-res // 32)
    points = max(settings.rays, settings.light_regions ** 2)  # GRID: a point a region at least
    # occupancy: texel bits, band bits, column and row bits
    occupancy = 4 * (res + -(-res // BAND) + 2) * words
    stack = count * (4 * points * res * words + 8 * plane + occupancy)
    scratch = max(4 * plane * (1 + MAX_CROSSINGS) + 64 * len(scene.triangles),
                  reach.estimate_bytes(tuning.reach_voxels) + 36 * len(scene.triangles))
    return areas * stack + scratch + traced


def _light_name(light, index):
    return f"'{light.name}'" if light.name else f"#{index + 1}"


def bake(scene, settings, engine, progress=silent, tuning=TUNING):
    """Direct light of every area light in ``scene.lights`` with soft shadows.

    Each light's ``rays`` points (placed by ``ray_pattern``, sorted into ``light_regions``
    squared parts that each receiver weighs by the light they give it) are seen or not from
    each receiver. ``slices_model`` 'TRACED': the way to each point is traced against the
    triangles (the scene's BVH, kept in ``engine.memory.kept('SLICES')`` while the triangles
    stay the same). 'SLICES', the talk's: each light gets ``slice_count`` slices of at most
    ``slice_resolution`` squared texels carrying a visibility bit per texel and point from
    the light outward, read by each receiver past an exact near field (the lookup,
    box-filtered over ``shadow_filter`` texels). The stacks are kept too: with
    ``slice_refresh`` HALF or QUARTER a bake redoes only that share of each stack's slices
    (the next share next time), while the stack settings and the lights' kinds stay the
    same; anything else is a full update, after which each light's stack goes back to the
    pool for the next (device memory for one stack, not one per light). Receivers no light
    can reach through free space are dark (reach.py; the traced model's rays see that
    themselves); its grid is kept while the triangles stay the same.

    Colours are the sum over lights of visibility x rect_irradiance x colour (x reach), in
    docs/design.md units (Units). Timings: 'slices_reach' (free space, when not kept),
    'slices_bvh' (when not kept), 'slices_geometry' (fit and rasterise), 'slices_propagate',
    'slices_shade' (unoccluded irradiance, reach and lookup). Cost is linear in the number
    of area lights.
    """
    lights = scene.lights
    areas = sum(light.kind == 'AREA' for light in lights)
    if not areas:
        raise VolumeGIError("Irradiance slices light a scene with area lights, and none "
                            "is chosen; add one, or switch it on under Lights")
    traced = settings.slices_model == 'TRACED'
    progress(0.1, f"{'Tracing' if traced else 'Slicing'} {len(scene.triangles)} triangles for "
                  f"{areas} area light(s)")
    kept = engine.memory.kept('SLICES')
    stride = 1 if traced else SLICE_REFRESH[settings.slice_refresh]
    # The stacks' shape; the traced model keys each light's visibilities itself.
    key = ('TRACED',) if traced else (
        settings.slices_model, settings.slice_count, settings.slice_resolution, settings.rays,
        settings.light_regions, settings.ray_pattern, tuple(light.kind for light in lights))
    if (stride == 1 and not traced) or key != kept.key:
        scene_wide = {name: kept.items.pop(name) for name in ('reach', 'bvh')
                      if name in kept.items}  # the stacks go; what the triangles make may stay
        kept.release()
        kept.items.update(scene_wide)
        stride, kept.key = 1, key
    phase = kept.state.get('phase', 0) % stride
    result = BakeResult(None, {stage: 0.0 for stage in ('slices_reach', 'slices_geometry',
                                                        'slices_propagate', 'slices_shade')})
    result.info.update(outline=np.zeros((0, 2, 3), np.float32), traced_lights=[])
    points = np.asarray(scene.receiver_points, np.float64).reshape(-1, 3)
    normals = np.asarray(scene.receiver_normals, np.float64).reshape(-1, 3)
    t0 = time.perf_counter()
    # What the triangles make is kept while they stay the same: one digest keys it all.
    digest = engine.digest(scene.triangles)
    seen_from = (digest, engine.digest(scene.receiver_points, scene.receiver_normals))
    if traced and 'reach' in kept.items:  # the stack's free space: rays need none
        kept.items.pop('reach').release()
    space = None if traced else _free_space(engine, kept, scene, tuning.reach_voxels, digest)
    result.timings['slices_reach'] = time.perf_counter() - t0
    hierarchy = _hierarchy(engine, kept, scene, digest, settings.trace_budget_ms > 0)
    if kept.state.get('diagonal', (None,))[0] != digest:
        kept.state['diagonal'] = digest, _diagonal(scene.triangles)
    touch = tuning.touch * kept.state['diagonal'][1]
    program = engine.program('slices', DEFINES)
    sides = None if hierarchy is None else (
        _sides(engine.queue, program, kept, hierarchy, points, normals, touch, seen_from),
        tuning.side_into * kept.state['diagonal'][1])
    result.timings['slices_bvh'] = time.perf_counter() - t0 - result.timings['slices_reach']
    result.colors = np.zeros((len(points), 3), np.float32)
    others = [light for light in lights if light.kind != 'AREA']
    if others:
        kinds = sorted({light.kind.lower() for light in others})
        result.warnings.append(f"{len(others)} {'/'.join(kinds)} light(s) ignored: irradiance "
                               "slices only handle area lights")
    each = settings.replace(trace_budget_ms=settings.trace_budget_ms / areas)  # shared
    reached = functools.partial(_reach, engine.queue, engine.program('sdf'), space)
    done = 0
    for index, light in enumerate(lights):
        if light.kind == 'AREA':
            progress(0.15 + 0.8 * done / areas,
                     f"Light {done + 1} of {areas}: {_light_name(light, index)}")
            done += 1
            _bake_light(engine.queue, program, engine.memory.pool, kept, index, light,
                        scene.triangles, points, normals, sides, reached, hierarchy, touch,
                        each, phase, stride, tuning, seen_from, result)
    kept.state['phase'] = phase + 1
    traces = kept.state.get('traced', {})
    for name in set(traces) - set(result.info.pop('traced_lights')):
        del traces[name]  # a light gone, or one that traced nothing this time
    result.info.update(slice_phase=phase, slice_stride=stride,
                       pending=sum(trace.pending for trace in traces.values()))
    return result


def _kept(kept, name, key, make):
    """``kept.items[name]`` while its key is ``key``; else the old one released and
    ``make()``'s in its place, keyed ``key``."""
    old = kept.items.pop(name, None)
    if old is not None and old.key == key:
        kept.items[name] = old
        return old
    if old is not None:
        old.release()
    kept.items[name] = item = make()
    item.key = key
    return item


def _free_space(engine, kept, scene, voxels, digest):
    """The scene's reach.FreeSpace (None with no budget or nothing to enclose anything),
    ``kept.items['reach']`` while the triangles (their ``digest``), the receivers' bounds and
    the budget stay the same."""
    if not voxels or not len(scene.triangles):
        return None
    key = (digest, reach.fit(scene.triangles, scene.receiver_points, voxels))
    return _kept(kept, 'reach', key, lambda: reach.free_space(
        engine.queue, engine.program('sdf'), scene.triangles, scene.receiver_points, voxels,
        key))


def _hierarchy(engine, kept, scene, digest, refit):
    """The scene's bvh.Hierarchy (the receivers' rays), ``kept.items['bvh']`` while the
    triangles (their ``digest``) stay the same (None without triangles); with ``refit`` (the
    live preview) new triangles as many as before refit the kept one (bvh.remade)."""
    if not len(scene.triangles):
        return None
    old = kept.items.get('bvh')
    if refit and old is not None and old.key != digest:
        kept.items.pop('bvh')
        kept.items['bvh'] = item = bvh.remade(engine.queue, engine.program('bvh'), old,
                                               scene.triangles)
        item.key = digest
        return item
    return _kept(kept, 'bvh', digest,
                 lambda: bvh.build(engine.queue, engine.program('bvh'), scene.triangles))


def _sides(queue, program, kept, hierarchy, points, normals, touch, seen_from):
    """(N, bvh.FACES) float32: each receiver's record of its sides (kernel
    'receiver_sides'), kept in ``kept.state['sides']`` while the triangles and receivers
    (their digests ``seen_from``) stay the same."""
    if kept.state.get('sides', (None,))[0] != seen_from:
        kept.state['sides'] = seen_from, per_receiver(
            queue, program.receiver_sides, points, normals, hierarchy.nodes, hierarchy.frames,
            np.float32(touch), channels=bvh.FACES)
    return kept.state['sides'][1]


def _diagonal(triangles):
    """The length of the triangles' bounding box's diagonal (1 without triangles)."""
    if not len(triangles):
        return 1.0
    lo, hi = bounds(triangles)
    return float(np.linalg.norm(hi - lo)) or 1.0


def _reach(queue, program, space, frame, points, normals):
    """(N,) share of each receiver the light of ``frame`` reaches through free space: the
    components of the free voxels just in front of its surface."""
    if space is None:
        return 1.0
    h = space.grid.h
    seeds = space.components(frame.surface_points(h / 2) + h * frame.n)
    return space.reached(queue, program, points, normals, seeds)


def light_irradiance(queue, program, frame, points, normals):
    """(N,) float32 unoccluded irradiance of the light of ``frame`` at the receivers (kernel
    'light_irradiance'; area_light.rect_irradiance, its reference, in numpy)."""
    polygon = upload(queue.context, xyz0(frame.polygon))
    try:
        return per_receiver(queue, program.light_irradiance, points, normals, polygon,
                            np.int32(len(frame.polygon)), float4(*frame.centre),
                            float4(*frame.n), np.float32(frame.radiance), channels=1)[:, 0]
    finally:
        polygon.release()


def region_shares(queue, program, frame, points, normals, regions):
    """(N, regions^2) float32: each receiver's share of the light's irradiance that comes from
    each region (Lambert's formula per region polygon, kernel region_shares), the weights its
    regions' visibilities are summed with; None for one region. A receiver under one half of
    a light gets most of its light from that half: equal weights under-read it wherever a
    shadow edge runs between regions (a wall through the light, an occluder's edge), by a
    half at worst."""
    if regions <= 1:
        return None
    polys = region_polygons(frame, regions)
    n, count = len(points), regions * regions
    side = regions if not frame.disk and regions <= 4 else 0  # the kernel's shared-edge path
    orientation = -1.0 if mirrored(frame) else 1.0
    ctx = queue.context
    bufs = [upload(ctx, xyz0(a)) for a in (points, normals, polys.reshape(-1, 3),
                                          region_corners(frame, regions))]
    out = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * max(n * count, 1))
    program.region_shares(queue, padded(n), (LOCAL_SIZE,), bufs[0], bufs[1], np.int32(n),
                          bufs[2], np.int32(count), np.int32(polys.shape[1]), bufs[3],
                          np.int32(side), np.float32(orientation), out)
    shares = np.empty((n, count), np.float32)
    cl.enqueue_copy(queue, shares, out)
    for buf in bufs + [out]:
        buf.release()
    return shares


def _traced_visibility(queue, program, kept, index, light, frame, points, normals, sides, lit,
                       hierarchy, touch, settings, seen_from, traced_lights):
    """(N,) float32 visibility of area light ``index`` at the receivers, the traced model's:
    kept in ``kept.state['traced']`` under the light's name (its place in the list without
    one) for its place and shape and the scene it was traced in (``seen_from``: the
    triangles' and the receivers' digests) with the light points' settings, and with a trace
    budget only a share of the stale receivers traced again (refresh.Refresh), the others
    keeping theirs. Receivers not ``lit`` get 0; the name goes to ``traced_lights``.
    ``sides``: (the receivers' records of their sides, how far into them rays start)."""
    traces = kept.state.setdefault('traced', {})
    name = light.name or index
    trace = traces.get(name)
    if trace is None or not trace.matches(len(points), 1):
        trace = traces[name] = Refresh(len(points))
    t0 = time.perf_counter()
    due = trace.due((seen_from, np.asarray(light.matrix, np.float64).tobytes(),
                     tuple(light.size), light.shape, settings.rays, settings.light_regions,
                     settings.ray_pattern), settings.trace_budget_ms / 1e3)
    values = np.zeros(len(due), np.float32)
    traced = due[lit[due]]
    if len(traced):
        shares = region_shares(queue, program, frame, points[traced], normals[traced],
                               settings.light_regions)
        cells_uv, starts = cell_points(settings.rays, settings.light_regions,
                                       settings.ray_pattern)
        values[lit[due]] = traced_visibility(
            queue, program, frame, (cells_uv, settings.light_regions, starts),
            (points[traced], normals[traced]), traced, hierarchy, touch, None, shares,
            (sides[0][traced], sides[1]))
    trace.store(due, values, time.perf_counter() - t0)
    traced_lights.append(name)
    return trace.values[:, 0]


def _bake_light(queue, program, pool, kept, index, light, triangles, points, normals, sides,
                reached, hierarchy, touch, settings, phase, stride, tuning, seen_from, result):
    """Add one area light's shadowed light to ``result.colors``; its stack goes to ``kept``.
    reached(frame, points, normals): the share of each receiver the light reaches (_reach);
    hierarchy: the scene's bvh.Hierarchy (the receivers' rays), hits within ``touch`` metres
    of a receiver its own surface, the rays started into its ``sides`` (records, metres);
    ``seen_from``: the digests of the scene's triangles and
    receivers (what the traced model's kept visibilities were traced in)."""
    timings, warnings = result.timings, result.warnings
    name = _light_name(light, index)
    t0 = time.perf_counter()
    frame = light_frame(light)
    if frame is None:
        warnings.append(f"Area light {name} has no area or no power; it adds no light")
        return
    irradiance = (light_irradiance(queue, program, frame, points, normals) *
                  reached(frame, points, normals))
    lit = irradiance > 0
    if settings.slices_model == 'TRACED':
        result.info['outline'] = np.concatenate([result.info['outline'], outline.loops(
            region_polygons(frame, settings.light_regions))])
    t1 = time.perf_counter()
    timings['slices_shade'] += t1 - t0
    if not lit.any():
        warnings.append(f"Area light {name} faces away from every receiver; it adds no light")
        return
    if hierarchy is None:  # nothing in the way: the exact irradiance
        result.colors[lit] += irradiance[lit, None] * np.asarray(light.color, np.float32)
        return
    if settings.slices_model == 'TRACED':
        seen = _traced_visibility(queue, program, kept, index, light, frame, points, normals,
                                  sides, lit, hierarchy, touch, settings, seen_from,
                                  result.info['traced_lights'])
        shaded = irradiance[lit].astype(np.float32) * seen[lit]
        result.colors[lit] += shaded[:, None] * np.asarray(light.color, np.float32)
        timings['slices_shade'] += time.perf_counter() - t1
        return
    shares = region_shares(queue, program, frame, points[lit], normals[lit],
                           settings.light_regions)
    # The stack's texel and slice spacing depend on the fit; fit once without the biases
    # to learn them, then fit to the biased lookup points.
    probe = frame.to_light(points[lit])
    tris_l = frame.to_light(triangles)
    depths, _, texel, _ = fit_stack(frame, tris_l, probe, settings.slice_count,
                                    settings.slice_resolution)
    look = lookup_points(frame, points[lit], normals[lit], texel, tuning.normal_bias)
    old = kept.items.get(index)
    stack = build_stack(queue, program, pool, frame, tris_l, np.concatenate([probe, look]),
                           settings.slice_count, settings.slice_resolution, old, stride, phase)
    result.info['outline'] = np.concatenate([result.info['outline'], outline.light_slices(
        frame, stack.origin, stack.texel, stack.dims, stack.depths)])
    if stack.crosses_light:
        warnings.append(f"Area light {name} intersects geometry: shadows near it are "
                        "approximate")
    kept.items[index] = stack  # the old stack's buffers moved to it, or it is released here
    if old is not None:
        old.release()
    t2 = time.perf_counter()
    propagate(queue, program, stack, settings.rays, settings.light_regions, settings.ray_pattern,
              phase, stride)
    t3 = time.perf_counter()
    # The read points against the final stack (its texel may differ slightly from the probe
    # fit's because the read points widened it).
    look = lookup_points(frame, points[lit], normals[lit], stack.texel, tuning.normal_bias)
    coords = stack.texel_coords(look)
    nx, ny = stack.dims
    outside = ((coords[:, 0] < -0.5) | (coords[:, 0] > nx - 0.5) | (coords[:, 1] < -0.5) |
               (coords[:, 1] > ny - 0.5) | (coords[:, 2] > len(stack.depths) - 1 + 1e-3))
    if outside.any():
        warnings.append(f"{int(outside.sum())} receivers lie outside area light {name}'s "
                        "slices; they read its nearest edge")
    shaded = stack_visibility(queue, program, stack, (points[lit], normals[lit]), hierarchy,
                              tuning.normal_bias * stack.texel, tuning.depth_bias, touch,
                              irradiance[lit], settings.shadow_filter, shares,
                              (sides[0][lit], sides[1]))
    result.colors[lit] += shaded[:, None] * np.asarray(light.color, np.float32)
    if SLICE_REFRESH[settings.slice_refresh] == 1:  # no later partial refresh reads it:
        kept.items.pop(index).release()             # the next light takes its buffers
    t4 = time.perf_counter()
    timings['slices_geometry'] += t2 - t1
    timings['slices_propagate'] += t3 - t2
    timings['slices_shade'] += t4 - t3
