"""Signed distance volume of a triangle soup and its blurred pyramid, on an OpenCL device.

Sign convention as in the talk: positive inside, negative outside; values in metres.
"""

import functools
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .clctx import float4, int4, padded, upload, FAR_AWAY, LOCAL_SIZE
from .errors import VolumeGIError

BAND = 1.5  # exact distances within this many voxels of a surface; swept beyond
MAX_LEVELS = 10
# A line sweep hands each voxel only its neighbour's pick, so one round can miss the closest
# point by several voxels far from surfaces; three rounds bring the far field within about a
# voxel (measured in the tests) at a fraction of the cost of jump flooding.
SWEEP_ROUNDS = 3
MAX_FLOOD_ROUNDS = 64
# Voxels within this many voxels of a surface block the flood fill (and are not free space in
# reach.py). Any path between neighbouring centres that crosses a surface has an end within
# half a voxel of it; 0.6 keeps that seal when a surface lies, to rounding, midway between
# two centres (at 0.5 the suite's thin-walled room leaked into its inside: relative RMSE
# 0.680, 0.355 at 0.6).
CLEARANCE = 0.6


@dataclass
class Pyramid:
    """Device pyramid: ``buffer`` holds every level's float4 voxels back to back;
    ``levels`` is an (L, 4) int32 array of (nx, ny, nz, offset). Channels are the SDF offset
    by red, green and blue albedo, then the plain SDF."""

    grid: object
    buffer: object
    levels: np.ndarray
    levels_buffer: object

    def level_array(self, queue, level):
        """Level ``level`` as an (nz, ny, nx, 4) float32 host array."""
        nx, ny, nz, offset = (int(v) for v in self.levels[level])
        out = np.empty((nz, ny, nx, 4), np.float32)
        cl.enqueue_copy(queue, out, self.buffer, src_offset=16 * offset)
        return out

    def release(self):
        self.buffer.release()
        self.levels_buffer.release()


def _lines(grid):
    """Work-items of a sweep along each axis: one per line of voxels."""
    nx, ny, nz = grid.dims
    return {0: ny * nz, 1: nx * nz, 2: nx * ny}


def band_keys(queue, program, tris_buf, tris, grid, band):
    """uint64 buffer, per voxel the least (distance, triangle) key of the triangles within
    ``band`` metres of its centre, or all ones where there is none (kernel band_scatter)."""
    key = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 8 * grid.voxels)
    cl.enqueue_fill_buffer(queue, key, np.uint64(np.iinfo(np.uint64).max), 0, 8 * grid.voxels)
    program.band_scatter(queue, padded(len(tris)), (LOCAL_SIZE,), tris_buf, np.int32(len(tris)),
                         int4(*grid.dims), float4(*grid.origin, grid.h), np.float32(band), key)
    return key


def narrow_band(queue, program, tris_buf, tris, grid):
    """Exact closest surface points of the voxels within BAND voxels of a triangle.

    tris_buf holds ``tris`` ((T, 3, 3) float32) on the device. Returns device buffers
    (seed, seed_tri): seed float4 per voxel = (closest point xyz, distance) with distance
    1e30 outside the band; seed_tri int32 = that triangle, or -1.
    """
    ctx = queue.context
    key = band_keys(queue, program, tris_buf, tris, grid, BAND * grid.h)
    seed = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16 * grid.voxels)
    seed_tri = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * grid.voxels)
    program.band_resolve(queue, padded(grid.voxels), (LOCAL_SIZE,), key, tris_buf,
                         int4(*grid.dims), float4(*grid.origin, grid.h), seed, seed_tri)
    queue.finish()
    key.release()
    return seed, seed_tri


def sweep_closest(queue, program, seed, seed_tri, grid, rounds=SWEEP_ROUNDS):
    """Carry closest points to every voxel: ``rounds`` times the six sweeps x+, x-, y+, y-,
    z+, z- (in place)."""
    for axis, lines in [item for _ in range(rounds) for item in _lines(grid).items()]:
        for direction in (1, -1):
            program.sweep_closest(queue, padded(lines), (LOCAL_SIZE,), seed, seed_tri,
                                  int4(*grid.dims), float4(*grid.origin, grid.h), np.int32(axis),
                                  np.int32(direction), np.int32(lines))


def sweep_until_settled(queue, kernel, buffer, grid, what, between=None):
    """Repeat the six line sweeps x+, x-, y+, y-, z+, z- of ``kernel`` (buffer, dims, axis,
    direction, lines, changed flag) until a round changes nothing; a few rounds however
    concave the scene. ``between()``, if given, runs after each round. ``what`` names the
    work in the error if it does not settle."""
    changed = np.zeros(1, np.int32)
    changed_buf = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 4)
    try:
        for _ in range(MAX_FLOOD_ROUNDS):
            cl.enqueue_fill_buffer(queue, changed_buf, np.int32(0), 0, 4)
            for axis, lines in _lines(grid).items():
                for direction in (1, -1):
                    kernel(queue, padded(lines), (LOCAL_SIZE,), buffer, int4(*grid.dims),
                           np.int32(axis), np.int32(direction), np.int32(lines), changed_buf)
            cl.enqueue_copy(queue, changed, changed_buf)
            if not changed[0]:
                return
            if between is not None:
                between()
    finally:
        changed_buf.release()
    raise VolumeGIError(f"The {what} did not settle; the scene is too maze-like for "
                        f"{MAX_FLOOD_ROUNDS} rounds")


