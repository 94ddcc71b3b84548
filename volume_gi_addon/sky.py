"""Sky light: rays traced against the triangles through a BVH (the default), or the talk's
cone traces through the blurred SDF pyramid (technique 2 of the talk); docs/design.md, Sky
light (SDF) and Traced sky."""

import math
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import bvh, grid as gridmod, neighbours, outline, sdf, solids as solidsmod
from .bvh import BVH_STACK, FACES, SIDES
from .clctx import float4, int4, padded, per_receiver, upload, xyz0, LOCAL_SIZE
from .refresh import Refresh
from .result import BakeResult, silent
from .scene import equirect_directions, sun_irradiance

SIZE_SETTING, SIZE_LABEL = 'resolution', 'Resolution'
TRACE_OFFSET = 0.01  # TRACED: rays start this far (voxels) off the surface and as far into
# one of its own faces (its sides, covered(); a sun's too); chosen on the suite
DEFINES = {'SIDES': SIDES, 'BVH_STACK': BVH_STACK}  # cl/sky.cl's
MAX_TINT = 4.0  # TRACED with bleeding: the talk's tint, bled over plain visibility, at most
# A surface this many voxels from a ray's start touches it, and never blocks it (the rays,
# the suns, covered()); one crossing a receiver's normal within COVER_REACH voxels covers it.
TOUCH, COVER_REACH = 1e-3, 0.25
VOXELISE_BYTES = 60  # device bytes per triangle while voxelising
RECEIVER_BYTES = 48  # point, normal and output float4s of the trace
CONE_BYTES = 4  # the traced model's visibility on the device, per receiver and cone
ENV_ROWS, ENV_COLUMNS = 16, 32  # the world map the traced model reads, averaged per cone
# A sun whose disc is wider than SUN_SOFT (radians) casts SUN_RAYS rays over it; others one.
SUN_SOFT, SUN_RAYS = math.radians(1.0), 16
# TRACED: the surface filter's width at sky_filter 1 (docs/design.md, Filtered sky): the lesser
# of FILTER_REACH times the harmonic mean distance of a receiver's blockers and
# FILTER_SPACING times its spacing (neighbours.SPACING_RANK); chosen on the suite.
FILTER_REACH, FILTER_SPACING = 0.25, 1.0


def trace_reach(settings):
    """How far the farthest sample lies from the surface, in voxels."""
    return settings.normal_offset + settings.d0 * 2 ** (settings.steps - 1)


def fit(scene, settings):
    """The grid a bake of ``scene`` with ``settings`` voxelises into."""
    reach = trace_reach(settings)
    lo, hi = gridmod.bounds(scene.triangles)
    return gridmod.fit_grid(lo, hi, settings.resolution,
                            gridmod.margin_voxels(settings.resolution, reach))


def estimate_bytes(scene, settings):
    """The pyramid (the traced model without bleeding: the solids, twice for their packing)
    and the voxeliser's scratch, the triangles (the BVH's) and the trace's receivers."""
    triangles = max(VOXELISE_BYTES, bvh.BYTES_PER_TRIANGLE) * len(scene.triangles)
    receivers = (RECEIVER_BYTES + CONE_BYTES * (settings.cones + 1) +
                 neighbours.BYTES_PER_RECEIVER) * len(scene.receiver_points)
    grid = fit(scene, settings)
    if _talk_reads(settings, grid):
        return gridmod.estimate_bytes(grid, triangles + receivers)
    return 2 * solidsmod.estimate_bytes(scene, grid) + triangles + receivers


def _talk_reads(settings, grid):
    """Whether a bake reads the talk's pyramid (its blurred levels): its cone model, or
    colour bleeding; else it reads only the solids (the covered test)."""
    return settings.sky_model == 'CONES' or bool(_bleed(settings, grid))


def _bleed(settings, grid):
    return settings.bleed_strength * grid.h if settings.bleeding else 0.0


def _volume_key(engine, scene, grid, bleed, talk_reads):
    """What the kept pyramid (the talk's) and BVH were made for: the triangles (and with
    bleeding their albedo), and for the pyramid its grid and bleeding."""
    arrays = (scene.triangles, scene.triangle_albedo) if bleed else (scene.triangles,)
    return (engine.digest(*arrays),) + ((grid, bleed) if talk_reads else ())


