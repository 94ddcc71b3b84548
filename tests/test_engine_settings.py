"""Every BakeSettings field changes what the engine gives, in the direction it promises.

One check per field, run through Engine.bake as a script would; a new field without a check
here fails ``test_every_setting_has_a_check``. Each check compares two bakes that differ in
that field alone, so replacing the field's use inside the engine by a constant turns it red.
"""

from dataclasses import fields

import numpy as np
import pytest

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, VolumeGIError, ViewCamera, \
    primitives

import reference as ref


def bake(scene, **settings):
    return ref.engine().bake(scene, BakeSettings(**settings))


# --- Sky light: a white floor, a wall standing on it, a red wall beside --------------------

def sky_scene():
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    wall = primitives.box((-0.1, -2, 0), (0.1, 2, 2), 4) + [-1.0, 0, 0]
    red = primitives.box((-0.1, -2, 0), (0.1, 2, 2), 4) + [1.0, 0, 0]
    tris = np.concatenate([floor, wall, red])
    albedo = np.concatenate([np.full((len(floor) + len(wall), 3), 0.9),
                             np.tile([0.9, 0.05, 0.05], (len(red), 1))])
    # Floor points along x (the first near the grey wall, the last near the red one), and
    # points on the grey wall's face, looking +x, at several heights.
    x = np.linspace(-0.85, 0.85, 9)
    floor_pts = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    z = np.linspace(0.05, 1.0, 5)
    wall_pts = np.column_stack([np.full_like(z, -0.9), np.zeros_like(z), z])
    pts = np.concatenate([floor_pts, wall_pts])
    nrm = np.concatenate([np.tile([0.0, 0, 1], (len(x), 1)), np.tile([1.0, 0, 0], (len(z), 1))])
    return SceneData(tris, albedo, pts, nrm)


SKY = sky_scene()
NEAR_WALL = 0  # floor point 0.15 m from the grey wall
NEAR_RED = 8  # floor point 0.15 m from the red wall
WALL_FACE = slice(9, 14)


def sky(**settings):
    """The talk's model unless told: k, d0, steps, skew and the cone angle shape only it."""
    return bake(SKY, **dict(dict(method='SKY', resolution=48, sky_model='CONES', cones=9),
                            **settings)).colors


def window_room(size=6.0, wall=0.2, height=2.0, window=(-0.4, 0.4, 0.8, 1.4)):
    """A closed room of solid walls with one window in its +y wall (x0, x1, z0, z1), on a
    ground: triangles, and receivers on the floor of the room's far half."""
    half, t, (x0, x1, z0, z1) = size / 2, wall, window
    parts = [((-half - t, -half - t, -t), (half + t, half + t, 0)),
             ((-half - t, -half - t, height), (half + t, half + t, height + t)),
             ((-half - t, -half - t, 0), (-half, half + t, height)),
             ((half, -half - t, 0), (half + t, half + t, height)),
             ((-half, -half - t, 0), (half, -half, height)),
             ((-half, half, 0), (x0, half + t, height)), ((x1, half, 0), (half, half + t, height)),
             ((x0, half, 0), (x1, half + t, z0)), ((x0, half, z1), (x1, half + t, height))]
    tris = np.concatenate([primitives.box(lo, hi, 6) for lo, hi in parts] +
                          [primitives.plane((0, 0, -t), (1.4 * size, 1.4 * size), (8, 8))])
    g = np.linspace(-0.8 * half, 0.8 * half, 5)
    x, y = np.meshgrid(g, g / 2 - half / 2)
    return tris, np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def check_sky_model():
    # The far half of a 6 m room lit only through a 0.8 x 0.6 m window (Cycles: about 0.01):
    # the talk's cones reach a few voxels and find open air, so it glows; traced to the
    # bounds, it stays dark but where one of its 16 rays finds the window (1/16 of the sky;
    # measured: none of these 25 points' rays does, one of their 1,600 at 64 cones).
    tris, pts = window_room()
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, np.tile([0, 0, 1.0], (25, 1)))
    talk, traced = (bake(scene, method='SKY', resolution=128, sky_model=model).colors[:, 1]
                    for model in ('CONES', 'TRACED'))
    assert talk.mean() > 0.2 and traced.mean() < 0.02 and traced.max() <= 1 / 16 + 1e-6, (
        talk.mean(), traced.mean(), traced.max())


