"""SDF kernels against numpy references and analytic distances."""

import numpy as np
import pyopencl as cl
import pytest

from volume_gi_addon import primitives, sdf
from volume_gi_addon.clctx import upload
from volume_gi_addon.grid import Grid, fit_grid

import reference as ref


def run_band(tris, grid):
    e = ref.engine()
    tris = tris.astype(np.float32)
    buf = upload(e.queue.context, tris)
    seed, seed_tri = sdf.narrow_band(e.queue, e.program('sdf'), buf, tris, grid)
    return e, buf, seed, seed_tri


def download(queue, buf, shape, dtype):
    out = np.empty(shape, dtype)
    cl.enqueue_copy(queue, out, buf)
    return out


@pytest.fixture(scope='module')
def soup():
    """A few random triangles of all sizes and a grid around them (not cube-shaped)."""
    rng = np.random.default_rng(7)
    centres = rng.uniform(-1, 1, (12, 1, 3)) * [1.0, 0.6, 0.4]
    tris = centres + rng.normal(0, 0.35, (12, 3, 3))
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 28, 2)
    return tris, grid


def test_band_distance_matches_brute_force(soup):
    tris, grid = soup
    e, _, seed, seed_tri = run_band(tris, grid)
    n = grid.voxels
    got = download(e.queue, seed, (n, 4), np.float32)
    exact = ref.unsigned_distance(grid.centres().reshape(-1, 3), tris)
    in_band = exact <= sdf.BAND * grid.h * 0.999
    # Every voxel within the band gets the exact distance, in float32 precision.
    ref.compare('band_distance', got[in_band, 3], exact[in_band], max_abs=1e-5 * grid.h * 100)
    assert in_band.sum() > 500
    # Outside the band the kernel reports "far away", never a wrong small distance.
    far = exact > sdf.BAND * grid.h * 1.001
    assert (got[far, 3] >= 1e29).all()
    tri = download(e.queue, seed_tri, (n,), np.int32)
    assert (tri[in_band] >= 0).all() and (tri[far] == -1).all()


def test_sweeps_give_near_exact_distance_everywhere(soup):
    tris, grid = soup
    e, _, seed, seed_tri = run_band(tris, grid)
    sdf.sweep_closest(e.queue, e.program('sdf'), seed, seed_tri, grid)
    got = download(e.queue, seed, (grid.voxels, 4), np.float32)[:, 3]
    exact = ref.unsigned_distance(grid.centres().reshape(-1, 3), tris)
    # Candidates are exact distances, so the swept value never undercuts the truth; the
    # vector propagation can pick a slightly farther point. This random soup is the hard
    # case (floating triangles at all angles): measured max 0.39, mean 0.012 voxels.
    assert (got >= exact - 1e-4 * grid.h).all()
    ref.compare('sweep_distance', got / grid.h, exact / grid.h, max_abs=0.5, mean_abs=0.02)


def test_flood_fill_matches_reference():
    # A closed box with a one-voxel-wide slot in its top, a sealed box inside a bigger
    # grid, and an open plane: three topologies in one volume.
    tris = np.concatenate([primitives.box((-1, -1, -1), (-0.2, 1, 1), 4),
                           primitives.box((0.2, -0.5, -0.5), (1, 0.5, 0.5), 4)])
    grid = fit_grid((-1, -1, -1), (1, 1, 1), 32, 2)
    e, _, seed, seed_tri = run_band(tris, grid)
    sdf.sweep_closest(e.queue, e.program('sdf'), seed, seed_tri, grid)
    label_buf = sdf.flood_outside(e.queue, e.program('sdf'), seed, grid)
    nx, ny, nz = grid.dims
    label = download(e.queue, label_buf, (nz, ny, nx), np.uint8)
    dist = download(e.queue, seed, (nz, ny, nx, 4), np.float32)[..., 3]
    expected = ref.flood_labels(dist <= sdf.CLEARANCE * grid.h)
    assert (label == expected).all()
    assert (label == 0).sum() > 1000  # both boxes have an inside


def signed_volume(tris, grid, bleed=0.0, albedo=None):
    e = ref.engine()
    albedo = np.full((len(tris), 3), 0.5) if albedo is None else albedo
    pyr = sdf.build_pyramid(e.queue, e.program('sdf'), tris.astype(np.float32),
                            albedo.astype(np.float32), grid, bleed)
    return e, pyr


