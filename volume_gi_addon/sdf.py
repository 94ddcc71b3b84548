"""Signed distance volume of a triangle soup and its blurred pyramid, on an OpenCL device.

Sign convention as in the talk: positive inside, negative outside; values in metres.
"""

import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .clctx import float4, int4, padded, LOCAL_SIZE
from .errors import VolumeGIError

BRICK = 4  # voxels per brick edge for binning triangles
BAND = 1.5  # exact distances within this many voxels of a surface; swept beyond
MAX_LEVELS = 10
# A line sweep hands each voxel only its neighbour's pick, so one round can miss the closest
# point by several voxels far from surfaces; three rounds bring the far field within about a
# voxel (measured in the tests) at a fraction of the cost of jump flooding.
SWEEP_ROUNDS = 3
MAX_FLOOD_ROUNDS = 64
PAIR_CHUNK = 4_000_000  # triangle-brick pairs expanded at once, bounds host memory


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


def bin_triangles(tris, grid, band=BAND, brick=BRICK):
    """CSR lists of the triangles within ``band`` voxels of each brick.

    tris: (T, 3, 3) float32 world corners. Returns (brick_start (B+1,) int32,
    brick_tris (P,) int32, brick_dims (3,) ints), bricks x-fastest.
    """
    dims = np.array(grid.dims)
    bdims = -(-dims // brick)
    origin, h = np.array(grid.origin), grid.h
    u = (tris.astype(np.float64) - origin) / h  # continuous voxel coordinates
    first = np.clip(np.ceil(u.min(axis=1) - band - 0.5), 0, dims - 1).astype(np.int64) // brick
    last = np.clip(np.floor(u.max(axis=1) + band - 0.5), 0, dims - 1).astype(np.int64) // brick
    span = last - first + 1
    counts = span.prod(axis=1)
    normal = np.cross(u[:, 1] - u[:, 0], u[:, 2] - u[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    reach = band + brick * np.sqrt(3.0) / 2  # a brick's half diagonal plus the band
    ends = np.cumsum(counts)
    bricks, owners = [], []
    start = 0
    while start < len(tris):
        stop = int(np.searchsorted(ends, ends[start] - counts[start] + PAIR_CHUNK, 'right'))
        stop = max(stop, start + 1)
        c = counts[start:stop]
        tri = np.repeat(np.arange(start, stop), c)
        local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        sx, sy = span[tri, 0], span[tri, 1]
        b = first[tri] + np.stack([local % sx, (local // sx) % sy, local // (sx * sy)], axis=1)
        centre = (b + 0.5) * brick
        near = np.abs(np.einsum('ij,ij->i', centre - u[tri, 0], normal[tri])) <= reach
        b, tri = b[near], tri[near]
        bricks.append(b[:, 0] + bdims[0] * (b[:, 1] + bdims[1] * b[:, 2]))
        owners.append(tri)
        start = stop
    bricks, owners = np.concatenate(bricks), np.concatenate(owners)
    order = np.argsort(bricks, kind='stable')
    brick_start = np.zeros(int(bdims.prod()) + 1, np.int64)
    np.cumsum(np.bincount(bricks, minlength=int(bdims.prod())), out=brick_start[1:])
    return brick_start.astype(np.int32), owners[order].astype(np.int32), bdims


def _upload(ctx, array):
    return cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(array))


def _lines(grid):
    """Work-items of a sweep along each axis: one per line of voxels."""
    nx, ny, nz = grid.dims
    return {0: ny * nz, 1: nx * nz, 2: nx * ny}


def narrow_band(queue, program, tris_buf, tris, grid):
    """Exact closest surface points of the voxels within BAND voxels of a triangle.

    Returns device buffers (seed, seed_tri): seed float4 per voxel = (closest point xyz,
    distance) with distance 1e30 outside the band; seed_tri int32 = that triangle, or -1.
    """
    ctx = queue.context
    brick_start, brick_tris, bdims = bin_triangles(tris, grid)
    start_buf = _upload(ctx, brick_start)
    list_buf = _upload(ctx, brick_tris if len(brick_tris) else np.zeros(1, np.int32))
    seed = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16 * grid.voxels)
    seed_tri = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4 * grid.voxels)
    program.band_distance(queue, padded(grid.voxels), (LOCAL_SIZE,), tris_buf, start_buf,
                          list_buf, int4(*grid.dims), int4(*bdims), np.int32(BRICK),
                          float4(*grid.origin, grid.h), np.float32(BAND * grid.h), seed, seed_tri)
    queue.finish()
    start_buf.release()
    list_buf.release()
    return seed, seed_tri


def sweep_closest(queue, program, seed, seed_tri, grid, rounds=SWEEP_ROUNDS):
    """Carry closest points to every voxel: ``rounds`` times the six sweeps x+, x-, y+, y-,
    z+, z- (in place)."""
    for axis, lines in [item for _ in range(rounds) for item in _lines(grid).items()]:
        for direction in (1, -1):
            program.sweep_closest(queue, padded(lines), (LOCAL_SIZE,), seed, seed_tri,
                                  int4(*grid.dims), float4(*grid.origin, grid.h), np.int32(axis),
                                  np.int32(direction), np.int32(lines))


def flood_outside(queue, program, seed, grid):
    """uint8 label buffer: 1 within h/2 of a surface, 2 reachable from the border without
    crossing one, 0 enclosed (inside)."""
    ctx = queue.context
    label = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, grid.voxels)
    program.flood_init(queue, padded(grid.voxels), (LOCAL_SIZE,), seed, int4(*grid.dims),
                       np.float32(0.5 * grid.h), label)
    changed = np.zeros(1, np.int32)
    changed_buf = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4)
    try:
        for _ in range(MAX_FLOOD_ROUNDS):
            cl.enqueue_fill_buffer(queue, changed_buf, np.int32(0), 0, 4)
            for axis, lines in _lines(grid).items():
                for direction in (1, -1):
                    program.flood_sweep(queue, padded(lines), (LOCAL_SIZE,), label,
                                        int4(*grid.dims), np.int32(axis), np.int32(direction),
                                        np.int32(lines), changed_buf)
            cl.enqueue_copy(queue, changed, changed_buf)
            if not changed[0]:
                return label
    finally:
        changed_buf.release()
    label.release()
    raise VolumeGIError("The outside flood fill did not settle; the scene is too maze-like "
                        f"for {MAX_FLOOD_ROUNDS} rounds")


def pyramid_levels(dims):
    """(L, 4) int32 rows (nx, ny, nz, offset): level 0 is ``dims``, each next one half as
    fine (rounded up), until one voxel or MAX_LEVELS."""
    levels = [(*dims, 0)]
    while len(levels) < MAX_LEVELS and max(levels[-1][:3]) > 1:
        fx, fy, fz, off = levels[-1]
        levels.append((-(-fx // 2), -(-fy // 2), -(-fz // 2), off + fx * fy * fz))
    return np.array(levels, np.int32)


def build_pyramid(queue, program, tris, albedo, grid, bleed=0.0, timings=None):
    """Voxelise ``tris`` into ``grid`` and build the blurred SDF pyramid on the device.

    tris: (T, 3, 3) float32 world corners; albedo: (T, 3) float32 in [0, 1]; bleed: metres
    of SDF taken off per unit albedo in each colour channel (0: no colour bleeding).
    ``timings`` (a dict) receives 'voxelise', 'sdf' and 'pyramid' seconds.
    """
    timings = {} if timings is None else timings
    ctx = queue.context
    t0 = time.perf_counter()
    tris_buf = _upload(ctx, tris)
    seed, seed_tri = narrow_band(queue, program, tris_buf, tris, grid)
    t1 = time.perf_counter()
    timings['voxelise'] = t1 - t0

    sweep_closest(queue, program, seed, seed_tri, grid)
    label = flood_outside(queue, program, seed, grid)
    levels = pyramid_levels(grid.dims)
    total = int(levels[-1, 3] + levels[-1, :3].prod())
    pyramid = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 16 * total)
    albedo_buf = _upload(ctx, albedo.astype(np.float32))
    program.finalize_sdf(queue, padded(grid.voxels), (LOCAL_SIZE,), seed, seed_tri, label,
                         tris_buf, albedo_buf, int4(*grid.dims), float4(*grid.origin, grid.h),
                         np.float32(bleed), pyramid)
    queue.finish()
    t2 = time.perf_counter()
    timings['sdf'] = t2 - t1

    for level, (fine, coarse) in enumerate(zip(levels[:-1], levels[1:])):
        program.downsample(queue, padded(coarse[:3].prod()), (LOCAL_SIZE,), pyramid,
                           np.int32(fine[3]), int4(*fine[:3]), np.float32(grid.h * 2**level),
                           np.int32(coarse[3]), int4(*coarse[:3]))
    levels_buf = _upload(ctx, levels)
    queue.finish()
    timings['pyramid'] = time.perf_counter() - t2
    for buf in (tris_buf, seed, seed_tri, label, albedo_buf):
        buf.release()
    return Pyramid(grid, pyramid, levels, levels_buf)
