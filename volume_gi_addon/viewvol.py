"""View-aligned irradiance volume: many moving lights at fixed cost (technique 3 of the talk).

The volume is ``slice_count`` slices parallel to the image plane, evenly spaced in 1/z
between near and far planes fitted to the receivers the camera sees, at a resolution that
follows the camera aspect (default 160 x 90 x 16, as LittleBigPlanet 2 shipped it). Every
point, spot and area light is splatted into it as its *average irradiance over all
directions*; shading reads that field and takes the light's direction from its gradient,
which is accumulated analytically at splat time. Unshadowed; all in Blender world space
(metres), results in DESIGN.md units (the value of Cycles' DIFFUSE direct bake with colour
off).

What the volume stores
----------------------
A point light of power P watts at distance r gives a surface facing it E0 = P / (4 pi^2 r^2)
(DESIGN.md); a surface with unit normal n gets E(n) = E0 max(0, n.l), l the unit direction
to the light. Averaged over all normals on the sphere, max(0, n.l) averages 1/4, so the
average irradiance is

    A(x) = sum_i E0_i(x) / 4 = sum_i I_i f_i(x) / r_i^2,       I_i = P_i / (16 pi^2),

with f_i the emission factor (1 for a point light, Cycles' smoothstep cone for a spot, and
max(0, cos) about the light's -Z for an area light treated as a point: an area light of
power P has radiance P / (pi A_light), so seen as a point it has intensity (P / pi) cos and a
facing surface bakes E0 = P cos / (pi^2 r^2), i.e. I = P / (4 pi^2)). A is stored per RGB
channel. Each light is multiplied by the window (1 - q^2)^2, q = r^2 / R_i^2, which takes
it to zero with a continuous slope at its cut-off radius R_i (see ``cutoff_radii``), so
every light touches a bounded set of voxels; the rest of each light, (1 - window), comes
from a coarse far-field volume added into every voxel (see "Far field" below), so the
stored field is every light's whole field. A voxel is 8 floats (one float8):

    (A_r, A_g, A_b, B, G_x, G_y, G_z, 0)
    B(x) = sum_i Abar_i(x) / r_i
    G(x) = sum_i f_i w_i grad(Ibar_i / r_i^2) = sum_i 2 Abar_i(x) lhat_i / r_i

with Abar_i the mean over channels of light i's share (window w_i and emission f_i
included), lhat_i the unit vector from x toward light i, r_i clamped below at the light's
r_min as in A. G is in *camera space* (the space the volume is splatted and shaded in); it
is trilinearly interpolated like A. B measures how coherent the light directions are, G
gives the direction (below).

Shading from the gradient (derivation)
--------------------------------------
For one point light, A = I / r^2 with r = |x - l|, so

    grad A = -2 I (x - l) / r^4 = 2 A (l - x) / r^2 = (2 A / r) * lhat.

The gradient points *toward* the light (A grows toward it), lhat = grad A / |grad A|, and
|grad A| = 2 A / r. The exact irradiance is then recovered from the field alone:

    E(n) = 4 A max(0, n . grad A / |grad A|)                                      (1)

which is the talk's formula. With a spot cone, an area lobe or the cut-off window,
A_i = f_i w_i I_i / r_i^2 and grad A_i = f_i w_i grad(I_i / r_i^2) + (I_i / r_i^2)
grad(f_i w_i). The second term is not the light's direction: a spot's smoothstep blend and
an area light's lobe slope across it, toward the axis, and over a wide blend that term
dominates, turning the 'light direction' sideways over most of the lit disk (measured:
relative RMSE 1.18 for one 70 deg spot with blend 0.3 over a floor); the window's slope is
along lhat but inflates |grad A_i|, over-weighting that light's direction among others and
pushing s (below) past 1. So the volume does not differentiate A. It stores the gradient
of the *unmasked* field, weighted by the mask,

    G = sum_i f_i w_i grad(I_i / r_i^2) = sum_i 2 A_i lhat_i / r_i,

accumulated analytically per light at splat time (a multiply and three FMAs per
light-voxel pair), and shades with G in place of grad A. For one light G is parallel to
lhat whatever f and w are, so (1) with G is exact for one light of any kind up to the
trilinear reconstruction of A and G, with no finite-difference error on top: near a light,
where 1/r^2 bends sharply between the coarse 1/z slices, central differences of the
interpolated A were poor (relative RMSE 0.20, now 0.18, for a point 0.7 m over a floor).
In what follows grad A means G.
For many lights G = sum_i (2 A_i / r_i) lhat_i points at a weighted mean direction, and (1)
over-darkens surfaces turned away from it (two equal lights on either side of a point give
G = 0 and no direction at all). What (1) lacks is how coherent the directions are. B
measures it: |G| <= 2 B, with equality exactly when all lights lie in one direction, so
s = |G| / (2 B) in [0, 1] is 1 for one light and 0 for light arriving evenly from opposite
sides (both sums clamp r alike, so s <= 1 holds voxel by voxel and after interpolation).
Write the exact value with c_i = n . lhat_i and max(0, c) = (c + |c|) / 2:

    E(n) = sum_i 4 A_i max(0, c_i) = 2 n . V + 2 sum_i A_i |c_i|,    V = sum_i A_i lhat_i.

Estimate V from the field: V = grad A * A / (2 B) (exact when all lights are equally far; in
general it weights near lights' directions more), so |V| = s A and n . V = s A c with
c = n . ghat. The unknown sum_i A_i |c_i| lies between |n . V| (one direction) and A
(all along n); take |n . V| plus half of the incoherent remainder, (1 - s)(A - |n . V|) / 2,
which is exact for one light (s = 1) and for isotropic light (s = 0: sum A_i |c_i| = A / 2):

    E(n) = A (4 s max(0, c) + (1 - s)(1 - s |c|))                                 (2)

This is the default ('coherence'). Its average over all normals is A (1 - s (1 - s) / 2),
within 1/8 of A; on a floor lit by lights all around it (a ring at elevation e: s = sin e)
it errs by A (1 - s)^2 where the plain blend A (4 s max(0, c) + 1 - s) errs by A (1 - s)
(measured in numpy on 1,000 random lights over a floor: relative RMSE 0.33 for (2), 0.41 for
the blend, 0.89 for (1)). Both use G of the mean channel for the direction and scale each
channel's A, exact for one light of any colour. ``mode='gradient'`` gives (1). What is left
for one light is reconstruction: the trilinear A blurs a spot's cone edge over a slice
spacing (inside the cone the spot is as exact as a point light), and 1/r^2 near a light is
coarsely sampled by 16 slices; both fall with slice count and resolution. For many lights
all above the receivers (the benchmark's floor) (2) itself over-counts: there almost every
c_i > 0, so sum_i A_i |c_i| ~ n . V, and the added half-remainder is surplus. Evaluated on
exact A, B and G (numpy, no volume) it errs 0.25 with the mean 1.23x the exact at 1,000
lights; the volume now gives the same (0.25). The finite-difference gradient
under-estimated |grad A|, hence s (mean 0.53 against 0.67 exact, 0.66 now), which offset
this by chance (0.13 there, while 0.46 on the four-light scene of
test_engine_viewvol).

Cut-off
-------
A light's contribution is dropped where it falls below ``cutoff`` times the view's light
level Lv = sum_i Imax_i / max(d_i, D)^2 (d_i the light's distance from the centre of the
fitted frustum's bounding sphere, D its radius): R_i = sqrt(Imax_i / (cutoff * Lv)). One
light reaches 1/sqrt(cutoff) bounding radii, covering the view; with n equal lights each
reaches D / sqrt(cutoff * n), so splat work per light falls as n grows and the total stays
roughly fixed (the fixed-cost property of the talk). The price would be the dropped tails:
each light's error is at most about 1.1 * cutoff * Lv at any point, but n lights drop n
tails, and over a floor (1/r^2 integrated over a plane grows like log r) they add up: on the
benchmark's floor the near splat alone keeps 0.91, 0.32 and 0.025 of the exact mean light at
100, 1,000 and 10,000 lights (relative RMSE 0.24, 0.70, 1.00; without a cut-off 0.31, 0.25,
0.25, which is formula (2)'s own error there). The far field puts the tails back.

Far field (the tails beyond the cut-off)
----------------------------------------
Each light is split into its near field w_i * field_i (the splat above, exact within R_i)
and its tail (1 - w_i) * field_i, the same A, B and G channels weighted by 1 - w_i (0 at the
light, rising with a continuous slope to 1 at R_i and beyond). The tails of *all* lights are
gathered into a coarse volume (``far_dims``: 1/FAR_SCALE = 1/16 of the fine x and y
resolution plus one node, nodes spanning the image edge to edge, and all slices: 11 x 7 x 16
at the default size) by the ``far_field`` kernel, then trilinearly upsampled and added into
every fine voxel by ``splat`` before shading, so shading is unchanged. The gather is over
light clusters, in the spirit of lightcuts (``cluster_lights``): the lights are binned into
at most FAR_CLUSTERS = 512 about-cubic cells of a grid over their bounding box; each cluster
keeps its intensity-weighted centroid, its summed colour, its radius rho and largest cut-off
radius R_max, and an 8 x 8 octahedral table of its summed emission (mean intensity times
each light's spot cone or area lobe toward the texel's direction, kernel ``far_table``).
A 2 x 2 x 2 block of coarse nodes farther than rho + max(R_max, kappa rho) (kappa = 2) from
the centroid sees every light of the cluster past its cut-off (tail = 1) and takes the
cluster as one point light with the tabulated lobe (the weighted centroid cancels the dipole
term, leaving an error ~ (rho / d)^2); nearer, it adds the cluster's lights one by one with
their exact tail weight. The cost is O(coarse nodes x (clusters + the lights near each
block)), independent of the light count once clustered: 0.5, 2.6 and 5.9 ms at 100, 1,000 and
10,000 lights (bench/results/viewvol.json, 'far', on a loaded machine), plus about 1 ms for
clustering and the upsampling in splat.

What it conserves, measured (bench scene, 2,000 floor receivers): the average irradiance A
at the receivers is 1.000, 0.982 and 0.998 of the no-cut-off volume's at 100, 1,000 and
10,000 lights (relative RMSE of A 0.003, 0.022, 0.017; at 1/8 resolution it is 0.996-1.001,
at twice the far-field cost); |G| is 0.997, 0.953, 0.932 of it (the coarse volume blurs the
directions a little, lowering s). The baked light is then 1.20, 1.17 and 1.10 of the exact
(formula (2)'s over-count, 1.20-1.23 without a cut-off, is what remains; the lower |G|
offsets it slightly) with relative RMSE 0.31, 0.20 and 0.16 (0.31, 0.25, 0.25 without a
cut-off). No seam: near plus far is one continuous field, each light's window handing its
field continuously to the coarse tail (test_no_seam_at_the_cut_off_radius: the largest step
of the error along a line through a cut-off radius is 0.004 of the mean, and the error
within 0.2 R of it 0.15 of the mean against 0.80 without the far field). What the far field
does not model: detail finer than a coarse node (about 1/16 of the image width) in the
tails, the emission lobes beyond the table's 8 x 8 directions for far clusters, and a
cluster's colour varying with direction. Single lights are unchanged up to the tail of
their own window (R reaches 4.5 bounding radii, so the tail is below 1% of the light in
view). ``far_field=False`` gives the near splat alone.

Filtering (the talk's aliasing warning)
----------------------------------------
16 slices in 1/z sample the field coarsely along the view ray; a light moving in depth
between slices changes what its neighbours receive unevenly. ``filter='splat'`` box-filters
each voxel along the view ray over one slice spacing (``filter_taps`` samples) when lights
are splatted ("blur at light render time"); ``filter='lookup'`` averages ``filter_taps``
lookups spread over one slice spacing along the view ray at shading time ("super-sampling at
surface render time"). Both trade some sharpness for stability; 'none' point-samples.

Receivers outside the volume
----------------------------
Receivers behind the camera, outside the image or outside [near, far] (only possible when
near/far are given rather than fitted) get ``outside='exact'`` (default): the exact
unshadowed sum over all lights, in an OpenCL kernel; or ``outside='clamp'``: the lookup at
the nearest point of the volume. Either way the count and the policy come back as a
warning string. Sun lights are not splatted (they are not local): they are added exactly
per receiver, E = S / pi * max(0, n . -dir) for strength S W/m^2.
"""

