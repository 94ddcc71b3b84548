"""View-aligned irradiance volume: kernels against numpy, and the lighting against the exact
unshadowed per-light sum (docs/design.md, Units)."""

import math
import re

import numpy as np
import pyopencl as cl_module
import pytest

from volume_gi_addon import BakeSettings, SceneData, VolumeGIError, primitives, viewvol as vv
from volume_gi_addon.scene import Light, ViewCamera
from volume_gi_addon.viewvol import TUNING, Tuning
from volume_gi_addon.viewvol.lights import pack_lights
from volume_gi_addon.viewvol.shading import exact_sum, shade
from volume_gi_addon.viewvol.volume import build_volume, fit_depth_range, plan_volume, resolution

import many_lights
import reference as ref
from volume_gi_addon.viewvol import near as nearfield

def volume(**tuning):
    """Tuning that bakes through the volume even where the exact sum is cheaper: the
    volume's own tests."""
    return Tuning(exact_where_cheaper=False, **tuning)


VOLUME = volume()

CAMERA = ViewCamera.look_at((0.0, -8.0, 3.0), (0.0, 0.0, 0.5), fov=math.radians(60))
DEFAULT = BakeSettings(method='VIEW_VOLUME')


@pytest.fixture(scope='module')
def cl():
    e = ref.engine()
    return e.queue, e.program('viewvol', vv.DEFINES)


def scene_of(pts, nrm, lights, camera=CAMERA):
    """SceneData of receivers (N, 3) under ``lights``; viewvol.bake reads no triangles."""
    return SceneData(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.asarray(pts, np.float32),
                     np.asarray(nrm, np.float32), tuple(lights), camera=camera)


def bake(pts, nrm, lights, camera=CAMERA, tuning=VOLUME, **settings):
    """viewvol.bake with BakeSettings(method='VIEW_VOLUME', **settings): (colors (N, 3),
    warnings, timings)."""
    result = vv.bake(scene_of(pts, nrm, lights, camera), DEFAULT.replace(**settings),
                     ref.engine(), tuning=tuning)
    return result.colors, result.warnings, result.timings


def default_dims(camera):
    """(nx, ny, nz) of a bake at the default settings."""
    return (*resolution(camera, DEFAULT.view_resolution), DEFAULT.view_slice_count)


def light(kind, pos, power=100.0, color=(1.0, 1.0, 1.0), aim=None, **kw):
    """A light at ``pos`` shining toward ``aim`` (its local -Z)."""
    m = np.eye(4)
    m[:3, 3] = pos
    if aim is not None:
        back = np.asarray(pos, float) - np.asarray(aim, float)
        back /= np.linalg.norm(back)
        side = np.cross((0.0, 1.0, 0.0) if abs(back[2]) > 0.9 else (0.0, 0.0, 1.0), back)
        side /= np.linalg.norm(side)
        m[:3, 0], m[:3, 1], m[:3, 2] = side, np.cross(back, side), back
    return Light(kind, m, color, power, **kw)


def floor(n=6000, seed=0, tilt=0.0):
    """Receivers on the floor z = 0 in view, normals up (optionally jittered by ``tilt``)."""
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-3, 3, n), rng.uniform(-2, 4, n), np.zeros(n)]
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1)) + rng.normal(0, tilt, (n, 3)) * (tilt > 0)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    _, u, v = CAMERA.project(pts)
    keep = (np.abs(u) < 0.98) & (np.abs(v) < 0.98)
    return pts[keep].astype(np.float32), nrm[keep].astype(np.float32)


def random_lights(n, seed=1):
    rng = np.random.default_rng(seed)
    kinds = rng.choice(['POINT', 'POINT', 'SPOT', 'AREA'], n)
    out = []
    for i, kind in enumerate(kinds):
        pos = (rng.uniform(-3, 3), rng.uniform(-2, 4), rng.uniform(0.6, 2.0))
        aim = (pos[0] + rng.uniform(-1, 1), pos[1] + rng.uniform(-1, 1), 0.0)
        out.append(light(kind, pos, rng.uniform(10, 100), tuple(rng.uniform(0.3, 1.0, 3)), aim,
                         spot_size=rng.uniform(0.6, 2.0), spot_blend=rng.uniform(0, 0.5)))
    return out


# ----- numpy references of the kernels -----

def field_ref(records, points):
    """splat's field at camera-space points (P, 3) from camera-space records: (P, 8) =
    A (RGB), B, G (xyz), 0 with G = sum_i 2 a_i mean_i (l_i - x) / max(r_i, r_min)^2."""
    r = records.astype(np.float64)
    d = points[:, None, :] - r[None, :, 0, :3]
    r2 = np.sum(d * d, axis=2)
    t = np.maximum(1 - (r2 * r[None, :, 0, 3]) ** 2, 0)
    tn = np.maximum(1 - (r2 * r[None, :, 3, 3]) ** 2, 0)  # the near field, summed exactly
    rr = np.maximum(r2, r[None, :, 3, 2])
    inv_r = 1 / np.sqrt(rr)
    c = np.einsum('plk,lk->pl', d, r[:, 2, :3]) * inv_r
    f = np.clip((c - r[None, :, 2, 3]) * r[None, :, 3, 0], 0, 1)
    f = f * f * (3 - 2 * f) * (1 - r[None, :, 3, 1] + r[None, :, 3, 1] * np.maximum(c, 0))
    a = np.maximum(t * t - tn * tn, 0) * f * inv_r * inv_r
    h = -2 * a * inv_r * inv_r * r[None, :, 1, 3]  # d = x - l points away from the light
    G = np.einsum('pl,plk->pk', h, d)
    return np.concatenate([a @ r[:, 1, :3], (a * inv_r) @ r[:, 1, 3:4], G,
                           np.zeros((len(points), 1))], axis=1)


