"""Engine facade: owns the OpenCL context, the built programs and all device memory kept
between bakes; dispatches a bake to its technique.

Every technique is a module with the same shape (docs/design.md, "Techniques"):

    bake(scene, settings, engine, progress) -> BakeResult
    estimate_bytes(scene, settings) -> device bytes the bake needs at most
    SIZE_SETTING, SIZE_LABEL: the BakeSettings field that sizes its volumes and its name in
        the panel (the memory check names a value of it that fits)

``scene`` is a validated SceneData, ``settings`` the BakeSettings as they are (no renaming),
``engine`` this Engine: ``queue``, ``program(name, defines)``, ``memory`` and
``digest(*arrays)``.
"""

import hashlib
import importlib
import time

import numpy as np

from . import clctx, pocl_library, quality
from .memory import DeviceMemory, enforce_budget
from .result import silent
from .settings import LIMITS

TECHNIQUES = {'SKY': 'sky', 'SLICES': 'slices', 'VIEW_VOLUME': 'viewvol'}
DIGESTS_KEPT = 4  # the last distinct array tuples whose digests are remembered, at most
DIGESTS_BYTES = 256 << 20  # and at most this many bytes of copies of them
SAMPLE = 4099  # a remembered copy is compared with every SAMPLE-th element first


class Digests:
    """Digests of arrays, what the kept volumes are keyed by, remembered for the last few
    distinct tuples of arrays: a live preview hands the same triangles and receivers over
    and over, and comparing them with a kept copy takes a sixth of the time of hashing them
    (3 MB: 1 against 6 ms). A tuple that changed is told apart by a sample of its elements
    first, so a miss costs little more than the hash."""

    def __init__(self):
        self._last = []  # (copies of the arrays, digest), the newest last

    @staticmethod
    def _same(arrays, copies):
        return len(copies) == len(arrays) and all(
            a.dtype == c.dtype and a.shape == c.shape and
            np.array_equal(a.reshape(-1)[::SAMPLE], c.reshape(-1)[::SAMPLE])
            for a, c in zip(arrays, copies)) and all(
                np.array_equal(a, c) for a, c in zip(arrays, copies))

    def __call__(self, *arrays):
        """The blake2b hex digest of ``arrays`` (numpy arrays) together."""
        for index in reversed(range(len(self._last))):
            copies, digest = self._last[index]
            if self._same(arrays, copies):
                self._last.append(self._last.pop(index))
                return digest
        digest = hashlib.blake2b(digest_size=16)
        for a in arrays:
            digest.update(np.ascontiguousarray(a).tobytes())
            digest.update(repr((a.dtype.str, a.shape)).encode())
        self._last.append((tuple(np.array(a) for a in arrays), digest.hexdigest()))
        while len(self._last) > DIGESTS_KEPT or (
                len(self._last) > 1 and
                sum(c.nbytes for copies, _ in self._last for c in copies) > DIGESTS_BYTES):
            self._last.pop(0)
        return digest.hexdigest()

    def clear(self):
        self._last.clear()


