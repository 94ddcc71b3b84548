"""The view volume itself: slices parallel to the image, evenly spaced in 1/z between depths
fitted to the receivers the camera sees, into which every light is splatted (within its
cut-off, less its near field: near.py), and a coarse far-field volume of the tails of all
lights beyond their cut-off, as an ambient cube the receivers read or added into the fine
volume (docs/design.md, View-aligned irradiance volume)."""

import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from ..clctx import LOCAL_SIZE, float4, int4, padded, upload
from ..errors import VolumeGIError
from ..scene import ViewCamera
from .binning import FAR_CLUSTERS, TILE, bin_lights, cluster_lights
from .lights import cutoff_radii, transform_records
from .near import inverse_square, near_radii

VOXEL_BYTES = 32  # float8: A (RGB), B, G (xyz, camera space), unused
RECORD_BYTES = 64  # a light record: 4 float4
MARGIN = 0.02  # fitted near/far widened by this fraction of the depth
FAR_SCALE = 8  # far-field volume: 1/8 of the fine resolution in x and y (+1 node), all slices
FAR_TABLE = 8  # octahedral emission table per cluster: FAR_TABLE x FAR_TABLE directions


def fit_depth_range(camera, points, margin=MARGIN):
    """Near and far planes around the receivers the camera sees.

    points: (N, 3) world positions. Returns (near, far, visible) with near, far in metres of
    depth, widened by ``margin`` of themselves, and visible an (N,) bool mask (in front of the
    camera and inside the image). Raises VolumeGIError when the camera sees none of them.
    """
    z, u, v = camera.project(points)
    visible = (z > 1e-6) & (np.abs(u) <= 1) & (np.abs(v) <= 1)
    if not visible.any():
        raise VolumeGIError("The camera sees none of the receivers: aim it at the objects "
                            "to bake, or pick another method")
    near, far = float(z[visible].min()), float(z[visible].max())
    near, far = near * (1 - margin), far * (1 + margin)
    # 1/z spacing puts slices where depth resolution matters; a receiver touching the camera
    # would pull every slice onto it, so keep near at least 1/1000 of far.
    return max(near, far * 1e-3), max(far, near * (1 + 1e-3)), visible


def resolution(camera, width):
    """(nx, ny) voxels per slice: ``width`` across, the height following the camera aspect."""
    nx = int(width)
    ny = max(1, int(round(nx / camera.aspect)))
    if nx < 2 or ny < 2:
        raise VolumeGIError(f"The view volume needs at least 2 x 2 voxels a slice, not {nx} x {ny}")
    return nx, ny