def splat_ref(vol):
    """(nz, ny, nx, 8) expected voxels: the field box-filtered over vol.taps depths."""
    nx, ny, nz = vol.dims
    tx, ty = vol.camera.tangents
    u = (np.arange(nx) + 0.5) * 2 / nx - 1
    v = (np.arange(ny) + 0.5) * 2 / ny - 1
    out = 0
    for s in range(vol.taps):
        w = vol.w_near + np.arange(nz) * vol.dw + vol.dw * ((s + 0.5) / vol.taps - 0.5)
        z = (1 / w)[:, None, None]
        p = np.stack(np.broadcast_arrays(u[None, None, :] * tx * z, v[None, :, None] * ty * z,
                                         -z), axis=-1).reshape(-1, 3)
        out = out + field_ref(vol.records, p)
    return (out / vol.taps).reshape(nz, ny, nx, 8)


def trilinear(arr, f):
    nz, ny, nx = arr.shape[:3]
    hi = np.array([nx - 1, ny - 1, nz - 1])
    f = np.clip(f, 0, hi)
    i0 = np.minimum(np.floor(f).astype(int), hi)
    i1, t = np.minimum(i0 + 1, hi), f - np.minimum(np.floor(f), hi)
    out = 0
    for cz in (0, 1):
        for cy in (0, 1):
            for cx in (0, 1):
                w = ((t[:, 0] if cx else 1 - t[:, 0]) * (t[:, 1] if cy else 1 - t[:, 1])
                     * (t[:, 2] if cz else 1 - t[:, 2]))
                ix = np.where([cx, cy, cz], i1, i0)
                out = out + w[:, None] * arr[ix[:, 2], ix[:, 1], ix[:, 0]]
    return out


def shade_ref(vol, arr, points, normals, mode='coherence', taps=1):
    """The shade kernel in numpy: (E (N, 3), outside (N,) bool)."""
    v = vol.camera.view_matrix()
    P, N = points @ v[:3, :3].T + v[:3, 3], normals @ v[:3, :3].T
    tx, ty = vol.camera.tangents
    nx, ny, nz = vol.dims
    z = np.maximum(-P[:, 2], 1e-6)
    w = 1 / z
    u, vv_ = P[:, 0] * w / tx, P[:, 1] * w / ty
    V = 0
    for s in range(taps):
        ws = w + vol.dw * ((s + 0.5) / taps - 0.5)
        f = np.stack([(u + 1) * nx / 2 - 0.5, (vv_ + 1) * ny / 2 - 0.5, (ws - vol.w_near) / vol.dw], 1)
        V = V + trilinear(arr, f)
    A, G = V[:, :4] / taps, V[:, 4:7] / taps  # the splatted gradient, camera space
    gl = np.linalg.norm(G, axis=1)
    c = np.where(gl > 0, np.sum(N * G, 1) / np.maximum(gl, 1e-30), 0)
    if mode == 'gradient':
        s = np.ones(len(P))
    else:
        s = np.where(A[:, 3] > 0, np.clip(gl / (2 * np.maximum(A[:, 3], 1e-30)), 0, 1), 0)
    E = np.maximum(A[:, :3], 0) * (4 * s * np.maximum(c, 0) + (1 - s) * (1 - s * np.abs(c)))[:, None]
    outside = (P[:, 2] >= 0) | (w < (1 / vol.far) * (1 - 1e-4)) | (w > vol.w_near * (1 + 1e-4)) \
        | (np.abs(u) > 1) | (np.abs(vv_) > 1)
    return E, outside


def rel_errors(got, exact):
    """(max error / peak, mean error / mean) of (N, 3) values."""
    err = np.abs(np.asarray(got, np.float64) - exact)
    return float(err.max() / exact.max()), float(err.mean() / exact.mean())


# ----- kernels against numpy -----

@pytest.mark.parametrize('cutoff,taps,near_field', [(0.0, 1, (0, 0)), (0.05, 1, (0, 0)),
                                                    (0.2, 3, (0, 0)), (0.05, 1, (3.0, 2.0))])
def test_splat_kernel_matches_numpy(cl, cutoff, taps, near_field):
    queue, prog = cl
    records = pack_lights(random_lights(40))[0]
    near, far, _ = fit_depth_range(CAMERA, floor()[0])
    # The splat alone (the far field has its own tests below).
    vol = build_volume(queue, prog, records, CAMERA, near, far, (48, 27, 8), cutoff, taps, False,
                       near_field=near_field)
    assert (vol.near_radii > 0).all() == (near_field[0] > 0)
    got = vol.array(queue)
    vol.release()
    expected = splat_ref(vol)
    # float32 with rsqrt under -cl-fast-relaxed-math against float64: measured 2e-6 of the
    # peak; a light missing from a bin costs more than the bound (checked: binning with
    # radii 10% short fails it, 2.8e-5).
    scale = np.abs(expected).max(axis=(0, 1, 2))
    scale[7] = 1.0  # the unused channel: zero
    # With a near field the splat's window t^2 - tn^2 cancels close to a light (both near 1,
    # times a large 1/r^2): measured 2.6e-5 there.
    bound = 4e-5 if near_field[0] else 2e-5
    ref.compare(f'viewvol_splat_{cutoff}_{taps}_{near_field[0]}', got[..., :4] / scale[:4],
                expected[..., :4] / scale[:4], max_abs=bound)
    # G carries inv_r^4 (A inv_r^2, B inv_r^3), so four times rsqrt's relative error at the
    # voxel nearest a light: measured 2.6e-5 of the peak (A 9e-6, B 1.4e-5).
    ref.compare(f'viewvol_splat_grad_{cutoff}_{taps}_{near_field[0]}', got[..., 4:] / scale[4:],
                expected[..., 4:] / scale[4:], max_abs=2 * bound)
    assert (expected[..., 0] == 0).mean() < 0.9  # the lights do reach the volume
    # The coherence s = |G| / (2 B) never exceeds 1 (|lhat| = 1, r clamped alike in both).
    assert (np.linalg.norm(got[..., 4:7], axis=-1) <= 2 * got[..., 3] * (1 + 1e-5) + 1e-30).all()