class Engine:
    """Create once and keep: bakes reuse the OpenCL context, programs and kept volumes.

    Each bake runs on ``settings.device``: '' for PoCL's CPU device (or the one the
    environment variable VOLUME_GI_CL_DEVICE names), else a substring of another OpenCL
    device's name. ``device`` is the one in use.
    """

    def __init__(self):
        self.device = ''
        self._queue = None
        self._programs = {}
        self._library = ({}, None)  # pocl_library.repair's (defines, warning) for the device
        self.memory = DeviceMemory()
        self.digest = Digests()

    @property
    def queue(self):
        if self._queue is None:
            context = clctx.create_context(self.device)  # raises VolumeGIError without OpenCL
            self._library = pocl_library.repair(context.devices[0])
            import pyopencl as cl
            self._queue = cl.CommandQueue(context)
        return self._queue

    def program(self, name, defines=None):
        """The built ``cl/<name>.cl`` with ``defines`` ({NAME: value}, the constants the kernels
        share with Python), memoised for this engine's context."""
        key = (name, tuple(sorted((defines or {}).items())))
        if key not in self._programs:
            context = self.queue.context  # first: it repairs PoCL's library before any build
            self._programs[key] = clctx.build_program(context, name,
                                                      {**(defines or {}), **self._library[0]})
        return self._programs[key]

    @staticmethod
    def technique(method):
        """The module that bakes ``method`` ('SKY', 'SLICES' or 'VIEW_VOLUME')."""
        return importlib.import_module(f'.{TECHNIQUES[method]}', __package__)

    def bake(self, scene, settings, progress=None):
        """Light ``scene.receiver_points`` with ``settings``; ``progress(fraction, text)`` is
        called between stages. Raises VolumeGIError; returns a BakeResult."""
        report = progress or silent
        t0 = time.perf_counter()
        scene = scene.validated()
        settings, chosen = quality.choose(scene, settings)
        self.use_device(settings.device)
        self.queue  # first, so a missing OpenCL gets its VolumeGIError before any import
        technique = self.technique(settings.method)
        need = enforce_budget(lambda s: technique.estimate_bytes(scene, s), settings,
                              technique.SIZE_SETTING, technique.SIZE_LABEL,
                              LIMITS[technique.SIZE_SETTING][0])
        if need + self.memory.held_bytes(besides=settings.method) > settings.memory_mb * 2**20:
            self.memory.release(besides=settings.method)  # what the others keep must go
        result = technique.bake(scene, settings, self, report)
        if chosen:
            result.info['auto'] = chosen
        self.memory.kept(settings.method).bytes = need
        result.info['device_memory_mb'] = round(need / 2**20, 1)
        if self._library[1]:
            result.warnings.insert(0, self._library[1])
        if scene.extra['dropped_faces']:
            result.warnings.insert(0, f"{scene.extra['dropped_faces']} zero-area faces were ignored")
        result.timings['total'] = time.perf_counter() - t0
        report(1.0, 'Done')
        return result

    def warm_up(self, device=''):
        """Compile every kernel the bakes use on ``device``: a tiny scene baked with each
        method and a few texels rasterised, then everything they kept released. For a UI with
        time to spare before the first bake; PoCL caches what it compiles on disk, so later
        processes start warm too. Raises VolumeGIError without OpenCL."""
        import math

        import numpy as np

        from . import primitives, texels
        from .scene import Light, SceneData, ViewCamera
        from .settings import BakeSettings

        above = np.eye(4)
        above[2, 3] = 1.5
        tris = np.concatenate([primitives.plane((0, 0, 0), (2, 2)),
                               primitives.box((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6))])
        points = np.array([[0.6, 0.6, 0.0], [0.0, 0.0, 0.6]])
        scene = SceneData(tris, np.full((len(tris), 3), 0.8), points, [[0, 0, 1]] * 2,
                          lights=(Light('AREA', above, (1, 1, 1), 10.0, size=(0.5, 0.5)),
                                  Light('POINT', above, (1, 1, 1), 10.0)),
                          camera=ViewCamera.look_at((0, -4, 2), (0, 0, 0), fov=math.radians(50)))
        small = BakeSettings(device=device, resolution=16, slice_count=4, slice_resolution=16,
                             view_resolution=16, view_slice_count=4)
        for changes in (dict(method='SKY'), dict(method='SKY', sky_model='TRACED', bleeding=True),
                        dict(method='SLICES'), dict(method='VIEW_VOLUME')):
            self.bake(scene, small.replace(**changes))
        texels.rasterise(self, primitives.grid_quads(2, 2), 8, 8)
        texels.dilate(self, np.zeros((8, 8, 4), np.float32), np.eye(8, dtype=bool), 1)
        self.release()

    def use_device(self, device):
        """Bake on ``device`` from now on: a change drops the context, programs and memory."""
        if device != self.device:
            self.release()
            self._queue, self._programs, self.device = None, {}, device

    def release(self):
        """Free every device buffer kept between bakes (volumes, slice stacks, the pool); the
        next bake starts from nothing. The context and programs stay."""
        self.memory.release()
        self.digest.clear()

    def clear_cache(self, method):
        """Forget what ``method`` keeps: its next bake starts over."""
        self.memory.kept(method).release()
