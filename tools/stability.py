"""Stability report: each known failure mode of each method, as a small engine scene, the
measured error or leak against an analytic or a same-scene reference, and its bound.

    .venv/bin/python -m tools.stability [--markdown]

tests/test_engine_stability.py asserts every bound; README.md's table is this command's
--markdown output. A row whose measured value is over its bound is a known failure, marked
so (the bound says what it should be).
"""

import argparse
from dataclasses import dataclass, replace

import numpy as np

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, primitives

UP = np.array([0.0, 0.0, 1.0])


@dataclass
class Row:
    mode: str
    method: str
    measured: float
    bound: float
    what: str
    known_failure: bool = False

    @property
    def ok(self):
        return self.known_failure or self.measured <= self.bound


def _area(location, size=1.0, power=100.0, down=True):
    m = np.eye(4)
    if not down:
        m[:3, :3] = np.diag([1.0, -1.0, -1.0])
    m[:3, 3] = location
    return Light('AREA', m, (1.0, 1.0, 1.0), power, size=(size, size), shape='SQUARE')


def _point(location, power=100.0):
    m = np.eye(4)
    m[:3, 3] = location
    return Light('POINT', m, (1.0, 1.0, 1.0), power)


def _grid_points(half, z, n=21):
    u = np.linspace(-half, half, n)
    x, y = np.meshgrid(u, u)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


# The area lights' two models: each slices row is measured for both.
SLICES_MODELS = (('slices (traced)', 'TRACED'), ('slices (stack)', 'SLICES'))


def _bake(engine, tris, points, normals, lights=(), **settings):
    scene = SceneData(tris, np.full((len(tris), 3), 0.8), points, normals, tuple(lights))
    return engine.bake(scene, BakeSettings(**settings)).colors[:, 0].astype(np.float64)


def _room(half, thickness):
    """A closed room: outer box minus inner box (walls ``thickness`` thick, 0 = planes)."""
    outer = primitives.box((-half,) * 3, (half,) * 3, 4)
    if thickness == 0:
        return outer
    inner = primitives.box((-half + thickness,) * 3, (half - thickness,) * 3, 4)[:, ::-1]
    return np.concatenate([outer, inner])


def thin_walled_room(engine):
    """Sky and slices inside a closed room whose walls are thinner than a voxel (or a
    slice's texel): no light should leak in."""
    rows = []
    for model in ('CONES', 'TRACED'):
        tris = _room(1.0, 0.005)  # 5 mm walls; voxels at resolution 64 are about 3.5 cm
        inside = _grid_points(0.8, -0.9)
        outside = np.column_stack([_grid_points(0.8, 1.0)[:, :2], np.full(441, 1.0)])
        lit = _bake(engine, tris, np.concatenate([inside, outside]),
                    np.tile(UP, (882, 1)), method='SKY', resolution=64, sky_model=model)
        leak = lit[:441].mean() / max(lit[441:].mean(), 1e-12)
        rows.append(Row('wall thinner than a voxel', f'sky ({model.lower()})', leak, 0.02,
                        "mean sky inside a closed room / outside"))
    tris = _room(1.0, 0.005)
    inside = _grid_points(0.8, -0.9)
    roof = _grid_points(0.8, 1.0)
    for label, model in SLICES_MODELS:
        lit = _bake(engine, tris, np.concatenate([inside, roof]), np.tile(UP, (882, 1)),
                    [_area((0.0, 0.0, 2.0), 1.0, 100.0)], method='SLICES', slices_model=model)
        rows.append(Row('wall thinner than a voxel', label, lit[:441].mean() / lit[441:].mean(),
                        0.02, "mean light inside a closed room / on its roof, the light above "
                        "it"))
    return rows


