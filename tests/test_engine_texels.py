"""Texels of UV triangles (docs/design.md, Image textures): the cover and weight kernels and
the margin kernel against numpy, conservative coverage of thin and big triangles, and
overlaps counted."""

import numpy as np

from volume_gi_addon import texels

import reference as ref


def _grid_uv(n, lo=0.05, hi=0.95, jitter=0.0, seed=0):
    """A regular n x n grid of quads (two triangles each) over [lo, hi]^2, its inner corners
    moved by up to ``jitter`` of the UV square."""
    g = np.linspace(lo, hi, n + 1)
    x, y = np.meshgrid(g, g)
    q = np.stack([x, y], axis=-1)
    q[1:-1, 1:-1] += np.random.default_rng(seed).uniform(-jitter, jitter, q[1:-1, 1:-1].shape)
    a, b, c, d = q[:-1, :-1], q[:-1, 1:], q[1:, 1:], q[1:, :-1]
    return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 2),
                           np.stack([a, c, d], -2).reshape(-1, 3, 2)])


def test_cover_and_weights_match_numpy():
    uv = _grid_uv(6, jitter=0.01)
    uv = np.concatenate([uv, uv[:3] + 0.004, [[[0.3, 0.3], [0.9, 0.31], [0.31, 0.305]]],
                         uv[:2, ::-1]])  # overlaps, a sliver, mirrored (clockwise) triangles
    got = texels.rasterise(ref.engine(), uv, 40, 32)
    want, overlapping = ref.texel_cover(uv, 40, 32, texels.INSIDE, texels.SCORE_SCALE)
    assert sorted(want) == got.texel.tolist()
    assert abs(got.overlapping - overlapping) <= 2
    expected = np.array([want[t][1] for t in got.texel])
    same = got.triangle == np.array([want[t][0] for t in got.texel])
    # The rest: a score on a step boundary, rounded the other way in float32.
    assert same.mean() > 0.99
    ref.compare('texel_weights', got.weights[same], expected[same], max_abs=2e-4)


def test_every_texel_a_thin_or_big_triangle_touches_is_baked():
    sliver = np.array([[[0.1, 0.5], [0.9, 0.5], [0.9, 0.502]]])  # 0.13 texels tall at 64
    got = texels.rasterise(ref.engine(), sliver, 64, 64)
    assert set(got.texel % 64) == set(range(6, 58)) and set(got.texel // 64) == {32}
    v = got.interpolate(sliver)[:, 1]  # lit on the sliver itself
    assert (v >= 0.5 - 1e-6).all() and (v <= 0.502 + 1e-6).all()
    square = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    big = texels.rasterise(ref.engine(), square * 1.2 - 0.1, 300, 200)  # 12 bands a triangle
    assert big.texel.tolist() == list(range(300 * 200)) and big.overlapping == 0
    assert len(texels.bands(square * (300, 200), 300, 200)) > 20
    outside = texels.rasterise(ref.engine(), square + 1.5, 32, 32)
    assert len(outside.texel) == 0


def test_overlapping_islands_are_counted_and_ties_go_to_the_lower_index():
    uv = _grid_uv(2, 0.25, 0.75)
    got = texels.rasterise(ref.engine(), np.concatenate([uv, uv]), 32, 32)
    alone = texels.rasterise(ref.engine(), uv, 32, 32)
    assert got.texel.tolist() == alone.texel.tolist()
    assert (got.triangle < len(uv)).all()
    assert got.overlapping >= 200  # of 256 in the island: all but those on an edge
    assert alone.overlapping == 0


def test_margin_matches_numpy():
    rng = np.random.default_rng(1)
    filled = np.zeros((48, 64), bool)
    filled[10:20, 5:30] = True
    filled[30:40, 40:41] = True
    rgba = rng.random((48, 64, 4)).astype(np.float32) * filled[..., None]
    got, got_filled = texels.dilate(ref.engine(), rgba, filled, 5)
    want, want_filled = ref.dilate(rgba, filled, 5)
    assert np.array_equal(got_filled, want_filled)
    ref.compare('texel_dilate', got, want, max_abs=1e-5)
    assert not got_filled[0, 63] and got_filled[5, 5] and not got_filled[4, 5]
