"""Engine facade: owns the OpenCL context and programs, caches the last volume."""

import hashlib
import time
from dataclasses import dataclass, field

import numpy as np

from . import clctx, grid as gridmod
from .errors import VolumeGIError
from .settings import SLICE_REFRESH


@dataclass
class BakeResult:
    """colors: (N, 3) float32 linear RGB per receiver, in DESIGN.md units."""

    colors: np.ndarray
    timings: dict = field(default_factory=dict)  # stage -> seconds
    warnings: list = field(default_factory=list)  # strings for the operator's report
    info: dict = field(default_factory=dict)  # grid dims, voxel size, cache hit, ...


class Engine:
    """Create once and keep: bakes reuse the OpenCL context, programs and the last volume.

    ``device`` is '' for PoCL's CPU device or a substring of another OpenCL device's name;
    the environment variable VOLUME_GI_CL_DEVICE overrides an empty setting.
    """

    def __init__(self, device=''):
        self.device = device
        self._queue = None
        self._programs = {}
        self._volume_key = None
        self._volume = None
        self._stacks, self._stacks_key, self._phase = {}, None, 0  # slices kept between bakes

    @property
    def queue(self):
        if self._queue is None:
            context = clctx.create_context(self.device)  # raises VolumeGIError without OpenCL
            import pyopencl as cl
            self._queue = cl.CommandQueue(context)
        return self._queue

    def program(self, name):
        """The built ``cl/<name>.cl``, memoised for this engine's context."""
        if name not in self._programs:
            self._programs[name] = clctx.build_program(self.queue.context, name)
        return self._programs[name]

    def bake(self, scene, settings, progress=None):
        """Light ``scene.receiver_points`` with ``settings``; ``progress(fraction, text)`` is
        called between stages. Raises VolumeGIError; returns a BakeResult."""
        report = progress or (lambda fraction, text: None)
        t0 = time.perf_counter()
        scene = scene.validated()
        result = BakeResult(None)
        if scene.extra['dropped_faces']:
            result.warnings.append(f"{scene.extra['dropped_faces']} zero-area faces were ignored")
        self.queue  # first, so a missing OpenCL gets its VolumeGIError before any import
        bake_method = {'SKY': self._bake_sky, 'SLICES': self._bake_slices,
                       'VIEW_VOLUME': self._bake_view_volume}[settings.method]
        result.colors = bake_method(scene, settings, report, result)
        result.timings['total'] = time.perf_counter() - t0
        report(1.0, 'Done')
        return result

    def _bake_sky(self, scene, settings, report, result):
        from . import sdf, sky
        t0 = time.perf_counter()
        report(0.05, 'Fitting the volume')
        reach = sky.trace_reach(settings)
        lo, hi = scene.triangles.min(axis=(0, 1)), scene.triangles.max(axis=(0, 1))
        grid = gridmod.check_memory(lo, hi, settings.resolution,
                                    lambda r: gridmod.margin_voxels(r, reach),
                                    settings.memory_mb, extra_bytes=60 * len(scene.triangles))
        bleed = settings.bleed_strength * grid.h if settings.bleeding else 0.0
        key = self._key(scene, grid, bleed)
        result.timings['prepare'] = time.perf_counter() - t0
        result.info.update(dims=grid.dims, voxel_size=grid.h, cached=key == self._volume_key)
        if key != self._volume_key:
            report(0.15, f"Voxelising {len(scene.triangles)} triangles into "
                         f"{'x'.join(map(str, grid.dims))}")
            self.clear_cache()
            self._volume = sdf.build_pyramid(self.queue, self.program('sdf'), scene.triangles,
                                             scene.triangle_albedo, grid, bleed, result.timings)
            self._volume_key = key
        report(0.8, f"Tracing sky light at {len(scene.receiver_points)} points")
        t1 = time.perf_counter()
        visibility = sky.sky_visibility(self.queue, self.program('sky'), self._volume,
                                        scene.receiver_points, scene.receiver_normals, settings)
        result.timings['trace'] = time.perf_counter() - t1
        outside = ~np.all((scene.receiver_points >= grid.origin) &
                          (scene.receiver_points <= grid.upper), axis=1)
        if outside.any():
            result.warnings.append(f"{int(outside.sum())} receivers lie outside the volume; "
                                   "they see empty space around it")
        sky_rgb = np.asarray(scene.world_color, np.float32) * np.float32(scene.world_strength)
        return visibility * sky_rgb

    def _bake_slices(self, scene, settings, report, result):
        from . import slices
        areas = sum(light.kind == 'AREA' for light in scene.lights)
        if not areas:
            raise VolumeGIError("Irradiance slices light a scene with area lights, and none "
                                "is chosen; add one, or switch it on under Lights")
        report(0.1, f"Slicing {len(scene.triangles)} triangles for {areas} area light(s)")
        # A partial refresh continues the kept stacks only while they are the same kind of
        # stack for the same lights; anything else starts over with a full update.
        stride = SLICE_REFRESH[settings.slice_refresh]
        key = (settings.slice_count, settings.slice_resolution, settings.rays,
               settings.light_regions, settings.ray_pattern,
               tuple(light.kind for light in scene.lights))
        if stride == 1 or key != self._stacks_key:
            self.clear_slices()
            stride, self._stacks_key = 1, key
        phase = self._phase % stride
        colors, warnings = slices.bake_slices(
            self.queue, self.program('slices'), scene.triangles, scene.receiver_points,
            scene.receiver_normals, scene.lights, slice_count=settings.slice_count,
            slice_res=settings.slice_resolution, rays=settings.rays,
            regions=settings.light_regions, phase=phase, stride=stride, cache=self._stacks,
            timings=result.timings, shadow_blur=settings.shadow_filter,
            pattern=settings.ray_pattern)
        self._phase = phase + 1
        result.info.update(slice_phase=phase, slice_stride=stride)
        result.warnings.extend(warnings)
        return colors

    def _bake_view_volume(self, scene, settings, report, result):
        from . import viewvol
        if scene.camera is None:
            raise VolumeGIError("The view volume follows the scene's perspective camera, and "
                                "the scene has none: set one in Scene Properties")
        if not scene.lights:
            raise VolumeGIError("The view volume lights a scene with its lights, and none is "
                                "chosen; add one, or switch it on under Lights")
        report(0.1, f"Splatting {len(scene.lights)} lights into the view volume")
        colors, warnings, timings = viewvol.bake_view_volume(
            self.queue, self.program('viewvol'), scene.receiver_points, scene.receiver_normals,
            scene.lights, scene.camera, slice_count=settings.view_slice_count,
            res=settings.view_resolution, filter=settings.view_filter.lower(),
            outside=settings.view_outside.lower())
        result.timings.update({f'view_{k}': v for k, v in timings.items() if k != 'total'})
        result.warnings.extend(warnings)
        return colors

    @staticmethod
    def _key(scene, grid, bleed):
        digest = hashlib.blake2b(scene.triangles.tobytes(), digest_size=16)
        if bleed:
            digest.update(scene.triangle_albedo.tobytes())
        return digest.hexdigest(), grid, bleed

    def clear_slices(self):
        """Forget the kept slice stacks: the next slices bake is a full update."""
        for stack in self._stacks.values():
            stack.release()
        self._stacks, self._stacks_key, self._phase = {}, None, 0

    def clear_cache(self):
        """Forget the cached volume: the next bake voxelises again."""
        if self._volume is not None:
            self._volume.buffer.release()
            self._volume.levels_buffer.release()
        self._volume, self._volume_key = None, None