def far_dims(dims):
    """(cnx, cny, cnz) nodes of the far-field volume for a fine volume of ``dims``: nodes
    span the image edge to edge (u = -1 + 2 i / (cnx - 1)), so cnx = ceil(nx / FAR_SCALE) + 1,
    and every slice."""
    nx, ny, nz = dims
    return (-(-nx // FAR_SCALE) + 1, -(-ny // FAR_SCALE) + 1, int(nz))


@dataclass
class ViewVolume:
    """A view volume: its geometry, the light records splatted into it, and (once built) its
    voxels on the device.

    buffer: nz*ny*nx float8 voxels, x-fastest: (average irradiance R, G, B, the B term,
    the splatted gradient G xyz in camera space, 0), see docs/design.md, View-aligned
    irradiance volume. near, far: depth range in metres; slice k lies at depth
    1 / (w_near + k dw). dims = (nx, ny, nz). ``records`` are the camera-space light records
    (L, 4, 4) with 1/R^2 filled in, ``world_records`` the same in world space; ``radii``
    (L,) the cut-off radii R, metres (inf without a cut-off).
    """

    camera: ViewCamera
    near: float
    far: float
    dims: tuple
    records: np.ndarray
    world_records: np.ndarray
    radii: np.ndarray
    taps: int = 1  # depths box-filtered along the view ray per voxel
    near_radii: np.ndarray = None
    buffer: object = None
    bin_entries: int = 0
    far_field: bool = False  # the lights' tails beyond their cut-off were added
    clusters: int = 0  # light clusters the far field gathered
    # With far_basis 'cube' the tails stay in the coarse volume (far, its ambient cube, the
    # far_map of the splat kernel) for shade to read; else they are in ``buffer``.
    far_cube: tuple = None  # (far buffer, cube buffer, far dims, far_map)

    @property
    def w_near(self):
        return 1.0 / self.near

    @property
    def dw(self):
        return (1.0 / self.far - 1.0 / self.near) / max(self.dims[2] - 1, 1)

    def frustum(self):
        tx, ty = self.camera.tangents
        return float4(tx, ty, self.w_near, self.dw)

    def array(self, queue):
        """The voxels as an (nz, ny, nx, 8) float32 host array: A (RGB), B, G (xyz,
        camera space), 0."""
        nx, ny, nz = self.dims
        out = np.empty((nz, ny, nx, 8), np.float32)
        cl.enqueue_copy(queue, out, self.buffer)
        return out

    def release(self):
        self.buffer.release()
        for buf in (self.far_cube or ())[:2]:
            buf.release()


def plan_volume(records, camera, near, far, dims, cutoff, taps, near_field=(0.0, 0.0)):
    """The host side of a view volume, before any splatting: ViewVolume (no buffer yet) for
    world-space light ``records`` (L, 4, 4) from pack_lights, between depths ``near`` and
    ``far`` (metres) at ``dims`` = (nx, ny, nz), each light cut off at ``cutoff`` times the
    view's light level (lights.cutoff_radii; 0: never), ``taps`` depths a voxel filters,
    and ``near_field`` = (voxels, spacing) of near.near_radii ((0, 0): none)."""
    if not (0 < near < far and np.isfinite(far)):
        raise VolumeGIError(f"The view volume needs 0 < near < far, not {near} .. {far}")
    if dims[2] < 2:
        raise VolumeGIError(f"The view volume needs at least 2 slices, not {dims[2]}")
    world = np.array(records, np.float32).reshape(-1, 4, 4)
    cam = transform_records(world, camera.view_matrix())
    tx, ty = camera.tangents
    # Bounding sphere of the frustum: centre on the axis mid-depth, through a far corner.
    mid = 0.5 * (near + far)
    centre = np.array([0.0, 0.0, -mid])
    radius = float(np.linalg.norm([far * tx, far * ty, far - mid]))
    radii = cutoff_radii(cam, centre, radius, cutoff)
    inv_r2 = np.where(np.isinf(radii), 0.0, 1.0 / np.maximum(radii, 1e-30) ** 2)
    cam[:, 0, 3] = inv_r2
    world[:, 0, 3] = inv_r2
    rn = near_radii(cam, radii, camera, near, far, dims, *near_field)
    cam[:, 3, 3] = world[:, 3, 3] = inverse_square(rn)
    return ViewVolume(camera, float(near), float(far), tuple(int(d) for d in dims), cam, world,
                      radii, taps, rn)


def device_bytes(dims, lights, entries, far_field):
    """Device bytes build_volume allocates, at most, for ``lights`` light records with
    ``entries`` (light, bin) pairs: the fine volume, the records and bin lists, and with the
    far field its sorted records, clusters, emission tables, coarse volume and cube."""
    nx, ny, nz = dims
    bins = -(-nx // TILE) * -(-ny // TILE) * nz
    total = (VOXEL_BYTES * nx * ny * nz + RECORD_BYTES * max(lights, 1)
             + 4 * (bins + 1 + max(entries, 1)))
    if not (far_field and lights):
        return total + VOXEL_BYTES
    c = min(FAR_CLUSTERS, lights)
    per_cluster = 4 + 32 + 4 * FAR_TABLE * FAR_TABLE  # CSR start, 2 float4, emission table
    return (total + RECORD_BYTES * lights + per_cluster * c + 4
            + 2 * VOXEL_BYTES * int(np.prod(far_dims(dims))))  # its A, B, G and its cube


def build_volume(queue, program, records, camera, near, far, dims, cutoff, taps, far_field,
                 timings=None, near_field=(0.0, 0.0), far_basis='volume'):
    """Splat world-space light ``records`` (L, 4, 4) from pack_lights (suns are never in them:
    scene.sun_irradiance) into a view volume; arguments as plan_volume. taps > 1
    box-filters each voxel along the view ray over one slice spacing. far_field: add the
    lights' tails beyond their cut-off from a coarse volume of far_dims(dims) nodes gathered
    over light clusters (binning.cluster_lights); off, each light simply ends at its cut-off
    radius. near_field: as plan_volume; the near fields are left out of the splat (near.near_sum
    adds them at the receivers). far_basis: 'volume' adds the tails into the fine volume (its
    A, B and G, shaded by formula (2)); 'cube' keeps them in the coarse volume as an ambient
    cube in world axes (``far_cube``), which shade reads. program: the built cl/viewvol.cl
    (viewvol.DEFINES). Timings: 'bin' is all host
    work (binning and clustering), 'splat' all device work (far field included; 'far'
    alone). Returns the ViewVolume, its buffer on the device.
    """
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    vol = plan_volume(records, camera, near, far, dims, cutoff, taps, near_field)
    nx, ny, nz = vol.dims
    records, radii = vol.records, vol.radii
    tx, ty = camera.tangents
    start, entries, (tiles_x, tiles_y) = bin_lights(records, radii, vol.dims, (tx, ty),
                                                    vol.w_near, vol.dw, taps)
    vol.bin_entries = int(start[-1])
    use_far = bool(far_field) and len(records) > 0 and np.isfinite(radii).all()
    cdims = far_dims(vol.dims)
    if use_far:
        if min(cdims) < 2:
            raise VolumeGIError(f"The far-field volume needs at least 2 nodes an axis, not {cdims}")
        order, cstart, crec = cluster_lights(records, radii)
        vol.clusters = len(crec)
    timings['bin'] = time.perf_counter() - t0
    t1 = time.perf_counter()
    ctx = queue.context
    mf = cl.mem_flags
    if use_far:
        sorted_rec = np.ascontiguousarray(records[order])
        m = FAR_TABLE
        bufs = [upload(ctx, a) for a in (sorted_rec, cstart, crec)]
        table_buf = cl.Buffer(ctx, mf.READ_WRITE, 4 * len(crec) * m * m)
        far_buf = cl.Buffer(ctx, mf.READ_WRITE, VOXEL_BYTES * int(np.prod(cdims)))
        cube_buf = cl.Buffer(ctx, mf.READ_WRITE, VOXEL_BYTES * int(np.prod(cdims)))
        cdw = (1.0 / far - 1.0 / near) / (cdims[2] - 1)
        program.far_table(queue, padded(len(crec) * m * m), (LOCAL_SIZE,), bufs[0], bufs[1],
                          np.int32(len(crec)), np.int32(m), table_buf)
        bx, by, bz = (-(-c // 2) for c in cdims)
        axes = camera.view_matrix()[:3, :3]  # columns: the world axes in camera space
        program.far_field(queue, padded(bx * by * bz), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2],
                          np.int32(len(crec)), table_buf, np.int32(m),
                          int4(*cdims, bx), np.int32(by), float4(tx, ty, vol.w_near, cdw),
                          *(float4(*axes[:, a]) for a in range(3)), far_buf, cube_buf)
        queue.finish()
        timings['far'] = time.perf_counter() - t1
        keep = bufs + [table_buf]
        far_map = float4(0.5 * (cdims[0] - 1), 0.5 * (cdims[1] - 1), 1.0 / cdw, 1.0)
        if far_basis == 'cube':
            vol.far_cube = (far_buf, cube_buf, int4(*cdims, 0), far_map)
            far_map = float4(0, 0, 0, 0)  # the splat leaves the tails out
        else:
            keep += [far_buf, cube_buf]
    else:
        far_buf = cl.Buffer(ctx, mf.READ_ONLY, VOXEL_BYTES)
        keep = [far_buf]
        far_map = float4(0, 0, 0, 0)
    vol.far_field = use_far
    rec = records if len(records) else np.zeros((1, 4, 4), np.float32)
    light_buf = upload(ctx, rec)
    start_buf = upload(ctx, start)
    entry_buf = upload(ctx, entries)
    vol.buffer = cl.Buffer(ctx, mf.READ_WRITE, VOXEL_BYTES * nx * ny * nz)
    groups = tiles_x * tiles_y * nz
    program.splat(queue, padded(groups * TILE), (LOCAL_SIZE,), light_buf, start_buf,
                  entry_buf, int4(nx, ny, nz, tiles_x), np.int32(tiles_y), vol.frustum(),
                  np.int32(max(1, taps)), far_buf, int4(*cdims, 0), far_map, vol.buffer)
    queue.finish()
    for buf in [light_buf, start_buf, entry_buf] + keep:
        buf.release()
    timings['splat'] = time.perf_counter() - t1
    return vol