def volume_at(vol, arr, points):
    """Trilinear lookup of the (nz, ny, nx, 8) voxels at world points (N, 3): (N, 8)."""
    v = vol.camera.view_matrix()
    P = points @ v[:3, :3].T + v[:3, 3]
    tx, ty = vol.camera.tangents
    nx, ny, nz = vol.dims
    w = 1 / np.maximum(-P[:, 2], 1e-6)
    f = np.stack([(P[:, 0] * w / tx + 1) * nx / 2 - 0.5, (P[:, 1] * w / ty + 1) * ny / 2 - 0.5,
                  (w - vol.w_near) / vol.dw], 1)
    return trilinear(arr, f)


def bench_scene(n):
    """The benchmark's floor, camera and n lights (tests/many_lights.py)."""
    camera, pts, nrm = many_lights.scene(2000)
    return camera, pts, nrm, many_lights.lights(n)


def test_far_field_point_lights_match_numpy(cl):
    """Point lights only (no emission table error): the far field's tails equal the numpy
    tail (1 - window) field, gathered exactly for near clusters and as centroid points
    beyond kappa radii; the whole field then equals the no-cut-off field."""
    queue, prog = cl
    lights = [light('POINT', p.matrix[:3, 3], p.power, p.color) for p in random_lights(300)]
    records = pack_lights(lights)[0]
    near, far, _ = fit_depth_range(CAMERA, floor()[0])
    dims = (48, 27, 8)
    vol = build_volume(queue, prog, records, CAMERA, near, far, dims, 0.05, 1, True)
    got = vol.array(queue)
    vol.release()
    assert vol.far_field and 1 < vol.clusters < len(lights)
    full = build_volume(queue, prog, records, CAMERA, near, far, dims, 0.0, 1, True)
    expected = splat_ref(full)
    full.release()
    scale = np.abs(expected).max(axis=(0, 1, 2))[:4]
    err = np.abs(got[..., :4] - expected[..., :4]) / scale
    # Trilinear reconstruction of the coarse far field (7 x 5 nodes a slice at this 48 x 27
    # resolution) and the monopole error of far clusters: measured max 3.0e-3 and mean
    # 3.4e-4 of the peak (8.0e-3 and 1.0e-3 at 1/16 of the resolution, 4 x 3 nodes).
    assert err.max() < 0.006 and err.mean() < 0.0007, (err.max(), err.mean())
    share = got[..., :3].sum() / expected[..., :3].sum()
    # Measured 0.990: the interpolated tails miss a little of the field between nodes (0.965
    # at 1/16 of the resolution).
    assert abs(share - 1) < 0.02, share


def test_far_field_cube_matches_numpy(cl):
    """Point lights: the far field's ambient cube at each coarse node holds the exact
    irradiance of surfaces facing the six world axes from every light's tail, clusters of
    far lights taken at their centroid."""
    queue, prog = cl
    lights = [light('POINT', p.matrix[:3, 3], p.power, p.color) for p in random_lights(300)]
    records = pack_lights(lights)[0]
    near, far, _ = fit_depth_range(CAMERA, floor()[0])
    vol = build_volume(queue, prog, records, CAMERA, near, far, (48, 27, 8), 0.05, 1, True,
                       far_basis='cube')
    _, cube_buf, cdims, _ = vol.far_cube
    cnx, cny, cnz = cdims[:3]
    got = np.empty((cnz, cny, cnx, 8), np.float32)
    cl_module.enqueue_copy(queue, got, cube_buf)
    # The nodes, in camera space, and the tails there in numpy.
    tx, ty = CAMERA.tangents
    cdw = (1 / far - 1 / near) / (cnz - 1)
    k, j, i = np.meshgrid(np.arange(cnz), np.arange(cny), np.arange(cnx), indexing='ij')
    z = 1 / (vol.w_near + k * cdw)
    nodes = np.stack([(2 * i / (cnx - 1) - 1) * tx * z, (2 * j / (cny - 1) - 1) * ty * z, -z],
                     axis=-1).reshape(-1, 3)
    r = vol.records.astype(np.float64)
    d = nodes[:, None, :] - r[None, :, 0, :3]
    r2 = np.sum(d * d, axis=2)
    tail = 1 - np.maximum(1 - (r2 * r[None, :, 0, 3]) ** 2, 0) ** 2
    facing = 4 * tail * r[None, :, 1, 3] / np.maximum(r2, r[None, :, 3, 2])
    lhat = -d / np.sqrt(r2)[..., None]
    world = lhat @ CAMERA.view_matrix()[:3, :3]  # camera-space directions in world axes
    expected = np.stack([np.sum(facing * np.maximum(s * world[..., a], 0), axis=1)
                         for a in range(3) for s in (1, -1)], axis=-1)
    vol.release()
    scale = expected.max()
    # The clusters taken as points beyond kappa radii: measured max 1.0e-3, mean 8.1e-5 of
    # the peak.
    ref.compare('viewvol_far_cube', got.reshape(-1, 8)[:, :6] / scale, expected / scale,
                max_abs=2e-3, mean_abs=2e-4)
    assert (got[..., 6:] == 0).all()