@pytest.mark.parametrize('wound', ['outward', 'inward'])
def test_sphere_sdf_is_analytic(wound):
    # A finely tessellated sphere: the flat facets sit up to r(1 - cos(pi/128)) = 0.0003 r
    # inside the true sphere, far below the tolerance. Its facets are smaller than a voxel.
    r = 0.7
    tris = primitives.sphere((0.1, -0.05, 0.02), r, 128, 64)
    tris = tris if wound == 'outward' else tris[:, ::-1]
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 40, 4)
    e, pyr = signed_volume(tris, grid)
    level0 = pyr.level_array(e.queue, 0)
    exact = r - np.linalg.norm(grid.centres() - [0.1, -0.05, 0.02], axis=-1)  # + inside
    near = np.abs(exact) < 3 * grid.h
    ref.compare('sphere_near', level0[..., 3][near] / grid.h, exact[near] / grid.h, max_abs=0.5)
    ref.compare('sphere_all', level0[..., 3] / grid.h, exact / grid.h, max_abs=0.5, mean_abs=0.05)
    assert (level0[..., 3][exact > grid.h] > 0).all() and (level0[..., 3][exact < -grid.h] < 0).all()


def box_sdf(p, lo, hi):
    """Analytic signed distance of a box, positive inside."""
    c, half = (np.array(lo) + hi) / 2, (np.array(hi) - lo) / 2
    q = np.abs(p - c) - half
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0)
    return -(outside + inside)


def test_box_sdf_is_analytic():
    lo, hi = (-0.6, -0.3, -0.2), (0.5, 0.4, 0.25)
    tris = primitives.box(lo, hi, 3)
    grid = fit_grid(lo, hi, 36, 5)
    e, pyr = signed_volume(tris, grid)
    level0 = pyr.level_array(e.queue, 0)[..., 3]
    exact = box_sdf(grid.centres(), lo, hi)
    ref.compare('box_all', level0 / grid.h, exact / grid.h, max_abs=0.5, mean_abs=0.05)


def test_l_shaped_block_sdf_is_analytic():
    # Two boxes sharing a face: a concave edge, and a face between two enclosed regions.
    tris = np.concatenate([primitives.box((-0.9, -0.6, -0.3), (-0.1, 0.2, 0.4), 3),
                           primitives.box((-0.9, 0.2, -0.3), (-0.5, 0.6, 0.4), 3)])
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 40, 3)
    e, pyr = signed_volume(tris, grid)
    level0 = pyr.level_array(e.queue, 0)[..., 3]
    exact = np.maximum(box_sdf(grid.centres(), (-0.9, -0.6, -0.3), (-0.1, 0.2, 0.4)),
                       box_sdf(grid.centres(), (-0.9, 0.2, -0.3), (-0.5, 0.6, 0.4)))
    ref.compare('l_block', level0 / grid.h, exact / grid.h, max_abs=0.5, mean_abs=0.05)


def test_hole_does_not_turn_outside_inside():
    # A box missing its top face: the open box is a cup; air inside the cup is outside
    # (reachable through the hole), and so is everything around it.
    lo, hi = np.array([-0.5, -0.5, -0.5]), np.array([0.5, 0.5, 0.5])
    tris = primitives.box(lo, hi, 2)
    top = np.all(np.isclose(tris[:, :, 2], 0.5), axis=1)
    grid = fit_grid(lo, hi, 32, 3)
    e, pyr = signed_volume(tris[~top], grid)
    level0 = pyr.level_array(e.queue, 0)[..., 3]
    exact = ref.unsigned_distance(grid.centres().reshape(-1, 3), tris[~top]).reshape(level0.shape)
    far = exact > 0.6 * grid.h
    assert (level0[far] < 0).all(), "voxels away from the open cup's walls must be outside"
    ref.compare('cup', -level0[far] / grid.h, exact[far] / grid.h, max_abs=0.5)


def test_open_plane_is_negative_on_both_sides():
    tris = primitives.plane((0, 0, 0), (2, 2), (4, 4))
    grid = fit_grid((-1, -1, 0), (1, 1, 0), 32, 4)
    assert grid.dims[2] == 9, "a flat scene gets a flat grid"
    e, pyr = signed_volume(tris, grid)
    level0 = pyr.level_array(e.queue, 0)[..., 3]
    assert (level0 <= 0).all()
    z = grid.centres()[..., 2]
    inner = np.all(np.abs(grid.centres()[..., :2]) < 0.95, axis=-1)
    ref.compare('plane', -level0[inner] / grid.h, np.abs(z[inner]) / grid.h, max_abs=1e-3)


