"""Partial refresh of the traced models (the live preview's trace budget): a budgeted bake
traces a share of the stale receivers, keeps the others' last values, and catches up to
exactly what a full bake gives."""

import math
from dataclasses import replace

import numpy as np

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, primitives
from volume_gi_addon.refresh import MIN_SHARE, Refresh

import reference as ref

TINY_MS = 1e-6  # a budget no receiver fits in: the least share per bake


def least(count):
    return math.ceil(MIN_SHARE * count)


def test_refresh_traces_the_stale_share_and_the_never_traced_all():
    r = Refresh(10, 2)
    assert len(r.due('a', budget_s=1.0)) == 10, "nothing known yet: every receiver"
    r.store(np.arange(10), np.ones((10, 2)), seconds=1.0)  # 0.1 s each
    assert r.pending == 0 and len(r.due('a', budget_s=1.0)) == 0, "fresh for its key"
    share = r.due('b', budget_s=0.35)
    assert len(share) == 3 and r.pending == 10, "a new key: all stale, 0.35 s of them due"
    r.store(share, np.zeros((3, 2)), seconds=0.3)
    assert r.pending == 7 and (r.values[share] == 0).all() and r.values.sum() == 14
    rest = r.due('b')  # no budget: every stale one
    assert sorted(np.concatenate([share, rest])) == list(range(10))
    assert list(r.order) != list(range(10)), "taken in a scattered order, not by index"


def test_a_drag_goes_round_every_receiver_and_a_tiny_budget_still_catches_up():
    r = Refresh(1000)
    r.store(r.due('start'), np.ones(1000), seconds=1.0)  # 1 ms each
    traced = set()
    for step in range(20):  # a new key every update, as while a light is dragged
        share = r.due(('drag', step), budget_s=0.05)
        assert len(share) == 50
        r.store(share, np.zeros(50), seconds=0.05)
        traced.update(share.tolist())
    assert len(traced) == 1000, "the shares went round, not the first 50 twenty times"
    r.due('stop')
    for bakes in range(1, 1000):
        share = r.due('stop', budget_s=1e-9)
        assert len(share) == least(1000)
        r.store(share, np.zeros(len(share)), seconds=1.0)
        if not r.pending:
            break
    assert bakes == math.ceil(1000 / least(1000))