@pytest.mark.parametrize('n', [1000, 10000])
def test_far_field_keeps_the_light_of_many_lights(cl, n):
    """The benchmark scene: without the far field the cut-off keeps 0.31 and 0.020 of the
    exact light at 1,000 and 10,000 lights; with it (the near fields exact, the tails an
    ambient cube) the bake keeps 0.968 and 0.946 of the exact light, and the volume's average
    irradiance A at the receivers is within 1 % of the no-cut-off volume's (0.996)."""
    queue, prog = cl
    camera, pts, nrm, lights = bench_scene(n)
    exact = ref.exact_irradiance(pts, nrm, lights)
    got, _, _ = bake(pts, nrm, lights, camera)
    share = got.mean() / exact.mean()
    off, _, _ = bake(pts, nrm, lights, camera, volume(far_field=False))
    assert share >= 0.92 and share > 3 * off.mean() / exact.mean(), share
    # Relative RMSE measured 0.077 and 0.097 (0.20 and 0.16 before the near fields and the
    # cube, whose tails formula (2) over-counted).
    assert np.sqrt(np.mean((got - exact) ** 2)) / exact.mean() < 0.12
    shaded, _, _ = bake(pts, nrm, lights, camera, volume(far_basis='volume'))
    # Formula (2) on the tails instead: measured 0.178 and 0.205.
    assert np.sqrt(np.mean((shaded - exact) ** 2)) > 1.3 * np.sqrt(np.mean((got - exact) ** 2))
    if n == 1000:  # the no-cut-off volume at 10,000 lights takes seconds
        near, far, _ = fit_depth_range(camera, pts)
        records = pack_lights(lights)[0]
        vols = [build_volume(queue, prog, records, camera, near, far, default_dims(camera), c,
                             1, True)
                for c in (TUNING.cutoff, 0.0)]
        A = [volume_at(v, v.array(queue), pts)[:, :3] for v in vols]
        for v in vols:
            v.release()
        a_share = A[0].mean() / A[1].mean()
        assert abs(a_share - 1) < 0.01, a_share  # 0.996 measured


def test_no_seam_at_the_cut_off_radius():
    """A light's window hands its field to the coarse far field: along a line through its
    cut-off radius the baked value has no jump, its steps no larger than the exact sum's
    own steps plus a stated bound, and near the radius it keeps the light the cut-off alone
    drops."""
    lights = random_lights(400, seed=3)
    pts_floor, _ = floor()
    near, far, _ = fit_depth_range(CAMERA, pts_floor)
    records = pack_lights(lights)[0]
    radii = plan_volume(records, CAMERA, near, far, default_dims(CAMERA), TUNING.cutoff, 1).radii
    i = int(np.argmax(radii))
    p0 = records[i, 0, :3].astype(np.float64)
    R = float(radii[i])
    # A horizontal line on the floor from under the light outward, through r = R.
    h = p0[2]
    assert R > h
    rho = np.linspace(0.2 * R, 1.6 * R, 700)
    pts = np.c_[p0[0] + rho, np.full_like(rho, p0[1]), np.zeros_like(rho)].astype(np.float32)
    nrm = np.tile(np.float32([0, 0, 1]), (len(pts), 1))
    _, u, v = CAMERA.project(pts)
    keep = (np.abs(u) < 0.98) & (np.abs(v) < 0.98)
    pts, nrm, rho = pts[keep], nrm[keep], rho[keep]
    got, _, _ = bake(pts, nrm, lights, tuning=volume(near_far=(near, far)))
    exact = ref.exact_irradiance(pts, nrm, lights)
    mean = exact.mean()
    crossing = np.sqrt(rho ** 2 + h ** 2) > R
    assert crossing.any() and not crossing.all()
    # Measured: the largest step of the baked value 0.0059 of the mean (the exact sum's own
    # 0.0085), and of its error 0.0039: a window cut without a continuous slope would step
    # by the light's share there.
    steps = np.abs(np.diff(got.mean(1))) / mean
    exact_steps = np.abs(np.diff(exact.mean(1))) / mean
    assert steps.max() <= exact_steps.max() + 0.01, (steps.max(), exact_steps.max())
    error = got.mean(1) - exact.mean(1)
    assert np.abs(np.diff(error)).max() / mean < 0.01
    # Within 0.2 R of the cut-off radius, the largest error: measured 0.033 of the mean with
    # the far field (0.15 when formula (2) shaded the tails), 0.80 without it (the tails the
    # cut-off drops, every light's together).
    off, _, _ = bake(pts, nrm, lights, tuning=volume(near_far=(near, far), far_field=False))
    near_r = np.abs(np.sqrt(rho ** 2 + h ** 2) - R) < 0.2 * R
    e_near = np.abs(error)[near_r].max() / mean
    e_off = np.abs(off.mean(1) - exact.mean(1))[near_r].max() / mean
    assert e_near < 0.06 and e_near < 0.1 * e_off, (e_near, e_off)


@pytest.mark.parametrize('mode,taps', [('coherence', 1), ('gradient', 1), ('coherence', 3)])
def test_shade_kernel_matches_numpy(cl, mode, taps):
    queue, prog = cl
    pts, nrm = floor(3000, tilt=0.5)
    # Some receivers beyond the volume (behind the camera, outside the image): flagged alike.
    near, far, _ = fit_depth_range(CAMERA, pts)
    # ... and beyond the far plane fitted to the others.
    pts = np.concatenate([pts, [[0, -9, 3], [40, 0, 0], [0, 60, 0]]]).astype(np.float32)
    nrm = np.concatenate([nrm, [[0, 0, 1]] * 3]).astype(np.float32)
    vol = build_volume(queue, prog, pack_lights(random_lights(30))[0], CAMERA, near, far,
                       (*resolution(CAMERA, 96), 12), TUNING.cutoff, 1, True)
    arr = vol.array(queue).astype(np.float64)
    got, outside = shade(queue, prog, vol, pts, nrm, mode, taps)
    vol.release()
    expected, expected_out = shade_ref(vol, arr, pts.astype(np.float64), nrm.astype(np.float64),
                                       mode, taps)
    # Measured 3e-6 of the peak (float32 against float64).
    ref.compare(f'viewvol_shade_{mode}_{taps}', got / expected.max(), expected / expected.max(),
                max_abs=1e-4)
    assert (outside == expected_out).all() and outside[-3:].all() and not outside[:-3].any()