def check_k():
    dim, dark = sky(k=0.03), sky(k=0.12)
    assert (dark <= dim + 1e-6).all() and dark[NEAR_WALL, 1] < dim[NEAR_WALL, 1] - 0.05


def check_steps():
    # Each step adds a non-negative term to the extinction sum: more steps, never brighter.
    few, many = sky(steps=3), sky(steps=7)
    assert (many <= few + 1e-6).all() and many[NEAR_WALL, 1] < few[NEAR_WALL, 1] - 0.02


def check_d0():
    # Samples start farther out and reach farther: the wall beside the floor point counts
    # more (samples at 1..64 voxels against 0.25..16).
    near, far = sky(d0=0.25), sky(d0=1.0)
    assert far[NEAR_WALL, 1] < near[NEAR_WALL, 1] - 0.02


def check_sky_skew():
    # One cone along N' = normalize(N + skew Z) from a wall's face looking +x, 0.3 m above
    # the floor: straight out it runs along the floor, bent up 45 degrees it leaves it.
    wall = primitives.box((-0.2, -2, 0), (0.0, 2, 2.0), 4)
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)), wall])
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), [[0.0, 0.0, 0.3]], [[1.0, 0, 0]])
    flat, up = (bake(scene, method='SKY', resolution=64, sky_model='CONES', cones=1,
                     sky_skew=skew).colors[0, 1] for skew in (0.0, 1.0))
    assert up > flat + 0.1, (flat, up)


SKY_BOXES = [((-1.1, -2, 0), (-0.9, 2, 2)), ((0.9, -2, 0), (1.1, 2, 2))]


def check_cones():
    # More cones over the hemisphere approach the cosine-weighted sky visibility a path
    # tracer measures (the floor between the two walls, 2,048 rays a point).
    truth = ref.hemisphere_visibility(SKY.receiver_points[:9] + [0, 0, 1e-4],
                                      SKY.receiver_normals[:9], SKY_BOXES, 2048)
    one, ring = sky(cones=1)[:9, 1], sky(cones=9)[:9, 1]
    assert np.abs(ring - truth).mean() < 0.8 * np.abs(one - truth).mean()


def quad(a, b, c, d):
    """Two triangles a b c, a c d."""
    return np.array([[a, b, c], [a, c, d]], float)


def check_sky_filter():
    # A shelter of single-sided planes, open on its far side (x = 2): walls at x = 0 and
    # y = +-1 under a roof 1 m up, on a ground; receivers 15 cm apart on the ground inside
    # and outside its x = 0 wall and on its foot. Averaged with its neighbours, each point's
    # 16 rays come nearer the visibility a path tracer measures (4,096 rays a point), and
    # the points just inside the wall take no light from its other side or its foot, 15 cm
    # away, where the open sky is seen (measured: 0.66 of the error unfiltered, 0.53 near
    # the wall; parted only by the distances, 0.81 and 3.3).
    walls = [quad((x0, y0, 0), (x1, y1, 0), (x1, y1, 1), (x0, y0, 1)) for (x0, y0), (x1, y1)
             in (((0, -1), (0, 1)), ((0, 1), (2, 1)), ((2, -1), (0, -1)))]
    roof = quad((0, -1, 1), (2, -1, 1), (2, 1, 1), (0, 1, 1))
    tris = np.concatenate([primitives.plane((0, 0, 0), (6, 6), (12, 12)), roof] + walls)
    g = np.arange(-0.9, 0.9001, 0.15)
    x, y = np.meshgrid(g, g)
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    up = np.tile([0.0, 0, 1], (len(pts), 1))
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts, up)
    plain, filtered = (bake(scene, method='SKY', resolution=64, sky_filter=f).colors[:, 1]
                       for f in (0.0, 1.0))
    thin = 1e-3  # the planes as boxes for the path tracer
    truth = ref.hemisphere_visibility(pts + [0, 0, 1e-4], up, [
        ((0, -1, 1), (2, 1, 1 + thin)), ((-thin, -1, 0), (0, 1, 1)),
        ((0, 1, 0), (2, 1 + thin, 1)), ((0, -1 - thin, 0), (2, -1, 1))], 4096)
    near = (pts[:, 0] > 0.01) & (pts[:, 0] < 0.2)
    error = [np.abs(v - truth) for v in (plain, filtered)]
    assert error[1].mean() < 0.75 * error[0].mean(), (error[0].mean(), error[1].mean())
    assert error[1][near].mean() < 0.7 * error[0][near].mean(), (error[0][near].mean(),
                                                                 error[1][near].mean())