import math
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .clctx import LOCAL_SIZE, float4, int4, padded, upload, xyz0
from .errors import VolumeGIError
from .scene import ViewCamera  # noqa: F401  (re-exported: the camera the volume follows)

TILE = 8  # screen tile edge in voxels: a 64-item work-group is one tile of one slice
VOXEL_BYTES = 32  # float8: A (RGB), B, G (xyz, camera space), unused
DEFAULT_WIDTH = 160
DEFAULT_SLICES = 16
DEFAULT_CUTOFF = 0.05
DEFAULT_MARGIN = 0.02  # fitted near/far widened by this fraction of the depth
FAR_SCALE = 16  # far-field volume: 1/16 of the fine resolution in x and y (+1 node), all slices
FAR_CLUSTERS = 512  # at most this many light clusters for the far field
FAR_KAPPA = 2.0  # a cluster is one point beyond kappa times its radius (and its cut-offs)
FAR_TABLE = 8  # octahedral emission table per cluster: FAR_TABLE x FAR_TABLE directions
MIN_RADIUS = 1e-3  # metres: closer than this a light is treated as this far (no 1/0)
FILTERS = ('none', 'splat', 'lookup')
OUTSIDE = ('exact', 'clamp')
MODES = ('coherence', 'gradient')
KINDS = ('POINT', 'SPOT', 'AREA')