def bake(scene, settings, engine, progress=silent):
    """Sky light of ``scene``'s world at its receivers. The pyramid (its blurred levels only
    where the talk's model reads them) and the BVH (the rays', the covered test's and the
    suns') are kept in ``engine.memory.kept('SKY')`` and reused while the triangles, grid
    and bleeding match, so changing only the cones or the talk's knobs re-traces without
    voxelising (steps, d0 and the normal offset set the grid's margin); with them the
    covered receivers, the last trace and the filter's neighbours and ways are kept, so a
    new world colour, or a knob the model does not read (the talk's in the traced model),
    re-bakes without tracing. The traced model's rays are kept through a new volume too:
    with ``trace_budget_ms`` a bake traces only that long's share of the stale receivers
    again (the live preview; ``info['pending']`` says how many wait), unfiltered until
    none does."""
    result = BakeResult(None)
    t0 = time.perf_counter()
    progress(0.05, 'Fitting the volume')
    grid = fit(scene, settings)
    bleed = _bleed(settings, grid)
    talk_reads = _talk_reads(settings, grid)  # and so the blurred levels
    key = _volume_key(engine, scene, grid, bleed, talk_reads)
    kept = engine.memory.kept('SKY')
    result.timings['prepare'] = time.perf_counter() - t0
    reuse = key == kept.key and (not talk_reads or len(kept.items['pyramid'].levels) ==
                                 len(sdf.pyramid_levels(grid.dims)))
    result.info.update(dims=grid.dims, voxel_size=grid.h, cached=reuse)
    if not reuse:
        # The receivers' last rays and their filter's ways stay, for a partial refresh, the
        # solids (each in its own space), and in the live preview the hierarchy, to refit
        # to moved triangles (bvh.remade).
        stay = {name: kept.state[name] for name in ('seen', 'filter') if name in kept.state}
        old = kept.items.pop('bvh', None) if settings.trace_budget_ms > 0 else None
        solids = kept.items.pop('solids', None)
        kept.release()
        kept.state.update(stay)
        if solids is not None and not talk_reads:
            kept.items['solids'] = solids
        elif solids is not None:
            solids.release()
        try:
            if talk_reads:
                progress(0.15, f"Voxelising {len(scene.triangles)} triangles into "
                               f"{'x'.join(map(str, grid.dims))}")
                kept.items['pyramid'] = sdf.build_pyramid(
                    engine.queue, engine.program('sdf'), scene.triangles,
                    scene.triangle_albedo, grid, bleed, result.timings)
        except BaseException:
            if old is not None:
                old.release()
            raise
        t1 = time.perf_counter()
        kept.items['bvh'] = bvh.remade(engine.queue, engine.program('bvh'), old,
                                       scene.triangles)
        result.timings['bvh'] = time.perf_counter() - t1
        kept.key = key
    kept.state['grid'] = grid
    if talk_reads:  # the talk's pyramid's level 0 is the one solid of the whole scene
        pyramid = kept.items['pyramid']
        solids = (pyramid.buffer, pyramid.levels_buffer,
                  solidsmod.record(grid, 0, np.eye(4), scene.triangles, grid.h)[None], 1)
    else:
        progress(0.3, "Finding what is inside each object")
        solids = kept.items.setdefault('solids', solidsmod.Solids()).update(
            engine.queue, engine.program('sdf'), scene, key[0], grid, result.timings)
    progress(0.8, f"Tracing sky light at {len(scene.receiver_points)} points")
    receivers = engine.digest(scene.receiver_points, scene.receiver_normals)
    seen = _seen(engine, kept, scene, settings, receivers, solids, result)
    hidden = seen.values[:, 0] > 0.5
    result.info['pending'] = seen.pending
    t1 = time.perf_counter()
    talk_key = (receivers, settings.k, settings.d0, settings.steps, settings.sky_skew,
                settings.cones, settings.cone_angle, settings.normal_offset)
    if talk_reads and kept.state.get('talk', (None,))[0] != talk_key:  # a new world: kept
        kept.state.pop('talk', None)  # first: a failed trace leaves nothing stale
        kept.state['talk'] = talk_key, sky_visibility(
            engine.queue, engine.program('sky', DEFINES), kept.items['pyramid'],
            scene.receiver_points, scene.receiver_normals, settings)
        result.timings['trace'] = time.perf_counter() - t1
    talk = kept.state['talk'][1] if talk_reads else None
    sky_rgb = np.asarray(scene.world_color, np.float32) * np.float32(scene.world_strength)
    if settings.sky_model == 'CONES':
        colors = talk[:, :3] * sky_rgb
        if scene.world_map is not None:
            result.warnings.append("The talk's sky model bakes a textured world as its mean "
                                   "colour (the traced model follows it per direction)")
    else:
        rays = ConeTrace(seen.values[:, FACES:-1], seen.values[:, -1])
        weighed = weigh(engine.queue, engine.program('sky', DEFINES), rays,
                        scene.receiver_normals, world_env(scene, settings.cones))
        if settings.sky_filter > 0:
            weighed = _filtered(engine, kept, scene, settings, receivers, seen, hidden,
                                weighed, TOUCH * grid.h, result.timings)
        colors = weighed[:, :3]
        if talk_reads:  # bleeding: the talk's tint, its bled visibility over its plain one,
            # with the tinted visibility at most 1
            tint = np.minimum(talk[:, :3] / np.maximum(talk[:, 3:], 1e-6), MAX_TINT)
            colors = colors * np.minimum(tint, 1.0 / np.maximum(weighed[:, 3:], 1e-6))
    result.info['covered'] = int(hidden.sum())
    result.info['outline'] = outline.box(grid.origin, grid.upper)
    outside = ~np.all((scene.receiver_points >= grid.origin) &
                      (scene.receiver_points <= grid.upper), axis=1)
    if outside.any():
        result.warnings.append(f"{int(outside.sum())} receivers lie outside the volume; "
                               "they see empty space around it")
    suns = [light for light in scene.lights if light.kind == 'SUN']
    others = sorted({light.kind.lower() for light in scene.lights if light.kind != 'SUN'})
    if others:
        result.warnings.append(f"{len(scene.lights) - len(suns)} {'/'.join(others)} light(s) "
                               "ignored: the sky light adds only suns (bake the others with "
                               "Irradiance slices or the View volume)")
    if not sky_rgb.any() and not suns:
        result.warnings.append("The world is black (or there is none), so the sky light bakes "
                               "black: give the scene a World with a Background colour")
    if suns:
        shadows = _sun_shadows(engine, kept, scene, receivers, seen.values[:, :FACES], suns,
                               result.timings)
        for sun, shadow in zip(suns, shadows):
            colors = colors + sun_irradiance(scene.receiver_normals, [sun]) * shadow[:, None]
    colors[hidden] = 0.0  # neither sky nor sun reaches a covered receiver
    result.colors = colors.astype(np.float32)
    return result


