"""Irradiance slices: direct light of planar area lights with soft shadows (technique 1 of the
talk, "repeated zoom and blur").

Per area light:
  1. ``light_frame``: an orthonormal light space (u, v along the light, w = distance in front
     of it along its emission normal) and the light's polygon.
  2. ``build_stack`` (OpenCL kernels 'raster', 'raster_finish', 'occupancy'): ``slice_count``
     planes w_0 < ... < w_{S-1} parallel to the light over the occluders' (and receivers')
     depth range, each an nx x ny grid of square texels over the receivers' and the light's
     footprint; per texel of slab s (between slice s-1 and s) the front and back depth
     [zmin, zmax] of the occluders in it, rasterised from the triangles, and a bit per texel
     saying whether it holds any.
  3. ``propagate`` (kernel 'propagate', one launch per slice): slice 0 sees the whole light;
     slice s traces ``rays`` rays per texel toward points on the light, only as far as slice
     s-1; a ray is blocked where it passes through a texel's [zmin, zmax] in slab s, else it
     takes slice s-1's visibility where it lands (bilinear). Rows are done 16 texels at a
     time with vector loads; blocks no ray can reach an occluder from (most) take one read per
     light region. Visibility in [0, 1] per texel per slice.
  4. shading (kernel 'lookup'): trilinear lookup of that visibility times the exact unoccluded
     irradiance of the light (``rect_irradiance``, Lambert's polygon formula).

Speed (bench/bench_slices.py, 2-core CPU under PoCL): 64 slices of 256^2 for one light and
1,280 triangles, a full update in about 0.1 s, 20k receivers shaded in about 10 ms.

Units (DESIGN.md): values are what Cycles' DIFFUSE direct bake with colour off gives, i.e.
irradiance / pi: a white upward surface under a uniform world of strength s bakes to s.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

import pyopencl as cl

from .clctx import padded, upload, LOCAL_SIZE

# Blender's area light of power P watts and area A has radiance L = P / (pi A) per unit
# colour in Cycles (a one-sided Lambertian emitter giving out all P watts), and the DIFFUSE
# direct bake with colour off gives L / pi * integral cos dOmega = L * (Lambert form factor).
# Measured against Cycles 5.0.1 DIFFUSE direct bakes (1024 samples) of a 13x13-vertex floor
# under five lights (square 1 m at 1 m; tilted 2 x 0.5 rectangle; 1.2 m disk; a vertical square
# half below the floor's horizon; a tilted 1.5 x 0.6 ellipse): summed ratio Cycles / ours
# 0.9998 to 1.0001, worst vertex off by 0.31 % of the peak (the disk and ellipse as 16-gons).
AREA_RADIANCE_PER_WATT = 1.0 / math.pi  # times 1/A
DISK_SIDES = 16  # disk and ellipse lights become area-preserving 16-gons (see light_frame)
EMPTY = 1e30  # zmin of a texel with nothing in its slab (zmax is -EMPTY)
MAX_CROSSINGS = 16  # cl/slices.cl: surfaces kept per texel column for inside/outside
W, PADX = 16, 16  # cl/slices.cl: texels per propagate work-item, padding columns per row side


@dataclass(frozen=True)
class LightFrame:
    """A planar light in its own orthonormal frame.

    centre: (3,) world position of the light's centre, metres
    u, v:   (3,) unit world vectors in the light's plane (u along the light's local X)
    n:      (3,) unit emission normal (the light's local -Z); w = (p - centre) . n >= 0 in front
    polygon:(K, 3) world corners of the emitting polygon, counter-clockwise about n
    area:   true area of the light in m^2 (for disks pi/4 * a * b, which the polygon keeps)
    radiance: emitted radiance per unit colour, W / (m^2 sr): P / (pi A) as Cycles has it; the
            baked value is radiance * (1/pi) * integral of cos over the light's solid angle
    """

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    n: np.ndarray
    polygon: np.ndarray
    area: float
    radiance: float
    disk: bool = False
    axes: np.ndarray = None  # (2, 3) world half-extent vectors of the light (local X, Y)

    def to_light(self, points):
        """(..., 3) world points -> (..., 3) light-space (u, v, w), metres."""
        d = np.asarray(points, np.float64) - self.centre
        return np.stack([d @ self.u, d @ self.v, d @ self.n], axis=-1)


def light_frame(light, sides=DISK_SIDES):
    """The LightFrame of an AREA ``scene.Light``, or None when the light has no area or power.

    The light's world matrix may scale (Blender scales an area light's extent with its object)
    and shear; the polygon follows it. SQUARE/RECTANGLE give 4 corners; DISK/ELLIPSE give a
    ``sides``-gon whose area equals the ellipse's, so the emitted power is kept exactly and
    irradiance differs from the true disk only near its rim.
    """
    m = np.asarray(light.matrix, np.float64)
    sx, sy = (float(s) for s in light.size)
    half_x, half_y = m[:3, 0] * sx / 2, m[:3, 1] * sy / 2
    normal = np.cross(half_x, half_y)
    length = float(np.linalg.norm(normal))
    disk = light.shape in ('DISK', 'ELLIPSE')
    area = 4.0 * length * (math.pi / 4 if disk else 1.0)
    if not (area > 1e-12 and light.power > 0 and np.isfinite(m).all()):
        return None
    n = normal / length
    if np.dot(n, -m[:3, 2]) < 0:  # emission is along local -Z, whatever the handedness
        n = -n
    u = half_x / np.linalg.norm(half_x)
    v = np.cross(n, u)
    if disk:
        a = 2 * math.pi * (np.arange(sides) + 0.5) / sides
        # An inscribed k-gon of radius r has area k/2 r^2 sin(2 pi / k): scale to the ellipse's.
        grow = math.sqrt(math.pi / (sides / 2 * math.sin(2 * math.pi / sides)))
        local = grow * np.stack([np.cos(a), np.sin(a)], axis=1)
    else:
        local = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    polygon = m[:3, 3] + local[:, :1] * half_x + local[:, 1:] * half_y
    if np.dot(np.cross(polygon[1] - polygon[0], polygon[2] - polygon[0]), n) < 0:
        polygon = polygon[::-1]
    radiance = float(light.power) * AREA_RADIANCE_PER_WATT / area
    return LightFrame(m[:3, 3].copy(), u, v, n, np.ascontiguousarray(polygon), area, radiance,
                      disk, np.stack([half_x, half_y]))


def _lambert_sum(rx, ry, rz, nrm):
    """sum over polygon edges of theta * (a x b) . n / |a x b| for corner vectors r (K, N)
    per component (corners counter-clockwise about the light's normal), N points."""
    bx, by, bz = np.roll(rx, -1, axis=0), np.roll(ry, -1, axis=0), np.roll(rz, -1, axis=0)
    cx = ry * bz - rz * by
    cy = rz * bx - rx * bz
    cz = rx * by - ry * bx
    sin = np.sqrt(cx * cx + cy * cy + cz * cz)
    theta = np.arctan2(sin, rx * bx + ry * by + rz * bz)
    cn = cx * nrm[:, 0] + cy * nrm[:, 1] + cz * nrm[:, 2]
    ok = sin > 0
    return (np.where(ok, theta * cn / np.where(ok, sin, 1.0), 0.0)).sum(axis=0)


def polygon_form_factor(points, normals, polygon):
    """Lambert's polygon formula: (1/pi) * integral of cos(theta) over the solid angle of
    ``polygon`` seen from each point, with the polygon first clipped to the point's upper
    hemisphere (so polygons partly below the horizon are exact).

    points, normals: (N, 3); polygon: (K, 3) world corners, counter-clockwise seen from the
    points (any other winding gives the negative). Returns (N,) float64 in [0, 1].

    Points that see every corner above their horizon (nearly all, usually) take the plain
    formula on (K, N) component arrays; only the others go through the clipping below.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, np.float64).reshape(-1, 3)
    poly = np.asarray(polygon, np.float64)
    ff = np.empty(len(p))
    # In chunks whose (K, chunk) temporaries stay in cache: 4x faster for a 16-gon.
    chunk = max(256, 32768 // len(poly))
    for start in range(0, len(p), chunk):
        q, n = p[start:start + chunk], nrm[start:start + chunk]
        rx = poly[:, 0:1] - q[:, 0]
        ry = poly[:, 1:2] - q[:, 1]
        rz = poly[:, 2:3] - q[:, 2]
        above = ((rx * n[:, 0] + ry * n[:, 1] + rz * n[:, 2]) >= 0).all(axis=0)
        out = ff[start:start + chunk]
        if above.all():
            out[:] = -_lambert_sum(rx, ry, rz, n) / (2 * math.pi)
        else:
            out[above] = -_lambert_sum(rx[:, above], ry[:, above], rz[:, above],
                                       n[above]) / (2 * math.pi)
            out[~above] = _clipped_form_factor(q[~above], n[~above], poly)
    return np.clip(ff, 0.0, 1.0)


def _clipped_form_factor(p, nrm, polygon):
    """polygon_form_factor for points that see part of the polygon below their horizon."""
    r = np.asarray(polygon, np.float64)[None, :, :] - p[:, None, :]  # (N, K, 3)
    k = r.shape[1]
    d = np.einsum('nkc,nc->nk', r, nrm)
    r1, d1 = np.roll(r, -1, axis=1), np.roll(d, -1, axis=1)
    inside, inside1 = d >= 0, d1 >= 0
    cross = inside != inside1
    t = np.where(cross, d / np.where(cross, d - d1, 1.0), 0.0)
    # Sutherland-Hodgman against the tangent plane in fixed slots: slot 2i the corner i (if
    # above), slot 2i+1 where edge i crosses the plane. Empty slots repeat the previous kept
    # vertex, so they add zero-length edges, which contribute nothing.
    slots = np.empty((len(p), 2 * k, 3))
    slots[:, 0::2] = r
    slots[:, 1::2] = r + t[..., None] * (r1 - r)
    keep = np.empty((len(p), 2 * k), bool)
    keep[:, 0::2], keep[:, 1::2] = inside, cross
    idx = np.where(keep, np.arange(2 * k), -1)
    idx = np.maximum.accumulate(idx, axis=1)
    idx = np.where(idx < 0, idx[:, -1:], idx)  # leading empties repeat the last kept vertex
    none = idx[:, -1] < 0
    idx = np.maximum(idx, 0)
    a = np.take_along_axis(slots, idx[..., None], axis=1)
    b = np.roll(a, -1, axis=1)
    c = np.cross(a, b)
    sin = np.linalg.norm(c, axis=-1)
    theta = np.arctan2(sin, np.einsum('nkc,nkc->nk', a, b))
    term = np.where(sin > 0, theta * np.einsum('nkc,nc->nk', c, nrm) / np.where(sin > 0, sin, 1), 0)
    # Counter-clockwise about the emission normal n means clockwise seen from in front, hence -.
    ff = -term.sum(axis=1) / (2 * math.pi)
    return np.where(none, 0.0, ff)


def rect_irradiance(points, normals, light):
    """Exact unoccluded irradiance of a one-sided Lambertian area light, in DESIGN.md units
    (what Cycles' DIFFUSE direct bake with colour off gives for a white light of colour 1).

    points, normals: (N, 3) world positions (metres) and unit normals; light: a scene.Light of
    kind 'AREA' (or a LightFrame). Rectangles are exact; disks and ellipses use the 16-gon of
    ``light_frame``. Points behind the light's plane get 0. Returns (N,) float32; multiply by
    the light's colour.
    """
    frame = light if isinstance(light, LightFrame) else light_frame(light)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if frame is None:
        return np.zeros(len(points), np.float32)
    front = (points - frame.centre) @ frame.n > 0
    ff = polygon_form_factor(points[front], np.asarray(normals, np.float64).reshape(-1, 3)[front],
                             frame.polygon)
    out = np.zeros(len(points), np.float32)
    out[front] = frame.radiance * ff
    return out


# ----------------------------------------------------------------------------------------
# The slice stack: light-space grid and per-slab depth intervals of the occluders
# ----------------------------------------------------------------------------------------

@dataclass
class SliceStack:
    """One light's slices. Light space is ``frame``'s (u, v, w); the grid is square texels.

    depths:  (S,) float64 light-space depth w_s of each slice, metres, increasing; slab s
             (s >= 1) is [w_{s-1}, w_s]; slice 0 sees the whole light (nothing lies before it)
    origin:  (2,) light-space (u, v) of texel (0, 0)'s low corner, metres
    texel:   texel edge, metres; dims: (nx, ny)
    zrange:  the (zmin, zmax) of the occluders in each slab per texel, (EMPTY, -EMPTY) where
             there are none (slab 0 always): an (S, ny, nx, 2) float32 host array, or the device
             buffer of one (what ``build_stack`` makes; ``slab_array`` reads it back)
    vis:     device buffer of S*C planes of visibility in [0, 1] (C = regions^2 channels, one
             per part of the light), each ny rows of ``row_stride`` float32 with the texels at
             PADX.. (see cl/slices.cl), or None before propagate; ``stack_array`` reads it
    """

    frame: LightFrame
    depths: np.ndarray
    origin: np.ndarray
    texel: float
    dims: tuple
    zrange: object
    vis: object = None
    crosses_light: bool = False  # some occluder pierces the light's plane inside its footprint
    regions: int = 1  # the light is split into regions x regions parts, a channel each
    occupancy: object = None  # device bits, one per texel per slab: occupied (propagate makes it)

    @property
    def delta(self):
        return float(self.depths[1] - self.depths[0])

    @property
    def row_stride(self):
        return row_stride(self.dims[0])

    def texel_coords(self, light_points):
        """(N, 3) light-space points -> (N, 3) float32 (x, y, slice) as the lookup kernel reads
        them: centre-based texel coordinates and a fractional slice index."""
        q = np.asarray(light_points, np.float64)
        x = (q[:, 0] - self.origin[0]) / self.texel - 0.5
        y = (q[:, 1] - self.origin[1]) / self.texel - 0.5
        z = (q[:, 2] - self.depths[0]) / self.delta
        return np.stack([x, y, z], axis=1).astype(np.float32)

    def release(self):
        """Give back the device buffers (visibility, slabs, occupancy) to the buffer pool."""
        for name in ('vis', 'occupancy', 'zrange'):
            buf = getattr(self, name)
            if isinstance(buf, cl.MemoryObjectHolder):
                _recycle(buf)
                setattr(self, name, None)


# Device buffers are kept for reuse between bakes (same context and size): a fresh one costs
# its page faults on first touch, about 30 % of a 64 x 256^2 bake on PoCL's CPU device.
_POOL = {}  # (context pointer, bytes) -> free READ_WRITE buffers
POOL_LIMIT = 512 << 20  # bytes kept at most; beyond, buffers are released


def _device_buffer(ctx, nbytes):
    free = _POOL.get((ctx.int_ptr, int(nbytes)))
    return free.pop() if free else cl.Buffer(ctx, cl.mem_flags.READ_WRITE, int(nbytes))


def _recycle(buf):
    kept = sum(b.size for bufs in _POOL.values() for b in bufs)
    if buf.flags != cl.mem_flags.READ_WRITE or kept + buf.size > POOL_LIMIT:
        buf.release()
    else:
        _POOL.setdefault((buf.context.int_ptr, buf.size), []).append(buf)


def row_stride(nx):
    """Floats per stored row of a visibility plane: the texels rounded up to whole W-blocks,
    and PADX replicated edge columns on each side (cl/slices.cl)."""
    return PADX + W * (-(-int(nx) // W)) + PADX


def lookup_points(frame, points, normals, texel, delta, normal_bias=2.0, depth_bias=1.0):
    """Where each receiver reads the stack, in light space (N, 3) float64.

    A receiver's own surface lies in the slab it sits in, so the slice just behind it is dark;
    read ``normal_bias`` texels out along the normal (clear of the conservatively rasterised
    texel of its own surface) and then ``depth_bias`` slice spacings back along the line to the
    light's centre (clear of its own slab). This ignores occluders nearer than about that to the
    receiver: contact shadows start a slice or two from the contact.
    """
    q = frame.to_light(np.asarray(points, np.float64) +
                       normal_bias * texel * np.asarray(normals, np.float64))
    alpha = np.clip(depth_bias * delta / np.maximum(q[:, 2], 1e-12), 0.0, 1.0)
    return q * (1.0 - alpha)[:, None]


def fit_stack(frame, light_tris, lit_points, slice_count, slice_res):
    """Depths and grid of a stack. light_tris: (T, 3, 3) light-space occluder corners;
    lit_points: (M, 3) light-space points that must lie inside (lookups of lit receivers).
    Returns (depths (S,), origin (2,), texel, (nx, ny)).

    Laterally the grid covers the lit points and the light itself: every ray from a receiver
    to the light stays within their convex hull, so that is all the occluders that matter, and
    the widest penumbra is inside it. In depth the slices run from the nearest occluder (there
    is nothing to trace before it) to the farthest occluder or lit point.
    """
    poly = frame.to_light(frame.polygon)
    uv = np.concatenate([lit_points[:, :2], poly[:, :2]])
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    extent = float((hi - lo).max())
    scale = max(extent, float(np.abs(lit_points[:, 2]).max(initial=0.0)), 1e-6)
    texel = max(extent, 1e-6 * scale) / (slice_res - 2)  # one texel of margin on each side
    dims = np.minimum(np.ceil((hi - lo) / texel - 1e-9).astype(int) + 2, slice_res)
    dims = np.maximum(dims, 2)
    origin = (lo + hi) / 2 - dims * texel / 2
    w = light_tris[..., 2].reshape(-1)
    in_front = light_tris[..., 2].max(axis=1) > 0
    w0 = max(0.0, float(light_tris[in_front][..., 2].min(initial=np.inf))) if in_front.any() else 0.0
    w1 = max(float(w.max(initial=0.0)), float(lit_points[:, 2].max(initial=0.0)))
    w0 = min(w0, w1)
    span = max(w1 - w0, 1e-6 * scale)
    depths = w0 + span * np.arange(slice_count) / (slice_count - 1)
    return depths, origin, float(texel), (int(dims[0]), int(dims[1]))


def _slab_buffers(queue, program, light_tris, depths, origin, texel, dims, slab_stride=1,
                  slab_phase=0, zr=None, want_inside=False):
    """Rasterise on the device into zr (a zrange buffer (S, ny, nx) float2, made when None):
    only slabs k % slab_stride == slab_phase (a partial update; the others keep what zr
    held). Returns (zr, inside buffer (S, ny, nx) uint8 or None). light_tris: (T, 3, 3)
    light-space corners (u, v, w), metres."""
    ctx = queue.context
    nx, ny = dims
    s_count = len(depths)
    plane = nx * ny
    slab_stride = max(1, int(slab_stride))
    slab_phase = int(slab_phase) % slab_stride
    tris = np.asarray(light_tris, np.float64).reshape(-1, 3, 3)
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    facing = np.where(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0, 1.0, -1.0)  # +1: faces the light
    corners = np.empty((len(tris), 3, 4), np.float32)
    corners[..., 0] = (tris[..., 0] - origin[0]) / texel
    corners[..., 1] = (tris[..., 1] - origin[1]) / texel
    corners[..., 2] = tris[..., 2]
    corners[..., 3] = facing[:, None]
    # Texel boxes, widened past the kernel's 1e-4-texel tolerance, clipped to the grid.
    lo = np.floor(corners[..., :2].min(axis=1) - 1e-3).astype(np.int64)
    hi = np.floor(corners[..., :2].max(axis=1) + 1e-3).astype(np.int64)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [nx - 1, ny - 1])
    keep = np.all(lo <= hi, axis=1) & (tris[..., 2].max(axis=1) >= depths[0]) & \
        (tris[..., 2].min(axis=1) <= depths[-1])
    corners, lo, hi = corners[keep], lo[keep], hi[keep]
    tiles = ((hi - lo) // 8 + 1).prod(axis=1)
    count = int(tiles.sum())
    empty = np.array([EMPTY, -EMPTY], np.float32)
    if zr is None:
        zr = _device_buffer(ctx, 8 * s_count * plane)
    if slab_stride == 1:
        cl.enqueue_fill_buffer(queue, zr, empty, 0, 8 * s_count * plane)
    else:
        for k in range(slab_phase, s_count, slab_stride):
            cl.enqueue_fill_buffer(queue, zr, empty, 8 * plane * k, 8 * plane)
    counts = _device_buffer(ctx, 4 * plane)
    cl.enqueue_fill_buffer(queue, counts, np.int32(0), 0, 4 * plane)
    keys = _device_buffer(ctx, 4 * MAX_CROSSINGS * plane)
    depth_buf = upload(ctx, np.asarray(depths, np.float32))
    pooled, temps = [counts, keys], [depth_buf]
    slabs = (np.int32(slab_stride), np.int32(slab_phase))
    if count:
        owner = np.repeat(np.arange(len(tiles)), tiles)
        local = np.arange(count) - np.repeat(np.cumsum(tiles) - tiles, tiles)
        pairs = np.stack([owner, local], axis=1).astype(np.int32)
        boxes = np.concatenate([lo, hi], axis=1).astype(np.int32)
        bufs = [upload(ctx, corners), upload(ctx, boxes), upload(ctx, pairs)]
        temps += bufs
        program.raster(queue, padded(count), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2],
                       np.int32(count), depth_buf, np.int32(s_count), np.int32(nx),
                       np.int32(ny), *slabs, zr, counts, keys)
    if want_inside:
        inside = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, s_count * plane)
        cl.enqueue_fill_buffer(queue, inside, np.uint8(0), 0, s_count * plane)
    else:
        inside = _device_buffer(ctx, 1)
        pooled.append(inside)
    program.raster_finish(queue, padded(plane), (LOCAL_SIZE,), zr, counts, keys, depth_buf,
                          np.int32(s_count), np.int32(nx), np.int32(ny), *slabs, inside,
                          np.int32(want_inside))
    queue.finish()
    for buf in temps:
        buf.release()
    for buf in pooled:
        _recycle(buf)
    return zr, (inside if want_inside else None)


def rasterise_slabs(queue, program, light_tris, depths, origin, texel, dims):
    """Front and back depth of the occluders in every slab, per texel, from the triangles
    (OpenCL kernels 'raster' and 'raster_finish'; tests/reference.py has them in numpy).

    light_tris: (T, 3, 3) light-space corners (u, v, w). Returns host arrays (zrange
    (S, ny, nx, 2) float32, inside (S, ny, nx) bool: texel centre of slice s inside a solid).

    Conservative: a triangle touching a texel anywhere (within 1e-4 texel) counts there, with
    the exact depth range it has over the texel's square, so every surface point lies in its
    texel's [zmin, zmax] of the slab it is in, edge-on walls included.

    Why triangles and not the SDF volume: slices are aligned to the light, not the world grid,
    and a 128^3 voxel volume is 2-4x coarser than a 256^2 slice, which would blur exactly the
    sharp contact shadows this technique is for; triangles give every slice its own exact,
    conservative footprint, edge-on walls and occluders thinner than a slab included.

    Slices inside geometry (the talk's warning): a slab wholly inside a solid has no surface in
    it, so surfaces alone would let light through. Each texel column's crossings (at texel
    centres; the first MAX_CROSSINGS of them) are sorted by depth; a slice plane is inside when the nearest crossing before it
    faces the light (an entry) and the nearest after it faces away (an exit). Unlike a winding
    count this stays right with open meshes (a floor plane, a table top) in the column; a slab
    that starts or ends inside then extends its interval to that slice.
    """
    zr, inside = _slab_buffers(queue, program, light_tris, depths, origin, texel, dims,
                               want_inside=True)
    nx, ny = dims
    zrange = np.empty((len(depths), ny, nx, 2), np.float32)
    flags = np.empty((len(depths), ny, nx), np.uint8)
    cl.enqueue_copy(queue, zrange, zr)
    cl.enqueue_copy(queue, flags, inside)
    _recycle(zr)
    inside.release()
    return zrange, flags.astype(bool)


def build_stack(queue, program, frame, light_tris, lit_points, slice_count=64, slice_res=256,
                old=None, stride=1, phase=0):
    """The geometry of one light's stack (slabs on the device; ``propagate`` makes ``vis``).

    frame: LightFrame; light_tris: (T, 3, 3) light-space occluder corners (T may be 0);
    lit_points: (M, 3) light-space lookup points of the receivers the light reaches.
    old: the light's previous SliceStack or None. When it has the same grid and slice count,
    its visibility and slab buffers move to the new stack (no new allocation); then with
    ``stride`` > 1 (a partial update) only the slabs s % stride == phase % stride are
    rasterised again, the ones the partial propagate reads. Returns (stack, partial: whether
    only those slabs were made).
    """
    if slice_count < 2 or slice_res < 4:
        raise ValueError("Irradiance slices need at least 2 slices of 4 x 4 texels")
    tris = np.asarray(light_tris, np.float64).reshape(-1, 3, 3)
    depths, origin, texel, dims = fit_stack(frame, tris, lit_points, slice_count, slice_res)
    poly = frame.to_light(frame.polygon)[:, :2]
    pierce = (tris[..., 2].min(axis=1) < 0) & (tris[..., 2].max(axis=1) > 0) & \
        np.all(tris[..., :2].max(axis=1) >= poly.min(axis=0), axis=1) & \
        np.all(tris[..., :2].min(axis=1) <= poly.max(axis=0), axis=1)
    stack = SliceStack(frame, depths, origin, texel, dims, None, crosses_light=bool(pierce.any()))
    reuse = (old is not None and old.dims == dims and len(old.depths) == len(depths) and
             isinstance(old.zrange, cl.MemoryObjectHolder) and old.occupancy is not None)
    partial = reuse and stride > 1 and old.vis is not None
    zr = None
    if reuse:  # the buffers are the right size: keep them (no allocation, no page faults)
        stack.vis, stack.regions, stack.occupancy, zr = old.vis, old.regions, old.occupancy, old.zrange
        old.vis = old.occupancy = old.zrange = None
    if not partial:
        stride, phase = 1, 0
    stack.zrange, _ = _slab_buffers(queue, program, tris, depths, origin, texel, dims, stride,
                                    phase, zr)
    _occupancy_bits(queue, program, stack, stride, phase, always=True)
    return stack, partial


def slab_array(queue, stack):
    """The stack's slabs as an (S, ny, nx, 2) float32 host array (tests, debugging)."""
    if isinstance(stack.zrange, np.ndarray):
        return stack.zrange
    nx, ny = stack.dims
    out = np.empty((len(stack.depths), ny, nx, 2), np.float32)
    cl.enqueue_copy(queue, out, stack.zrange)
    return out


def light_samples(frame, stack, per_region, grid, slice_index, pattern='HAMMERSLEY'):
    """(grid*grid*per_region, 2) float32 stratified points on the light, in the stack's texel
    units, region-major: region (gx, gy) of a grid x grid split of the light's parameter
    square gets per_region points. An array of slice indices gives one such set per index
    (shape index.shape + (grid*grid*per_region, 2)).

    Within a region: Hammersley points ((k + 1/2)/R, radical inverse of k), shifted per slice
    by a fixed irrational step (toroidally within the region), so successive slices use
    different but fixed points: deterministic (no flicker), and the slices' blurs do not stack
    up aligned. The square maps to the parallelogram of the light's axes; disks go through
    Shirley's concentric map, which keeps areas, so regions stay equal in area.
    ``pattern='GRID'`` instead puts the points on a regular grid of ceil(sqrt(R)) columns,
    the same for every slice (the talk's block of rays).
    """
    k = np.arange(per_region)
    index = np.asarray(slice_index, np.float64)
    if pattern == 'GRID':
        cols = int(np.ceil(np.sqrt(per_region)))
        rows = -(-per_region // cols)
        xi = np.stack([(k % cols + 0.5) / cols, (k // cols + 0.5) / rows], axis=1)
        xi = np.broadcast_to(xi, index.shape + xi.shape)
    else:
        bits = k.astype(np.uint32)
        rad = np.zeros(per_region)
        scale = 0.5
        while bits.any():
            rad += scale * (bits & 1)
            bits >>= 1
            scale *= 0.5
        xi = np.stack([(k + 0.5) / per_region, rad + 0.5 / per_region], axis=1)
        xi = (xi + index[..., None, None] * np.array([0.7548776662466927, 0.5698402909980532])) % 1.0
    gy, gx = np.divmod(np.arange(grid * grid), grid)
    cell = np.stack([gx, gy], axis=1)[:, None, :]
    p = 2 * ((cell + xi[..., None, :, :]) / grid).reshape(index.shape + (-1, 2)) - 1
    if frame.disk:
        a, b = p[..., 0], p[..., 1]
        big = np.abs(a) > np.abs(b)
        r = np.where(big, a, b)
        phi = np.where(big, (np.pi / 4) * b / np.where(a == 0, 1, a),
                       np.pi / 2 - (np.pi / 4) * a / np.where(b == 0, 1, b))
        p = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    # Light space of centre + p0 * axis0 + p1 * axis1: the axes' (u, v) components.
    axes_uv = np.stack([frame.axes @ frame.u, frame.axes @ frame.v], axis=1)  # (2, 2)
    uv = p @ axes_uv  # the centre is the light-space origin
    return ((uv - stack.origin) / stack.texel).astype(np.float32)


def _occupancy_bits(queue, program, stack, stride=1, phase=0, always=False):
    """Upload a host zrange if need be, and make the slabs' occupancy bits (one per texel)
    if there are none (or ``always``): slabs s % stride == phase only, when there were."""
    ctx = queue.context
    nx, ny = stack.dims
    s_count = len(stack.depths)
    if isinstance(stack.zrange, np.ndarray):
        stack.zrange = upload(ctx, np.asarray(stack.zrange, np.float32))
    words = s_count * ny * (-(-nx // 32))
    if stack.occupancy is None:
        stack.occupancy = _device_buffer(ctx, 4 * words)
        stride, phase = 1, 0
    elif not always:
        return
    program.occupancy(queue, padded(words), (LOCAL_SIZE,), stack.zrange, np.int32(nx),
                      np.int32(ny), np.int32(s_count), np.int32(stride),
                      np.int32(phase % stride), stack.occupancy)


def propagate(queue, program, stack, rays=16, phase=0, stride=1, regions=2,
              pattern='HAMMERSLEY'):
    """Carry visibility through ``stack`` from the light outward, on the device.

    rays: rays per texel, spread over regions x regions equal parts of the light (rounded up
    to a multiple of their count); each part keeps its own visibility channel, because
    averaging a ray's continuation over the whole light ("zoom and blur" with one channel)
    turns each penumbra's linear ramp into a narrower bell-shaped one (it convolves many small
    boxes, whose widths add only in quadrature); per-part channels keep which side of the light
    a ray came from. regions=1 is the talk's single channel.

    A ray is blocked when it touches an occupied texel of the slab at a depth inside that
    texel's [zmin, zmax]; every texel it crosses is tested once, exactly. Where a block of texels
    has no occupied texel within reach of any of its rays (most of a slab), each region's
    rays are all unblocked and land close together: one read where their mean lands stands
    for them (cl/slices.cl, propagate_fast).

    Refreshes slices s >= 1 with s % stride == phase % stride (stride 1: all), in order, each
    reading slice s-1 as it is now; a stale stack (another light position) can thus be brought
    up to date a fraction per call, as the talk's demo does a quarter per frame. A stack with
    no ``vis`` of this shape gets one (all ones) and a full update. Returns the stack.
    """
    ctx = queue.context
    nx, ny = stack.dims
    s_count = len(stack.depths)
    plane = stack.row_stride * ny
    channels = regions * regions
    per_region = max(1, -(-int(rays) // channels))
    size = 4 * s_count * channels * plane
    if stack.vis is None or stack.vis.size != size or stack.regions != regions:
        if stack.vis is not None:
            _recycle(stack.vis)
        stack.vis = _device_buffer(ctx, size)
        # Slice 0 sees the whole light; a full update writes every other slice.
        cl.enqueue_fill_buffer(queue, stack.vis, np.float32(1.0), 0, 4 * channels * plane)
        stride, phase = 1, 0
    stack.regions = regions
    stride = max(1, int(stride))
    todo = [s for s in range(1, s_count) if s % stride == phase % stride]
    if not todo:
        return stack
    _occupancy_bits(queue, program, stack)
    samples = light_samples(stack.frame, stack, per_region, regions, np.array(todo), pattern)
    bounds = np.concatenate([samples.min(axis=1), samples.max(axis=1)], axis=1)
    means = samples.reshape(len(todo), channels, per_region, 2).mean(axis=2)
    samples_buf, bounds_buf = upload(ctx, samples), upload(ctx, bounds.astype(np.float32))
    means_buf = upload(ctx, means.astype(np.float32))
    blocks = -(-nx // W)
    items = padded(-(-blocks // 2) * ny)  # pairs of blocks
    for n, s in enumerate(todo):
        program.propagate(queue, items, (LOCAL_SIZE,), stack.vis, stack.zrange,
                          stack.occupancy, samples_buf, means_buf, bounds_buf, np.int32(channels),
                          np.int32(per_region), np.int32(n * channels * per_region),
                          np.int32(n), np.int32(s), np.int32(nx), np.int32(ny),
                          np.int32(stack.row_stride), np.float32(stack.depths[s]),
                          np.float32(stack.delta))
    queue.finish()
    for buf in (samples_buf, means_buf, bounds_buf):
        buf.release()
    return stack


def stack_visibility(queue, program, stack, coords, scale=None, blur=0.0):
    """Trilinear visibility of the stack at (N, 3) float32 ``coords`` (from texel_coords),
    times ``scale`` (N,) if given; ``blur`` > 0 box-filters it over that many texels (four
    taps). Returns (N,) float32."""
    ctx = queue.context
    n = len(coords)
    nx, ny = stack.dims
    packed = np.empty((max(n, 1), 4), np.float32)
    packed[:n, :3] = coords
    packed[:n, 3] = 1.0 if scale is None else scale
    coords_buf = upload(ctx, packed)
    out_buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 4 * max(n, 1))
    program.lookup(queue, padded(n), (LOCAL_SIZE,), stack.vis, coords_buf, np.int32(n),
                   np.int32(nx), np.int32(ny), np.int32(stack.row_stride),
                   np.int32(len(stack.depths)), np.int32(stack.regions ** 2), np.float32(blur),
                   out_buf)
    out = np.empty(n, np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    coords_buf.release()
    out_buf.release()
    return out


def stack_array(queue, stack):
    """The stack's visibility as an (S, C, ny, nx) float32 host array, C = regions^2
    channels (tests, debugging)."""
    nx, ny = stack.dims
    c = stack.regions ** 2
    out = np.empty((len(stack.depths), c, ny, stack.row_stride), np.float32)
    cl.enqueue_copy(queue, out, stack.vis)
    return np.ascontiguousarray(out[..., PADX:PADX + nx])


def _light_name(light, index):
    return f"'{light.name}'" if light.name else f"#{index + 1}"


def bake_slices(queue, program, triangles, points, normals, lights, slice_count=64,
                slice_res=256, rays=16, phase=0, stride=1, cache=None, normal_bias=2.0,
                depth_bias=1.0, regions=2, timings=None, shadow_blur=0.0,
                pattern='HAMMERSLEY'):
    """Direct light of every area light in ``lights`` with irradiance-slice shadows.

    queue: pyopencl CommandQueue; program: ``clctx.build_program(ctx, 'slices')``;
    triangles: (T, 3, 3) world occluder corners, metres (T may be 0); points, normals: (N, 3)
    receivers and their unit normals; lights: scene.Light objects (only kind 'AREA' is used).
    slice_count slices of at most slice_res x slice_res texels per light, ``rays`` rays per
    texel. phase/stride: refresh only slices s % stride == phase (needs ``cache``, a dict the
    caller keeps between calls; it maps light index -> SliceStack; a stack whose shape changed
    is rebuilt in full). regions: the light is split into regions x regions parts with a
    visibility channel each (see propagate). Measured against Cycles on the benchmark's box
    (64 slices of 256^2, 16 rays, which 3 x 3 rounds up to 18): relative RMSE 0.017 for the
    default 2 x 2 in 97 ms, 0.011 for 3 x 3 in 130 ms, 0.011 for 4 x 4 in 210 ms.
    normal_bias (texels), depth_bias (slices): see lookup_points.
    ``timings`` (a dict) gets 'slices_geometry' (fit and rasterise), 'slices_propagate' and
    'slices_shade' (unoccluded irradiance and the stack lookup) seconds.
    shadow_blur: texels of box filter on the visibility lookup (0: bilinear only).
    pattern: the rays' points on the light, 'HAMMERSLEY' (stratified, shifted per slice) or
    'GRID' (the same regular grid for every slice, like the talk's 4 x 4 block); both are
    deterministic, so bakes do not flicker.

    Returns (colors (N, 3) float32 in DESIGN.md units: sum over lights of visibility x
    rect_irradiance x colour; warnings: list of strings for the operator's report). Cost is
    linear in the number of area lights.
    """
    timings = {} if timings is None else timings
    for key in ('slices_geometry', 'slices_propagate', 'slices_shade'):
        timings.setdefault(key, 0.0)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    normals = np.asarray(normals, np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    colors = np.zeros((len(points), 3), np.float32)
    warnings = []
    others = [light for light in lights if light.kind != 'AREA']
    if others:
        kinds = sorted({light.kind.lower() for light in others})
        warnings.append(f"{len(others)} {'/'.join(kinds)} light(s) ignored: irradiance slices "
                        "only handle area lights")
    for index, light in enumerate(lights):
        if light.kind != 'AREA':
            continue
        name = _light_name(light, index)
        t0 = time.perf_counter()
        frame = light_frame(light)
        if frame is None:
            warnings.append(f"Area light {name} has no area or no power; it adds no light")
            continue
        irradiance = rect_irradiance(points, normals, frame)
        lit = irradiance > 0
        t1 = time.perf_counter()
        timings['slices_shade'] += t1 - t0
        if not lit.any():
            warnings.append(f"Area light {name} faces away from every receiver; it adds no light")
            continue
        # The stack's texel and slice spacing depend on the fit; fit once without the biases
        # to learn them, then fit to the biased lookup points.
        probe = frame.to_light(points[lit])
        tris_l = frame.to_light(triangles)
        depths, _, texel, _ = fit_stack(frame, tris_l, probe, slice_count, slice_res)
        delta = float(depths[1] - depths[0])
        look = lookup_points(frame, points[lit], normals[lit], texel, delta, normal_bias,
                             depth_bias)
        old = cache.get(index) if cache is not None else None
        if old is not None and old.regions != regions:
            old.release()  # another channel count: a full update
            old = None
        stack, _ = build_stack(queue, program, frame, tris_l, np.concatenate([probe, look]),
                               slice_count, slice_res, old, stride, phase)
        if stack.crosses_light:
            warnings.append(f"Area light {name} intersects geometry: shadows near it are "
                            "approximate")
        if old is not None:
            old.release()
        t2 = time.perf_counter()
        propagate(queue, program, stack, rays, phase, stride, regions, pattern)
        t3 = time.perf_counter()
        # Recompute the lookups against the final stack (its texel/delta may differ slightly
        # from the probe fit because the lookup points widened it).
        look = lookup_points(frame, points[lit], normals[lit], stack.texel, stack.delta,
                             normal_bias, depth_bias)
        coords = stack.texel_coords(look)
        nx, ny = stack.dims
        outside = ((coords[:, 0] < -0.5) | (coords[:, 0] > nx - 0.5) | (coords[:, 1] < -0.5) |
                   (coords[:, 1] > ny - 0.5) | (coords[:, 2] > len(stack.depths) - 1 + 1e-3))
        if outside.any():
            warnings.append(f"{int(outside.sum())} receivers lie outside area light {name}'s "
                            "slices; they read its nearest edge")
        shaded = stack_visibility(queue, program, stack, coords, irradiance[lit], shadow_blur)
        colors[lit] += shaded[:, None] * np.asarray(light.color, np.float32)
        t4 = time.perf_counter()
        timings['slices_geometry'] += t2 - t1
        timings['slices_propagate'] += t3 - t2
        timings['slices_shade'] += t4 - t3
        if cache is not None:
            cache[index] = stack
        else:
            stack.release()
    return colors, warnings