def flood_outside(queue, program, seed, grid):
    """uint8 label buffer: 1 within CLEARANCE voxels of a surface, 2 reachable from the
    border without crossing one, 0 enclosed (inside)."""
    label = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, grid.voxels)
    program.flood_init(queue, padded(grid.voxels), (LOCAL_SIZE,), seed, int4(*grid.dims),
                       np.float32(CLEARANCE * grid.h), label)
    try:
        sweep_until_settled(queue, program.flood_sweep, label, grid, "outside flood fill")
    except VolumeGIError:
        label.release()
        raise
    return label


def free_components(queue, program, tris, grid):
    """Per voxel with no surface within CLEARANCE voxels (those the flood fill passes), the
    least voxel index of its 6-connected component of such voxels, -1 for the others
    (docs/design.md, Reach). ``tris``: (T, 3, 3) float32. Returns the int32 device buffer
    and its (nz, ny, nx) copy."""
    tris_buf = upload(queue.context, tris)
    key = band_keys(queue, program, tris_buf, tris, grid, CLEARANCE * grid.h)
    label = cl.Buffer(queue.context, cl.mem_flags.READ_WRITE, 4 * grid.voxels)
    try:
        program.component_init(queue, padded(grid.voxels), (LOCAL_SIZE,), key,
                               np.int32(grid.voxels), label)
        jump = functools.partial(program.component_jump, queue, padded(grid.voxels),
                                 (LOCAL_SIZE,), label, np.int32(grid.voxels))
        sweep_until_settled(queue, program.component_sweep, label, grid,
                            "labelling of free space", jump)
        out = np.empty(grid.dims[::-1], np.int32)
        cl.enqueue_copy(queue, out, label)
    except BaseException:
        label.release()
        raise
    finally:
        tris_buf.release()
        key.release()
    return label, out


def pyramid_levels(dims):
    """(L, 4) int32 rows (nx, ny, nz, offset): level 0 is ``dims``, each next one half as
    fine (rounded up), until one voxel or MAX_LEVELS."""
    levels = [(*dims, 0)]
    while len(levels) < MAX_LEVELS and max(levels[-1][:3]) > 1:
        fx, fy, fz, off = levels[-1]
        levels.append((-(-fx // 2), -(-fy // 2), -(-fz // 2), off + fx * fy * fz))
    return np.array(levels, np.int32)


def build_pyramid(queue, program, tris, albedo, grid, bleed=0.0, timings=None, coarse=True):
    """Voxelise ``tris`` into ``grid`` and build the blurred SDF pyramid on the device.

    tris: (T, 3, 3) float32 world corners; albedo: (T, 3) float32 in [0, 1]; bleed: metres
    of SDF taken off per unit albedo in each colour channel (0: no colour bleeding).
    ``coarse``: the whole SDF and its blurred levels (the talk's cones read them); else
    level 0 alone, exact within BAND voxels of a surface and +-BAND voxels (by its sign)
    beyond, all the traced sky reads: its inside tests lie within a voxel or two of a
    surface, so the sweeps that carry distances into the far field are skipped.
    ``timings`` (a dict) receives 'voxelise', 'sdf' and 'pyramid' seconds.
    """
    timings = {} if timings is None else timings
    ctx = queue.context
    t0 = time.perf_counter()
    tris_buf = upload(ctx, tris)
    seed, seed_tri = narrow_band(queue, program, tris_buf, tris, grid)
    t1 = time.perf_counter()
    timings['voxelise'] = t1 - t0

    if coarse:
        sweep_closest(queue, program, seed, seed_tri, grid)
    label = flood_outside(queue, program, seed, grid)
    levels = pyramid_levels(grid.dims)[:None if coarse else 1]
    total = int(levels[-1, 3] + levels[-1, :3].prod())
    pyramid = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16 * total)
    albedo_buf = upload(ctx, albedo.astype(np.float32))
    program.finalize_sdf(queue, padded(grid.voxels), (LOCAL_SIZE,), seed, seed_tri, label,
                         tris_buf, albedo_buf, int4(*grid.dims), float4(*grid.origin, grid.h),
                         np.float32(bleed), np.float32(FAR_AWAY if coarse else BAND * grid.h),
                         pyramid)
    queue.finish()
    t2 = time.perf_counter()
    timings['sdf'] = t2 - t1

    for level, (fine, coarse) in enumerate(zip(levels[:-1], levels[1:])):
        program.downsample(queue, padded(coarse[:3].prod()), (LOCAL_SIZE,), pyramid,
                           np.int32(fine[3]), int4(*fine[:3]), np.float32(grid.h * 2**level),
                           np.int32(coarse[3]), int4(*coarse[:3]))
    levels_buf = upload(ctx, levels)
    queue.finish()
    timings['pyramid'] = time.perf_counter() - t2
    for buf in (tris_buf, seed, seed_tri, label, albedo_buf):
        buf.release()
    return Pyramid(grid, pyramid, levels, levels_buf)