def test_exact_kernel_and_numpy_sum_agree(cl):
    queue, prog = cl
    pts, nrm = floor(2000, tilt=0.7)
    lights = random_lights(50)
    expected = ref.exact_irradiance(pts, nrm, lights)
    got = exact_sum(queue, prog, pts, nrm, pack_lights(lights)[0])
    ref.compare('viewvol_exact', got / expected.max(), expected / expected.max(), max_abs=1e-5)


def test_exact_sum_is_design_units():
    # A 100 W point light 2 m above an upward surface: P / (4 pi^2 r^2); tilted 60 deg: half.
    lights = [light('POINT', (0, 0, 2), 100.0)]
    got = ref.exact_irradiance([[0, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, math.sin(math.pi / 3), 0.5]],
                              lights)
    expected = 100 / (4 * math.pi ** 2 * 4)
    assert np.allclose(got, [[expected] * 3, [expected / 2] * 3], rtol=1e-5)
    # An area light of power P facing the point, as a point: P / (pi^2 r^2) (radiance P/(pi A)).
    got = ref.exact_irradiance([[0, 0, 0]], [[0, 0, 1]], [light('AREA', (0, 0, 2), 100.0)])
    assert np.allclose(got, 100 / (math.pi ** 2 * 4), rtol=1e-5)
    # A sun of 3 W/m^2 straight down: 3 / pi.
    got = ref.exact_irradiance([[0, 0, 0]], [[0, 0, 1]], [light('SUN', (0, 0, 5), 3.0)])
    assert np.allclose(got, 3 / math.pi, rtol=1e-5)


def test_near_sum_kernel_matches_numpy(cl):
    queue, prog = cl
    records = pack_lights(random_lights(300))[0]
    pts, nrm = floor(3000, tilt=0.4)
    near, far, _ = fit_depth_range(CAMERA, pts)
    vol = plan_volume(records, CAMERA, near, far, (48, 27, 8), 0.05, 1, (3.0, 2.0))
    assert (vol.near_radii > 0).all() and (vol.near_radii <= vol.radii).all()
    got, count = nearfield.near_sum(queue, prog, vol, pts, nrm)
    v = CAMERA.view_matrix()
    P, N = pts @ v[:3, :3].T + v[:3, 3], nrm @ v[:3, :3].T
    r = vol.records.astype(np.float64)
    d = P[:, None, :] - r[None, :, 0, :3]
    r2 = np.sum(d * d, axis=2)
    qn = r2 * r[None, :, 3, 3]
    window = np.where(qn < 1, (1 - qn ** 2) ** 2, 0.0)
    inv_r = 1 / np.sqrt(np.maximum(r2, r[None, :, 3, 2]))
    cosn = np.maximum(-np.einsum('pk,plk->pl', N, d) * inv_r, 0)
    c = np.einsum('plk,lk->pl', d, r[:, 2, :3]) * inv_r
    f = np.clip((c - r[None, :, 2, 3]) * r[None, :, 3, 0], 0, 1)
    f = f * f * (3 - 2 * f) * (1 - r[None, :, 3, 1] + r[None, :, 3, 1] * np.maximum(c, 0))
    expected = (4 * window * cosn * f * inv_r ** 2) @ r[:, 1, :3]
    assert np.array_equal(count, (qn < 1).sum(axis=1))  # every near light found, none else
    assert count.mean() > 1
    # float32 and rsqrt against float64: measured 3e-6 of the peak.
    ref.compare('viewvol_near_sum', got / expected.max(), expected / expected.max(),
                max_abs=2e-5)


def test_the_near_field_takes_the_peak_of_a_light_close_to_the_floor():
    """A point light 0.15 m over the floor: its 1/r^2 peak is far finer than a voxel or a
    slice. Near field plus splat plus far field is the whole light, counted once."""
    pts, nrm = floor(8000)
    lights = [light('POINT', (0.3, 1.0, 0.15), 20.0)]
    exact = ref.exact_irradiance(pts, nrm, lights)
    rmse = {}
    for voxels in (0.0, 1.0, TUNING.near_voxels):
        got, _, _ = bake(pts, nrm, lights, tuning=volume(near_voxels=voxels))
        rmse[voxels] = float(np.sqrt(np.mean((got - exact) ** 2)) / exact.mean())
    # Measured: 4.33 splatted whole, 0.51 with a near field of 1 voxel, 0.018 of 3 (the
    # default; 0.005 at 5 voxels).
    assert rmse[TUNING.near_voxels] < 0.03 and rmse[0.0] > 100 * rmse[TUNING.near_voxels]
    assert rmse[1.0] > 10 * rmse[TUNING.near_voxels], rmse
    info = vv.bake(scene_of(pts, nrm, lights), DEFAULT, ref.engine(), tuning=VOLUME).info
    assert info['near_lights_per_receiver'] > 0


# ----- the lighting against the exact sum -----

