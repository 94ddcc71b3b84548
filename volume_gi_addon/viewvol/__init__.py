"""View-aligned irradiance volume: many moving lights at fixed cost, unshadowed (technique 3
of the talk; docs/design.md, View-aligned irradiance volume).

Point, spot and area lights become records (lights), are binned to the screen tiles and
slices their cut-off spheres reach and clustered for the far field (binning), splatted into
slices that follow the camera with their tails in a coarse ambient cube (volume), and read
back at each receiver (shading), which also sums each light's near field exactly (near).
Suns are added exactly. The entry point is ``bake``.
"""

import time
from dataclasses import dataclass

import numpy as np

from .. import outline
from ..errors import VolumeGIError
from ..result import BakeResult, silent
from .binning import TILE, tile_spans
from . import near as nearfield
from ..scene import sun_irradiance
from .lights import NO_CONE, pack_lights, radius_floor
from .shading import exact_sum, shade
from .volume import RECORD_BYTES, build_volume, device_bytes, fit_depth_range, plan_volume, \
    resolution

SIZE_SETTING, SIZE_LABEL = 'view_resolution', 'View Resolution'
DEFINES = {'TILE': TILE, 'NO_CONE': NO_CONE}  # cl/viewvol.cl is built with these


@dataclass(frozen=True)
class Tuning:
    """Internal knobs, not user settings.

    cutoff:      a light's splat ends where it falls below this fraction of the view's light
                 level (lights.cutoff_radii); 0 splats every light into every voxel
    far_field:   add each light's tail beyond its cut-off from the coarse far-field volume
    mode:        shading formula, 'coherence' (formula (2)) or 'gradient' (the talk's (1))
    near_far:    (near, far) depths in metres, else fitted to the receivers the camera sees
    splat_taps:  depths each voxel averages over one slice spacing when view_filter is 'SPLAT'
    lookup_taps: lookups each receiver averages over one slice spacing along the view ray
                 (the talk's super-sampling at surface render time); 1 point-samples
    exact_where_cheaper: sum every light exactly at every receiver instead when the cost
                 model (exact_seconds, volume_seconds) says that is faster
    near_voxels: each light's near field, summed exactly at the receivers instead of
                 splatted, reaches this many voxels or slice spacings (the coarser) at its
                 depth (near.near_radii); 0 splats every light whole
    near_spacing: ... and at most this many times the lights' mean spacing
    far_basis:   the lights' tails beyond their cut-off as 'cube' (an ambient cube in world
                 axes, read at the receivers) or 'volume' (added into the fine volume and
                 shaded by ``mode``)
    """

    cutoff: float = 0.05
    far_field: bool = True
    mode: str = 'coherence'
    near_far: tuple = None
    splat_taps: int = 3
    lookup_taps: int = 1
    exact_where_cheaper: bool = True
    near_voxels: float = 3.0
    near_spacing: float = 2.0
    far_basis: str = 'cube'


TUNING = Tuning()
# The cost model behind exact_where_cheaper, measured on a 2-core CPU under PoCL: the exact
# sum costs about 1 ms + 5.2 ns per light-receiver pair (bench/bench_scaling.py's synthetic
# scenes, 5k-100k receivers, 10-1,000 lights); a volume bake, with its near fields and far
# cube, about 15 ms + 0.45 us per receiver + 4 us per light (bench/bench_viewvol.py's floor,
# 20k and 100k receivers, 10-10,000 lights: 10-54 ms and 24-87 ms). They cross near 200
# lights at 20k receivers.
EXACT_SECONDS = (1e-3, 5.2e-9)  # fixed, per pair
VOLUME_SECONDS = (15e-3, 0.45e-6, 4e-6)  # fixed, per receiver, per light


def exact_seconds(lights, receivers):
    return EXACT_SECONDS[0] + EXACT_SECONDS[1] * lights * receivers


def volume_seconds(lights, receivers):
    return VOLUME_SECONDS[0] + VOLUME_SECONDS[1] * receivers + VOLUME_SECONDS[2] * lights