def _sun_shadows(engine, kept, scene, receivers, faces, suns, timings):
    """(N,) shadow of each sun at the receivers in [0, 1]: the share of rays toward its disc
    no triangle blocks, at least one from each of a receiver's sides (``faces``, covered()'s
    records; docs/design.md, Suns). The last ones are kept with the pyramid, keyed by the
    receivers and the suns' directions and discs, so a sun's colour or strength re-bakes
    without tracing ('suns' in ``timings`` when it traced)."""
    key = (receivers, tuple((tuple(sun.toward.round(9)), sun.angle) for sun in suns))
    if kept.state.get('suns', (None,))[0] != key:
        t0 = time.perf_counter()
        hierarchy, h = kept.items['bvh'], kept.state['grid'].h
        shadows = []
        faces_buf = upload(engine.queue.context, np.ascontiguousarray(faces, np.float32))
        try:
            for sun in suns:
                half = 0.5 * min(max(sun.angle, 0.0), math.radians(179))
                rays = SUN_RAYS if sun.angle > SUN_SOFT else 1
                shadows.append(per_receiver(
                    engine.queue, engine.program('sky', DEFINES).sun_shadow,
                    scene.receiver_points, scene.receiver_normals, faces_buf,
                    np.float32(TRACE_OFFSET * h), hierarchy.nodes, hierarchy.frames,
                    float4(*sun.toward, math.tan(half)), np.int32(rays),
                    np.float32(TOUCH * h))[:, 0])
        finally:
            faces_buf.release()
        kept.state['suns'] = key, shadows
        timings['suns'] = time.perf_counter() - t0
    return kept.state['suns'][1]