def test_single_point_light_equals_exact():
    pts, nrm = floor(8000, tilt=0.4)
    lights = [light('POINT', (0.4, 0.7, 1.2), 80.0, (1.0, 0.6, 0.3))]
    got, warnings, _ = bake(pts, nrm, lights)
    exact = ref.exact_irradiance(pts, nrm, lights)
    worst, mean = rel_errors(got, exact)
    # Discretisation only (160x90x16, the light between slices): measured max 4.5% of the
    # peak, mean 1.5% of the mean. Formulas (1) and (2) agree for one light.
    assert worst < 0.07 and mean < 0.025, (worst, mean)
    talk, _, _ = bake(pts, nrm, lights, tuning=volume(mode='gradient'))
    assert rel_errors(talk, exact)[1] < 0.02
    assert warnings == []


def test_many_lights_against_exact_sum():
    lights = random_lights(100)
    pts, nrm = floor(8000, tilt=0.4)
    exact = ref.exact_irradiance(pts, nrm, lights)
    errors = {}
    for mode in ('coherence', 'gradient'):
        got, _, _ = bake(pts, nrm, lights, tuning=volume(mode=mode, cutoff=0.0))
        errors[mode] = float(np.sqrt(np.mean((got - exact) ** 2)) / exact.mean())
    # Relative RMSE, measured: 0.122 with formula (2), 0.452 with the talk's (1), the near
    # fields exact in both (0.145 and 0.49 without; 0.18 and 0.43 with the finite-difference
    # gradient, which spot cones and the window bent). Many lights from many directions are
    # where the gradient is an approximation.
    assert errors['coherence'] < 0.2 and errors['gradient'] > 1.5 * errors['coherence'], errors
    got, _, _ = bake(pts, nrm, lights)
    # The default cut-off drops each light's tail below 5% of the view's level: measured 0.116
    # (0.18 without the near fields, 0.26 when the window's slope entered the direction).
    assert np.sqrt(np.mean((got - exact) ** 2)) / exact.mean() < 0.25


def test_error_falls_with_slices_and_resolution():
    pts, nrm = floor(6000, tilt=0.3)
    lights = [light('POINT', (0.3, 0.5, 0.8), 50.0)]  # one light: discretisation error only
    exact = ref.exact_irradiance(pts, nrm, lights)
    errors = []
    alone = volume(cutoff=0.0, near_voxels=0.0)  # the volume's own error: no near field
    for slices, res in ((4, 40), (8, 80), (16, 160), (32, 320)):
        got, _, _ = bake(pts, nrm, lights, tuning=alone, view_slice_count=slices,
                         view_resolution=res)
        errors.append(rel_errors(got, exact)[1])
    # Mean relative error measured 0.47, 0.10, 0.028, 0.0062 at 4/40, 8/80, 16/160, 32/320.
    assert all(b < 0.7 * a for a, b in zip(errors, errors[1:])), errors
    # Slices alone (resolution fixed) also matter.
    few, _, _ = bake(pts, nrm, lights, tuning=alone, view_slice_count=4)
    many, _, _ = bake(pts, nrm, lights, tuning=alone, view_slice_count=32)
    assert rel_errors(many, exact)[1] < 0.5 * rel_errors(few, exact)[1]


def test_spot_cone_is_respected():
    pts, nrm = floor(8000)
    spot = light('SPOT', (0.0, 1.0, 2.0), 200.0, aim=(0.0, 1.0, 0.0), spot_size=math.radians(50),
                 spot_blend=0.1)
    got, _, _ = bake(pts, nrm, [spot])
    exact = ref.exact_irradiance(pts, nrm, [spot])
    radial = np.hypot(pts[:, 0], pts[:, 1] - 1.0) / 2.0  # tan of the angle off the axis
    inside, outside = radial < math.tan(math.radians(15)), radial > math.tan(math.radians(28))
    assert inside.sum() > 100 and outside.sum() > 1000
    assert np.abs(exact[outside]).max() == 0
    # Outside the cone, beyond a voxel of blur: dark. The 1/z slices cross the floor here
    # about 0.5 m apart, so the trilinear A spreads up to ~0.45 m (9 deg) past the 25 deg
    # edge: measured 3% of the peak at 32-34 deg, 0 beyond 34 deg. (With the finite-difference
    # gradient the cone factor's slope tilted the direction toward the axis and darkened
    # 22-34 deg alike, inside the cone too; it passed at 32 deg by that error.)
    assert got[outside & (radial > math.tan(math.radians(34)))].max() < 0.01 * exact.max()
    # Inside, away from the edge: near the exact value (measured 0.8% mean, 1.6% before
    # the splatted gradient).
    assert rel_errors(got[inside], exact[inside])[1] < 0.03


# The scene of test_blender_view_volume, numpy only: a 6 m floor of 61 x 61 vertices under
# three coloured point lights and a wide-blend spot, seen by a camera 6 m up tilted 50 deg
# (lens 30 mm on 36 mm, 16:9).
BLENDER_LIGHTS = (
    ('POINT', (-1.5, 0.5, 1.0), 60.0, (1.0, 0.4, 0.2)),
    ('POINT', (1.0, 1.5, 0.7), 30.0, (0.2, 0.5, 1.0)),
    ('POINT', (0.5, -1.5, 1.5), 80.0, (1.0, 1.0, 1.0)),
    ('SPOT', (-0.5, -0.5, 2.0), 150.0, (1.0, 0.9, 0.6)))