def fit_depth_range(camera, points, margin=DEFAULT_MARGIN):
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


def resolution(camera, res=DEFAULT_WIDTH):
    """(nx, ny) voxels per slice: ``res`` as a width following the camera aspect, or an
    explicit (nx, ny)."""
    if np.ndim(res) == 0:
        nx = int(res)
        ny = max(1, int(round(nx / camera.aspect)))
    else:
        nx, ny = (int(r) for r in res)
    if nx < 2 or ny < 2:
        raise VolumeGIError(f"The view volume needs at least 2 x 2 voxels a slice, not {nx} x {ny}")
    return nx, ny


def pack_lights(lights, matrix=None):
    """Point, spot and area lights as kernel records; suns and others left out.

    lights: iterable of scene.Light. matrix: optional (4, 4) transform applied to positions and
    axes (world -> camera). Returns (records (L, 4, 4) float32, suns list, skipped names): a
    record is (position, 1/R^2 = 0), (average intensity RGB, its mean), (emission axis,
    cos_half), (inv_spread, lobe, r_min^2, 0), as viewvol.cl documents; intensity in bake
    units times m^2 (average irradiance at 1 m). Vectorised: 10,000 lights take milliseconds.
    """
    lights = list(lights)
    suns = [light for light in lights if light.kind == 'SUN']
    local = [light for light in lights if light.kind != 'SUN']
    if not local:
        return np.zeros((0, 4, 4), np.float32), suns, []
    m = np.array([light.matrix for light in local], np.float64).reshape(-1, 4, 4)
    kind = np.array([KINDS.index(light.kind) if light.kind in KINDS else -1 for light in local])
    power = np.array([light.power for light in local], np.float64)
    color = np.array([light.color for light in local], np.float64).reshape(-1, 3)
    radius = np.array([light.radius for light in local], np.float64)
    size = np.array([light.spot_size for light in local], np.float64)
    blend = np.array([light.spot_blend for light in local], np.float64)
    ok = (kind >= 0) & (power > 0) & np.isfinite(m).all(axis=(1, 2)) & np.isfinite(color).all(1)
    skipped = [local[i].name or local[i].kind for i in np.flatnonzero(~ok)]
    m, kind, power, color = m[ok], kind[ok], power[ok], color[ok]
    radius, size, blend = radius[ok], size[ok], blend[ok]
    axis = -m[:, :3, 2]
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(length > 0, axis / np.maximum(length, 1e-300), [0.0, 0.0, -1.0])
    area, spot = kind == KINDS.index('AREA'), kind == KINDS.index('SPOT')
    # Average irradiance at 1 m: P/(16 pi^2) for point and spot, P/(4 pi^2) times the cosine
    # lobe for an area light seen as a point (see the module docstring).
    rgb = (power / np.where(area, 4 * math.pi ** 2, 16 * math.pi ** 2))[:, None] * color
    cos_half = np.where(spot, np.cos(0.5 * np.minimum(size, math.pi)), -2.0)
    spread = (1 - cos_half) * blend
    inv_spread = np.where(spot & (spread > 1e-12), 1.0 / np.maximum(spread, 1e-12),
                          np.where(spot, 1e20, 1.0))
    r_min = np.maximum(radius, MIN_RADIUS)
    records = np.zeros((len(m), 4, 4), np.float64)
    records[:, 0, :3] = m[:, :3, 3]
    records[:, 1, :3], records[:, 1, 3] = rgb, rgb.mean(axis=1)
    records[:, 2, :3], records[:, 2, 3] = axis, cos_half
    records[:, 3, 0], records[:, 3, 1], records[:, 3, 2] = inv_spread, area, r_min * r_min
    if matrix is not None:
        records = transform_records(records, matrix)
    return records.astype(np.float32), suns, skipped