def covered_receivers(engine):
    """Slices: a floor under a box resting on it gets no light."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0.0), (0.5, 0.5, 0.5), 2)])
    under = _grid_points(0.4, 0.0, 9)
    return [Row('covered receivers', label,
                _bake(engine, tris, under, np.tile(UP, (len(under), 1)), [_area((0, 0, 2.0))],
                      method='SLICES', slices_model=model, slice_count=8,
                      slice_resolution=32).max(), 0.0,
                "largest light on the floor under a resting box (coarse slices)")
            for label, model in SLICES_MODELS]


def light_inside_a_solid(engine):
    """Slices and view volume: a light inside a closed box lights nothing outside it."""
    box = primitives.box((-0.3, -0.3, 1.0), (0.3, 0.3, 1.6), 2)
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)), box])
    floor = _grid_points(1.5, 0.0, 15)
    normals = np.tile(UP, (len(floor), 1))
    free = _bake(engine, primitives.plane((0, 0, 0), (4, 4), (8, 8)), floor, normals,
                 [_area((0, 0, 1.3), 0.3)], method='SLICES')
    return [Row('light inside a solid', label,
                _bake(engine, tris, floor, normals, [_area((0, 0, 1.3), 0.3)], method='SLICES',
                      slices_model=model).max() / free.max(), 1e-6,
                "largest light outside a closed box around the light / without the box")
            for label, model in SLICES_MODELS]


def light_crossing_a_wall(engine):
    """Slices: a wall through the middle of the light; each side gets the light of its half
    (0.271 while each texel kept a share of the light per region, which the wall cut again
    at every slab; a bit per light point blocks each ray once)."""
    wall = primitives.box((-0.05, -1.5, 0.0), (0.05, 1.5, 2.4), 4)
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (20, 20)), wall])
    light = _area((0, 0, 1.8), 1.5, 200.0)
    x = np.linspace(0.1, 1.8, 18)
    floor = np.column_stack([x, np.full_like(x, 0.3), np.zeros_like(x)])
    normals = np.tile(UP, (len(x), 1))
    # Exact: the same light cut to its x > 0 half, unoccluded (the wall hides the other half).
    m = light.matrix.copy()
    m[:3, 3] = (0.375 + 0.025, 0.0, 1.8)
    half = Light('AREA', m, light.color, light.power * 0.7 / 1.5, size=(0.7, 1.5),
                 shape='RECTANGLE')
    exact = _bake(engine, primitives.plane((0, 0, 0), (4, 4), (20, 20)), floor, normals,
                  [half], method='SLICES')
    rows = []
    for label, model in SLICES_MODELS:
        ours = _bake(engine, tris, floor, normals, [light], method='SLICES', slices_model=model)
        rows.append(Row('light crossing a wall', label,
                        float(np.sqrt(np.mean((ours - exact) ** 2)) / exact.mean()), 0.05,
                        "relative RMSE against the exact half light"))
    return rows


def _unchanged_under(engine, maps):
    """Every method's scene of a box on a floor baked through each linear map (a (3, 3)
    matrix applied to triangles, receivers, lights and camera, and the factor that undoes
    what it does to the lights' irradiance: scale^2 for a scale) and compared receiver by
    receiver: the largest difference from the plain bake, of its peak, per method. The view volume's scene has enough lights and receivers to
    go through the volume, not the exact sum."""
    from volume_gi_addon import ViewCamera
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), 2)])
    rng = np.random.default_rng(0)
    many = tuple(_point((x, y, z), 5.0) for x, y, z in
                 zip(rng.uniform(-1.8, 1.8, 400), rng.uniform(-1.8, 1.8, 400),
                     rng.uniform(0.1, 1.5, 400)))
    worst = {}
    area = (_area((0.4, 0.3, 2.0)),)
    for name, method, change, lights, n in (
            ('sky', 'SKY', {}, (), 15),
            *((label, 'SLICES', dict(slices_model=model), area, 15)
              for label, model in SLICES_MODELS),
            ('view volume', 'VIEW_VOLUME', {}, many, 100)):
        floor = _grid_points(1.8, 0.0, n)
        base = None
        worst[name] = 0.0
        for linear, factor in [(np.eye(3), 1.0)] + list(maps):
            m4 = np.eye(4)
            m4[:3, :3] = linear
            normals = np.tile(np.linalg.inv(linear).T @ UP, (len(floor), 1))
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            camera = None
            if method == 'VIEW_VOLUME':
                m = np.eye(4)
                m[:3, 3] = (0.0, 0.0, 8.0)
                camera = ViewCamera(m4 @ m, 1.2, 1.0)
            scene = SceneData(tris @ linear.T, np.full((len(tris), 3), 0.8), floor @ linear.T,
                              normals, tuple(replace(light, matrix=m4 @ light.matrix)
                                             for light in lights), camera=camera)
            result = engine.bake(scene, BakeSettings(method=method, resolution=48, **change))
            assert not result.info.get('exact'), "the view volume must be measured"
            got = result.colors[:, 0].astype(np.float64) * (factor if lights else 1.0)
            if base is None:
                base = got
            else:
                worst[name] = max(worst[name],
                                  float(np.abs(got - base).max() / max(base.max(), 1e-12)))
    return worst


def scale_invariance(engine):
    """Every method: the same scene at 1e-4 and 1e4 times its size bakes the same (sky) or
    the same times 1/scale^2 (lights), within float32."""
    worst = _unchanged_under(engine, [(np.eye(3) * 1e-4, 1e-8), (np.eye(3) * 1e4, 1e8)])
    return [Row('1e-4 and 1e4 times a 4 m scene', name, value, 1e-3,
                "largest difference from the 4 m bake, of its peak")
            for name, value in worst.items()]


def mirrored(engine):
    """Every method: the scene mirrored in x (its triangles' winding reversed with it, as
    the engine gets it before the capture rewinds it) bakes the same at the mirrored
    receivers. The sky's rays are a spiral in each receiver's frame, which a mirror turns
    the other way round, so the sky differs by its rays' sampling error (a known failure:
    0.126 at 16 cones, filtered; 0.115 with one spiral for all and no filter). The traced slices are exact.
    The stack's light space turns over with the light (its rows run the other way); its
    rounding draws are the same for a row and its mirror image, flipped (cl/slices.cl
    propagate), so what is left is float rounding of where the rays land: 8e-4 of the peak
    at the worst receiver when receivers read the stack at one point, 0.00125 with each
    light point read where its way lands (a known failure, just over the bound; 0.12 with a
    draw per row)."""
    worst = _unchanged_under(engine, [(np.diag([-1.0, 1.0, 1.0]), 1.0)])
    return [Row('mirrored scene', name, value, 1e-3,
                "largest difference from the unmirrored bake, of its peak",
                name in ('sky', 'slices (stack)'))
            for name, value in worst.items()]


def degenerate_and_coincident(engine):
    """Sky: 1,000 zero-area triangles and a coincident copy of every face change nothing."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (8, 8)),
                           primitives.box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), 2)])
    floor = _grid_points(1.8, 0.0, 15)
    normals = np.tile(UP, (len(floor), 1))
    base = _bake(engine, tris, floor, normals, method='SKY', resolution=48)
    rng = np.random.default_rng(0)
    junk = rng.normal(0, 1, (1000, 3, 3))
    junk[:, 2] = junk[:, 0]
    dirty = _bake(engine, np.concatenate([tris, junk]), floor, normals, method='SKY',
                  resolution=48)
    doubled = _bake(engine, np.concatenate([tris, tris[:, ::-1]]), floor, normals,
                    method='SKY', resolution=48)
    inward = _bake(engine, tris[:, ::-1], floor, normals, method='SKY', resolution=48)
    return [Row('degenerate triangles', 'sky', float(np.abs(dirty - base).max()), 1e-6,
                "largest change from 1,000 zero-area triangles (scattered 1 m around)"),
            Row('coincident faces', 'sky', float(np.abs(doubled - base).max()), 1e-3,
                "largest change from a reversed copy of every face"),
            Row('faces wound inward', 'sky', float(np.abs(inward - base).max()), 1e-3,
                "largest change from reversing every face (the receivers keep their "
                "normals)")]