def check_cone_angle():
    # The outer cones lean further from the normal; their excess is measured against the
    # receiver's tangent plane, so leaning cones add less: wider is brighter on the open
    # floor (measured 0.33 at 20 degrees, 0.80 at 70, mid-floor).
    narrow, wide = sky(cone_angle=20.0), sky(cone_angle=70.0)
    assert (wide[1:8, 1] > narrow[1:8, 1] + 0.2).all()


def check_normal_offset():
    # The start point moves off the surface by the offset and the excess gets it added back,
    # so an open plane is unchanged in principle; near another surface the start point comes
    # closer to it, which darkens (measured near the wall 0.44 at 0, 0.001 at 2 voxels).
    close, off = sky(normal_offset=0.0), sky(normal_offset=2.0)
    assert off[NEAR_WALL, 1] < close[NEAR_WALL, 1] - 0.1


def check_resolution():
    # Voxels along the longest side: the grid's longest axis has that many (margin included).
    # The talk's trace distances are in voxels, so its bake changes with the resolution; the
    # traced model's rays meet the triangles themselves (only its covered test reads voxels),
    # so it does not change here (measured 0).
    change = {}
    for model in ('CONES', 'TRACED'):
        coarse = bake(SKY, method='SKY', resolution=32, sky_model=model)
        fine = bake(SKY, method='SKY', resolution=96, sky_model=model)
        assert max(coarse.info['dims']) == 32 and max(fine.info['dims']) == 96
        change[model] = float(np.abs(fine.colors - coarse.colors).mean())
    assert change['CONES'] > 0.05 and change['TRACED'] < 1e-4, change


def check_bleeding():
    plain, bled = sky(cones=5), sky(cones=5, bleeding=True)
    assert np.allclose(plain[:, 0], plain[:, 1])
    assert bled[NEAR_RED, 0] > bled[NEAR_RED, 1] + 0.05


def check_bleed_strength():
    weak = sky(cones=5, bleeding=True, bleed_strength=0.5)
    strong = sky(cones=5, bleeding=True, bleed_strength=3.0)
    assert strong[NEAR_RED, 0] - strong[NEAR_RED, 1] > weak[NEAR_RED, 0] - weak[NEAR_RED, 1] + 0.02


# --- Irradiance slices: a box on a floor under a square area light --------------------------

BOX = ((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6))
LIGHT_AT = (0.0, 0.0, 2.0)


def slices_case(size, q0, q1, light_at=LIGHT_AT):
    """A box on a floor under a size x size light, and a line of floor receivers from q0 to
    q1 m beside the box's wall; with the ray-traced visibility of the light there."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)), primitives.box(*BOX)])
    q = np.linspace(q0, q1, 60)
    pts = np.column_stack([q, np.zeros_like(q), np.zeros_like(q)])
    m = np.eye(4)
    m[:3, 3] = light_at
    light = Light('AREA', m, (1.0, 1.0, 1.0), 100.0, size=(size, size))
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), pts,
                      np.tile([0.0, 0, 1], (len(q), 1)), (light,))
    return scene, ref.box_visibility(pts, light_at, size, BOX)


CONTACT = slices_case(0.3, 0.31, 0.45)  # the first 15 cm from the box's foot
SHARP = slices_case(0.3, 0.32, 1.2)  # a small light's penumbra
SOFT = slices_case(1.0, 0.4, 1.2)  # a large light's penumbra


def slices_visibility(scene, engine=None, **settings):
    from volume_gi_addon import slices
    settings = BakeSettings(**dict(dict(method='SLICES', slice_count=16, slice_resolution=64),
                                   **settings))
    colors = (engine or ref.engine()).bake(scene, settings).colors[:, 0]
    return colors / slices.rect_irradiance(scene.receiver_points, scene.receiver_normals,
                                           scene.lights[0])


def shadow_error(case, **settings):
    """Mean |visibility - ray-traced visibility| along the case's line of receivers."""
    scene, traced = case
    return float(np.abs(slices_visibility(scene, **settings) - traced).mean())


