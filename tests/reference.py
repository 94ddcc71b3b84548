"""Numpy references for the OpenCL kernels, and the comparison helper the engine tests use.

A failing comparison writes actual and expected arrays to out/test-failures/<name>.npz so
they can be looked at; tolerances are stated where each test calls ``compare``.
"""

import functools
from pathlib import Path

import numpy as np

from volume_gi_addon import Engine
from volume_gi_addon.scene import sun_irradiance
from volume_gi_addon.slices.sampling import concentric
from volume_gi_addon.viewvol.lights import pack_lights

FAILURES = Path(__file__).resolve().parent.parent / 'out' / 'test-failures'


@functools.lru_cache(maxsize=None)
def engine():
    """One engine (OpenCL context and built programs) for the whole test session."""
    return Engine()


def compare(name, actual, expected, max_abs, mean_abs=None, mask=None):
    """Assert |actual - expected| <= max_abs everywhere (and its mean <= mean_abs)."""
    actual, expected = np.asarray(actual, np.float64), np.asarray(expected, np.float64)
    err = np.abs(actual - expected)
    if mask is not None:
        err = err[mask]
    worst, mean = float(err.max(initial=0.0)), float(err.mean()) if err.size else 0.0
    ok = worst <= max_abs and (mean_abs is None or mean <= mean_abs)
    if not ok:
        FAILURES.mkdir(parents=True, exist_ok=True)
        np.savez(FAILURES / f'{name}.npz', actual=actual, expected=expected)
    assert ok, (f"{name}: max error {worst:.3g} (bound {max_abs:.3g}), mean {mean:.3g} "
                f"(bound {mean_abs}); arrays in {FAILURES / name}.npz")
    return worst, mean