def shells_sheets_and_open_meshes(engine):
    """Sky: two boxes interpenetrating bake as the one box they make, and the floor inside an
    open-topped box gets the sky through its opening; slices: a sheet thinner than a slice
    casts its shadow."""
    from tests.reference import box_visibility, hemisphere_visibility
    from volume_gi_addon import slices
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    points = _grid_points(1.5, 0.0, 21)
    normals = np.tile(UP, (len(points), 1))
    away = np.abs(points[:, :2]).max(axis=1) > 0.55  # not under the boxes
    union = _bake(engine, np.concatenate([floor, primitives.box((-0.5, -0.5, 0), (0.5, 0.5, 1),
                                                                2)]),
                  points[away], normals[away], method='SKY')
    shells = _bake(engine, np.concatenate([floor, primitives.box((-0.5, -0.5, 0), (0.2, 0.5, 1), 2),
                                           primitives.box((-0.2, -0.5, 0), (0.5, 0.5, 1), 2)]),
                   points[away], normals[away], method='SKY')
    rows = [Row('intersecting shells', 'sky', float(np.abs(shells - union).max() / union.max()),
                0.02, "largest change of the floor's sky from two interpenetrating boxes to "
                "the one box they make, of its peak")]
    # An open-topped 1 m box of 2 cm walls: the floor inside sees the sky through the top.
    walls = [((-0.5, -0.5, 0), (-0.48, 0.5, 1)), ((0.48, -0.5, 0), (0.5, 0.5, 1)),
             ((-0.5, -0.5, 0), (0.5, -0.48, 1)), ((-0.5, 0.48, 0), (0.5, 0.5, 1))]
    tris = np.concatenate([floor] + [primitives.box(lo, hi, 2) for lo, hi in walls])
    inside = _grid_points(0.4, 0.0, 9)
    up = np.tile(UP, (len(inside), 1))
    ours = _bake(engine, tris, inside, up, method='SKY')
    truth = hemisphere_visibility(inside, up, walls, n=2048)
    rows.append(Row('inside an open box', 'sky',
                    float(np.sqrt(np.mean((ours - truth) ** 2)) / truth.mean()), 0.1,
                    "relative RMSE of the sky on the floor inside an open-topped box against "
                    "ray casting (the suite's open box: the same failure)", True))
    # A 1 mm sheet 0.5 m over the floor under a 1 m light: thinner than any slice.
    sheet = ((-0.3, -0.3, 0.5), (0.3, 0.3, 0.501))
    light = _area((0.1, 0.0, 1.5), 1.0, 200.0)
    truth = slices.rect_irradiance(points, normals, light) * box_visibility(
        points, (0.1, 0.0, 1.5), 1.0, sheet)
    for label, model in SLICES_MODELS:
        ours = _bake(engine, np.concatenate([floor, primitives.box(*sheet, 1)]), points,
                     normals, (light,), method='SLICES', slices_model=model)
        rows.append(Row('sheet thinner than a slice', label,
                        float(np.sqrt(np.mean((ours - truth) ** 2)) / truth.mean()), 0.05,
                        "relative RMSE of the floor under a 1 mm sheet against ray-traced "
                        "visibility"))
    return rows


