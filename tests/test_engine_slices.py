"""Irradiance slices: the analytic irradiance, the slab rasteriser, the kernels against numpy,
and the shadows a box casts on a floor against their geometric widths."""

import math
from dataclasses import replace

import numpy as np
import pytest

from volume_gi_addon import BakeSettings, Engine, SceneData, bvh, primitives, slices
from volume_gi_addon.scene import Light

import reference as ref


def area_light(size=(1.0, 1.0), location=(0, 0, 2.0), power=100.0, shape='RECTANGLE',
               rotation=None, color=(1.0, 1.0, 1.0), name='Area'):
    m = np.eye(4)
    if rotation is not None:
        m[:3, :3] = rotation
    m[:3, 3] = location
    return Light('AREA', m, color, power, size=size, shape=shape, name=name)


def rot_x(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def program():
    return ref.engine().program('slices', slices.DEFINES)


def brute_force(points, normals, frame, cells=300):
    """Midpoint rule over the light's parallelogram: (1/pi) sum L cos cos / r^2 dA."""
    g = (np.arange(cells) + 0.5) / cells * 2 - 1
    a, b = np.meshgrid(g, g)
    y = frame.centre + a.reshape(-1, 1) * frame.axes[0] + b.reshape(-1, 1) * frame.axes[1]
    d_a = frame.area / cells ** 2
    out = []
    for p, n in zip(points, normals):
        d = y - p
        r2 = np.einsum('ij,ij->i', d, d)
        cos_r = np.clip(d @ n, 0, None) / np.sqrt(r2)
        cos_l = np.clip(-(d @ frame.n), 0, None) / np.sqrt(r2)
        out.append(frame.radiance * (cos_r * cos_l / r2).sum() * d_a / math.pi)
    return np.array(out)


def test_polygon_formula_matches_numerical_integration():
    # A tilted rectangle, receivers all around, some normals tipping the light below their
    # horizon, some behind the light's plane (they must get 0).
    light = area_light((1.2, 0.6), (0.2, -0.1, 1.0), 40.0, rotation=rot_x(0.6))
    frame = slices.light_frame(light)
    rng = np.random.default_rng(1)
    pts = rng.uniform([-2, -2, -0.5], [2, 2, 0.8], (60, 3))
    nrm = rng.normal(0, 1, (60, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    got = slices.rect_irradiance(pts, nrm, light)
    expected = brute_force(pts, nrm, frame)
    # 300^2 midpoint cells: discretisation error about 1e-4 of the peak at these distances.
    ref.compare('slices_polygon_formula', got, expected, max_abs=2e-3 * expected.max())
    assert (got == 0).sum() >= 5 and (got > 0).sum() >= 20  # both cases exercised
    assert np.all(got[(pts - frame.centre) @ frame.n <= 0] == 0)


def test_units_match_cycles_far_field_and_disk_axis():
    # Far away a Blender area light of power P facing a surface is a point of intensity P/pi:
    # bake = P / (pi^2 r^2) (docs/design.md, Units).
    light = area_light((0.02, 0.02), (0, 0, 3.0), 50.0)
    got = slices.rect_irradiance([[0, 0, 0]], [[0, 0, 1]], light)[0]
    assert got == pytest.approx(50.0 / (math.pi ** 2 * 9.0), rel=1e-4)
    # A disk of radius R at height h on its axis: form factor R^2 / (R^2 + h^2) exactly; the
    # area-preserving 16-gon is within 0.5 %.
    disk = area_light((1.0, 1.0), (0, 0, 0.8), 30.0, shape='DISK')
    got = slices.rect_irradiance([[0, 0, 0]], [[0, 0, 1]], disk)[0]
    exact = 30.0 / (math.pi * math.pi * 0.25) * 0.25 / (0.25 + 0.64)
    assert got == pytest.approx(exact, rel=5e-3)
    assert slices.light_frame(disk).area == pytest.approx(math.pi * 0.25)


def test_rasterised_slabs_hold_every_surface_point():
    # Conservative: every point of every triangle lies within its texel's [zmin, zmax] of the
    # slab it is in; and a triangle facing the light gets exactly its own depth.
    rng = np.random.default_rng(4)
    tris = rng.uniform([-1, -1, 0.3], [1, 1, 1.7], (12, 3, 3))
    tris = np.concatenate([tris, [[[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0, 0.5, 1.0]]],
                           # seen edge-on from the light: covers no area, must still block
                           [[[0.2, -0.9, 0.4], [0.2, -0.3, 0.4], [0.2, -0.6, 1.5]]]])
    depths = np.linspace(0.2, 1.8, 9)
    origin, texel, dims = np.array([-1.1, -1.1]), 2.2 / 24, (24, 24)
    e = ref.engine()
    zrange, _ = slices.rasterise_slabs(e.queue, program(), e.memory.pool, tris, depths, origin, texel, dims)
    w = rng.dirichlet([1, 1, 1], (len(tris), 4000))
    p = np.einsum('tnc,tcd->tnd', w, tris).reshape(-1, 3)
    ti = np.floor((p[:, 0] - origin[0]) / texel).astype(int)
    tj = np.floor((p[:, 1] - origin[1]) / texel).astype(int)
    # A point on a slice plane belongs to the slab before it, as in the rasteriser.
    k = np.clip(np.ceil((p[:, 2] - depths[0]) / (depths[1] - depths[0]) - 1e-9), 1, 8).astype(int)
    z = zrange[k, tj, ti]
    assert np.all(z[:, 0] <= p[:, 2] + 1e-5) and np.all(p[:, 2] <= z[:, 1] + 1e-5)
    # The flat triangle alone, at w = 1.0 = a slice plane: in the slabs on both sides, exactly.
    zrange, _ = slices.rasterise_slabs(e.queue, program(), e.memory.pool, tris[12:13], depths, origin, texel, dims)
    assert np.all(zrange[4:6, 12, 12] == np.float32(1.0))
    assert np.all(zrange[[3, 6], 12, 12, 0] > zrange[[3, 6], 12, 12, 1])
    assert np.all(zrange[0, ..., 0] > zrange[0, ..., 1])  # slab 0 is always empty


def test_slices_inside_a_solid_block_and_open_planes_do_not():
    # A thick closed box spans many slabs with no surface inside them: its interior texels
    # must be fully blocked there. An open plane must not make what is beyond it solid.
    box = primitives.box((-0.5, -0.5, 0.5), (0.5, 0.5, 1.5), 2)[:, :, [0, 1, 2]]
    box[..., 2] = 2.0 - box[..., 2]  # world z up -> depth from a light at z = 2 (w = 2 - z)
    box = box[:, ::-1]  # mirroring z flips the winding: keep the normals pointing out
    plane = primitives.plane((0, 0, 0), (3, 3), (2, 2))
    plane[..., 2] = 0.3
    plane = plane[:, ::-1]  # faces the light (its normal points toward w = 0)
    tris = np.concatenate([box, plane])
    depths = np.linspace(0.3, 1.5, 13)
    e = ref.engine()
    zrange, inside = slices.rasterise_slabs(e.queue, program(), e.memory.pool, tris, depths, np.array([-1.0, -1.0]),
                                            2 / 32, (32, 32))
    centre = zrange[:, 16, 16]
    for s in range(3, 12):  # slabs strictly inside the box (0.5 < w < 1.5)
        assert centre[s, 0] == pytest.approx(depths[s - 1]) and centre[s, 1] == pytest.approx(depths[s])
    assert inside[5, 16, 16] and not inside[5, 2, 2]  # beyond the open plane: not solid
    assert np.all(zrange[3:, 2, 2, 0] > zrange[3:, 2, 2, 1])


# Cases: slabs close to the light (delta / w up to 0.3: long rays, several landing offsets
# per 32-texel word), and far from it with sparse occupancy (most words have no lane near an
# occluder); grids not a multiple of the 32-texel words, light samples off the grid (reads
# clamped to its edge).
# The third: more than 32 points in uneven regions (3 x 3 of a 40-point net) and more than
# 32 rows (two words of row bits).
# The random slabs block some rays: the last slice sees within `seen` (measured 0.37, 0.89
# and 0.67 of its bits set).
@pytest.mark.parametrize('w_range,occupancy,nx,ny,rays,regions,seen',
                         [((0.3, 0.9), 0.15, 20, 14, 8, 2, (0.2, 0.6)),
                          ((2.0, 2.5), 0.02, 45, 30, 8, 2, (0.8, 0.97)),
                          ((0.6, 1.4), 0.05, 37, 41, 40, 3, (0.5, 0.85))])
def test_propagate_kernel_matches_numpy(w_range, occupancy, nx, ny, rays, regions, seen):
    e = ref.engine()
    rng = np.random.default_rng(7)
    light = area_light((0.8, 0.5), (0, 0, 1.0), 10.0)
    frame = slices.light_frame(light)
    s_count = 6
    depths = np.linspace(*w_range, s_count)
    zr = np.full((s_count, ny, nx, 2), [slices.EMPTY, -slices.EMPTY], np.float32)
    occupied = rng.random((s_count, ny, nx)) < occupancy
    lo = rng.uniform(depths[:-1, None, None], depths[1:, None, None], (s_count - 1, ny, nx))
    hi = lo + rng.uniform(0, 0.05, lo.shape)
    zr[1:, ..., 0] = np.where(occupied[1:], lo, slices.EMPTY)
    zr[1:, ..., 1] = np.where(occupied[1:], hi, -slices.EMPTY)
    stack = slices.SliceStack(frame, depths, np.array([-1.0, -0.7]), 0.1, (nx, ny), zr,
                              pool=e.memory.pool)
    slices.propagate(e.queue, program(), stack, rays=rays, regions=regions, pattern='HAMMERSLEY')
    got = slices.stack_array(e.queue, stack)
    assert got.shape == (s_count, rays, ny, nx) and got[0].all()
    samples = slices.light_samples(frame, stack, rays, regions, 'HAMMERSLEY')[0]
    for s in range(1, s_count):
        expected = ref.propagate_slice(got[s - 1], zr[s], samples, s, depths[s],
                                       depths[1] - depths[0])
        # Fed the kernel's own previous slice, so only one slice's rounding shows: a landing
        # point within float32 rounding of a texel edge, or of the hash's threshold, may take
        # the other texel (measured: 1 bit of 368,600 over these 15 slices).
        assert np.mean(got[s] != expected) <= 1e-3, f"slice {s}"
    assert seen[0] < got[-1].mean() < seen[1]
    # Receivers in front of the light and up to past the last slice (some read no slice:
    # they trace all the way), under and beside the grid, facing every way (many see only
    # part of the light above their horizon), and 40 triangles their near field is traced
    # through.
    lo_uv, hi_uv = stack.origin, stack.origin + stack.texel * np.array([nx, ny])
    light_space = np.column_stack([rng.uniform(lo_uv[0] - 0.1, hi_uv[0] + 0.1, 60),
                                   rng.uniform(lo_uv[1] - 0.1, hi_uv[1] + 0.1, 60),
                                   np.where(np.arange(60) % 2, rng.uniform(0.0, 0.05, 60),
                                            rng.uniform(0.05, depths[-1] * 1.1, 60))])
    axes = np.stack([frame.u, frame.v, frame.n])
    points = frame.centre + light_space @ axes
    normals = rng.normal(size=(60, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    above = np.einsum('pkd,pd->pk', np.column_stack(
        [samples * stack.texel + stack.origin, np.zeros(len(samples))])[None] -
        light_space[:, None], normals @ axes.T) > 0
    partial = (above.sum(axis=1) > 0) & (above.sum(axis=1) < len(samples))
    assert partial.mean() > 0.1  # the horizon test matters for many (measured 0.13-0.32)
    centres = frame.centre + np.column_stack([rng.uniform(lo_uv[0], hi_uv[0], 40),
                                              rng.uniform(lo_uv[1], hi_uv[1], 40),
                                              rng.uniform(0.1, depths[-1], 40)]) @ axes
    tris = centres[:, None] + rng.normal(scale=0.15, size=(40, 3, 3))
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    for near, blur in ((1.0, 0.0), (3.0, 1.5), (1.0, 6.0), (2.0, 14.0)):  # filters up to
        looked = slices.stack_visibility(e.queue, program(), stack, (points, normals),  # the max
                                         hierarchy, 0.02, near, 1e-4, blur=blur)
        expected = ref.traced_lookup(got, stack, tris, points, normals, 0.02, near, 1e-4, blur)
        # float32 against float64: a segment within rounding of a triangle's edge, or a
        # landing point of a texel's, may go the other way (one point of 8-40: 1/40 to 1/8).
        ref.compare(f'slices_lookup_{near}_{blur}', looked, expected, max_abs=0.13,
                    mean_abs=2e-3)
        assert np.mean(np.abs(looked - expected) < 1e-5) > 0.95
    darker = np.mean(ref.traced_lookup(got, stack, tris, points, normals, 0.02, 3.0, 1e-4) <
                     ref.traced_lookup(got, stack, np.zeros((0, 3, 3)), points, normals, 0.02,
                                       3.0, 1e-4) - 1e-9)
    assert 0.05 < darker < 0.9  # the triangles darken some receivers (measured 0.12-0.2)
    weights = rng.dirichlet(np.ones(regions ** 2), 60).astype(np.float32)
    weighted = slices.stack_visibility(e.queue, program(), stack, (points, normals), hierarchy,
                                       0.02, 1.0, 1e-4, weights=weights)
    ref.compare('slices_lookup_weighted', weighted,
                ref.traced_lookup(got, stack, tris, points, normals, 0.02, 1.0, 1e-4,
                                  weights=weights), max_abs=0.13, mean_abs=2e-3)
    hierarchy.release()
    stack.release()


def test_rasteriser_kernels_match_numpy():
    # The kernels against tests/reference.py's float64 rasteriser: the same slabs, except
    # that the kernels' texels are 1e-4 texel wider (float32), which may add a texel a
    # triangle only grazes; depths agree to float32 rounding.
    e = ref.engine()
    tris = np.concatenate([primitives.plane((0, 0, 0), (3, 3), (3, 3)),
                           primitives.box((-0.5, -0.4, 0), (0.3, 0.5, 0.7), 2),
                           primitives.sphere((0.6, 0.5, 0.5), 0.3, 12, 6)])
    tris[..., 2] = 2.0 - tris[..., 2]  # a light at z = 2 looking down: w = 2 - z
    tris = tris[:, ::-1]
    depths = np.linspace(1.2, 2.0, 17)
    # (origin off the geometry's round coordinates: no edge lies on a texel boundary, where
    # the reference's float64 box may drop a texel the edge touches)
    origin, texel, dims = np.array([-1.6037, -1.5981]), 3.2 / 40, (40, 37)
    got, inside = slices.rasterise_slabs(e.queue, program(), e.memory.pool, tris, depths, origin, texel, dims)
    expected, inside_ref = ref.rasterise_slabs(tris, depths, origin, texel, dims)
    occ, occ_ref = got[..., 0] <= got[..., 1], expected[..., 0] <= expected[..., 1]
    assert np.all(occ[occ_ref]) and (occ & ~occ_ref).sum() <= 0.01 * occ_ref.sum()
    both = occ & occ_ref
    # Conservative: the kernels' range holds the reference's; wider by the 1e-4-texel widening
    # times the depth slope of steep (silhouette) triangles, measured 4.4e-5 m.
    assert np.all(got[both][:, 0] <= expected[both][:, 0] + 1e-6)
    assert np.all(got[both][:, 1] >= expected[both][:, 1] - 1e-6)
    assert np.abs(got[both] - expected[both]).max() <= 2e-4
    # Inside/outside agrees except on slice planes that a vertex lies on exactly (the box's
    # top at w = 1.3, its bottom and the floor at 2.0, ...), where float rounding decides
    # which side of the plane a crossing falls.
    on_plane = np.any(np.abs(tris[..., 2].reshape(-1, 1) - depths) < 1e-6, axis=0)
    assert (~on_plane).sum() >= 8
    assert np.array_equal(inside[~on_plane], inside_ref[~on_plane]) and inside.sum() > 1000


def bake(tris, pts, nrm, lights, engine=None, **settings):
    """(colors, warnings) of one slices bake through the technique's entry point, which (unlike
    Engine.bake) takes a scene with no occluders; the talk's stack unless ``slices_model``
    says otherwise."""
    settings = BakeSettings(method='SLICES', **dict(dict(slices_model='SLICES', slice_count=32,
                                                         slice_resolution=128), **settings))
    scene = SceneData(tris, np.zeros((len(tris), 3)), pts, nrm, tuple(lights))
    result = slices.bake(scene, settings, engine or ref.engine())
    return result.colors, result.warnings


def floor_points(n=400, half=1.5):
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(-half, half, (n, 2)), np.zeros(n)])
    return pts, np.tile([0.0, 0.0, 1.0], (n, 1))


@pytest.mark.parametrize('model', ['TRACED', 'SLICES'])
def test_without_occluders_the_bake_is_the_analytic_irradiance(model):
    pts, nrm = floor_points()
    light = area_light((1.0, 0.5), (0.3, 0, 1.5), 80.0, rotation=rot_x(0.3), color=(1, 0.5, 0.25))
    expected = slices.rect_irradiance(pts, nrm, light)[:, None] * [1, 0.5, 0.25]
    colors, warnings = bake(np.zeros((0, 3, 3)), pts, nrm, [light], slices_model=model)
    ref.compare('slices_unoccluded', colors, expected, max_abs=1e-6 * expected.max())
    # The floor itself is an occluder: receivers on it must not shadow themselves.
    floor = primitives.plane((0, 0, 0), (3.2, 3.2), (4, 4))
    colors, warnings = bake(floor, pts, nrm, [light], slices_model=model)
    ref.compare('slices_floor_only', colors, expected, max_abs=1e-6 * expected.max())
    assert warnings == []


BOX, HEIGHT, LIGHT_Z = 0.5, 0.5, 2.0


def box_profile(size, regions, slice_count=32, slice_res=128, model='SLICES'):
    """Visibility along the floor away from a box's wall under a square light centred above,
    and the geometric profile: a floor point q from the wall sees the light points x_l beyond
    s/2 - q K, K = (H - h) / h (similar triangles through the box's top edge)."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (4, 4)),
                           primitives.box((-BOX / 2, -BOX / 2, 0), (BOX / 2, BOX / 2, HEIGHT), 2)])
    light = area_light((size, size), (0, 0, LIGHT_Z), 100.0)
    q = np.linspace(0, 0.6, 241)
    pts = np.column_stack([BOX / 2 + q, np.zeros_like(q), np.zeros_like(q)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(q), 1))
    colors, warnings = bake(tris, pts, nrm, [light], slice_count=slice_count,
                            light_regions=regions, rays=32, slice_resolution=slice_res,
                            slices_model=model)
    assert warnings == []
    vis = colors[:, 0] / slices.rect_irradiance(pts, nrm, light)
    k = (LIGHT_Z - HEIGHT) / HEIGHT
    # The light's part beyond x = BOX/2 - q K is what q sees: its share of the irradiance
    # (Lambert's formula on that part of the rectangle), not of the area, since nearer parts
    # of the light give more.
    polygon = slices.light_frame(light).polygon
    geometric = np.empty(len(q))
    for i, cut in enumerate(BOX / 2 - q * k):
        part = polygon.copy()
        part[:, 0] = np.maximum(part[:, 0], cut)
        geometric[i] = (slices.polygon_form_factor(pts[i:i + 1], nrm[i:i + 1], part)[0] /
                        slices.polygon_form_factor(pts[i:i + 1], nrm[i:i + 1], polygon)[0])
    umbra = max(0.0, (BOX - size) / (2 * k))  # fully dark up to here
    lit = (BOX + size) / (2 * k)  # fully lit from here
    return q, vis, geometric, umbra, lit


def edges(q, vis):
    return q[vis < 0.05].max(initial=0.0), q[vis < 0.95].max(initial=0.0)


def test_small_light_gives_a_sharp_contact_shadow():
    # The grid spans the receivers' line and the light: 256 texels over 0.7 m, 3 mm each.
    q, vis, geometric, umbra, lit = box_profile(0.1, regions=2, slice_res=256)
    dark, bright = edges(q, vis)
    # Geometric: umbra 0.067 m, penumbra 0.033 m. Measured: dark to 0.0625, lit from 0.100.
    # Each slice resamples the previous one bilinearly, which blurs by about a texel per
    # sqrt(slice count); so edges stay within a few texels.
    assert umbra == pytest.approx(0.0667, abs=1e-3) and lit == pytest.approx(0.1, abs=1e-3)
    assert abs(dark - umbra) <= 0.008 and abs(bright - lit) <= 0.008
    assert np.all(vis[q < 0.05] < 0.02) and np.all(vis[q > 0.11] > 0.98)
    ref.compare('slices_sharp_profile', vis, geometric, max_abs=0.2, mean_abs=0.008)


@pytest.mark.parametrize('regions,lit_bound,mean_bound', [(4, 0.06, 0.016), (2, 0.11, 0.04)])
def test_large_light_gives_a_soft_shadow_of_geometric_width(regions, lit_bound, mean_bound):
    q, vis, geometric, umbra, lit = box_profile(1.5, regions=regions)
    dark, bright = edges(q, vis)
    # Geometric: no umbra (a third of the light is seen at the wall's foot), lit from 0.333 m.
    assert umbra == 0 and lit == pytest.approx(1 / 3)
    assert dark <= 0.01 and abs(bright - lit) <= lit_bound
    assert 0.2 < vis[np.searchsorted(q, 0.1)] < 0.8  # soft: half-lit 10 cm from the wall
    # Measured (32 slices of 128^2, 32 points): mean |V - geometric| 0.0085 with 4x4 regions,
    # 0.0120 with 2x2 (another draw of the rounding hash: 0.0111 and 0.0091); the worst is at
    # the wall's foot, where the receivers read one slice up.
    ref.compare(f'slices_soft_profile_{regions}', vis, geometric, max_abs=0.4, mean_abs=mean_bound)


def test_regions_weigh_the_points_by_the_light_they_give():
    # One region counts every point of the light alike, but the nearer parts of a wide light
    # give a receiver more: the penumbra's profile errs (measured mean 0.028 against 0.0085
    # with 4 x 4 regions weighed by each receiver's share of them). Its width is right: a
    # bit per point carries no average over the light from slice to slice (where the talk's
    # single channel narrowed it to under 0.6 of the geometric width); measured 0.295 and
    # 0.303 m against 0.333 in two draws of the rounding hash.
    q, one, geometric, _, lit = box_profile(1.5, regions=1)
    _, split, _, _, _ = box_profile(1.5, regions=4)
    assert abs(edges(q, one)[1] - lit) < 0.15 * lit
    assert np.abs(split - geometric).mean() < 0.5 * np.abs(one - geometric).mean()


def test_partial_update_refreshes_only_its_slices():
    # A QUARTER refresh: the first bake of a fresh engine is a full update, the next ones
    # redo slices s % 4 == 1, 2, 3, 0 in turn.
    e = Engine()
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)),
                           primitives.box((-0.3, -0.3, 0), (0.3, 0.3, 0.6))])
    pts, nrm = floor_points(200)
    light = area_light((0.6, 0.6), (0, 0, 2.0), 100.0)
    moved = area_light((0.6, 0.6), (0.4, 0, 2.0), 100.0)
    kept = e.memory.kept('SLICES').items
    quarter = dict(engine=e, slice_count=12, slice_refresh='QUARTER')
    bake(tris, pts, nrm, [light], **quarter)
    before = slices.stack_array(e.queue, kept[0])
    bake(tris, pts, nrm, [moved], **quarter)  # phase 1
    after = slices.stack_array(e.queue, kept[0])
    changed = (after != before).reshape(len(before), -1).any(axis=1)
    assert changed[1::4].all() and not changed[0::4].any() and not changed[2::4].any()
    # Only the refreshed slabs were rasterised again, and they are the moved light's.
    fresh = Engine()  # its first QUARTER bake is a full update, and keeps the stack
    bake(tris, pts, nrm, [moved], engine=fresh, slice_count=12, slice_refresh='QUARTER')
    slabs = slices.slab_array(e.queue, kept[0])
    fresh_slabs = slices.slab_array(fresh.queue, fresh.memory.kept('SLICES').items[0])
    assert np.array_equal(slabs[1::4], fresh_slabs[1::4])
    fresh.release()
    # Each round of four phases brings at least four more slices up to date (slice s reads
    # s-1, refreshed this round only if its phase came first), so 12 slices need 3 rounds.
    for _ in [2, 3, 0] + [1, 2, 3, 0] * 2:
        bake(tris, pts, nrm, [moved], **quarter)
    full, _ = bake(tris, pts, nrm, [moved], slice_count=12)
    result, _ = bake(tris, pts, nrm, [moved], **quarter)  # phase 1 again
    ref.compare('slices_partial', result, full, max_abs=1e-6)
    e.release()


def test_lights_add_up_and_bad_lights_are_reported():
    tris = primitives.plane((0, 0, 0), (4, 4))
    pts, nrm = floor_points(100)
    a = area_light((0.5, 0.5), (0.5, 0, 1.0), 50.0, name='A')
    b = area_light((1.0, 0.3), (-0.5, 0.2, 1.5), 20.0, shape='ELLIPSE', color=(0.2, 1, 0.5), name='B')
    up = area_light((0.5, 0.5), (0, 0, 1.0), 50.0, rotation=rot_x(math.pi), name='Up')
    dark = area_light((0.5, 0.5), (0, 0, 1.0), 0.0, name='Dark')
    flat = area_light((0.0, 0.5), (0, 0, 1.0), 10.0, name='Flat')
    point = Light('POINT', np.eye(4), (1, 1, 1), 100.0, name='P')
    both, warnings = bake(tris, pts, nrm, [a, b, up, dark, flat, point])
    only_a, _ = bake(tris, pts, nrm, [a])
    only_b, _ = bake(tris, pts, nrm, [b])
    ref.compare('slices_additive', both, only_a + only_b, max_abs=1e-6 * both.max())
    text = ' | '.join(warnings)
    assert "'Up' faces away from every receiver" in text
    assert "'Dark' has no area or no power" in text and "'Flat' has no area or no power" in text
    assert "1 point light(s) ignored" in text
    colors, warnings = bake(tris, pts, nrm, [up])
    assert np.all(colors == 0) and len(warnings) == 1


def test_thin_occluders_shadow_and_a_light_inside_geometry_is_reported():
    pts, nrm = floor_points(400)
    floor = primitives.plane((0, 0, 0), (4, 4), (2, 2))
    # A sheet of zero thickness, far thinner than the spacing of 8 slices over 2 m.
    sheet = primitives.plane((0, 0, 1.0), (1.0, 1.0))
    light = area_light((0.3, 0.3), (0, 0, 2.0), 100.0)
    colors, warnings = bake(np.concatenate([floor, sheet]), pts, nrm, [light], slice_count=8)
    under = np.abs(pts[:, :2]).max(axis=1) < 0.3  # the sheet's umbra on the floor
    open_floor = np.abs(pts[:, :2]).max(axis=1) > 1.5
    exact = slices.rect_irradiance(pts, nrm, light)
    assert under.sum() > 5 and (colors[under, 0] < 0.05 * exact[under]).all()
    assert np.allclose(colors[open_floor, 0], exact[open_floor], rtol=1e-3)
    assert warnings == []
    # A wall straight through the light: still a defined result (the wall's shadow splits the
    # floor), and the report says shadows near the light are approximate.
    wall = primitives.box((-0.02, -1.0, 1.5), (0.02, 1.0, 2.5))
    colors, warnings = bake(np.concatenate([floor, wall]), pts, nrm, [light], slice_count=8)
    assert np.isfinite(colors).all() and (colors >= 0).all()
    assert (colors[open_floor, 0] <= exact[open_floor] * (1 + 1e-3)).all()
    assert any('intersects geometry' in w for w in warnings), warnings


def test_engine_refreshes_a_quarter_of_the_slices_per_bake_and_catches_up():
    from volume_gi_addon import BakeSettings, Engine, SceneData
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)),
                           primitives.box((-0.3, -0.3, 0), (0.3, 0.3, 0.6))])
    pts, nrm = floor_points(200)
    albedo = np.full((len(tris), 3), 0.8)
    scene = lambda light: SceneData(tris, albedo, pts, nrm, lights=(light,))
    here = area_light((0.6, 0.6), (0, 0, 2.0), 100.0)
    there = area_light((0.6, 0.6), (0.5, 0, 2.0), 100.0)
    settings = BakeSettings(method='SLICES', slices_model='SLICES', slice_count=8,
                            slice_refresh='QUARTER')
    e = Engine()
    first = e.bake(scene(here), settings)
    assert first.info['slice_stride'] == 1, "nothing kept yet: a full update"
    full_there = Engine().bake(scene(there), settings.replace(slice_refresh='ALL')).colors
    lagging = e.bake(scene(there), settings)
    assert lagging.info['slice_stride'] == 4 and lagging.info['slice_phase'] == 1
    # The shadow lags behind the light ...
    assert np.abs(lagging.colors - full_there).max() > 1e-3
    # ... and catches up: 8 slices take two rounds of four phases (slice s reads slice s-1).
    for _ in range(8):
        caught = e.bake(scene(there), settings).colors
    ref.compare('slices_refresh_catch_up', caught, full_there, max_abs=1e-5 * full_there.max())
    # Other settings start over with a full update.
    assert e.bake(scene(there), settings.replace(rays=8)).info['slice_stride'] == 1


@pytest.mark.parametrize('pattern', ['HAMMERSLEY', 'GRID'])
def test_ray_patterns_and_shadow_filter_keep_the_light_and_the_shadow(pattern):
    pts, nrm = floor_points(400)
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)),
                           primitives.box((-0.3, -0.3, 0), (0.3, 0.3, 0.6))])
    light = area_light((1.0, 1.0), (0, 0, 2.0), 100.0)
    base, _ = bake(tris, pts, nrm, [light], slice_count=16)
    other, _ = bake(tris, pts, nrm, [light], slice_count=16, ray_pattern=pattern,
                    shadow_filter=1.0)
    exact = slices.rect_irradiance(pts, nrm, light)
    far = np.abs(pts[:, :2]).max(axis=1) > 1.6
    assert np.allclose(other[far, 0], exact[far], rtol=1e-3), "unshadowed: still exact"
    near = ~far & (np.abs(pts[:, :2]).max(axis=1) > 0.35)
    # Same shadow up to sampling and filtering (measured mean 0.0004 / 0.0015 of the peak).
    assert np.abs(other[near, 0] - base[near, 0]).mean() < 0.005 * exact.max()
    points, starts = slices.light_samples(slices.light_frame(light), type('S', (), {
        'origin': np.zeros(2), 'texel': 1.0})(), 32, 4, pattern)
    # Two points in each of the 4 x 4 regions, and for the stratified set a column and a row
    # of the light of each point's own (the grid repeats its 2 columns in every region).
    assert np.array_equal(starts, 2 * np.arange(17))
    # However the regions divide the points, never more than the settings allow (the lookup
    # holds a bit per point for at most 256).
    for regions in (1, 2, 3, 4):
        many, _ = slices.light_samples(slices.light_frame(light), type('S', (), {
            'origin': np.zeros(2), 'texel': 1.0})(), 256, regions, pattern)
        assert len(many) <= 256
    for axis in (0, 1):
        distinct = len(np.unique(np.round(points[:, axis], 6)))
        assert distinct == (32 if pattern == 'HAMMERSLEY' else (8, 4)[axis])


def test_a_full_bake_keeps_one_stack_whatever_the_lights():
    # Without a partial refresh to feed, each light's stack goes back to the pool for the
    # next: device memory (and the memory check) for one stack, however many lights.
    tris = primitives.plane((0, 0, 0), (4, 4), (2, 2))
    pts, nrm = floor_points(50)
    lights = [area_light((0.5, 0.5), (x, 0, 2.0), 50.0) for x in (-1.0, 0.0, 1.0)]
    scene = SceneData(tris, np.zeros((len(tris), 3)), pts, nrm, tuple(lights))
    stack = BakeSettings(method='SLICES', slices_model='SLICES')
    one, many = (slices.estimate_bytes(replace(scene, lights=scene.lights[:n]), stack)
                 for n in (1, 3))
    kept = [slices.estimate_bytes(replace(scene, lights=scene.lights[:n]),
                                  stack.replace(slice_refresh='QUARTER'))
            for n in (1, 2, 3)]
    assert many == one == kept[0] and kept[2] - kept[1] == kept[1] - kept[0] > 0
    traced = [slices.estimate_bytes(replace(scene, lights=scene.lights[:n]),
                                    BakeSettings(method='SLICES')) for n in (1, 3)]
    assert traced[0] == traced[1] < one  # rays keep nothing per light
    e = Engine()
    colors, _ = bake(tris, pts, nrm, lights, engine=e)
    assert [k for k in e.memory.kept('SLICES').items if k not in ('reach', 'bvh')] == []
    assert 'reach' in e.memory.kept('SLICES').items
    bake(tris, pts, nrm, lights, engine=e, slices_model='TRACED')  # rays keep no free space
    assert sorted(e.memory.kept('SLICES').items) == ['bvh']
    alone = sum(bake(tris, pts, nrm, [light])[0] for light in lights)
    ref.compare('slices_three_lights', colors, alone, max_abs=1e-5 * alone.max())
    e.release()


@pytest.mark.parametrize('shape', ['RECTANGLE', 'DISK'])
def test_region_shares_match_numpy_and_the_regions_tile_the_light(shape):
    """Each receiver's share of the light from each region: the kernel against Lambert's
    formula in numpy on the region polygons, receivers partly below the light's plane
    included (clipped to their horizon); the regions' light sums to the whole light's."""
    m = np.eye(4)
    m[:3, 3] = (0.2, -0.1, 1.2)
    m[:3, :3] = np.array([[1.0, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]])  # tilted
    light = Light('AREA', m, (1.0, 1.0, 1.0), 50.0, size=(1.2, 0.8), shape=shape)
    frame = slices.light_frame(light)
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-2, 2, 400), rng.uniform(-2, 2, 400),
                           rng.uniform(0, 1.6, 400)])
    nrm = rng.normal(size=(400, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    front = (pts - frame.centre) @ frame.n > 0
    pts, nrm = pts[front], nrm[front]
    e = ref.engine()
    got = slices.region_shares(e.queue, program(), frame, pts, nrm, 3)
    polys = slices.region_polygons(frame, 3)
    ff = np.stack([slices.polygon_form_factor(pts, nrm, poly) for poly in polys], axis=1)
    whole = slices.polygon_form_factor(pts, nrm, frame.polygon)
    lit = ff.sum(axis=1) > 1e-6
    expected = ff[lit] / ff[lit].sum(axis=1, keepdims=True)
    # float32 atan2 and clipping against float64: measured max 1.5e-4 (rectangle) and 8.7e-4
    # (disk) at receivers near the light's plane, mean 1.3e-6 and 3.4e-6.
    ref.compare(f'region_shares_{shape}', got[lit], expected, max_abs=2e-3, mean_abs=1e-5)
    assert np.allclose(got.sum(axis=1), 1, atol=1e-5) and lit.mean() > 0.5
    # The regions tile the light (a disk's within its 16-gon's area-kept outline).
    assert np.allclose(ff.sum(axis=1), whole, atol=2e-3 if shape == 'DISK' else 1e-9)
    assert slices.region_shares(e.queue, program(), frame, pts, nrm, 1) is None


@pytest.mark.parametrize('shape', ['RECTANGLE', 'DISK'])
def test_traced_lookup_matches_numpy_with_each_receivers_own_points(shape):
    """The traced model's lookup (no stack) against numpy: every receiver aims at the light
    points moved its own way within their cells, by a hash of its index, and each region's
    share is the mean over its points above the horizon, weighted; 60 receivers under a
    tilted light, 40 triangles between, some receivers facing partly away."""
    light = area_light((1.2, 0.8), (0.1, 0.2, 2.0), 100.0, shape, rotation=rot_x(0.3))
    frame = slices.light_frame(light)
    rng = np.random.default_rng(7)
    points = np.column_stack([rng.uniform(-1.5, 1.5, 60), rng.uniform(-1.5, 1.5, 60),
                              rng.uniform(0.0, 0.3, 60)])
    normals = rng.normal(size=(60, 3)) * [0.5, 0.5, 1.0] + [0, 0, 0.8]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centres = np.column_stack([rng.uniform(-1, 1, 40), rng.uniform(-1, 1, 40),
                               rng.uniform(0.6, 1.6, 40)])
    tris = centres[:, None] + rng.normal(scale=0.15, size=(40, 3, 3))
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    cells_uv, starts = slices.cell_points(32, 4, 'HAMMERSLEY')
    ids = rng.permutation(10_000)[:60]  # whichever share of the receivers a bake traces
    weights = rng.dirichlet(np.ones(16), 60).astype(np.float32)
    got = slices.traced_visibility(e.queue, program(), frame, (cells_uv, 4, starts),
                                   (points, normals), ids, hierarchy, 1e-4, weights=weights)
    expected = ref.traced_visibility(frame, cells_uv, 4, starts, ids, tris, points, normals,
                                     1e-4, weights)
    # float32 against float64: a way within rounding of a triangle's edge may go the other
    # way (one point of a region's two: a weight's half at most).
    ref.compare(f'traced_lookup_{shape}', got, expected, max_abs=0.3, mean_abs=2e-3)
    assert np.mean(np.abs(got - expected) < 1e-5) > 0.95
    assert np.mean((expected > 0.01) & (expected < 0.99)) > 0.3  # penumbrae (measured 0.9)
    # Each receiver's points are its own: the same receivers under other indices differ in
    # the penumbrae, and a fixed set of points would not.
    other = slices.traced_visibility(e.queue, program(), frame, (cells_uv, 4, starts),
                                     (points, normals), ids + 1, hierarchy, 1e-4,
                                     weights=weights)
    assert np.mean(np.abs(other - got) > 1e-3) > 0.1
    hierarchy.release()


@pytest.mark.parametrize('shape', ['RECTANGLE', 'DISK'])
def test_light_irradiance_kernel_matches_numpy(shape):
    # Receivers all round a tilted light: in front, behind its plane, and with normals that
    # put part of it below their horizon (the clipped polygon).
    light = area_light((1.2, 0.7), (0.2, -0.1, 1.5), 150.0, shape, rotation=rot_x(0.6))
    rng = np.random.default_rng(11)
    pts = rng.uniform([-3, -3, -1], [3, 3, 3], (4000, 3))
    nrm = rng.normal(size=(4000, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    e = ref.engine()
    frame = slices.light_frame(light)
    got = slices.light_irradiance(e.queue, program(), frame, pts, nrm)
    want = slices.rect_irradiance(pts, nrm, light)
    assert (want == 0).mean() > 0.3 and (want > 0).mean() > 0.3  # both sides, lit and not
    ref.compare('light_irradiance', got, want, max_abs=1e-5 * want.max())


def test_receiver_sides_match_the_sky_covered_tests_sides():
    """The slices' own-face search (kernel receiver_sides) against the numpy covered(): at
    the triangles' corners of a floor and a box over it (touching nothing, so that the
    covered test reads no volume), the same sides."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (2, 2), (4, 4)),
                           primitives.box((-0.5, -0.5, 0.2), (0.5, 0.5, 1), 2)])
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    pts, nrm = tris[::3, 0], (n / np.linalg.norm(n, axis=1, keepdims=True))[::3]
    e = ref.engine()
    hierarchy = bvh.build(e.queue, e.program('bvh'), tris)
    got = slices_per_receiver(e, 'receiver_sides', pts, nrm, hierarchy.nodes, hierarchy.frames,
                              np.float32(1e-4))
    hierarchy.release()
    _, expected = ref.covered(pts, nrm, tris, 1e-6, 1e-4, lambda x: np.zeros(len(x), bool),
                              1.0, bvh.SIDES)
    counts = got[:, 1].astype(int)
    assert list(counts) == [len(s) for s in expected] and counts.sum() > 2 * len(pts)
    for record, own in zip(got, expected):
        sides = record[4:].reshape(bvh.SIDES, 4)[:len(own), :3]
        ref.compare('receiver_sides', sides, own, max_abs=1e-5)