@dataclass
class _Filter:
    """What the surface filter keeps (kept.state['filter']): the receivers' neighbours
    (``near``, neighbours.nearest's) and the digest of the receivers they were found for
    (``receivers``), and their free ways (``free``, neighbours.free_ways's) and what they
    were cast for (``key``: the trace's key, the cones, the filter's scale)."""

    receivers: str
    near: tuple
    key: tuple = None
    free: np.ndarray = None


def _filtered(engine, kept, scene, settings, receivers, seen, hidden, weighed, touch,
              timings):
    """``weighed`` (weigh()'s) averaged over each receiver's neighbours on its surface
    (neighbours.surface_filter; docs/design.md, Filtered sky): as wide as the lesser of
    FILTER_REACH times its blockers' harmonic mean distance (``seen``, _seen's) and
    FILTER_SPACING times its spacing, both times the sky filter setting; the covered
    receivers (``hidden``) give nothing, nor those a triangle parts from it (beyond
    ``touch`` metres). Kept (a _Filter), and through a new volume: the neighbours for the
    receivers (their digest ``receivers``) and the free ways for the trace. While
    receivers are pending (a trace budget: the live preview), ``weighed`` as it is: the
    bake that catches up filters. 'neighbours', 'free' and 'filter' in ``timings``."""
    if seen.pending:
        return weighed
    program = engine.program('neighbours', neighbours.DEFINES)
    state = kept.state.get('filter')
    t0 = time.perf_counter()
    if state is None or state.receivers != receivers:
        kept.state.pop('filter', None)
        state = kept.state['filter'] = _Filter(receivers, neighbours.nearest(
            engine.queue, program, scene.receiver_points))
        timings['neighbours'] = time.perf_counter() - t0
    scale = settings.sky_filter
    width = neighbours.widths(state.near, scale * FILTER_REACH * seen.values[:, -1],
                              scale * FILTER_SPACING)
    key = (seen.key, settings.cones, scale)
    t1 = time.perf_counter()
    if state.key != key:
        state.free = neighbours.free_ways(engine.queue, program, scene.receiver_points,
                                          scene.receiver_normals, width, kept.items['bvh'],
                                          touch)
        state.key = key
        timings['free'] = time.perf_counter() - t1
    t2 = time.perf_counter()
    out = neighbours.surface_filter(engine.queue, program, scene.receiver_points,
                                    scene.receiver_normals, weighed, ~hidden, state.near,
                                    width, state.free)
    timings['filter'] = time.perf_counter() - t2
    return out


