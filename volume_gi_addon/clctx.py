"""OpenCL context selection and program building. Nothing here runs at import time."""

import os
import re
from pathlib import Path

import numpy as np

from .errors import VolumeGIError

CL_DIR = Path(__file__).with_name('cl')
LOCAL_SIZE = 64  # PoCL compiles one work-group function per local size: always use this one
FAR_AWAY = 1e30  # cl/common.h's: a finite 'no such distance' (kernels build with
# -cl-fast-relaxed-math, which may assume no infinities)
NO_OPENCL = ("No OpenCL device found. Volume GI runs its kernels on PoCL's CPU device: "
             "install it into Blender's Python with "
             "'python -m pip install pyopencl pocl-binary-distribution'")


def _cl():
    try:
        import pyopencl
    except ImportError as exc:
        raise VolumeGIError(NO_OPENCL) from exc
    return pyopencl


def create_context(device=''):
    """Return a pyopencl Context on one device.

    ``device`` (or, when empty, the environment variable VOLUME_GI_CL_DEVICE) is a
    case-insensitive substring of the device or platform name; empty picks PoCL's CPU device,
    else the first device found.
    """
    cl = _cl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        platforms = []
    devices = []
    for platform in platforms:
        try:
            devices += [(platform, d) for d in platform.get_devices()]
        except cl.Error:
            continue
    if not devices:
        raise VolumeGIError(NO_OPENCL)
    wanted = (device or os.environ.get('VOLUME_GI_CL_DEVICE', '')).strip().lower()
    if wanted:
        chosen = [d for p, d in devices if wanted in d.name.lower() or wanted in p.name.lower()]
        if not chosen:
            names = ', '.join(f"'{d.name}' ({p.name})" for p, d in devices)
            raise VolumeGIError(f"No OpenCL device matches '{wanted}'; found {names}")
    else:
        chosen = [d for p, d in devices if 'portable computing language' in p.name.lower()]
        chosen = chosen or [d for _, d in devices]
    return cl.Context([chosen[0]])


class Kernels:
    """A built program whose kernels are fetched once: ``kernels.name(queue, ...)``."""

    def __init__(self, program):
        self._program = program
        self._kernels = {}

    def __getattr__(self, name):
        if name.startswith('_'):
            raise AttributeError(name)
        if name not in self._kernels:
            self._kernels[name] = _cl().Kernel(self._program, name)
        return self._kernels[name]


def program_source(name):
    """``cl/<name>.cl`` with its ``#include "x.h"`` lines replaced by ``cl/x.h``. Inlined rather
    than found through ``-I``, so the build options (and PoCL's kernel cache key) do not
    depend on where the extension is installed."""
    def inline(match):
        return (CL_DIR / match.group(1)).read_text()
    return re.sub(r'^#include "([\w.]+)"[ \t]*$', inline, (CL_DIR / f'{name}.cl').read_text(),
                  flags=re.M)


def build_options(defines):
    """Build options: relaxed maths and one ``-D NAME=value`` per constant the kernels share
    with Python, so each such number is written once, in the Python module that owns it."""
    return ['-cl-fast-relaxed-math'] + [f'-D{key}={value}' for key, value in sorted(defines.items())]


def build_program(ctx, name, defines=None):
    """Build ``cl/<name>.cl`` for ``ctx`` with ``defines`` ({NAME: value}); returns Kernels."""
    cl = _cl()
    try:
        program = cl.Program(ctx, program_source(name)).build(options=build_options(defines or {}))
    except cl.Error as exc:
        raise VolumeGIError(f"OpenCL kernels '{name}.cl' failed to build: {exc}") from exc
    return Kernels(program)


def upload(ctx, array):
    """A read-only device buffer holding a contiguous copy of ``array``."""
    cl = _cl()
    return cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(array))


def xyz0(points):
    """(N, 3) vectors as (N, 4) float32 rows with w = 0, the layout float4 kernels read."""
    points = np.asarray(points, np.float32).reshape(-1, 3)
    rows = np.zeros((len(points), 4), np.float32)
    rows[:, :3] = points
    return rows


def per_receiver(queue, kernel, points, normals, *args, channels=4):
    """Run a kernel of signature (points, normals, n, *args, out) over the receivers
    (``points``, ``normals``: (N, 3)); returns its (N, channels) float32 output."""
    cl = _cl()
    ctx = queue.context
    n = len(points)
    points_buf, normals_buf = upload(ctx, xyz0(points)), upload(ctx, xyz0(normals))
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * channels * max(n, 1))
    try:
        kernel(queue, padded(n), (LOCAL_SIZE,), points_buf, normals_buf, np.int32(n), *args,
               out_buf)
        out = np.empty((n, channels), np.float32)
        cl.enqueue_copy(queue, out, out_buf)
    finally:
        for buf in (points_buf, normals_buf, out_buf):
            buf.release()
    return out


def padded(n):
    """Global size for ``n`` work-items: a multiple of LOCAL_SIZE (kernels bound-check)."""
    return (max(1, -(-int(n) // LOCAL_SIZE)) * LOCAL_SIZE,)


def int4(*values):
    v = np.zeros(4, np.int32)
    v[:len(values)] = values
    return v


def float4(*values):
    v = np.zeros(4, np.float32)
    v[:len(values)] = values
    return v