SLICES = dict(slices_model='SLICES')  # the talk's stack: the knobs below shape only it


def check_slices_model():
    # Traced, the ways to the light's points are exact; through the stack, only the first
    # slice spacing of them is (measured along the box's foot 0.0061 against 0.037).
    assert shadow_error(CONTACT) < 0.3 * shadow_error(CONTACT, **SLICES)


def check_slice_count():
    # A receiver's way to the light is exact for one slice spacing, the stack's bits after
    # that: fewer slices, a longer exact part and a truer contact shadow (measured 0.0061 at
    # 2 slices, where nearly every way is traced to the light, 0.012 at 8, 0.023 at 64), for
    # more rays' work per receiver.
    assert shadow_error(CONTACT, slice_count=8, slice_resolution=128, **SLICES) < \
        0.7 * shadow_error(CONTACT, slice_count=64, slice_resolution=128, **SLICES)


def check_slice_resolution():
    # Finer texels, sharper shadows of a small light (measured 0.090 at 12, 0.0031 at 256).
    assert shadow_error(SHARP, slice_resolution=256, **SLICES) < \
        0.3 * shadow_error(SHARP, slice_resolution=12, **SLICES)


def check_rays():
    # More rays, a smoother and truer penumbra (measured 0.078 with 1 ray, 0.013 with 16).
    assert shadow_error(SOFT, rays=16, light_regions=1) < 0.8 * shadow_error(SOFT, rays=1,
                                                                              light_regions=1)


def check_light_regions():
    # One region weighs every point of a wide light alike; regions weigh them by the light
    # each part gives the receiver (measured at 32 points 0.012 with one, 0.0035 with 2 x 2).
    assert shadow_error(SOFT, light_regions=2, rays=32) < 0.6 * shadow_error(SOFT, light_regions=1,
                                                                              rays=32)


def check_ray_pattern():
    # The points on a regular grid, or stratified over the whole light: both keep the
    # penumbra; they differ in where its steps fall.
    scene, traced = SOFT
    grid = slices_visibility(scene, ray_pattern='GRID', rays=4, light_regions=1)
    spread = slices_visibility(scene, ray_pattern='HAMMERSLEY', rays=4, light_regions=1)
    assert np.abs(grid - spread).max() > 0.02
    assert np.abs(spread - traced).mean() < 0.1 and np.abs(grid - traced).mean() < 0.1


def check_shadow_filter():
    # A box filter widens every edge: the rise from 10 % to 90 % visibility across a small
    # light's shadow edge gets longer (measured 0.104 m unfiltered, 0.149 m over 6 texels).
    scene, _ = SHARP
    q = scene.receiver_points[:, 0]

    def rise(**settings):
        v = slices_visibility(scene, slice_resolution=128, **SLICES, **settings)
        return q[v > 0.9].min() - q[v > 0.1].min()
    assert rise(shadow_filter=6.0) > 1.2 * rise()


def check_slice_refresh():
    # After the light moves, a QUARTER refresh redoes a quarter of the slices and so lags
    # behind a full update; ALL is the full update.
    here, _ = SOFT
    there, _ = slices_case(1.0, 0.4, 1.2, light_at=(0.0, 0.0, 2.3))  # same grid, new depths
    full = slices_visibility(there, Engine(), **SLICES)
    for refresh, lags in (('ALL', False), ('QUARTER', True)):
        e = Engine()
        slices_visibility(here, e, slice_refresh=refresh, **SLICES)
        got = slices_visibility(there, e, slice_refresh=refresh, **SLICES)
        assert (np.abs(got - full).max() > 1e-3) == lags, refresh