def _seen(engine, kept, scene, settings, receivers, solids, result):
    """What each receiver sees, kept in ``kept.state['seen']`` (a refresh.Refresh) for the
    triangles, the grid, the receivers (their digest ``receivers``) and the model: per
    receiver its covered() record (whether it is covered, the directions into its own
    faces), then with the traced model its rays' visibilities, one per cone (each ray from
    TRACE_OFFSET voxels off its surface and into one of those faces), and their blockers'
    harmonic mean distance (trace_cones). Kept through a new volume, so that with a trace
    budget only a share of the stale receivers is traced again ('covered' and 'trace' in
    the timings when any was). ``solids``: what the covered test reads as inside
    (solids.Solids.update's, or the talk's pyramid as one)."""
    n, cones = len(scene.receiver_points), settings.cones
    width = FACES + (cones + 1 if settings.sky_model == 'TRACED' else 0)
    seen = kept.state.get('seen')
    if seen is None or not seen.matches(n, width):
        seen = kept.state['seen'] = Refresh(n, width)
    t0 = time.perf_counter()
    # What it is traced in: the triangles and the grid (the albedo that colours a bleeding
    # pyramid shapes none of it), and the receivers.
    grid = kept.state['grid']
    due = seen.due((engine.digest(scene.triangles), grid, receivers),
                   settings.trace_budget_ms / 1e3)
    if not len(due):
        return seen
    h = grid.h
    points, normals = scene.receiver_points[due], scene.receiver_normals[due]
    program = engine.program('sky', DEFINES)
    faces = covered(engine.queue, program, solids, kept.items['bvh'], points, normals,
                    COVER_REACH * h, TOUCH * h, h)
    values = [faces]
    t1 = time.perf_counter()
    result.timings['covered'] = t1 - t0
    if width > FACES:
        trace = trace_cones(engine.queue, program, kept.items['bvh'], points, normals, due,
                            faces, TRACE_OFFSET * h, cones, TOUCH * h)
        values += [trace.visibility, trace.distance[:, None]]
        result.timings['trace'] = time.perf_counter() - t1
    seen.store(due, np.concatenate(values, axis=1), time.perf_counter() - t0)
    return seen


def covered(queue, program, solids, hierarchy, points, normals, reach, touch, h):
    """The receivers a surface covers, which no sky reaches: one crossing the segment from
    the point ``reach`` metres along its normal, or pressed against it face to face within
    ``touch`` metres with a solid beside the point (a box's base on a floor: the two
    surfaces' distances cannot tell them apart), looked for a voxel (``h`` metres) from
    it in ``solids`` (solids.Solids.update's); ``hierarchy``: the triangles' bvh.Hierarchy.
    Returns (N, FACES) float32 records (kernel 'covered'): column 0 is 1 where covered,
    column 1 the count m of its sides, then SIDES float4s whose first m hold the unit
    directions into its own faces (docs/design.md, Traced sky)."""
    volumes, levels, records, count = solids
    records_buf = upload(queue.context, np.ascontiguousarray(records, np.float32))
    try:
        return per_receiver(queue, program.covered, points, normals, volumes, levels,
                            records_buf, np.int32(count), hierarchy.nodes, hierarchy.frames,
                            np.float32(reach), np.float32(touch), np.float32(h),
                            channels=FACES)
    finally:
        records_buf.release()


def sky_visibility(queue, program, pyramid, points, normals, settings):
    """Per-channel sky visibility in [0, 1] of each receiver, the talk's model (kernel
    'sky_trace').

    points, normals: (N, 3) float32 world positions (metres) and unit normals. Channels are
    red, green, blue, then the plain SDF's; the first three differ from it only with colour
    bleeding. Returns (N, 4) float32.
    """
    grid = pyramid.grid
    return per_receiver(queue, program.sky_trace, points, normals, pyramid.buffer,
                        pyramid.levels_buffer, np.int32(len(pyramid.levels)),
                        float4(*grid.origin, grid.h),
                        float4(*grid.upper), np.float32(settings.k), np.float32(settings.d0),
                        np.int32(settings.steps), np.float32(settings.sky_skew),
                        np.int32(settings.cones),
                        np.float32(math.cos(math.radians(settings.cone_angle))),
                        np.float32(settings.normal_offset))


def cone_cos_half(cones):
    """The cosine of the half-angle of ``cones`` cones tiling the hemisphere, 2 pi (1 - cos) =
    2 pi / cones (one cone gets 84 degrees, not 90): the traced model's rays each stand for
    one, and world_env averages the world over half of it."""
    return max(1.0 - 1.0 / cones, 0.1)


@dataclass
class ConeTrace:
    """The traced model's trace: per receiver and cone its visibility (``visibility``,
    (N, cones) float32, 0 or 1), and per receiver the harmonic mean distance (metres) of its
    rays' blockers, an open ray's infinite (``distance``, (N,) float32; clctx.FAR_AWAY where
    none was blocked)."""

    visibility: np.ndarray
    distance: np.ndarray

    @property
    def cones(self):
        return self.visibility.shape[1]

    @property
    def seen(self):
        """(N,) float32: each receiver's mean visibility."""
        return self.visibility.mean(axis=1, dtype=np.float32)