def _scene(lights, box_at=0.0):
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)),
                           primitives.box((box_at - 0.3, -0.3, 0), (box_at + 0.3, 0.3, 0.6))])
    g = np.linspace(-1.5, 1.5, 24)
    x, y = np.meshgrid(g, g)
    pts = np.stack([x.ravel(), y.ravel(), np.full(x.size, 1e-3)], axis=1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return SceneData(tris, np.full((len(tris), 3), 0.8), pts, nrm, lights=tuple(lights),
                     world_color=(1.0, 1.0, 1.0), world_strength=1.0)


def _area(x):
    m = np.eye(4)
    m[:3, 3] = (x, 0.0, 2.0)
    return Light('AREA', m, (1.0, 1.0, 1.0), 100.0, size=(0.6, 0.6), shape='RECTANGLE')


def _catch_up(engine, scene, settings, full):
    """Bake with the budget until nothing is pending; the last colours, and how many bakes."""
    for bakes in range(1, 2000):
        result = engine.bake(scene, settings)
        if result.info['pending'] == 0:
            return result.colors, bakes
    raise AssertionError("never caught up")


def test_traced_slices_refresh_a_share_after_a_light_moves_and_catch_up():
    settings = BakeSettings(method='SLICES', rays=8, light_regions=2)
    e = Engine()
    e.bake(_scene([_area(0.0)]), settings)
    there = _scene([_area(0.8)])
    full = Engine().bake(there, settings).colors
    budget = settings.replace(trace_budget_ms=TINY_MS)
    lagging = e.bake(there, budget)
    assert lagging.info['pending'] == len(full) - least(len(full)), "the rest wait"
    # The unshadowed light follows at once (exact irradiance), the shadow lags.
    assert np.abs(lagging.colors - full).max() > 0.05
    lit = full[:, 0] > 0.05 * full.max()
    far = np.abs(lagging.colors - full)[lit].mean() / full[lit].mean()
    assert far < 0.5, "stale shadows under a moved light: close, not lost"
    caught, bakes = _catch_up(e, there, budget, full)
    assert bakes > 100
    ref.compare('slices_traced_catch_up', caught, full, max_abs=1e-6 * full.max())
    # A bake without a budget (the Bake button) traces every stale receiver at once.
    e.bake(_scene([_area(0.0)]), budget)
    ref.compare('slices_traced_no_budget', e.bake(_scene([_area(0.0)]), settings).colors,
                Engine().bake(_scene([_area(0.0)]), settings).colors, max_abs=1e-6 * full.max())


def test_traced_slices_light_colour_and_power_trace_nothing():
    settings = BakeSettings(method='SLICES', rays=8, light_regions=2,
                            trace_budget_ms=TINY_MS)
    e = Engine()
    e.bake(_scene([_area(0.0)]), settings)
    brighter = _area(0.0)
    brighter = Light('AREA', brighter.matrix, (1.0, 0.5, 0.5), 300.0, size=brighter.size,
                     shape=brighter.shape)
    result = e.bake(_scene([brighter]), settings)
    assert result.info['pending'] == 0
    ref.compare('slices_traced_recolour', result.colors,
                Engine().bake(_scene([brighter]), settings.replace(trace_budget_ms=0)).colors,
                max_abs=1e-6 * 300)


def test_traced_sky_refreshes_a_share_after_an_object_moves_and_catches_up():
    settings = BakeSettings(method='SKY', cones=8, resolution=32)
    e = Engine()
    e.bake(_scene([]), settings)
    moved = _scene([], box_at=0.7)
    full = Engine().bake(moved, settings).colors
    budget = settings.replace(trace_budget_ms=TINY_MS)
    hierarchy = e.memory.kept('SKY').items['bvh']
    lagging = e.bake(moved, budget)
    assert e.memory.kept('SKY').items['bvh'] is hierarchy, "refit to the moved box, not built"
    assert lagging.info['pending'] == len(full) - least(len(full))
    assert np.abs(lagging.colors - full).max() > 0.1, "the old shadow stays a while"
    assert 'filter' not in lagging.timings, "while receivers wait their own rays show"
    caught, bakes = _catch_up(e, moved, budget, full)
    assert bakes > 100
    ref.compare('sky_traced_catch_up', caught, full, max_abs=1e-6)


def test_the_sky_filter_keeps_its_neighbours_and_ways_through_a_new_world():
    # A new world colour traces nothing again (the rays are kept), nor finds the
    # neighbours or casts the free ways again: only the weighing and the filter's sums.
    settings = BakeSettings(method='SKY', cones=8, resolution=32)
    e = Engine()
    first = e.bake(_scene([]), settings)
    assert {'neighbours', 'free', 'filter', 'trace'} <= set(first.timings)
    red = replace(_scene([]), world_color=(1.0, 0.2, 0.2))
    again = e.bake(red, settings)
    assert not {'neighbours', 'free', 'trace'} & set(again.timings) and 'filter' in again.timings
    ref.compare('sky_filter_new_world', again.colors, first.colors * [1.0, 0.2, 0.2],
                max_abs=1e-6)


def test_traced_slices_refit_their_hierarchy_to_a_moved_object_and_catch_up():
    settings = BakeSettings(method='SLICES', rays=8, light_regions=2)
    budget = settings.replace(trace_budget_ms=TINY_MS)
    e = Engine()
    e.bake(_scene([_area(0.0)]), budget)
    hierarchy = e.memory.kept('SLICES').items['bvh']
    moved = _scene([_area(0.0)], box_at=0.7)
    full = Engine().bake(moved, settings).colors
    assert e.bake(moved, budget).info['pending'] > 0
    assert e.memory.kept('SLICES').items['bvh'] is hierarchy, "refit, not built"
    caught, _ = _catch_up(e, moved, budget, full)
    ref.compare('slices_traced_refit_catch_up', caught, full, max_abs=1e-6 * full.max())


def _named(x, name, power=100.0):
    light = _area(x)
    return Light('AREA', light.matrix, light.color, power, size=light.size, shape=light.shape,
                 name=name)


def test_traced_slices_keep_each_lights_visibility_by_name():
    settings = BakeSettings(method='SLICES', rays=8, light_regions=2)
    budget = settings.replace(trace_budget_ms=TINY_MS)
    e = Engine()
    e.bake(_scene([_named(-0.8, 'A'), _named(0.8, 'B')]), settings)
    alone = e.bake(_scene([_named(0.8, 'B')]), budget)  # A switched off: B moves up the list
    assert alone.info['pending'] == 0, "B's visibility is B's, kept"
    ref.compare('slices_traced_by_name', alone.colors,
                Engine().bake(_scene([_named(0.8, 'B')]), settings).colors, max_abs=1e-5)


def test_a_light_that_stops_lighting_leaves_nothing_pending():
    budget = BakeSettings(method='SLICES', rays=8, light_regions=2, trace_budget_ms=TINY_MS)
    e = Engine()
    e.bake(_scene([_named(0.0, 'A')]), budget)
    assert e.bake(_scene([_named(0.8, 'A')]), budget).info['pending'] > 0
    dark = e.bake(_scene([_named(0.8, 'A', power=0.0)]), budget)
    assert dark.info['pending'] == 0, "the preview would re-bake forever"


def test_digests_tell_arrays_apart_and_remember_few():
    from volume_gi_addon.engine import DIGESTS_KEPT, Digests
    digest = Digests()
    a = np.arange(30000, dtype=np.float32).reshape(-1, 3)
    first = digest(a)
    b = a.copy()
    assert digest(b) == first, "equal arrays, one digest"
    b[5000, 1] += 1.0  # off the compared sample: the full comparison tells it apart
    assert digest(b) != first and digest(a) == first
    assert digest(a.reshape(-1)) != first, "the shape counts"
    for k in range(DIGESTS_KEPT + 2):
        digest(a + k + 1)
    assert len(digest._last) == DIGESTS_KEPT