def check_trace_budget_ms():
    # After the light moves, a budget no receiver fits in traces one receiver's shadow again
    # and keeps the others' (lagging behind a full bake); 0 traces them all.
    here, _ = SOFT
    there, _ = slices_case(1.0, 0.4, 1.2, light_at=(0.3, 0.0, 2.0))
    full = slices_visibility(there, Engine())
    for budget, lags in ((0.0, False), (1e-6, True)):
        e = Engine()
        slices_visibility(here, e, trace_budget_ms=budget)
        got = slices_visibility(there, e, trace_budget_ms=budget)
        assert (np.abs(got - full).max() > 1e-3) == lags, budget


# --- View volume: a floor under point lights, seen by a camera -------------------------------

def view_scene(outside=False):
    g = np.linspace(-2, 2, 41)
    x, y = np.meshgrid(g, g)
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    if outside:  # receivers behind the camera
        pts = np.concatenate([pts, pts[:50] + [0, -9.0, 0]])
    lights = []
    for i, (px, py, pz) in enumerate([(-1.2, 0.3, 0.4), (0.8, -0.6, 0.3), (0.2, 1.1, 0.8)]):
        m = np.eye(4)
        m[:3, 3] = (px, py, pz)
        lights.append(Light('POINT', m, (1.0, 1.0, 1.0), 40.0, name=f'P{i}'))
    camera = ViewCamera.look_at((0.0, -5.0, 3.0), (0.0, 0.0, 0.0))
    return SceneData(primitives.plane((0, 0, 0), (4, 4)), np.full((2, 3), 0.8), pts,
                     np.tile([0.0, 0, 1], (len(pts), 1)), tuple(lights), camera=camera)


VIEW = view_scene()


def view_bake(scene, **settings):
    """A view-volume bake that goes through the volume, all of it: scenes this small would
    otherwise be summed exactly (where that is cheaper), and the near fields, summed exactly
    within a few voxels of each light, grow as the voxels do, making up for what a coarser
    volume loses; these checks are of the volume."""
    from volume_gi_addon import viewvol
    return viewvol.bake(scene.validated(), BakeSettings(method='VIEW_VOLUME', **settings),
                        ref.engine(), tuning=viewvol.Tuning(exact_where_cheaper=False,
                                                            near_voxels=0.0))
VIEW_EXACT = ref.exact_irradiance(VIEW.receiver_points, VIEW.receiver_normals, VIEW.lights)


def view_error(**settings):
    colors = view_bake(VIEW, **settings).colors
    return float(np.sqrt(np.mean((colors - VIEW_EXACT) ** 2)) / VIEW_EXACT.mean())


def check_view_slice_count():
    assert view_error(view_slice_count=32) < 0.8 * view_error(view_slice_count=3)


def check_view_resolution():
    assert view_error(view_resolution=160) < 0.8 * view_error(view_resolution=16)


def check_view_filter():
    # The talk's aliasing: a light sliding in depth through few slices makes the baked total
    # jump; blurring each light over a slice spacing at splat time steadies it.
    def largest_step(view_filter):
        ratio = []
        for y in np.linspace(0.0, 2.0, 9):
            m = np.eye(4)
            m[:3, 3] = (0.2, y, 0.6)
            scene = SceneData(VIEW.triangles, VIEW.triangle_albedo, VIEW.receiver_points,
                              VIEW.receiver_normals, (Light('POINT', m, (1, 1, 1), 30.0),),
                              camera=VIEW.camera)
            got = view_bake(scene, view_slice_count=6, view_filter=view_filter)
            ratio.append(got.colors.sum() / ref.exact_irradiance(
                scene.receiver_points, scene.receiver_normals, scene.lights).sum())
        return np.abs(np.diff(ratio)).max()
    assert largest_step('SPLAT') < 0.8 * largest_step('NONE')


def check_view_outside():
    scene = view_scene(outside=True)
    behind = slice(len(scene.receiver_points) - 50, None)
    exact = ref.exact_irradiance(scene.receiver_points, scene.receiver_normals, scene.lights)
    summed = view_bake(scene, view_outside='EXACT')
    clamped = view_bake(scene, view_outside='CLAMP')
    ref.compare('view_outside_exact', summed.colors[behind], exact[behind],
                max_abs=1e-4 * exact.max())
    assert np.abs(clamped.colors[behind] - exact[behind]).max() > 0.01 * exact.max()