def trace_cones(queue, program, hierarchy, points, normals, index, faces, offset, cones,
                touch):
    """``cones`` rays per receiver about ``normals`` ((N, 3) float32), each started
    ``offset`` metres off its point and into one of its sides (``faces``, covered()'s
    records) in turn, to the nearest triangle of ``hierarchy`` (a bvh.Hierarchy) it meets
    beyond ``touch`` metres (kernel 'sky_traced'): a ConeTrace. The directions are turned
    by a hash of each receiver's index among all (``index``, (N,) ints)."""
    ctx = queue.context
    bufs = [upload(ctx, np.asarray(index, np.int32)),
            upload(ctx, np.ascontiguousarray(faces, np.float32))]
    try:
        out = per_receiver(queue, program.sky_traced, points, normals, *bufs,
                           np.float32(offset), hierarchy.nodes, hierarchy.frames,
                           np.int32(cones), np.float32(touch), channels=cones + 1)
    finally:
        for buf in bufs:
            buf.release()
    return ConeTrace(out[:, :cones], out[:, cones])


def weigh(queue, program, trace, normals, env):
    """(N, 4) float32: per receiver the sky from a ConeTrace of all the receivers, their
    ``normals`` and ``env``, the world's radiance as an equirectangular (H, W, 3) map
    averaged over a cone (world_env), in xyz, and the mean visibility in w (kernel
    'sky_weigh'). A uniform world (1 x 1) needs only the trace's mean visibility."""
    n = len(normals)
    if env.shape[:2] == (1, 1):
        seen = trace.seen[:, None]
        return np.concatenate([seen * env.reshape(1, 3), seen], axis=1).astype(np.float32)
    ctx = queue.context
    env4 = np.zeros(env.shape[:2] + (4,), np.float32)
    env4[..., :3] = env
    bufs = [upload(ctx, xyz0(normals)), upload(ctx, env4),
            cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 16 * max(n, 1)),
            upload(ctx, trace.visibility)]
    try:
        program.sky_weigh(queue, padded(n), (LOCAL_SIZE,), bufs[0], np.int32(n),
                          bufs[3], bufs[1], int4(env.shape[1], env.shape[0]),
                          np.int32(trace.cones), bufs[2])
        out = np.empty((n, 4), np.float32)
        cl.enqueue_copy(queue, out, bufs[2])
    finally:
        for buf in bufs:
            buf.release()
    return out


def world_env(scene, cones):
    """The world sky_weigh reads: ``scene``'s world map (radiance per unit strength) times
    its strength, averaged over a cap of half the half-angle of the traced model's cones
    (for ``cones`` of them) around each of ENV_ROWS x ENV_COLUMNS directions; a uniform
    world's colour times its strength as a 1 x 1 map. float32 (H, W, 3). A cap as wide as a
    cone would flatten a smooth sky's gradient (a cap averages a + b cos from the zenith to
    a + b cos (1 + cos alpha) / 2: 3 % of b at 16 cones); half of it keeps that under 1 %
    and still spreads a sharp feature over several cones."""
    if scene.world_map is None:
        rgb = np.asarray(scene.world_color, np.float64) * scene.world_strength
        return rgb[None, None].astype(np.float32)
    src = np.asarray(scene.world_map, np.float64)
    dirs, area = equirect_directions(*src.shape[:2])
    out_dirs, _ = equirect_directions(ENV_ROWS, ENV_COLUMNS)
    cap = 0.5 * math.acos(cone_cos_half(cones))
    near = out_dirs @ dirs.T
    weight = (near >= math.cos(cap)) * area
    nearest = np.argmax(near, axis=1)  # where no texel's centre lies inside the cone
    weight[np.arange(len(out_dirs)), nearest] += area[nearest] * (weight.sum(axis=1) == 0)
    env = weight @ src.reshape(-1, 3) / weight.sum(axis=1, keepdims=True)
    return (env * scene.world_strength).reshape(ENV_ROWS, ENV_COLUMNS, 3).astype(np.float32)