def blender_scene():
    u = np.linspace(-3.0, 3.0, 61)
    xs, ys = np.meshgrid(u, u, indexing='ij')
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype(np.float32)
    nrm = np.tile(np.float32([0.0, 0.0, 1.0]), (len(pts), 1))
    eye, tilt = np.array([0.0, -7.0, 6.0]), math.radians(50)
    camera = ViewCamera.look_at(eye, eye + (0.0, math.sin(tilt), -math.cos(tilt)),
                                   fov=2 * math.atan(18 / 30), aspect=16 / 9)
    lights = []
    for kind, pos, power, color in BLENDER_LIGHTS:
        m = np.eye(4)
        m[:3, 3] = pos  # identity rotation: the light points down -Z
        lights.append(Light(kind, m, color, power, spot_size=math.radians(70), spot_blend=0.3))
    return pts, nrm, camera, lights


# Relative RMSE bounds per light and for all four, at the default 160x90x16 and cut-off.
# Measured with the splatted gradient G: 0.062, 0.177, 0.010, 0.177 and 0.097 together; with
# the finite-difference gradient of A they were 0.056, 0.203, 0.008, 1.175 and 0.458 (the
# spot's cone factor slope turned the direction sideways over most of its lit disk). What is
# left is discretisation: at 32 x 320 x 180 it falls to 0.015, 0.048, 0.002, 0.049.
BLENDER_BOUNDS = {0: 0.08, 1: 0.22, 2: 0.02, 3: 0.22, 'all': 0.13}


@pytest.mark.parametrize('which', list(BLENDER_BOUNDS))
def test_blender_scene_lights_against_exact(which):
    pts, nrm, camera, lights = blender_scene()
    chosen = lights if which == 'all' else [lights[which]]
    exact = ref.exact_irradiance(pts, nrm, chosen)
    got, warnings, _ = bake(pts, nrm, chosen, camera)
    err = float(np.sqrt(np.mean((got - exact) ** 2)) / exact.mean())
    assert err < BLENDER_BOUNDS[which], (which, err)
    assert warnings == []


def test_wide_blend_spot_is_as_good_as_a_point():
    """A lone spot with a wide smoothstep blend (70 deg, blend 0.3: the factor rises from 29
    to 35 deg off the axis) is exact where a point light at the same place is: the cone
    factor scales the light, it no longer steers its direction. Its error is left at the
    cone's edge, where the trilinear A blurs the blend band over a slice spacing."""
    pts, nrm, camera, lights = blender_scene()
    spot = lights[3]
    point = Light('POINT', spot.matrix, spot.color, spot.power)
    angle = np.degrees(np.arctan(np.hypot(pts[:, 0] + 0.5, pts[:, 1] + 0.5) / 2.0))
    core = angle < 26  # inside the blend's start by more than a slice spacing (0.34 m)
    edge = (angle >= 26) & (angle < 39)
    got = {}
    for name, one in (('spot', spot), ('point', point)):
        exact = ref.exact_irradiance(pts, nrm, [one])
        got[name] = exact, bake(pts, nrm, [one], camera)[0]
    (exact, spot_got), (point_exact, point_got) = got['spot'], got['point']
    rmse = float(np.sqrt(np.mean((spot_got - exact) ** 2)) / exact.mean())
    # Measured 0.177 (1.175 with the finite-difference gradient): as large as the point
    # light 0.7 m above the floor of the same scene (0.177), not yet the 0.007 of a point here.
    assert rmse < 0.22, rmse
    # Inside the core the spot is the point light: measured mean error 0.38% and 0.36%.
    core_spot = rel_errors(spot_got[core], exact[core])[1]
    core_point = rel_errors(point_got[core], point_exact[core])[1]
    assert core_spot < 0.01 and core_spot < 2 * core_point + 0.002, (core_spot, core_point)
    # ... and the rest is the edge: measured 99.5% of the squared error.
    se = np.sum((spot_got - exact) ** 2, axis=1)
    assert se[edge].sum() > 0.9 * se.sum()


@pytest.mark.parametrize('policy', ['EXACT', 'CLAMP'])
def test_receivers_outside_the_view(policy):
    pts, nrm = floor(2000)
    # Receivers behind the camera and far off to the side.
    extra = np.array([[0, -10, 1], [8, 0, 0], [-9, 3, 0.5]], np.float32)
    all_pts = np.concatenate([pts, extra])
    all_nrm = np.concatenate([nrm, [[0, 0, 1]] * 3]).astype(np.float32)
    lights = [l for l in random_lights(20) if l.kind != 'AREA']
    got, warnings, timings = bake(all_pts, all_nrm, lights, view_outside=policy)
    exact = ref.exact_irradiance(all_pts, all_nrm, lights)
    assert len(warnings) == 1 and '3 receivers' in warnings[0] and 'outside' in warnings[0]
    assert np.isfinite(got).all() and (got >= 0).all()
    if policy == 'EXACT':
        assert 'exactly' in warnings[0] and 'view_outside' in timings
        ref.compare('viewvol_outside_exact', got[-3:] / exact.max(), exact[-3:] / exact.max(),
                    max_abs=1e-5)
    else:
        assert 'nearest point' in warnings[0]
        # Clamped: bounded by what the volume holds, never garbage.
        assert got[-3:].max() <= 4 * got[:-3].max()


def test_filters_run_and_stay_close():
    pts, nrm = floor(4000)
    lights = random_lights(20)
    exact = ref.exact_irradiance(pts, nrm, lights)
    # 'lookup' is the talk's other filter, averaging lookups at shading time (not a setting).
    for name, view_filter, lookup_taps in (('none', 'NONE', 1), ('splat', 'SPLAT', 1),
                                           ('lookup', 'NONE', TUNING.splat_taps)):
        got, _, _ = bake(pts, nrm, lights, tuning=volume(cutoff=0.0, lookup_taps=lookup_taps),
                         view_filter=view_filter)
        # Relative RMSE measured 0.12 for each filter (0.22 with the finite-difference
        # gradient).
        assert np.sqrt(np.mean((got - exact) ** 2)) / exact.mean() < 0.18, name
    with pytest.raises(VolumeGIError):
        DEFAULT.replace(view_filter='GAUSS')