def transform_records(records, matrix):
    """Light records (L, 4, 4) with positions and axes moved by the rigid (4, 4) ``matrix``."""
    t = np.asarray(matrix, np.float64)
    out = np.array(records, np.float64)
    out[:, 0, :3] = out[:, 0, :3] @ t[:3, :3].T + t[:3, 3]
    out[:, 2, :3] = out[:, 2, :3] @ t[:3, :3].T
    return out.astype(np.float32)


def sun_irradiance(normals, suns):
    """(N, 3) float32 exact value of sun lights: strength S W/m^2 gives S/pi on a facing
    surface (Cycles' diffuse bake, colour off); normals (N, 3) unit world vectors."""
    out = np.zeros((len(normals), 3), np.float64)
    for sun in suns:
        d = -np.asarray(sun.matrix, np.float64)[:3, 2]
        d /= max(np.linalg.norm(d), 1e-30)
        facing = np.maximum(np.asarray(normals, np.float64) @ -d, 0.0)
        out += facing[:, None] * (sun.power / math.pi) * np.asarray(sun.color, np.float64)
    return out.astype(np.float32)


def exact_irradiance(points, normals, lights, chunk=1 << 22):
    """The exact unshadowed per-light sum, numpy (float64, vectorised over light chunks).

    points, normals: (N, 3) world positions (metres) and unit normals; lights: scene.Light
    iterable (point, spot, area as points, sun). Returns (N, 3) float32 in DESIGN.md units:
    sum_i 4 I_i f_i max(0, n . l_i) / max(r_i, r_min)^2.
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


def cutoff_radii(records, centre, radius, cutoff=DEFAULT_CUTOFF):
    """(L,) cut-off radius R_i in metres of each light record: where its average irradiance
    Imax_i / r^2 falls to ``cutoff`` times the view level Lv = sum_i Imax_i / max(d_i, D)^2
    (d_i = distance of light i from ``centre``, D = ``radius``: the frustum's bounding
    sphere). cutoff <= 0 gives infinite radii (every light reaches every voxel)."""
    imax = records[:, 1, :3].max(axis=1).astype(np.float64)
    if cutoff <= 0 or len(records) == 0:
        return np.full(len(records), np.inf)
    d2 = np.sum((records[:, 0, :3].astype(np.float64) - centre) ** 2, axis=1)
    level = float(np.sum(imax / np.maximum(d2, radius * radius)))
    return np.sqrt(imax / (cutoff * level))


def bin_lights(records, radii, dims, tangents, w_near, dw, taps=1):
    """CSR lists of the lights whose cut-off sphere reaches each (tile, slice) bin.

    records: (L, 4, 4) camera-space light records; radii: (L,) metres. dims = (nx, ny, nz);
    bins are TILE x TILE voxels of one slice, tile x fastest, then tile y, then slice.
    With taps > 1 a slice stands for the slab of depths one slice spacing around it.
    Returns (bin_start (bins+1,) int32, bin_lights (P,) int32, (tiles_x, tiles_y)).
    """
    nx, ny, nz = dims
    tiles_x, tiles_y = -(-nx // TILE), -(-ny // TILE)
    tx, ty = tangents
    pos = records[:, 0, :3].astype(np.float64)
    xc, yc, zc = pos[:, 0:1], pos[:, 1:2], -pos[:, 2:3]  # (L, 1): depth positive in front
    k = np.arange(nz)[None, :]
    half = 0.5 * abs(dw) if taps > 1 else 0.0
    w0 = w_near + k * dw
    z_lo, z_hi = 1.0 / (w0 + half), 1.0 / np.maximum(w0 - half, 1e-12)  # slab's depth range
    gap = np.maximum(np.maximum(z_lo - zc, zc - z_hi), 0.0)  # (L, S) light to slab distance
    # Only the (light, slice) pairs the sphere reaches, in light-major order: with many
    # lights each reaches few slices, and the rest is work on these alone.
    li, sk = np.nonzero(gap < radii[:, None])
    gap = gap[li, sk]
    R = radii[li]
    rho = np.sqrt(np.maximum(R * R - gap * gap, 0.0))
    z_lo, z_hi = z_lo[0, sk], z_hi[0, sk]
    # The sphere's cross-section in a plane of depth z spans x in [xc - rho, xc + rho]; in
    # image coordinates u = x / (z tx), monotonic in 1/z, so the slab's ends bound it.
    def span(c, t, n):
        """First and last tile (first clipped at 0, last at the image's last tile; last <
        first when none) whose voxel centres, at continuous index (u + 1) n / 2 - 1/2, fall in
        the cross-section. An infinite radius spans the image (fmax/fmin also map NaN so)."""
        s_lo, s_hi = (0.5 * n / t) / z_lo, (0.5 * n / t) / z_hi
        off = 0.5 * n - 0.5
        with np.errstate(invalid='ignore', over='ignore'):
            a, b = c - rho, c + rho
            lo = np.minimum(a * s_lo, a * s_hi)
            hi = np.maximum(b * s_lo, b * s_hi)
            # floor(floor(x) / TILE) == floor(x / TILE) exactly (TILE a power of 2), and
            # true division is 5x faster than numpy's float floor division.
            lo += off
            lo *= 1.0 / TILE
            np.floor(lo, out=lo)
            hi += off
            np.ceil(hi, out=hi)
            hi *= 1.0 / TILE
            np.floor(hi, out=hi)
        return np.fmax(lo, 0.0), np.fmin(hi, -(-n // TILE) - 1.0)

    ix0, ix1 = span(xc[li, 0], tx, nx)
    iy0, iy1 = span(yc[li, 0], ty, ny)
    cx = np.maximum(ix1 - ix0 + 1, 0).astype(np.int64)
    cy = np.maximum(iy1 - iy0 + 1, 0).astype(np.int64)
    total = int((cx * cy).sum())
    bins = tiles_x * tiles_y * nz
    if total == 0:
        return np.zeros(bins + 1, np.int32), np.zeros(1, np.int32), (tiles_x, tiles_y)
    # Expand each (light, slice) rectangle of tiles into its rows of tiles, then each row
    # into entries: a row is a run of consecutive bins, so an entry's bin is its own index
    # plus its row's (first bin - first entry). Entries keep the pair order (light, slice),
    # so each bin's lights come out in light order after the stable sort.
    first = ix0.astype(np.int64) + tiles_x * (iy0.astype(np.int64) + tiles_y * sk)
    rows = np.where(cx > 0, cy, 0)
    row_pair = np.repeat(np.arange(rows.size), rows)
    row_in_pair = np.arange(row_pair.size) - np.repeat(np.cumsum(rows) - rows, rows)
    row_width = cx[row_pair]
    row_shift = first[row_pair] + tiles_x * row_in_pair - (np.cumsum(row_width) - row_width)
    bin_id = (np.arange(total) + np.repeat(row_shift, row_width)).astype(np.int32)
    light = np.repeat(li[row_pair].astype(np.int32), row_width)
    # Fewer than 2^16 bins: a stable argsort of 16-bit keys is numpy's radix sort, O(P).
    order = np.argsort(bin_id.astype(np.uint16) if bins < 65536 else bin_id, kind='stable')
    start = np.zeros(bins + 1, np.int64)
    np.cumsum(np.bincount(bin_id, minlength=bins), out=start[1:])
    return start.astype(np.int32), light[order].astype(np.int32), (tiles_x, tiles_y)


def cluster_lights(records, radii, clusters=FAR_CLUSTERS, kappa=FAR_KAPPA):
    """Lights grouped into at most ``clusters`` cells of a uniform grid over their bounding box
    (cells about cubic), for the far field.

    records: (L, 4, 4) camera-space records; radii: (L,) cut-off radii (metres, finite).
    Returns (order (L,) light indices sorted by cluster, start (C+1,) int32 CSR, cluster
    records (C, 2, 4) float32: (intensity-weighted centroid xyz, near distance), (rgb / mean
    of the summed intensity, 0)). The near distance is rho + max(R_max, kappa rho), rho the
    cluster's radius about its centroid and R_max its largest cut-off radius: farther than
    that, every light of the cluster is past its cut-off and the cluster is within a
    quadrupole error ~ (rho / d)^2 of one point at its centroid.
    """
    pos = records[:, 0, :3].astype(np.float64)
    mean = np.maximum(records[:, 1, 3].astype(np.float64), 1e-30)
    n = len(pos)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    ext = np.maximum(hi - lo, max(float((hi - lo).max()), 1e-6) * 1e-3)
    side = (np.prod(ext) / min(clusters, n)) ** (1 / 3)
    cells = np.maximum(np.floor(ext / side), 1).astype(np.int64)
    while np.prod(cells) > clusters:
        cells[np.argmax(cells)] -= 1
    idx = np.minimum(((pos - lo) / ext * cells).astype(np.int64), cells - 1)
    cid = idx[:, 0] + cells[0] * (idx[:, 1] + cells[1] * idx[:, 2])
    counts = np.bincount(cid, minlength=int(np.prod(cells)))
    used = counts > 0
    cid = (np.cumsum(used) - 1)[cid]
    counts = counts[used]
    k = len(counts)
    w = np.bincount(cid, mean, k)
    centroid = np.stack([np.bincount(cid, mean * pos[:, a], k) for a in range(3)], 1) / w[:, None]
    rgb = np.stack([np.bincount(cid, records[:, 1, a].astype(np.float64), k) for a in range(3)], 1)
    order = np.argsort(cid, kind='stable')
    start = np.zeros(k + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    dist = np.linalg.norm(pos[order] - centroid[cid[order]], axis=1)
    rho = np.maximum.reduceat(dist, start[:-1])
    rmax = np.maximum.reduceat(np.asarray(radii, np.float64)[order], start[:-1])
    out = np.zeros((k, 2, 4), np.float32)
    out[:, 0, :3] = centroid
    out[:, 0, 3] = rho + np.maximum(rmax, kappa * rho)
    out[:, 1, :3] = rgb / w[:, None]
    return order, start.astype(np.int32), out


def far_dims(dims, scale=FAR_SCALE, slices=None):
    """(cnx, cny, cnz) nodes of the far-field volume for a fine volume of ``dims``: nodes
    span the image edge to edge (u = -1 + 2 i / (cnx - 1)), so cnx = ceil(nx / scale) + 1."""
    nx, ny, nz = dims
    return (-(-nx // scale) + 1, -(-ny // scale) + 1, int(slices or nz))


@dataclass
class ViewVolume:
    """A splatted view volume on the device.

    buffer: nz*ny*nx float8 voxels, x-fastest: (average irradiance R, G, B, the B term,
    the splatted gradient G xyz in camera space, 0), see the module docstring. near, far:
    depth range in metres; slice k lies at depth 1 / (w_near + k dw). dims = (nx, ny, nz).
    ``records`` are the camera-space light records splatted (with 1/R^2 filled in),
    ``world_records`` the same in world space.
    """

    camera: ViewCamera
    near: float
    far: float
    dims: tuple
    buffer: object
    records: np.ndarray
    world_records: np.ndarray
    bin_entries: int
    taps: int = 1
    far_field: bool = False  # the lights' tails beyond their cut-off were added
    clusters: int = 0  # light clusters the far field gathered

    @property
    def w_near(self):
        return 1.0 / self.near

    @property
    def dw(self):
        return (1.0 / self.far - 1.0 / self.near) / max(self.dims[2] - 1, 1)

    def frustum(self):
        tx, ty = self.camera.tangents
        return float4(tx, ty, self.w_near, self.dw)

    def slice_depths(self):
        """(nz,) depth of each slice, metres."""
        return 1.0 / (self.w_near + np.arange(self.dims[2]) * self.dw)

    def voxel_points(self):
        """(nz, ny, nx, 3) camera-space voxel centres (float64)."""
        nx, ny, nz = self.dims
        tx, ty = self.camera.tangents
        u = (np.arange(nx) + 0.5) * 2 / nx - 1
        v = (np.arange(ny) + 0.5) * 2 / ny - 1
        z = self.slice_depths()
        return np.stack(np.broadcast_arrays(u[None, None, :] * tx * z[:, None, None],
                                            v[None, :, None] * ty * z[:, None, None],
                                            -z[:, None, None] + 0 * u[None, None, :]), axis=-1)

    def array(self, queue):
        """The voxels as an (nz, ny, nx, 8) float32 host array: A (RGB), B, G (xyz,
        camera space), 0."""
        nx, ny, nz = self.dims
        out = np.empty((nz, ny, nx, 8), np.float32)
        cl.enqueue_copy(queue, out, self.buffer)
        return out

    def release(self):
        self.buffer.release()


def build_volume(queue, program, lights, camera, near, far, slice_count=DEFAULT_SLICES,
                 res=DEFAULT_WIDTH, cutoff=DEFAULT_CUTOFF, splat_taps=1, timings=None,
                 far_field=True, far_scale=FAR_SCALE, far_slices=None,
                 far_clusters=FAR_CLUSTERS, far_kappa=FAR_KAPPA):
    """Splat ``lights`` (scene.Light iterable, suns skipped, see sun_irradiance; or world-space
    records (L, 4, 4) from pack_lights, the fast path for lights that move) into a
    view volume between depths ``near`` and ``far`` (metres). res: width (height follows the
    aspect) or (nx, ny). splat_taps > 1 box-filters along the view ray. far_field: add the
    lights' tails beyond their cut-off from a coarse volume (far_dims(dims, far_scale,
    far_slices) nodes) gathered over at most far_clusters light clusters (cluster_lights);
    off, each light simply ends at its cut-off radius. Timings: 'bin' is all host work
    (binning and clustering), 'splat' all device work (far field included; 'far' alone).
    Returns ViewVolume."""
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    if not (0 < near < far and np.isfinite(far)):
        raise VolumeGIError(f"The view volume needs 0 < near < far, not {near} .. {far}")
    if slice_count < 2:
        raise VolumeGIError(f"The view volume needs at least 2 slices, not {slice_count}")
    nx, ny = resolution(camera, res)
    dims = (nx, ny, int(slice_count))
    view = camera.view_matrix()
    world = lights if isinstance(lights, np.ndarray) else pack_lights(lights)[0]
    world = np.array(world, np.float32).reshape(-1, 4, 4)
    records = transform_records(world, view)
    tx, ty = camera.tangents
    # Bounding sphere of the frustum: centre on the axis mid-depth, through a far corner.
    mid = 0.5 * (near + far)
    centre = np.array([0.0, 0.0, -mid])
    radius = float(np.linalg.norm([far * tx, far * ty, far - mid]))
    radii = cutoff_radii(records, centre, radius, cutoff)
    inv_r2 = np.where(np.isinf(radii), 0.0, 1.0 / np.maximum(radii, 1e-30) ** 2)
    records[:, 0, 3] = inv_r2
    world[:, 0, 3] = inv_r2
    vol = ViewVolume(camera, float(near), float(far), dims, None, records, world, 0, splat_taps)
    start, entries, (tiles_x, tiles_y) = bin_lights(records, radii, dims, (tx, ty), vol.w_near,
                                                    vol.dw, splat_taps)
    vol.bin_entries = int(start[-1])
    use_far = bool(far_field) and len(records) > 0 and np.isfinite(radii).all()
    cdims = far_dims(dims, far_scale, far_slices)
    if use_far:
        if min(cdims) < 2:
            raise VolumeGIError(f"The far-field volume needs at least 2 nodes an axis, not {cdims}")
        order, cstart, crec = cluster_lights(records, radii, far_clusters, far_kappa)
        vol.clusters = len(crec)
    timings['bin'] = time.perf_counter() - t0
    t1 = time.perf_counter()
    ctx = queue.context
    mf = cl.mem_flags
    keep = []
    cw_near, cdw = vol.w_near, (1.0 / far - 1.0 / near) / (cdims[2] - 1)
    if use_far:
        sorted_rec = np.ascontiguousarray(records[order])
        m = FAR_TABLE
        bufs = [upload(ctx, a) for a in (sorted_rec, cstart, crec)]
        table_buf = cl.Buffer(ctx, mf.READ_WRITE, 4 * len(crec) * m * m)
        far_buf = cl.Buffer(ctx, mf.READ_WRITE, VOXEL_BYTES * int(np.prod(cdims)))
        program.far_table(queue, padded(len(crec) * m * m), (LOCAL_SIZE,), bufs[0], bufs[1],
                          np.int32(len(crec)), np.int32(m), table_buf)
        bx, by, bz = (-(-c // 2) for c in cdims)
        program.far_field(queue, padded(bx * by * bz), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2],
                          np.int32(len(crec)), table_buf, np.int32(m),
                          int4(*cdims, bx), np.int32(by), float4(tx, ty, cw_near, cdw), far_buf)
        queue.finish()
        timings['far'] = time.perf_counter() - t1
        keep = bufs + [table_buf, far_buf]
        far_map = float4(0.5 * (cdims[0] - 1), 0.5 * (cdims[1] - 1), 1.0 / cdw, 1.0)
    else:
        far_buf = cl.Buffer(ctx, mf.READ_ONLY, VOXEL_BYTES)
        keep = [far_buf]
        far_map = float4(0, 0, 0, 0)
    vol.far_field = use_far
    rec = records if len(records) else np.zeros((1, 4, 4), np.float32)
    light_buf = upload(ctx, rec)
    start_buf = upload(ctx, start)
    entry_buf = upload(ctx, entries)
    vol.buffer = cl.Buffer(ctx, mf.READ_WRITE, VOXEL_BYTES * nx * ny * dims[2])
    groups = tiles_x * tiles_y * dims[2]
    program.splat(queue, padded(groups * TILE), (LOCAL_SIZE,), light_buf, start_buf,
                  entry_buf, int4(nx, ny, dims[2], tiles_x), np.int32(tiles_y), vol.frustum(),
                  np.int32(max(1, splat_taps)), far_buf, int4(*cdims, 0), far_map, vol.buffer)
    queue.finish()
    for buf in [light_buf, start_buf, entry_buf] + keep:
        buf.release()
    timings['splat'] = time.perf_counter() - t1
    return vol


def shade(queue, program, volume, points, normals, mode='coherence', lookup_taps=1):
    """Per-receiver value from the volume.

    points, normals: (N, 3) world positions (metres) and unit normals. mode: 'coherence'
    (formula (2) of the module docstring) or 'gradient' (the talk's formula (1)).
    lookup_taps > 1 supersamples along the view ray. Returns (colors (N, 3) float32 in
    DESIGN.md units, outside (N,) bool: receivers beyond the volume, whose value is the
    clamped lookup).
    """
    if mode not in MODES:
        raise VolumeGIError(f"Unknown view volume shading mode '{mode}'; use one of {MODES}")
    ctx = queue.context
    mf = cl.mem_flags
    n = len(points)
    view = volume.camera.view_matrix().astype(np.float32)
    points_buf = upload(ctx, xyz0(points))
    normals_buf = upload(ctx, xyz0(normals))
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 16 * max(n, 1))
    program.shade(queue, padded(n), (LOCAL_SIZE,), points_buf, normals_buf, np.int32(n),
                  view[0].copy(), view[1].copy(), view[2].copy(), volume.buffer,
                  int4(*volume.dims), volume.frustum(),
                  float4(1.0 / volume.far, 1e-4), np.int32(0 if mode == 'gradient' else 1),
                  np.int32(max(1, lookup_taps)), out_buf)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in (points_buf, normals_buf, out_buf):
        buf.release()
    return out[:, :3], out[:, 3] > 0.5


def exact_cl(queue, program, points, normals, records, index=None):
    """The exact unshadowed sum over all world-space light ``records`` (pack_lights) at
    points[index], in OpenCL. Returns (len(index), 3) float32 in DESIGN.md units."""
    index = np.arange(len(points)) if index is None else np.asarray(index)
    n = len(index)
    if n == 0 or len(records) == 0:
        return np.zeros((n, 3), np.float32)
    ctx = queue.context
    mf = cl.mem_flags
    bufs = [upload(ctx, a) for a in
            (xyz0(points), xyz0(normals), np.ascontiguousarray(index, np.int32),
             np.ascontiguousarray(records, np.float32))]
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 16 * n)
    program.exact(queue, padded(n), (LOCAL_SIZE,), bufs[0], bufs[1], bufs[2], np.int32(n),
                  bufs[3], np.int32(len(records)), out_buf)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    for buf in bufs + [out_buf]:
        buf.release()
    return out[:, :3]


def bake_view_volume(queue, program, points, normals, lights, camera,
                     slice_count=DEFAULT_SLICES, res=DEFAULT_WIDTH, filter='none',
                     filter_taps=3, cutoff=DEFAULT_CUTOFF, mode='coherence', outside='exact',
                     near_far=None, far_field=True):
    """Direct light of ``lights`` at receivers through a view-aligned irradiance volume.

    points, normals: (N, 3) world positions (metres) and unit normals; lights: scene.Light
    iterable (point, spot, area as points; suns added exactly; others skipped with a
    warning); camera: ViewCamera. slice_count, res: volume size (res a width following the
    aspect, or (nx, ny)). filter: 'none', 'splat' or 'lookup' with filter_taps samples over
    one slice spacing. cutoff: relative threshold below which a light's contribution is
    dropped (see cutoff_radii). mode: 'coherence' or 'gradient' shading. outside: 'exact' or
    'clamp' for receivers beyond the volume. near_far: (near, far) metres, else fitted to the
    visible receivers. far_field: add the lights' tails beyond their cut-off from the coarse
    far-field volume (see the module docstring). program: ``clctx.build_program(ctx, 'viewvol')``.
    Returns (colors (N, 3) float32 in DESIGN.md units, warnings [str], timings {stage: s}).
    """
    if filter not in FILTERS:
        raise VolumeGIError(f"Unknown view volume filter '{filter}'; use one of {FILTERS}")
    if outside not in OUTSIDE:
        raise VolumeGIError(f"Unknown out-of-view policy '{outside}'; use one of {OUTSIDE}")
    t0 = time.perf_counter()
    timings, warnings = {}, []
    points = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
    normals = np.ascontiguousarray(normals, np.float32).reshape(-1, 3)
    lights = tuple(lights)
    if near_far is None:
        near, far, _ = fit_depth_range(camera, points)
    else:
        near, far = (float(v) for v in near_far)
    timings['fit'] = time.perf_counter() - t0
    t_pack = time.perf_counter()
    records, suns, skipped = pack_lights(lights)
    timings['pack'] = time.perf_counter() - t_pack
    if skipped:
        warnings.append(f"{len(skipped)} lights without power or of an unsupported kind were "
                        f"skipped: {', '.join(skipped[:5])}{' ...' if len(skipped) > 5 else ''}")
    if any(light.kind == 'AREA' for light in lights):
        warnings.append("Area lights are treated as points at their centre with a cosine lobe "
                        "(soft near-field falloff and size are not modelled)")
    taps = max(1, int(filter_taps))
    volume = build_volume(queue, program, records, camera, near, far, slice_count, res, cutoff,
                          taps if filter == 'splat' else 1, timings, far_field=far_field)
    try:
        t1 = time.perf_counter()
        colors, out = shade(queue, program, volume, points, normals, mode,
                            taps if filter == 'lookup' else 1)
        timings['shade'] = time.perf_counter() - t1
        if out.any():
            t2 = time.perf_counter()
            count = int(out.sum())
            if outside == 'exact':
                idx = np.flatnonzero(out)
                colors[idx] = exact_cl(queue, program, points, normals, volume.world_records, idx)
                warnings.append(f"{count} receivers lie outside the camera's view volume; their "
                                "light was summed exactly over every light (slower)")
            else:
                warnings.append(f"{count} receivers lie outside the camera's view volume; they "
                                "took the light at the nearest point of the volume (approximate)")
            timings['outside'] = time.perf_counter() - t2
    finally:
        volume.release()
    if suns:
        colors = colors + sun_irradiance(normals, suns)
        warnings.append(f"{len(suns)} sun lights were added exactly (not splatted)")
    timings['total'] = time.perf_counter() - t0
    return colors, warnings, timings