def _exact_is_cheaper(lights, receivers, tuning):
    return tuning.exact_where_cheaper and exact_seconds(lights, receivers) < volume_seconds(
        lights, receivers)


def _depth_range(scene, tuning):
    if tuning.near_far is None:
        return fit_depth_range(scene.camera, scene.receiver_points)[:2]
    return tuple(float(v) for v in tuning.near_far)


def _splat_taps(settings, tuning):
    return max(1, int(tuning.splat_taps)) if settings.view_filter == 'SPLAT' else 1


def estimate_bytes(scene, settings, tuning=TUNING):
    """Device bytes a bake of ``scene`` with ``settings`` needs at most: the volume with its
    light records and bin lists (counted: volume.device_bytes), and the exact sum's buffers
    for every receiver. 0 without a camera or lights: ``bake`` refuses those."""
    if scene.camera is None or not scene.lights:
        return 0
    records = pack_lights(scene.lights, radius_floor(scene.receiver_points))[0]
    receivers = 52 * len(scene.receiver_points)  # points, normals, index and output
    if _exact_is_cheaper(len(records), len(scene.receiver_points), tuning):
        return receivers + RECORD_BYTES * len(records)
    near, far = _depth_range(scene, tuning)
    dims = (*resolution(scene.camera, settings.view_resolution), settings.view_slice_count)
    vol = plan_volume(records, scene.camera, near, far, dims, tuning.cutoff,
                      _splat_taps(settings, tuning))
    *_, across, down = tile_spans(vol.records, vol.radii, vol.dims, scene.camera.tangents,
                                  vol.w_near, vol.dw, vol.taps)
    return (device_bytes(vol.dims, len(records), int((across * down).sum()), tuning.far_field)
            + receivers + RECORD_BYTES * len(records)
            + nearfield.device_bytes(len(records), len(scene.receiver_points)))


def bake(scene, settings, engine, progress=silent, tuning=TUNING):
    """Direct light of ``scene.lights`` at the receivers through a view-aligned volume.

    The volume follows ``scene.camera``: ``settings.view_slice_count`` slices of
    ``view_resolution`` voxels across (the height follows the aspect); ``view_filter``
    'SPLAT' box-filters each light along the view ray; receivers outside the volume get
    ``view_outside`` 'EXACT' (the exact sum over lights) or 'CLAMP' (the nearest voxel).
    Point, spot and area lights (as points) are splatted, suns added exactly, others
    skipped with a warning. Unshadowed.

    Returns a BakeResult: colors (N, 3) float32 in docs/design.md units (Units); timings
    view_fit, view_pack, view_bin, view_splat (view_far: the far field's part of it),
    view_near (the near fields, summed exactly), view_shade and, when receivers lie outside,
    view_outside; info exact (True when every light was summed exactly, being cheaper: then
    timing view_exact), dims, near_far (metres), clusters (of the far field) and
    near_lights_per_receiver (the mean number of lights whose near field a receiver is in).
    """
    if scene.camera is None:
        why = scene.extra.get('camera_note') or "the scene has none: set one in Scene Properties"
        raise VolumeGIError(f"The view volume follows the scene's perspective camera, and {why}")
    if not scene.lights:
        raise VolumeGIError("The view volume lights a scene with its lights, and none is "
                            "chosen; add one, or switch it on under Lights")
    progress(0.1, f"Splatting {len(scene.lights)} lights into the view volume")
    t0 = time.perf_counter()
    timings, warnings = {}, []
    points, normals = scene.receiver_points, scene.receiver_normals
    near, far = _depth_range(scene, tuning)
    timings['fit'] = time.perf_counter() - t0
    t_pack = time.perf_counter()
    records, suns, skipped = pack_lights(scene.lights, radius_floor(points))
    timings['pack'] = time.perf_counter() - t_pack
    if skipped:
        warnings.append(f"{len(skipped)} lights without power or of an unsupported kind were "
                        f"skipped: {', '.join(skipped[:5])}{' ...' if len(skipped) > 5 else ''}")
    if any(light.kind == 'AREA' for light in scene.lights):
        warnings.append("Area lights are treated as points at their centre with a cosine lobe "
                        "(soft near-field falloff and size are not modelled)")
    queue, program = engine.queue, engine.program('viewvol', DEFINES)
    if _exact_is_cheaper(len(records), len(points), tuning):
        exact = exact_seconds(len(records), len(points))
        volume = volume_seconds(len(records), len(points))
        t1 = time.perf_counter()
        colors = exact_sum(queue, program, points, normals, records)
        timings['exact'] = time.perf_counter() - t1
        if len(records):  # with suns only there is nothing to splat, and nothing to say
            warnings.append(f"{len(records)} lights at {len(points)} receivers were summed "
                            f"exactly (about {exact * 1e3:.0f} ms, the volume "
                            f"{volume * 1e3:.0f} ms): exact where that is cheaper")
        info = dict(exact=True, near_far=(near, far))
    else:
        colors, info = _through_volume(queue, program, scene, settings, tuning, records,
                                       near, far, timings, warnings)
    if suns:
        colors = colors + sun_irradiance(normals, suns)
        warnings.append(f"{len(suns)} sun lights were added exactly (not splatted)")
    return BakeResult(colors, {f'view_{k}': v for k, v in timings.items()}, warnings, info)