def test_splat_filter_steadies_a_light_moving_in_depth():
    """The talk's aliasing: a light sliding through 8 slices makes the baked total flicker.
    Box-filtering along the view ray at splat time steadies it (at some cost in error)."""
    pts, nrm = floor(3000)
    near, far, _ = fit_depth_range(CAMERA, pts)
    flicker = {}
    for f in ('NONE', 'SPLAT'):
        ratio = []
        for y in np.linspace(0.0, 2.0, 17):
            lights = [light('POINT', (0.2, y, 0.6), 30.0)]
            got, _, _ = bake(pts, nrm, lights, tuning=volume(near_far=(near, far)),
                             view_slice_count=8, view_filter=f)
            ratio.append(got.sum() / ref.exact_irradiance(pts, nrm, lights).sum())
        flicker[f] = float(np.abs(np.diff(ratio)).max())
    # Largest step of baked/exact total between positions: measured 0.104 -> 0.052 (0.086 ->
    # 0.040 with the finite-difference gradient, whose stencil smoothed a little more).
    assert flicker['SPLAT'] < 0.7 * flicker['NONE'], flicker


def test_camera_and_depth_fit():
    cam = ViewCamera.look_at((0, -5, 0), (0, 0, 0), fov=math.radians(90), aspect=2.0)
    # Looking down -Z: a point 5 m ahead has depth 5 and sits at the image centre.
    z, u, v = cam.project([[0, 0, 0], [5, 0, 0], [0, 0, 2.5], [0, -6, 0]])
    assert np.allclose(z[:3], 5) and np.allclose(u[:3], [0, 1, 0]) and np.allclose(v[:3], [0, 0, 1])
    assert z[3] < 0
    near, far, visible = fit_depth_range(cam, [[0, 0, 0], [0, 5, 0], [0, -6, 0], [50, 0, 0]],
                                            margin=0.0)
    assert (near, far) == (5.0, 10.0) and visible.tolist() == [True, True, False, False]
    assert resolution(cam, 160) == (160, 80)
    assert math.isclose(ViewCamera.from_lens(np.eye(4), 18.0, 36.0).fov, math.pi / 2)
    with pytest.raises(VolumeGIError):
        fit_depth_range(cam, [[0, -9, 0]])


def test_bake_refuses_a_scene_without_camera_or_lights():
    pts, nrm = floor(100)
    lights = random_lights(3)
    # The estimate leaves both to bake, whose messages say what to do.
    for camera, chosen, message in ((None, lights, 'perspective camera'),
                                    (CAMERA, [], 'none is chosen')):
        assert vv.estimate_bytes(scene_of(pts, nrm, chosen, camera), DEFAULT) == 0
        with pytest.raises(VolumeGIError, match=message):
            bake(pts, nrm, chosen, camera)


def test_a_view_resolution_over_the_memory_limit_is_refused_naming_one_that_fits():
    """4096 voxels across (4096 x 2304 x 16 float8, 4.8 GB) is refused before any buffer is
    made, naming the largest resolution within the limit; that one bakes."""
    pts, nrm = floor(20000)  # with 300 lights: past where the exact sum is cheaper
    scene = SceneData(primitives.plane((0, 1, 0), (6, 6), (1, 1)), np.full((2, 3), 0.8), pts,
                      nrm, tuple(random_lights(300)), camera=CAMERA)
    settings = DEFAULT.replace(view_resolution=4096, memory_mb=512)
    with pytest.raises(VolumeGIError, match=r'View Resolution \d+ fits') as refused:
        ref.engine().bake(scene, settings)
    fits = int(re.search(r'View Resolution (\d+) fits', str(refused.value)).group(1))
    budget = settings.memory_mb * 2 ** 20
    assert vv.estimate_bytes(scene, settings.replace(view_resolution=fits)) <= budget
    assert vv.estimate_bytes(scene, settings.replace(view_resolution=fits + 1)) > budget
    result = ref.engine().bake(scene, settings.replace(view_resolution=fits))
    assert result.info['dims'][0] == fits and np.isfinite(result.colors).all()
    assert result.colors.mean() > 0


def test_exact_where_that_is_cheaper_and_the_volume_where_not():
    # Few lights at few receivers: the exact sum costs less than a volume, so the bake is
    # exact and says so; many lights at many receivers go through the volume.
    pts, nrm = floor(3000)
    few = tuple(random_lights(20))
    result = vv.bake(scene_of(pts, nrm, few), DEFAULT, ref.engine())  # the default Tuning
    assert result.info['exact'] and 'view_exact' in result.timings
    assert any('summed exactly' in w for w in result.warnings)
    exact = ref.exact_irradiance(pts, nrm, few)
    ref.compare('viewvol_exact_path', result.colors, exact, max_abs=1e-5 * exact.max())
    pts, nrm = floor(20000)
    many = tuple(random_lights(400))
    assert vv.exact_seconds(400, 20000) > vv.volume_seconds(400, 20000)
    result = vv.bake(scene_of(pts, nrm, many), DEFAULT, ref.engine())
    assert not result.info['exact'] and 'dims' in result.info


def test_suns_alone_are_added_exactly_and_say_only_that():
    pts, nrm = floor(500)
    lights = [light('SUN', (0, 0, 5), 3.0)]
    got, warnings, _ = bake(pts, nrm, lights, tuning=Tuning())  # exact where cheaper
    ref.compare('view_suns', got, ref.exact_irradiance(pts, nrm, lights), max_abs=1e-6)
    assert warnings == ["1 sun lights were added exactly (not splatted)"]
