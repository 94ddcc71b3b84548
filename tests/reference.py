"""Numpy references for the OpenCL kernels, and the comparison helper the engine tests use.

A failing comparison writes actual and expected arrays to out/test-failures/<name>.npz so
they can be looked at; tolerances are stated where each test calls ``compare``.
"""

import functools
from pathlib import Path

import numpy as np

from volume_gi_addon import Engine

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
        for axis in range(3):
            for shift in (1, -1):
                moved = np.roll(outside, shift, axis=axis)
                idx = [slice(None)] * 3
                idx[axis] = 0 if shift == 1 else -1
                moved[tuple(idx)] = False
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
    """The sky_trace kernel in numpy: levels is a list of (nz, ny, nx, 4) arrays."""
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
    total, weight = np.zeros((len(points), 3)), np.zeros((len(points), 1))
    for c in range(s.cones):
        if c == 0:
            d = axis
        else:
            phi = 2 * np.pi * (c - 1) / (s.cones - 1)
            d = cc * axis + sc * (np.cos(phi) * T + np.sin(phi) * B)
        facing = np.sum(d * normals, axis=1, keepdims=True)
        excess = np.zeros((len(points), 3))
        for i in range(s.steps):
            di = s.d0 * 2 ** i
            lv = min(i, len(levels) - 1)
            v = sample_level(levels[lv], grid, lv, P + di * h * d)[:, :3]
            excess += np.maximum(v / h + s.normal_offset + di * facing, 0)
        use = facing > 0
        total += np.where(use, facing * np.exp(-s.k * excess), 0)
        weight += np.where(use, facing, 0)
    start = sample_level(levels[0], grid, 0, P)[:, :3]
    contact = np.exp(-4.0 * np.maximum(start / h + s.normal_offset, 0))
    return np.where(weight > 0, contact * total / np.maximum(weight, 1e-30), 0)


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


def propagate_slice(prev, zrange, samples, w_s, delta, max_march):
    """One slice of the propagate kernel in numpy. prev: (C, ny, nx) visibility of slice s-1;
    zrange: (ny, nx, 2) slab s; samples: (C, R, 2) light points in texel units (region-major).
    Marches every ray (no bounding-box skip, which must not change the result)."""
    channels, ny, nx = prev.shape
    j, i = np.mgrid[0:ny, 0:nx]
    a = np.stack([i.ravel() + 0.5, j.ravel() + 0.5], axis=1)
    f = delta / w_s
    out = np.zeros((channels, ny * nx))
    for c in range(channels):
        for y in samples[c]:
            b = a + (y - a) * f
            n = np.clip(np.ceil(2 * np.linalg.norm(b - a, axis=1)).astype(int) + 1, 2, max_march)
            blocked = np.zeros(len(a), bool)
            for k in range(int(n.max())):
                live = k < n
                t = np.where(live, k / (n - 1), 0.0)
                p = np.floor(a + (b - a) * t[:, None]).astype(int)
                inside = live & (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < nx) & (p[:, 1] < ny)
                pc = np.clip(p, 0, [nx - 1, ny - 1])
                z = zrange[pc[:, 1], pc[:, 0]]
                d = w_s - delta * t
                tol = 0.5 * delta / (n - 1)
                blocked |= inside & (d >= z[:, 0] - tol) & (d <= z[:, 1] + tol)
            out[c] += np.where(blocked, 0.0, slice_bilinear(prev[c], b - 0.5))
    return (out / samples.shape[1]).reshape(channels, ny, nx)


def stack_lookup(vis, coords):
    """The lookup kernel in numpy: vis (S, C, ny, nx), coords (P, 3) (x, y, slice)."""
    s_count = vis.shape[0]
    z = np.clip(coords[:, 2], 0, s_count - 1)
    s0 = np.minimum(z.astype(int), s_count - 1)
    s1 = np.minimum(s0 + 1, s_count - 1)
    total = np.zeros(len(coords))
    for c in range(vis.shape[1]):
        a = np.array([slice_bilinear(vis[s, c], coords[k:k + 1, :2])[0] for k, s in enumerate(s0)])
        b = np.array([slice_bilinear(vis[s, c], coords[k:k + 1, :2])[0] for k, s in enumerate(s1)])
        total += a + (b - a) * (z - s0)
    return total / vis.shape[1]