def closest_on_triangles(p, tris):
    """Closest points of triangles to points, brute force: p (P, 3), tris (T, 3, 3) ->
    (P, T, 3). Projects onto the plane, falls back to the closest point of the 3 edges."""
    p = p[:, None, :]
    a, b, c = (tris[None, :, i, :] for i in range(3))
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    q = p - np.sum((p - a) * n, axis=-1, keepdims=True) * n
    inside = np.ones(q.shape[:2], bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.sum(np.cross(v - u, q - u) * n, axis=-1) >= 0
    best = q.copy()
    best_d = np.where(inside, np.linalg.norm(p - q, axis=-1), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.sum((p - u) * e, axis=-1) / np.sum(e * e, axis=-1), 0, 1)[..., None]
        r = u + t * e
        d = np.linalg.norm(p - r, axis=-1)
        closer = (d < best_d) & ~inside
        best[closer], best_d[closer] = r[closer], d[closer]
    return best


def unsigned_distance(points, tris):
    """(P,) exact distance from each point to the nearest triangle, brute force."""
    out = np.empty(len(points))
    for s in range(0, len(points), 2048):
        q = closest_on_triangles(points[s:s + 2048], tris)
        out[s:s + 2048] = np.linalg.norm(points[s:s + 2048, None] - q, axis=-1).min(axis=1)
    return out


def _neighbours(volume, fill):
    """The volume shifted by one voxel along +-x, +-y, +-z, ``fill`` where a shift comes in
    from beyond its edge: each voxel's six neighbours, in turn."""
    for axis in range(3):
        for shift in (1, -1):
            moved = np.roll(volume, shift, axis=axis)
            idx = [slice(None)] * 3
            idx[axis] = 0 if shift == 1 else -1
            moved[tuple(idx)] = fill
            yield moved


def flood_labels(blocked):
    """0 enclosed, 1 blocked, 2 reachable from the border through unblocked 6-neighbours."""
    outside = np.zeros_like(blocked)
    border = np.zeros_like(blocked)
    for axis in range(3):
        idx = [slice(None)] * 3
        for end in (0, -1):
            idx[axis] = end
            border[tuple(idx)] = True
    outside = border & ~blocked
    while True:
        grown = outside.copy()
        for moved in _neighbours(outside, False):
            grown |= moved
        grown &= ~blocked
        if (grown == outside).all():
            break
        outside = grown
    return np.where(blocked, 1, np.where(outside, 2, 0))


def downsample(fine, h):
    """One pyramid level from the one below, as the kernel does: tent 1 3 3 1 per axis over
    fine voxels 2j-1 .. 2j+2, taps past the border = edge value - distance past it.
    fine: (nz, ny, nx, C) array indexed [z, y, x]; h: fine voxel size."""
    nz, ny, nx = fine.shape[:3]
    cz, cy, cx = -(-nz // 2), -(-ny // 2), -(-nx // 2)
    w = np.array([1, 3, 3, 1], float) / 8
    out = np.zeros((cz, cy, cx, fine.shape[3]))
    taps = [np.arange(n)[:, None] * 2 - 1 + np.arange(4)[None, :] for n in (cz, cy, cx)]
    for k in range(4):
        for j in range(4):
            for i in range(4):
                z, y, x = taps[0][:, k], taps[1][:, j], taps[2][:, i]
                zc, yc, xc = np.clip(z, 0, nz - 1), np.clip(y, 0, ny - 1), np.clip(x, 0, nx - 1)
                past = h * np.sqrt((z - zc)[:, None, None] ** 2 + (y - yc)[None, :, None] ** 2
                                   + (x - xc)[None, None, :] ** 2)
                out += w[k] * w[j] * w[i] * (fine[np.ix_(zc, yc, xc)] - past[..., None])
    return out


def sample_level(level, grid, lv, p):
    """Trilinear read of one pyramid level (nz, ny, nx, C) at world points p (P, 3), with the
    kernel's extrapolation beyond the grid."""
    origin, upper = np.array(grid.origin), np.array(grid.upper)
    pc = np.clip(p, origin, upper)
    hl = grid.h * 2 ** lv
    dims = np.array(level.shape[2::-1])
    u = np.clip((pc - origin) / hl - 0.5, 0, dims - 1)
    i0 = np.minimum(np.floor(u).astype(int), dims - 1)
    i1 = np.minimum(i0 + 1, dims - 1)
    f = u - i0
    out = 0
    for cz in (0, 1):
        for cy in (0, 1):
            for cx in (0, 1):
                wgt = ((f[:, 0] if cx else 1 - f[:, 0]) * (f[:, 1] if cy else 1 - f[:, 1])
                       * (f[:, 2] if cz else 1 - f[:, 2]))
                ix = np.where([cx, cy, cz], i1, i0)
                out = out + wgt[:, None] * level[ix[:, 2], ix[:, 1], ix[:, 0]]
    return out - np.linalg.norm(p - pc, axis=1)[:, None]


def sky_visibility(levels, grid, points, normals, s):
    """The sky_trace kernel in numpy: levels is a list of (nz, ny, nx, 4) arrays. Returns
    (N, 4): red, green, blue, then the plain SDF's."""
    h = grid.h
    P = points + s.normal_offset * h * normals
    axis = normals + np.array([0, 0, s.sky_skew])
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(length > 1e-4, axis / np.maximum(length, 1e-30), normals)
    x, y, z = axis.T
    sgn = np.where(z >= 0, 1.0, -1.0)
    a = -1 / (sgn + z)
    b = x * y * a
    T = np.stack([1 + sgn * x * x * a, sgn * b, -sgn * x], axis=1)
    B = np.stack([b, sgn + y * y * a, -y], axis=1)
    cc = np.cos(np.radians(s.cone_angle))
    sc = np.sqrt(max(0.0, 1 - cc * cc))
    total, weight = np.zeros((len(points), 4)), np.zeros((len(points), 1))
    for c in range(s.cones):
        if c == 0:
            d = axis
        else:
            phi = 2 * np.pi * (c - 1) / (s.cones - 1)
            d = cc * axis + sc * (np.cos(phi) * T + np.sin(phi) * B)
        facing = np.sum(d * normals, axis=1, keepdims=True)
        excess = np.zeros((len(points), 4))
        for i in range(s.steps):
            di = s.d0 * 2 ** i
            lv = min(i, len(levels) - 1)
            v = sample_level(levels[lv], grid, lv, P + di * h * d)
            excess += np.maximum(v / h + s.normal_offset + di * facing, 0)
        use = facing > 0
        total += np.where(use, facing * np.exp(-s.k * excess), 0)
        weight += np.where(use, facing, 0)
    start = sample_level(levels[0], grid, 0, P)
    contact = np.exp(-4.0 * np.maximum(start / h + s.normal_offset, 0))
    return np.where(weight > 0, contact * total / np.maximum(weight, 1e-30), 0)


def cone_frame(n):
    """The kernels' frame_of: (t, b) about unit n (Duff et al. 2017)."""
    x, y, z = n
    sgn = 1.0 if z >= 0 else -1.0
    a = -1 / (sgn + z)
    b = x * y * a
    return np.array([1 + sgn * x * x * a, sgn * b, -sgn * x]), np.array([b, sgn + y * y * a, -y])


def receiver_hash(r):
    """cl/common.h's receiver_hash of a receiver's index, as an int."""
    mask = 0xFFFFFFFF
    h = (int(r) * 0x9E3779B9) & mask
    h ^= h >> 16
    h = (h * 0x7FEB352D) & mask
    h ^= h >> 15
    h = (h * 0x846CA68B) & mask
    return h ^ (h >> 16)


def cone_directions(r, n, cones):
    """The traced model's (cones, 3) cone axes about unit n of receiver r (its index): the
    spiral turned and its strata shifted by receiver_hash(r)."""
    t_axis, b_axis = cone_frame(n)
    c = np.arange(cones)
    h = receiver_hash(r)
    turn = (h >> 8) * (6.28318531 / 16777216.0)
    u, phi = (c + (h & 255) / 256.0) / cones, 2.39996322973 * c + turn
    return (np.sqrt(u)[:, None] * (np.cos(phi)[:, None] * t_axis + np.sin(phi)[:, None] * b_axis)
            + np.sqrt(1 - u)[:, None] * n)


def line_hits(origin, d, tris, bary_eps=1e-5):
    """Where the line origin + s d meets each triangle of ``tris`` ((T, 3, 3) float64):
    (s, inside), inside where it meets it within ``bary_eps`` of its edges (the kernels'
    line_hits, cl/bvh.h, against every triangle)."""
    a, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    pv = np.cross(d, e2)
    det = np.einsum('ij,ij->i', e1, pv)
    ok = det != 0
    det = np.where(ok, det, 1.0)
    tv = origin - a
    qv = np.cross(tv, e1)
    u, v = np.einsum('ij,ij->i', tv, pv) / det, (qv @ d) / det
    s = np.einsum('ij,ij->i', e2, qv) / det
    return s, ok & (u >= -bary_eps) & (v >= -bary_eps) & (u + v <= 1 + bary_eps)


def ray_hits(origin, d, tris, touch, reach=np.inf):
    """Does the ray origin + s d, touch < s < reach, meet a triangle of ``tris`` ((T, 3, 3))
    origin is not a corner of (bvh_ray_blocked of cl/bvh.h)?"""
    t = np.asarray(tris, np.float64)
    s, inside = line_hits(origin, d, t)
    corner = (np.linalg.norm(t - origin, axis=2) ** 2).min(axis=1) <= touch * touch
    return bool(np.any(inside & (s > touch) & (s < reach) & ~corner))


def ray_nearest(origin, d, tris, touch):
    """The distance along the ray origin + s d, s > touch, to the nearest triangle of
    ``tris`` that origin is not a corner of (the one ray_hits finds), inf if none."""
    t = np.asarray(tris, np.float64)
    s, inside = line_hits(origin, d, t)
    corner = (np.linalg.norm(t - origin, axis=2) ** 2).min(axis=1) <= touch * touch
    hits = s[inside & (s > touch) & ~corner]
    return float(hits.min()) if len(hits) else np.inf


def sky_traced(tris, points, normals, sides, offset, cones, touch):
    """The sky_traced kernel in numpy, the receivers' indices 0 .. N - 1: (N, cones), 1 where
    ray c along its cone's axis, from ``offset`` off each point along its normal and into its side c mod m (``sides``:
    per point an (m, 3) array, as covered() gives them), meets no triangle; and (N,) the
    harmonic mean over the rays of the distance to the nearest triangle each meets (an open
    ray's infinite), inf where none meets one."""
    nearest = np.array([[ray_nearest(ray_start(p, n, own, c, offset, offset), d, tris, touch)
                         for c, d in enumerate(cone_directions(r, n, cones))]
                        for r, (p, n, own) in enumerate(zip(points, normals, sides))])
    inverse = (1.0 / nearest).sum(axis=1)
    with np.errstate(divide='ignore'):
        return np.isinf(nearest).astype(float), np.where(inverse > 0, cones / inverse, np.inf)


def ray_start(p, n, sides, j, lift, into):
    """The kernels' ray_start: ray j from ``p`` starts ``into`` along ``n`` and into side
    j mod m of ``sides`` ((m, 3)); without sides ``lift`` along n."""
    return p + (into * (n + sides[j % len(sides)]) if len(sides) else lift * n)


def nearest_clusters(lo, hi, radius):
    """The ploc_nearest kernel in Python: per box i of lo..hi ((m, 3)) the index j != i,
    |i - j| <= radius, whose union with it has the least surface area, the lowest among
    equals."""
    m = len(lo)
    out = np.zeros(m, np.int64)
    for i in range(m):
        best = None
        for j in range(max(0, i - radius), min(m, i + radius + 1)):
            if j != i:
                e = np.maximum(hi[i], hi[j]) - np.minimum(lo[i], lo[j])
                area = e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
                if best is None or area < best:
                    best, out[i] = area, j
    return out


def clustered_nodes(lo, hi, radius, pad):
    """Locally-ordered clustering in numpy (volume_gi_addon/bvh.py, cluster): the (n - 1,
    16) float32 node records over n leaf boxes lo..hi in order, each node its children's
    boxes grown by ``pad`` and their indices (a node, or ~leaf) in each lo's w, the pair
    that chose each other made in order and numbered down from n - 2."""
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    n = len(lo)
    ids = list(~np.arange(n))
    nodes = np.zeros((n - 1, 16), np.float32)
    free = n - 2
    while len(ids) > 1:
        nearest = nearest_clusters(lo, hi, radius)
        keep_lo, keep_hi, keep_ids = [], [], []
        for i, j in enumerate(nearest):
            mutual = nearest[j] == i
            if mutual and j < i:
                continue
            a, b, c = lo[i], hi[i], ids[i]
            if mutual:
                for side, (x, y, z) in enumerate(((lo[i], hi[i], ids[i]),
                                                  (lo[j], hi[j], ids[j]))):
                    nodes[free, 8 * side:8 * side + 3] = x - pad
                    nodes[free, 8 * side + 3] = np.int32(z).view(np.float32)
                    nodes[free, 8 * side + 4:8 * side + 7] = y + pad
                a, b, c = np.minimum(lo[i], lo[j]), np.maximum(hi[i], hi[j]), free
                free -= 1
            keep_lo.append(a)
            keep_hi.append(b)
            keep_ids.append(c)
        lo, hi, ids = np.array(keep_lo), np.array(keep_hi), keep_ids
    return nodes


def world_radiance(env, d):
    """The kernels' bilinear equirectangular lookup of (H, W, 3) ``env`` toward (3,) d."""
    rows, columns = env.shape[:2]
    u = 0.5 - np.arctan2(d[1], d[0]) / (2 * np.pi)
    v = 1 - np.arccos(np.clip(d[2], -1, 1)) / np.pi
    x, y = u * columns - 0.5, np.clip(v * rows - 0.5, 0, rows - 1)
    x0, y0 = int(np.floor(x)), int(y)
    fx, fy = x - x0, y - y0
    y1 = min(y0 + 1, rows - 1)
    xa, xb = x0 % columns, (x0 + 1) % columns
    bottom = env[y0, xa] * (1 - fx) + env[y0, xb] * fx
    top = env[y1, xa] * (1 - fx) + env[y1, xb] * fx
    return bottom * (1 - fy) + top * fy


def sky_weigh(normals, visibility, env):
    """The sky_weigh kernel in numpy: (N, 4), per receiver the mean over its cones of
    visibility x the radiance toward them (xyz) and of visibility (w)."""
    cones = visibility.shape[1]
    out = np.zeros((len(normals), 4))
    for k, n in enumerate(normals):
        radiance = np.array([world_radiance(env, d) for d in cone_directions(k, n, cones)])
        out[k, :3] = (visibility[k, :, None] * radiance).mean(axis=0)
        out[k, 3] = visibility[k].mean()
    return out


SIDE_TURN = 0.1234  # cl/bvh.h's


def covered(points, normals, tris, reach, touch, solid, h, sides=8, facing=-0.5,
            bary_eps=1e-5):
    """The covered kernel in numpy, every receiver against every triangle (Moller-Trumbore):
    (covered (N,) bool, sides: per receiver an (m, 3) array). Covered where the segment
    P .. P + reach N meets a triangle beyond ``touch``, or touches one along its surface
    (|N . n| > -``facing``) not its own with a solid there (``solid`` (M, 3) -> (M,) bool),
    from a voxel (``h``) into P's own faces (those it is a corner of that face its way), a
    voxel along N or -N for one facing it, else ``reach`` along N. Its sides: the own faces' centroids - P along its
    tangent plane, summed in ``sides`` equal turns about N, each non-empty one's unit
    direction in turn order."""
    p, d = np.asarray(points, np.float64), np.asarray(normals, np.float64)
    t = np.asarray(tris, np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    centroid = t.mean(axis=1)
    hidden, found = np.zeros(len(p), bool), []
    for i in range(len(p)):
        dn = n @ d[i]
        s, inside = line_hits(p[i], d[i], t, bary_eps)
        inside &= np.abs(dn) > 1e-4
        touching = inside & (np.abs(s) <= touch)
        corner = np.linalg.norm(t - p[i], axis=2).min(axis=1) <= touch
        own = touching & (dn > -facing) & corner
        to = centroid[own] - p[i]
        to -= np.outer(to @ d[i], d[i])
        spread = np.linalg.norm(to, axis=1).sum()
        inward = to.sum(axis=0) / spread if spread > 0 else np.zeros(3)
        t_axis, b_axis = cone_frame(d[i])
        turn = np.arctan2(to @ b_axis, to @ t_axis) + np.pi + SIDE_TURN
        bins = (turn * sides / (2 * np.pi)).astype(int) % sides
        summed = np.array([to[bins == b].sum(axis=0) for b in range(sides) if (bins == b).any()])
        found.append(summed / np.linalg.norm(summed, axis=1, keepdims=True) if len(summed)
                     else np.zeros((0, 3)))
        hidden[i] = np.any(inside & (s > touch) & (s <= reach))
        facing_it, along = touching & (dn < facing), touching & ~own & (dn > -facing)
        if not hidden[i] and (facing_it.any() or along.any()):
            q = p[i] + h * inward
            near = (q + h * np.array([d[i], -d[i]]) if facing_it.any()
                    else (q + reach * d[i])[None])
            hidden[i] = solid(near).any()
    return hidden, found


def inside_solids(solids):
    """``solid`` for covered(): a point is inside when, taken into the own space of any of
    ``solids`` ((level 0 (nz, ny, nx, 4), its grid, (4, 4) own -> world matrix) each), that
    level's sign there is positive (the kernel's inside_any)."""
    def inside(x):
        x = np.asarray(x, np.float64)
        hit = np.zeros(len(x), bool)
        for level0, grid, matrix in solids:
            m = np.linalg.inv(np.asarray(matrix, np.float64))
            hit |= sample_level(level0, grid, 0, x @ m[:3, :3].T + m[:3, 3])[:, 3] > 0
        return hit
    return inside


def slice_bilinear(plane, g):
    """The slices kernel's bilinear read: plane (ny, nx), g (P, 2) centre-based texel coords,
    clamped to the edge."""
    ny, nx = plane.shape
    g = np.clip(g, 0, [nx - 1, ny - 1])
    i0 = np.minimum(g.astype(int), [nx - 1, ny - 1])
    i1 = np.minimum(i0 + 1, [nx - 1, ny - 1])
    f = g - i0
    a, b = plane[i0[:, 1], i0[:, 0]], plane[i0[:, 1], i1[:, 0]]
    c, d = plane[i1[:, 1], i0[:, 0]], plane[i1[:, 1], i1[:, 0]]
    return (a * (1 - f[:, 0]) + b * f[:, 0]) * (1 - f[:, 1]) + (c * (1 - f[:, 0]) + d * f[:, 0]) * f[:, 1]


def axis_span(a, d, k):
    """The kernel's axis_span: the part (t0, t1) of a + t d, t in [0, 1], with k <= x <= k + 1
    along one axis; t0 > t1 where it misses."""
    moving = d != 0
    u = (k - a) / np.where(moving, d, 1.0)
    v = (k + 1 - a) / np.where(moving, d, 1.0)
    still = (a >= k) & (a <= k + 1)
    t0 = np.where(moving, np.maximum(np.minimum(u, v), 0.0), np.where(still, 0.0, 1.0))
    t1 = np.where(moving, np.minimum(np.maximum(u, v), 1.0), np.where(still, 1.0, 0.0))
    return t0, t1


def segment_blocked(zrange, a, b, w_s, delta, tol=1e-3):
    """(P,) bool: segment a -> b (texel units, depth w_s at a, w_s - delta at b) meets an
    occluder of the slab: some texel it touches (closed squares, inside the grid) has a
    [zmin, zmax] overlapping the depths the segment has inside that texel (within tol slabs).
    Brute force over every texel near the segment, where the kernel walks rows."""
    ny, nx = zrange.shape[:2]
    d = b - a
    reach = int(np.ceil(np.abs(d).max(initial=0.0))) + 1
    base = np.floor(a).astype(int)
    blocked = np.zeros(len(a), bool)
    for dj in range(-reach, reach + 1):
        for di in range(-reach, reach + 1):
            ix, iy = base[:, 0] + di, base[:, 1] + dj
            x0, x1 = axis_span(a[:, 0], d[:, 0], ix)
            y0, y1 = axis_span(a[:, 1], d[:, 1], iy)
            t0, t1 = np.maximum(x0, y0), np.minimum(x1, y1)
            ok = (t0 <= t1) & (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
            z = zrange[np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)]
            blocked |= ok & (z[:, 0] <= w_s - delta * t0 + tol * delta) & \
                (z[:, 1] >= w_s - delta * t1 - tol * delta)
    return blocked


def mix_bits(x):
    """The kernels' 32-bit hash (cl/slices.cl mix_bits) on uint32 arrays."""
    x = np.asarray(x, np.uint32).copy()
    with np.errstate(over='ignore'):
        x ^= x >> np.uint32(16)
        x *= np.uint32(0x7feb352d)
        x ^= x >> np.uint32(15)
        x *= np.uint32(0x846ca68b)
        x ^= x >> np.uint32(16)
    return x


def propagate_slice(prev, zrange, samples, s, w_s, delta):
    """One slice of the propagate kernel in numpy. prev: (K, ny, nx) bool visibility of slice
    s-1, a plane per light point; zrange: (ny, nx, 2) slab s; samples: (K, 2) the points in
    texel units.

    Every ray toward point k: blocked (segment_blocked) -> False, else point k's bit of slice
    s-1 at the texel below or above its landing point in each axis, chosen by the kernel's
    hash of (32-texel word, row or its mirror image, point, slice) in proportion to the linear
    weights (the mirrored row's draw flipped); a texel
    whose slice point lies inside an occluder is False for every point."""
    points, ny, nx = prev.shape
    words = -(-nx // 32)
    j, i = np.mgrid[0:ny, 0:nx]
    i, j = i.ravel(), j.ravel()
    a = np.stack([i + 0.5, j + 0.5], axis=1)
    f = delta / w_s
    tol = 1e-3 * delta
    closed = (zrange[j, i, 0] <= w_s + tol) & (zrange[j, i, 1] >= w_s - tol)
    out = np.zeros((points, ny * nx), bool)
    for k, y in enumerate(samples):
        b = a + (y - a) * f
        with np.errstate(over='ignore'):
            row = np.minimum(j, ny - 1 - j)
            seed = ((i // 32 + words * (row + ny * (k + points * s))).astype(np.uint32) *
                    np.uint32(747796405) + np.uint32(2891336453))
        h = mix_bits(seed)
        xi_x, xi_y = (h & 0xffff) / 65536.0, (h >> 16) / 65536.0
        xi_y = np.where(j > ny - 1 - j, 1.0 - xi_y, xi_y)
        tx = np.clip(np.floor(b[:, 0] - 0.5 + 1.0 - xi_x), 0, nx - 1).astype(int)
        gy = np.clip(b[:, 1] - 0.5, 0, ny - 1)
        ty = np.minimum(np.floor(gy) + (xi_y < gy - np.floor(gy)), ny - 1).astype(int)
        seen = prev[k, ty, tx] & ~segment_blocked(zrange, a, b, w_s, delta)
        out[k] = seen & ~closed
    return out.reshape(points, ny, nx)


def traced_lookup(vis, stack, tris, points, normals, hop, near, touch, blur=0.0,
                  weights=None):
    """The lookup kernel in numpy (float64), receiver by receiver and light point by point:
    vis (S, K, ny, nx) bits of ``stack`` (its frame, grid, depths, starts and samples); tris
    (T, 3, 3) the occluders the near field is traced through; points, normals (P, 3) world.
    Returns (P,) visibility (the kernel's output with scale 1)."""
    frame, origin, texel, depths = stack.frame, stack.origin, stack.texel, stack.depths
    delta, s_count = depths[1] - depths[0], len(depths)
    axes = np.stack([frame.u, frame.v, frame.n])
    y = np.column_stack([np.asarray(stack.samples, np.float64) * texel + origin,
                         np.zeros(len(stack.samples))])  # light space, metres
    offsets = [(0.0, 0.0)] if blur <= 0 else [(dx * blur, dy * blur) for dy in (-0.5, 0.5)
                                             for dx in (-0.5, 0.5)]
    regions = len(stack.starts) - 1
    out = np.zeros(len(points))
    for i, (P, N) in enumerate(zip(np.asarray(points, np.float64),
                                   np.asarray(normals, np.float64))):
        q = (P + hop * N - frame.centre) @ axes.T  # the read point, light space
        p, nl = (P - frame.centre) @ axes.T, axes @ N
        s_r = min(int(np.floor((q[2] - depths[0]) / delta - near)), s_count - 1)
        w_r = depths[0] + s_r * delta if s_r >= 0 else 0.0
        f = float(np.clip((q[2] - w_r) / q[2], 0, 1)) if s_r >= 0 and q[2] > 0 else 1.0
        above = (y - p) @ nl > 0
        for r, (k0, k1) in enumerate(zip(stack.starts[:-1], stack.starts[1:])):
            if k0 == k1:
                k0, k1 = 0, len(y)
            keep = np.arange(k0, k1)
            if above[keep].any():
                keep = keep[above[keep]]
            seen = 0.0
            for k in keep:
                b = q + (y[k] - q) * f
                seg = frame.centre + b @ axes - P
                length = np.linalg.norm(seg)
                if length > touch and ray_hits(P, seg / length, tris, touch, length):
                    continue
                if s_r < 0:
                    seen += 1.0
                    continue
                g = (b[:2] - origin) / texel - 0.5
                seen += np.mean([slice_bilinear(vis[s_r, k].astype(np.float64),
                                                (g + off)[None])[0] for off in offsets])
            w = 1.0 / regions if weights is None else weights[i, r]
            out[i] += w * seen / len(keep)
    return out


def light_point(c, shift, cells, axes, disk):
    """cl/slices.cl's light_point in float64: points ``c`` (K, 2) in cell units moved by
    ``shift`` (2,) with wraparound within their cells, then onto the light (``axes`` (2, 2)
    the axes' light-space (u, v), rows)."""
    cell = np.floor(c)
    w = c - cell + shift
    p = 2 * (cell + (w - np.floor(w))) / cells - 1
    return (concentric(p) if disk else p) @ axes


def traced_visibility(frame, cells_uv, cells, starts, ids, tris, points, normals, touch,
                      weights=None):
    """The lookup kernel with no stack (the traced model) in numpy (float64): per receiver
    its light points moved by the shift of receiver_hash(ids[i]), every way from the point
    to them tested against every triangle of ``tris`` ((T, 3, 3)), a region's share the mean
    over its points above the receiver's horizon. Returns (P,) visibility."""
    axes = np.stack([frame.u, frame.v, frame.n])
    uv_axes = np.stack([frame.axes @ frame.u, frame.axes @ frame.v], axis=1)
    regions = len(starts) - 1
    out = np.zeros(len(points))
    for i, (P, N) in enumerate(zip(np.asarray(points, np.float64),
                                   np.asarray(normals, np.float64))):
        h = receiver_hash(ids[i])
        shift = np.array([h & 0xFFFF, h >> 16]) / 65536.0
        y = light_point(np.asarray(cells_uv, np.float64), shift, cells, uv_axes, frame.disk)
        targets = frame.centre + y @ axes[:2]
        above = (targets - P) @ N > 0
        for r, (k0, k1) in enumerate(zip(starts[:-1], starts[1:])):
            keep = np.arange(k0, k1) if k0 < k1 else np.arange(len(y))
            if above[keep].any():
                keep = keep[above[keep]]
            seen = 0
            for k in keep:
                seg = targets[k] - P
                length = np.linalg.norm(seg)
                seen += not (length > touch and ray_hits(P, seg / length, tris, touch, length))
            out[i] += (1.0 / regions if weights is None else weights[i, r]) * seen / len(keep)
    return out


# The irradiance slices' slab rasteriser in numpy (it ran on the host before the OpenCL
# kernels 'raster' and 'raster_finish' replaced it): the reference those kernels are checked
# against. float64 and exact-to-1e-7-texel conservative, where the kernels widen texels by
# 1e-4 texel in float32.
EMPTY = 1e30
PAIR_CHUNK = 400_000


def _depth_range_in_texels(tri, ti, tj, origin, texel):
    """For pairs (triangle, texel): (lo, hi) light-space depth of triangle ∩ texel square, or
    lo > hi where they miss. tri: (P, 3, 3) (u, v, w); ti, tj: (P,) texel indices.

    Depth is linear on a triangle, so its extremes over the (convex) clipped polygon are at that
    polygon's vertices: triangle corners inside the square, square corners inside the triangle,
    and triangle edges crossing the square's sides. Checking all 19 candidates handles triangles
    seen edge-on (walls parallel to the light's normal), which cover no area but do block.
    """
    eps = 1e-7 * texel
    ul = origin[0] + ti * texel
    vl = origin[1] + tj * texel
    uh, vh = ul + texel, vl + texel
    cands, valid = [], []
    for c in range(3):  # triangle corners in the square
        u, v = tri[:, c, 0], tri[:, c, 1]
        cands.append(tri[:, c, 2])
        valid.append((u >= ul - eps) & (u <= uh + eps) & (v >= vl - eps) & (v <= vh + eps))
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    ok = np.abs(area) > 1e-12 * texel * texel
    inv = np.where(ok, 1.0 / np.where(ok, area, 1.0), 0.0)
    for su, sv in ((ul, vl), (uh, vl), (ul, vh), (uh, vh)):  # square corners in the triangle
        l1 = ((b[:, 0] - su) * (c[:, 1] - sv) - (b[:, 1] - sv) * (c[:, 0] - su)) * inv
        l2 = ((c[:, 0] - su) * (a[:, 1] - sv) - (c[:, 1] - sv) * (a[:, 0] - su)) * inv
        l3 = 1.0 - l1 - l2
        cands.append(l1 * a[:, 2] + l2 * b[:, 2] + l3 * c[:, 2])
        valid.append(ok & (l1 >= -1e-9) & (l2 >= -1e-9) & (l3 >= -1e-9))
    for e0, e1 in ((a, b), (b, c), (c, a)):  # triangle edges crossing the square's sides
        d = e1 - e0
        for axis, other, lo_side, hi_side in ((0, 1, vl, vh), (1, 0, ul, uh)):
            for side in ((ul, uh) if axis == 0 else (vl, vh)):
                moving = np.abs(d[:, axis]) > 0
                t = np.where(moving, (side - e0[:, axis]) / np.where(moving, d[:, axis], 1.0), -1.0)
                o = e0[:, other] + t * d[:, other]
                cands.append(e0[:, 2] + t * d[:, 2])
                valid.append(moving & (t >= 0) & (t <= 1) & (o >= lo_side - eps) & (o <= hi_side + eps))
    cands, valid = np.stack(cands, axis=1), np.stack(valid, axis=1)
    lo = np.where(valid, cands, np.inf).min(axis=1)
    hi = np.where(valid, cands, -np.inf).max(axis=1)
    return lo, hi


def _texel_pairs(light_tris, origin, texel, dims):
    """Yield chunks (tri index (P,), ti (P,), tj (P,)) of every texel in each triangle's
    bounding box (clipped to the grid)."""
    nx, ny = dims
    uv = light_tris[..., :2]
    first = np.floor((uv.min(axis=1) - origin) / texel).astype(np.int64)
    last = np.floor((uv.max(axis=1) - origin) / texel).astype(np.int64)
    keep = (last[:, 0] >= 0) & (last[:, 1] >= 0) & (first[:, 0] < nx) & (first[:, 1] < ny)
    first = np.maximum(first, 0)
    last = np.minimum(last, [nx - 1, ny - 1])
    tris = np.nonzero(keep)[0]
    first, last = first[tris], last[tris]
    span = last - first + 1
    counts = span[:, 0] * span[:, 1]
    ends = np.cumsum(counts)
    start = 0
    while start < len(tris):
        stop = max(int(np.searchsorted(ends, ends[start] - counts[start] + PAIR_CHUNK, 'right')),
                   start + 1)
        c = counts[start:stop]
        owner = np.repeat(np.arange(start, stop), c)
        local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        yield (tris[owner], first[owner, 0] + local % span[owner, 0],
               first[owner, 1] + local // span[owner, 0])
        start = stop


def rasterise_slabs(light_tris, depths, origin, texel, dims):
    """Front and back depth of the occluders in every slab, per texel, from the triangles.

    light_tris: (T, 3, 3) light-space corners (u, v, w). Returns (zrange (S, ny, nx, 2)
    float32, inside (S, ny, nx) bool: texel centre of slice s inside a solid).

    Why triangles and not the SDF volume: slices are aligned to the light, not the world grid,
    and a 128^3 voxel volume is 2-4x coarser than a 256^2 slice, which would blur exactly the
    sharp contact shadows this technique is for; triangles give every slice its own exact,
    conservative footprint (a triangle touching a texel anywhere counts there), edge-on walls
    and occluders thinner than a slab included.

    Slices inside geometry (the talk's warning): a slab wholly inside a solid has no surface in
    it, so surfaces alone would let light through. Each texel column's crossings (at texel
    centres) are sorted by depth; a slice plane is inside when the nearest crossing before it
    faces the light (an entry) and the nearest after it faces away (an exit). Unlike a winding
    count this stays right with open meshes (a floor plane, a table top) in the column; a slab
    that starts or ends inside then extends its interval to that slice.
    """
    s_count = len(depths)
    nx, ny = dims
    w0, delta = float(depths[0]), float(depths[1] - depths[0])
    zmin = np.full(s_count * ny * nx, np.inf)
    zmax = np.full(s_count * ny * nx, -np.inf)
    # Crossings per column, bucketed by the first slice after them (0 .. S; S = after all):
    # keep per bucket the latest crossing's facing (for "before") and the earliest's (after).
    buckets = (s_count + 1) * ny * nx
    last_d = np.full(buckets, -np.inf)
    first_d = np.full(buckets, np.inf)
    last_sign = np.zeros(buckets, np.int8)
    first_sign = np.zeros(buckets, np.int8)
    e1 = light_tris[:, 1] - light_tris[:, 0]
    e2 = light_tris[:, 2] - light_tris[:, 0]
    facing = np.where(np.cross(e1, e2)[:, 2] < 0, 1, -1).astype(np.int8)  # +1: faces the light
    for tri_idx, ti, tj in _texel_pairs(light_tris, origin, texel, dims):
        tri = light_tris[tri_idx]
        lo, hi = _depth_range_in_texels(tri, ti, tj, origin, texel)
        lo, hi = np.maximum(lo, w0), np.minimum(hi, depths[-1])
        hit = lo <= hi
        lo, hi, ti_h, tj_h = lo[hit], hi[hit], ti[hit], tj[hit]
        # A surface exactly on a slice plane goes into the slabs on both sides of it.
        ka = np.clip(np.ceil((lo - w0) / delta - 1e-9), 1, s_count - 1).astype(np.int64)
        kb = np.clip(np.floor((hi - w0) / delta + 1e-9) + 1, 1, s_count - 1).astype(np.int64)
        kb = np.maximum(kb, ka)
        n = kb - ka + 1
        rep = np.repeat(np.arange(len(lo)), n)
        k = ka[rep] + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        idx = ti_h[rep] + nx * (tj_h[rep] + ny * k)
        z0, z1 = np.maximum(lo[rep], depths[k - 1]), np.minimum(hi[rep], depths[k])
        fits = z0 <= z1
        np.minimum.at(zmin, idx[fits], z0[fits])
        np.maximum.at(zmax, idx[fits], z1[fits])
        # Crossings of the texel centre's column, for inside/outside.
        cu = origin[0] + (ti + 0.5) * texel
        cv = origin[1] + (tj + 0.5) * texel
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        ok = np.abs(area) > 1e-12 * texel * texel
        inv = np.where(ok, 1.0 / np.where(ok, area, 1.0), 0.0)
        l1 = ((b[:, 0] - cu) * (c[:, 1] - cv) - (b[:, 1] - cv) * (c[:, 0] - cu)) * inv
        l2 = ((c[:, 0] - cu) * (a[:, 1] - cv) - (c[:, 1] - cv) * (a[:, 0] - cu)) * inv
        l3 = 1.0 - l1 - l2
        cover = ok & (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
        d = (l1 * a[:, 2] + l2 * b[:, 2] + l3 * c[:, 2])[cover]
        sign = facing[tri_idx[cover]]
        m = np.clip(np.floor((d - w0) / delta) + 1, 0, s_count).astype(np.int64)
        col = (ti[cover] + nx * tj[cover])
        cell = col + nx * ny * m
        np.maximum.at(last_d, cell, d)
        np.minimum.at(first_d, cell, d)
        last_sign[cell[d >= last_d[cell]]] = sign[d >= last_d[cell]]
        first_sign[cell[d <= first_d[cell]]] = sign[d <= first_d[cell]]
    last_sign = last_sign.reshape(s_count + 1, ny, nx)
    first_sign = first_sign.reshape(s_count + 1, ny, nx)
    inside = np.zeros((s_count, ny, nx), bool)
    before = np.zeros((ny, nx), np.int8)
    after = np.zeros((s_count + 1, ny, nx), np.int8)
    running = np.zeros((ny, nx), np.int8)
    for m in range(s_count, 0, -1):  # nearest crossing at or after bucket m
        running = np.where(first_sign[m] != 0, first_sign[m], running)
        after[m] = running
    for s in range(s_count):  # slice s: crossings before it are buckets 0..s
        before = np.where(last_sign[s] != 0, last_sign[s], before)
        inside[s] = (before == 1) & (after[s + 1] == -1)
    zmin = zmin.reshape(s_count, ny, nx)
    zmax = zmax.reshape(s_count, ny, nx)
    w = depths[:, None, None]
    zmin[1:] = np.where(inside[:-1], np.minimum(zmin[1:], w[:-1]), zmin[1:])
    zmax[1:] = np.where(inside[1:], np.maximum(zmax[1:], w[1:]), zmax[1:])
    zmin[0], zmax[0] = np.inf, -np.inf
    empty = ~(zmin <= zmax)
    zrange = np.stack([np.where(empty, EMPTY, zmin), np.where(empty, -EMPTY, zmax)], axis=-1)
    return zrange.astype(np.float32), inside


def box_blocks(origins, dirs, lo, hi, reach=np.inf):
    """Whether each ray origins + t dirs, 1e-6 < t < reach - 1e-6, passes through the
    axis-aligned box [lo, hi] (slab test); origins and dirs broadcast, xyz last."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    with np.errstate(divide='ignore', invalid='ignore'):
        t0, t1 = (lo - origins) / dirs, (hi - origins) / dirs
    near = np.nanmax(np.minimum(t0, t1), axis=-1)
    far = np.nanmin(np.maximum(t0, t1), axis=-1)
    return (near < far) & (far > 1e-6) & (near < reach - 1e-6)


def box_visibility(points, light_centre, size, box, n=48):
    """Cosine-weighted share of a downward size x size light each point sees past an
    axis-aligned box, by n x n rays (slab test): the shadow the slices approximate."""
    u = (np.arange(n) + 0.5) / n - 0.5
    lx, ly = np.meshgrid(u * size, u * size, indexing='ij')
    light = np.stack([lx.ravel(), ly.ravel(), np.zeros(n * n)], axis=1) + light_centre
    d = light[None, :, :] - points[:, None, :]  # (P, L, 3) from point to light
    blocked = box_blocks(points[:, None, :], d, *box, reach=1.0)
    r2 = np.einsum('plk,plk->pl', d, d)
    weight = d[..., 2] ** 2 / r2 ** 2  # cos at the floor times cos at the light over r^2
    return (weight * ~blocked).sum(axis=1) / weight.sum(axis=1)


def hemisphere_visibility(points, normals, boxes, n=4096, seed=0):
    """Cosine-weighted share of the hemisphere about each normal that no axis-aligned box
    (lo, hi) blocks: what Cycles' DIFFUSE direct bake gives under a uniform white world when
    the scene is those boxes. n cosine-distributed rays per point (noise about 0.4/sqrt(n))."""
    rng = np.random.default_rng(seed)
    u1, u2 = rng.random(n), rng.random(n)
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)], axis=1)
    out = []
    for p, nz in zip(np.asarray(points, float), np.asarray(normals, float)):
        nz = nz / np.linalg.norm(nz)
        t1 = np.cross(nz, [1.0, 0, 0] if abs(nz[0]) < 0.9 else [0, 1.0, 0])
        t1 /= np.linalg.norm(t1)
        d = local[:, :1] * t1 + local[:, 1:2] * np.cross(nz, t1) + local[:, 2:] * nz
        blocked = np.zeros(n, bool)
        for lo, hi in boxes:
            blocked |= box_blocks(p, d, lo, hi)
        out.append(1 - blocked.mean())
    return np.array(out)


def exact_irradiance(points, normals, lights, chunk=1 << 22):
    """The exact unshadowed per-light sum the view volume approximates, float64, vectorised
    over chunks of lights (the reference of its kernels, its bakes and its benchmark).

    points, normals: (N, 3) world positions (metres) and unit normals; lights: scene.Light
    iterable (point, spot, area as points, sun). Returns (N, 3) float32 in docs/design.md
    units (Units): sum_i 4 I_i f_i max(0, n . l_i) / max(r_i, r_min)^2.
    """
    records, suns, _ = pack_lights(lights)
    rec = records.astype(np.float64)
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    out = np.zeros((len(p), 3))
    step = max(1, chunk // max(len(p), 1))
    for s in range(0, len(rec), step):
        r = rec[s:s + step]
        d = p[:, None, :] - r[None, :, 0, :3]  # (N, L, 3) from the light to the point
        rr = np.maximum(np.einsum('nlk,nlk->nl', d, d), r[None, :, 3, 2])
        inv_r = 1.0 / np.sqrt(rr)
        c = np.einsum('nlk,lk->nl', d, r[:, 2, :3]) * inv_r
        t = np.clip((c - r[None, :, 2, 3]) * r[None, :, 3, 0], 0.0, 1.0)
        f = t * t * (3 - 2 * t) * (1 - r[None, :, 3, 1] + r[None, :, 3, 1] * np.maximum(c, 0))
        cosn = np.maximum(-np.einsum('nlk,nk->nl', d, n) * inv_r, 0.0)
        out += (4 * cosn * f * inv_r * inv_r) @ r[:, 1, :3]
    return (out + sun_irradiance(n, suns)).astype(np.float32)


def components(blocked):
    """Per unblocked voxel the least flat index (x fastest) of its 6-connected component of
    unblocked voxels, -1 for blocked ones: (nz, ny, nx) int32, by repeated neighbour minima."""
    big = np.iinfo(np.int64).max
    label = np.where(blocked, big, np.arange(blocked.size).reshape(blocked.shape))
    while True:
        low = label.copy()
        for moved in _neighbours(label, big):
            low = np.minimum(low, moved)
        low[blocked] = big
        if (low == label).all():
            return np.where(blocked, -1, label).astype(np.int32)
        label = low


def reach_share(labels, grid, points, normals, wanted):
    """Kernel reach_share in numpy: per receiver the free-weight share of ``wanted``
    components around points 1, 1.5 or 2 voxels along the normal (the first where any voxel
    is free), the most of five samples (the point and half a voxel either way along two
    tangents); 1 where none is free."""
    h, dims = grid.h, np.array(grid.dims)
    out = np.ones(len(points))
    for i, (p, n) in enumerate(zip(np.asarray(points, np.float64), np.asarray(normals, np.float64))):
        t1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.6 else [0, 1.0, 0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        for offset in (1.0, 1.5, 2.0):
            shares = []
            for side in (np.zeros(3), t1, -t1, t2, -t2):
                c = (p + offset * h * n + 0.5 * h * side - grid.origin) / h - 0.5
                base = np.floor(c)
                f = c - base
                free = inside = 0.0
                for corner in np.ndindex(2, 2, 2):
                    v = np.clip(base + corner, 0, dims - 1).astype(int)
                    label = labels[v[2], v[1], v[0]]
                    if label < 0:
                        continue
                    w = np.prod(np.where(corner, f, 1 - f)) + 1e-3
                    free += w
                    inside += w if label in wanted else 0.0
                if free > 0:
                    shares.append(inside / free)
            if shares:
                out[i] = max(shares)
                break
    return out


def texel_cover(uv, width, height, inside_tol, scale):
    """Kernels texel_cover and texel_weights in numpy, by brute force over every texel of
    each triangle's box: ({texel: (triangle, weights (3,))}, overlapping texel count). A texel
    is touched when its square's farthest corner is inside every edge; it takes the toucher
    whose edges its centre is deepest inside, in steps of 1/``scale`` texel (ties to the
    lower index), sampled at the centre or, outside, at the nearest point of the triangle."""
    p = np.asarray(uv, np.float64).reshape(-1, 3, 2) * (width, height)
    best, inside = {}, {}
    for t, (a, b, c) in enumerate(p):
        area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area2) <= 1e-12:
            continue
        corners = (a, b, c)
        normals = [np.sign(area2) * np.array([-(corners[(i + 1) % 3] - corners[i])[1],
                                              (corners[(i + 1) % 3] - corners[i])[0]])
                   for i in range(3)]
        lo = np.maximum(np.floor(p[t].min(axis=0)), 0).astype(int)
        hi = np.minimum(np.floor(p[t].max(axis=0)), (width - 1, height - 1)).astype(int)
        for y in range(lo[1], hi[1] + 1):
            for x in range(lo[0], hi[0] + 1):
                q = np.array([x + 0.5, y + 0.5])
                e = [n @ (q - corners[i]) for i, n in enumerate(normals)]
                if any(e[i] + 0.5 * np.abs(n).sum() < 0 for i, n in enumerate(normals)):
                    continue
                score = min(e[i] / np.linalg.norm(n) for i, n in enumerate(normals))
                key = y * width + x
                inside[key] = inside.get(key, 0) + (score > inside_tol)
                if key not in best or np.floor(score * scale) > np.floor(best[key][0] * scale):
                    best[key] = (score, t)
    out = {}
    for key, (score, t) in best.items():
        q = np.array([key % width + 0.5, key // width + 0.5])
        a, b, c = p[t]
        if score < 0:  # the nearest point on the triangle's edges
            options = []
            for i, (s, e) in enumerate(((a, b), (b, c), (c, a))):
                f = np.clip((q - s) @ (e - s) / ((e - s) @ (e - s)), 0, 1)
                options.append((np.sum((s + f * (e - s) - q) ** 2), s + f * (e - s)))
            q = min(options, key=lambda o: o[0])[1]
        m = np.column_stack([b - a, c - a])
        w1, w2 = np.linalg.solve(m, q - a)
        out[key] = (t, np.array([1 - w1 - w2, w1, w2]))
    return out, sum(1 for v in inside.values() if v > 1)


def dilate(rgba, filled, margin):
    """Kernel texel_dilate, ``margin`` times, in numpy."""
    rgba, filled = np.array(rgba, np.float64), np.array(filled, bool)
    h, w = filled.shape
    for _ in range(margin):
        total = np.zeros_like(rgba)
        count = np.zeros((h, w))
        pad_rgba = np.pad(rgba * filled[..., None], ((1, 1), (1, 1), (0, 0)))
        pad_f = np.pad(filled, 1).astype(float)
        for dy in range(3):
            for dx in range(3):
                if dy == dx == 1:
                    continue
                total += pad_rgba[dy:dy + h, dx:dx + w]
                count += pad_f[dy:dy + h, dx:dx + w]
        grow = ~filled & (count > 0)
        rgba[grow] = total[grow] / count[grow][:, None]
        filled = filled | grow
    return rgba, filled