def light_receivers(queue, program, volume, points, normals, tuning=TUNING, timings=None):
    """The light of a built ViewVolume at world-space ``points`` with unit ``normals``: the
    volume read by ``tuning.mode`` (with its far field) plus each light's near field summed
    exactly. Returns (colors (N, 3) float32, outside (N,) bool, near lights per receiver);
    timings 'shade' and 'near' are added to ``timings``."""
    timings = {} if timings is None else timings
    t1 = time.perf_counter()
    colors, out = shade(queue, program, volume, points, normals, tuning.mode,
                        tuning.lookup_taps)
    timings['shade'] = time.perf_counter() - t1
    t1 = time.perf_counter()
    near_lights = 0.0
    if (volume.near_radii > 0).any():
        exact_near, count = nearfield.near_sum(queue, program, volume, points, normals)
        colors += exact_near
        near_lights = float(count.mean())
    timings['near'] = time.perf_counter() - t1
    return colors, out, near_lights


def _through_volume(queue, program, scene, settings, tuning, records, near, far, timings,
                    warnings):
    """Colours from a splatted view volume, the receivers outside it by ``view_outside``;
    and the info dict."""
    camera, points, normals = scene.camera, scene.receiver_points, scene.receiver_normals
    dims = (*resolution(camera, settings.view_resolution), settings.view_slice_count)
    volume = build_volume(queue, program, records, camera, near, far, dims, tuning.cutoff,
                          _splat_taps(settings, tuning), tuning.far_field, timings,
                          (tuning.near_voxels, tuning.near_spacing), tuning.far_basis)
    try:
        colors, out, near_lights = light_receivers(queue, program, volume, points, normals,
                                                   tuning, timings)
        if out.any():
            t2 = time.perf_counter()
            count = int(out.sum())
            if settings.view_outside == 'EXACT':
                idx = np.flatnonzero(out)
                colors[idx] = exact_sum(queue, program, points, normals, volume.world_records, idx)
                warnings.append(f"{count} receivers lie outside the camera's view volume; their "
                                "light was summed exactly over every light (slower)")
            else:
                warnings.append(f"{count} receivers lie outside the camera's view volume; they "
                                "took the light at the nearest point of the volume (approximate)")
            timings['outside'] = time.perf_counter() - t2
    finally:
        volume.release()
    return colors, dict(exact=False, dims=volume.dims, near_far=(near, far),
                        clusters=volume.clusters, near_lights_per_receiver=near_lights,
                        outline=outline.view_slices(camera, near, far, volume.dims[2]))