def slices_per_receiver(e, kernel, points, normals, *args):
    from volume_gi_addon.clctx import per_receiver
    return per_receiver(e.queue, getattr(program(), kernel), points.astype(np.float32),
                        normals.astype(np.float32), *args, channels=bvh.FACES)


@pytest.mark.parametrize('model', ['TRACED', 'SLICES'])
def test_a_floor_vertex_a_thin_wall_stands_on_sees_the_light_from_both_sides(model):
    """A Cycles bake lights each corner from inside its face: a floor vertex under a
    zero-thickness wall, the light beyond one side of it, has its corners on that side lit
    and the others in the wall's shadow: about half (a start on the wall's line saw it all)."""
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    wall = primitives.plane((0, 0, 0), (2, 4), (2, 8))[:, :, [2, 1, 0]] + [0.0, 0, 1.0]
    tris = np.concatenate([floor, wall, wall[:, ::-1]])
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.5, 0.0, 0.0]])
    nrm = np.tile([0.0, 0, 1], (3, 1))
    light = area_light((0.5, 0.5), (2.0, 0.0, 1.5))  # beyond x > 0, under the wall's top
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm, (light,))
    got = ref.engine().bake(scene, BakeSettings(method='SLICES', slices_model=model,
                                                rays=64)).colors[:, 0]
    open_ = slices.rect_irradiance(pts, nrm, light)
    assert np.abs(got[:2] / open_[:2] - 0.5).max() < 0.2, got / open_  # at the foot (was 1)
    assert got[2] / open_[2] > 0.95, got / open_  # on the light's side, away from the wall