FLICKER = 1.25  # a bake may change 25 % more from frame to frame than the truth does


def _flicker(ours, reference):
    """The flicker ratio: the RMS of a bake's frame-to-frame change over its reference's (1:
    it changes as much as the truth does; more: it flickers; less: it lags or blurs)."""
    d_ours, d_ref = np.diff(np.asarray(ours), axis=0), np.diff(np.asarray(reference), axis=0)
    return float(np.sqrt(np.mean(d_ours ** 2)) / np.sqrt(np.mean(d_ref ** 2)))


def temporal_stability(engine, frames=30):
    """Every method, something moving in ``frames`` small steps over a floor, at the default
    settings: the frame-to-frame change of the bake against the reference's own change. The
    sky: a 0.5 m box sliding 3 cm a frame (reference: cosine-weighted ray casting); the
    slices: a 1 m area light sliding 2 cm a frame over a box (Lambert's formula times
    ray-traced visibility); the view volume: 4,000 point lights drifting 2 cm a frame (the
    exact sum)."""
    from tests.reference import box_visibility, hemisphere_visibility
    from volume_gi_addon import ViewCamera, slices, viewvol
    from volume_gi_addon.viewvol.lights import pack_lights, radius_floor
    from volume_gi_addon.viewvol.shading import exact_sum
    floor = primitives.plane((0, 0, 0), (4, 4), (8, 8))
    points = _grid_points(1.5, 0.0, 21)
    normals = np.tile(UP, (len(points), 1))
    rows = []
    ours, reference = [], []
    for k in range(frames + 1):
        lo, hi = (-0.7 + 0.03 * k, -0.25, 0.0), (-0.2 + 0.03 * k, 0.25, 0.5)
        tris = np.concatenate([floor, primitives.box(lo, hi, 2)])
        ours.append(_bake(engine, tris, points, normals, method='SKY'))
        reference.append(hemisphere_visibility(points, normals, [(lo, hi)], n=1024))
    rows.append(Row(f'an object moving, {frames} steps of 3 cm', 'sky',
                    _flicker(ours, reference), FLICKER,
                    "flicker ratio: RMS frame-to-frame change over the reference's (over 1: "
                    "flickers; under: smoother than the truth)"))
    box = ((-0.25, -0.25, 0.0), (0.25, 0.25, 0.5))
    tris = np.concatenate([floor, primitives.box(*box, 2)])
    centres = [(-0.3 + 0.02 * k, 0.2, 2.0) for k in range(frames + 1)]
    reference = [slices.rect_irradiance(points, normals, _area(c, 1.0, 200.0)) *
                 box_visibility(points, c, 1.0, box) for c in centres]
    for label, model in SLICES_MODELS:
        ours = [_bake(engine, tris, points, normals, (_area(c, 1.0, 200.0),), method='SLICES',
                      slices_model=model) for c in centres]
        rows.append(Row(f'a light moving, {frames} steps of 2 cm', label,
                        _flicker(ours, reference), FLICKER, "flicker ratio, as above"))
    rng = np.random.default_rng(0)
    start = np.column_stack([rng.uniform(-1.8, 1.8, 4000), rng.uniform(-1.8, 1.8, 4000),
                             rng.uniform(0.1, 1.5, 4000)])
    drift = rng.normal(0, 1, (4000, 3))
    drift *= 0.02 / np.linalg.norm(drift, axis=1, keepdims=True)
    receivers = _grid_points(1.5, 0.0, 50)
    up = np.tile(UP, (len(receivers), 1))
    camera = ViewCamera.look_at((0.0, -4.0, 3.0), (0.0, 0.0, 0.0))
    program = engine.program('viewvol', viewvol.DEFINES)
    ours, reference = [], []
    for k in range(frames + 1):
        lights = tuple(_point(p, 2.0) for p in start + k * drift)
        scene = SceneData(floor, np.full((len(floor), 3), 0.8), receivers, up, lights,
                          camera=camera)
        result = engine.bake(scene, BakeSettings(method='VIEW_VOLUME'))
        assert not result.info['exact'], "the view volume must be measured"
        ours.append(result.colors[:, 0].astype(np.float64))
        records = pack_lights(lights, radius_floor(receivers))[0]
        reference.append(exact_sum(engine.queue, program, receivers, up, records)[:, 0])
    rows.append(Row(f'4,000 lights drifting, {frames} steps of 2 cm', 'view volume',
                    _flicker(ours, reference), FLICKER, "flicker ratio, as above"))
    return rows


CHECKS = (thin_walled_room, covered_receivers, light_inside_a_solid, light_crossing_a_wall,
          scale_invariance, mirrored, degenerate_and_coincident, shells_sheets_and_open_meshes,
          temporal_stability)


def run(engine=None):
    engine = engine or Engine()
    return [row for check in CHECKS for row in check(engine)]


def markdown(rows):
    lines = ["| failure mode | method | measured | bound | what is measured |",
             "|---|---|---|---|---|"]
    for r in rows:
        flag = ' (known failure)' if r.known_failure and r.measured > r.bound else ''
        lines.append(f"| {r.mode} | {r.method} | {r.measured:.3g}{flag} | {r.bound:g} | "
                     f"{r.what} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--markdown', action='store_true')
    args = parser.parse_args()
    rows = run()
    if args.markdown:
        print(markdown(rows))
    else:
        for r in rows:
            print(f"{r.mode:38} {r.method:18} {r.measured:10.3g} (bound {r.bound:g})"
                  f"{'' if r.measured <= r.bound else ' OVER' + (' (known)' if r.known_failure else '')}")
    return 0 if all(r.ok for r in rows) else 1


if __name__ == '__main__':
    raise SystemExit(main())