# --- Method and machine settings ---------------------------------------------------------------

def check_quality():
    # Auto sizes the bake from the scene and says why (quality.choose; its rules are tested
    # in test_engine_quality.py); Custom bakes what it is given.
    custom = bake(SKY, method='SKY', resolution=32, cones=4)
    auto = bake(SKY, method='SKY', resolution=32, cones=4, quality='AUTO')
    assert max(custom.info['dims']) == 32 and max(auto.info['dims']) >= 64
    assert 'auto' not in custom.info and any('cones' in r for r in auto.info['auto'])
    assert not np.array_equal(auto.colors, custom.colors)  # more cones than 4


def check_method():
    # The same scene (lights and a world) baked three ways: the sky ignores the lights and
    # stays under the world's value; the two light methods scale with the lights' power.
    base, _ = SOFT
    scene = SceneData(base.triangles, base.triangle_albedo, base.receiver_points,
                      base.receiver_normals, base.lights + VIEW.lights, camera=VIEW.camera)
    brighter = SceneData(scene.triangles, scene.triangle_albedo, scene.receiver_points,
                         scene.receiver_normals, tuple(
                             Light(l.kind, l.matrix, l.color, 2 * l.power, size=l.size, name=l.name)
                             for l in scene.lights), camera=scene.camera)
    out = {}
    for method in ('SKY', 'SLICES', 'VIEW_VOLUME'):
        once = bake(scene, method=method, resolution=32, slice_count=8, slice_resolution=32)
        twice = bake(brighter, method=method, resolution=32, slice_count=8, slice_resolution=32)
        out[method] = once.colors
        ratio = twice.colors.sum() / once.colors.sum()
        assert ratio == pytest.approx(1.0 if method == 'SKY' else 2.0, rel=1e-3), method
    assert out['SKY'].max() <= 1.0 + 1e-6
    assert not np.allclose(out['SLICES'], out['VIEW_VOLUME'], rtol=0.05)


def check_memory_mb():
    big = BakeSettings(method='SLICES', slices_model='SLICES', slice_resolution=512,
                       slice_count=64)
    with pytest.raises(VolumeGIError, match='Slice Resolution'):
        ref.engine().bake(SOFT[0], big.replace(memory_mb=64))
    assert len(ref.engine().bake(SOFT[0], big.replace(slice_resolution=64, memory_mb=64)).colors)


def check_device():
    e = Engine()
    with pytest.raises(VolumeGIError, match="No OpenCL device matches 'no such device'"):
        e.bake(SOFT[0], BakeSettings(device='no such device'))
    assert e.bake(SOFT[0], BakeSettings(device='portable')).colors.any()  # PoCL, by name


CHECKS = {name[len('check_'):]: check for name, check in globals().items()
          if name.startswith('check_')}


def test_every_setting_has_a_check():
    assert sorted(CHECKS) == sorted(f.name for f in fields(BakeSettings))


@pytest.mark.parametrize('name', [f.name for f in fields(BakeSettings)])
def test_setting_changes_the_bake_as_it_promises(name):
    assert name in CHECKS, f"BakeSettings.{name} has no check in this file"
    CHECKS[name]()


@pytest.mark.parametrize('change,message', [
    (dict(rays=0), 'Rays 0 is outside 1..256'), (dict(rays=257), 'Rays 257 is outside 1..256'),
    (dict(shadow_filter=-1.0), 'shadow filter 0 to 14'),
    (dict(shadow_filter=14.5), 'shadow filter 0 to 14'),
    (dict(light_regions=5), 'Light regions 5 is outside 1..4')])
def test_out_of_range_slice_settings_are_refused_with_their_range(change, message):
    with pytest.raises(VolumeGIError, match=message):
        BakeSettings(method='SLICES', **change)
    BakeSettings(method='SLICES', rays=256, shadow_filter=14.0)  # the ends are allowed