@pytest.mark.parametrize('wound, cuts', [('outward', 2), ('inward', 2), ('inward', 24)])
def test_box_on_a_floor_has_its_inside_whatever_the_winding(wound, cuts):
    # The floor runs under the box, so voxels just above it inside the box and just outside
    # the box's wall share the floor as their closest face: only the wall between them tells
    # them apart; with 24 cuts a side that wall is not the closest triangle of any voxel
    # beside it. Grids of random voxel size and offset; every voxel's sign is checked.
    box = primitives.box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), cuts)
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2 * cuts, 2 * cuts)),
                           box if wound == 'outward' else box[:, ::-1]])
    rng = np.random.default_rng(3)
    for _ in range(6):
        h = rng.uniform(0.03, 0.1)
        origin = np.array([-2.3, -2.3, -0.5]) - rng.uniform(0, 1, 3) * h
        grid = Grid(tuple(origin), h, tuple(int(n) for n in np.ceil([4.6 / h, 4.6 / h, 2 / h])))
        e, pyr = signed_volume(tris, grid)
        level0 = pyr.level_array(e.queue, 0)[..., 3]
        pyr.release()
        c = grid.centres()
        inside = (np.abs(c[..., 0]) < 0.5) & (np.abs(c[..., 1]) < 0.5) & (c[..., 2] > 0) & (
            c[..., 2] < 1)
        decided = np.abs(level0) > 1e-3 * h  # a centre on a surface has either sign
        assert ((level0 > 0) == inside)[decided].all(), f"wrong sign at h = {h:.3f}"


@pytest.mark.parametrize('wound', ['outward', 'inward'])
def test_band_only_level_is_the_sdf_clamped_to_the_band(wound):
    # What the traced sky builds (coarse=False): level 0 alone, without the sweeps. Within
    # the band it is the whole SDF; beyond, the band's edge with the SDF's sign.
    lo, hi = (-0.6, -0.3, -0.2), (0.5, 0.4, 0.25)
    box = primitives.box(lo, hi, 3)
    tris = np.concatenate([primitives.plane((0, 0, -0.2), (3, 3), (6, 6)),
                           box if wound == 'outward' else box[:, ::-1]]).astype(np.float32)
    grid = fit_grid((-1.5, -1.5, -0.2), (1.5, 1.5, 0.25), 48, 4)
    e = ref.engine()
    albedo = np.full((len(tris), 3), 0.5, np.float32)
    whole, band = (sdf.build_pyramid(e.queue, e.program('sdf'), tris, albedo, grid,
                                     coarse=coarse) for coarse in (True, False))
    full, level0 = whole.level_array(e.queue, 0), band.level_array(e.queue, 0)
    assert len(band.levels) == 1 and len(whole.levels) > 1
    edge = sdf.BAND * grid.h
    expected = np.sign(full) * np.minimum(np.abs(full), edge)
    ref.compare('band_only', level0 / grid.h, expected / grid.h, max_abs=1e-5)
    assert (np.abs(level0[..., 3]) == np.float32(edge)).mean() > 0.5  # the far field, cut
    assert (level0[..., 3] > 0).sum() > 500  # the box's inside


def test_pyramid_levels_match_reference():
    tris = np.concatenate([primitives.box((-0.5, -0.4, 0), (0.1, 0.3, 0.6), 2),
                           primitives.plane((0, 0, 0), (2, 1.5), (2, 2))])
    albedo = np.tile([[0.9, 0.2, 0.1]], (len(tris), 1))
    grid = fit_grid(tris.min(axis=(0, 1)), tris.max(axis=(0, 1)), 24, 3)
    e, pyr = signed_volume(tris, grid, bleed=0.5 * grid.h, albedo=albedo)
    level0 = pyr.level_array(e.queue, 0)
    # Colour channels are the SDF offset by albedo times the bleed distance.
    ref.compare('bleed_offset', level0[..., :3] - level0[..., 3:],
                np.broadcast_to(-0.5 * grid.h * np.array([0.9, 0.2, 0.1]), level0[..., :3].shape),
                max_abs=1e-6)
    fine = level0.astype(np.float64)
    for lv in range(1, len(pyr.levels)):
        coarse = pyr.level_array(e.queue, lv)
        expected = ref.downsample(fine, grid.h * 2 ** (lv - 1))
        ref.compare(f'pyramid_{lv}', coarse, expected, max_abs=1e-5 * (1 + np.abs(expected).max()))
        fine = coarse.astype(np.float64)
    assert pyr.levels[-1, :3].max() == 1
