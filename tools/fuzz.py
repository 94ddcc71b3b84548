"""Fuzz the engine with random small scenes: every bake must either succeed with finite,
non-negative colours for every receiver, or stop with a VolumeGIError (a message for the
user); anything else (another exception, NaN, a wrong shape) is a failure.

    .venv/bin/python -m tools.fuzz [--count 1000] [--seed 0]

Scenes: 1-6 objects, each a box, sphere, plane, thin sheet or a soup of random (often
degenerate or self-intersecting) triangles, under random transforms (rotations, non-uniform
and negative scales, scenes from 1 mm to 1 km across); receivers on them with random or
zero normals; random lights of every kind (zero size or power, inside geometry); random
methods and settings at small sizes; a camera or none. tests/test_engine_fuzz.py runs a
short version; the README quotes the long one.
"""

import argparse
import sys
import time
import traceback

import numpy as np

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, ViewCamera, VolumeGIError
from volume_gi_addon import primitives

KINDS = ('POINT', 'SPOT', 'SUN', 'AREA')
SHAPES = ('SQUARE', 'RECTANGLE', 'DISK', 'ELLIPSE')


def _rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _shape(rng):
    kind = rng.integers(5)
    if kind == 0:
        return primitives.box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5), int(rng.integers(1, 4)))
    if kind == 1:
        return primitives.sphere((0, 0, 0), 0.5, int(rng.integers(4, 20)), int(rng.integers(3, 10)))
    if kind == 2:
        return primitives.plane((0, 0, 0), (1, 1), (int(rng.integers(1, 6)),) * 2)
    if kind == 3:  # a sheet thinner than any voxel: two planes 1e-4 apart
        sheet = primitives.plane((0, 0, 0), (1, 1), (2, 2))
        return np.concatenate([sheet, sheet[:, ::-1] + [0, 0, 1e-4]])
    soup = rng.normal(0, 0.5, (int(rng.integers(1, 40)), 3, 3))
    degenerate = rng.random(len(soup)) < 0.3
    soup[degenerate, 2] = soup[degenerate, int(rng.integers(2))]  # a repeated corner
    return soup


def _look_at(eye, target):
    """A camera matrix at ``eye`` looking at ``target`` (its local -Z), +Z roughly up."""
    forward = (target - eye) / max(np.linalg.norm(target - eye), 1e-12)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-6 else np.array([1.0, 0, 0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(right, forward), -forward, eye
    return m


def random_scene(rng, method):
    """A SceneData of random objects, receivers, lights, world and camera; mostly one the
    ``method`` can bake (an area light for the slices, a camera aimed at the receivers for
    the view volume), so most cases reach the kernels."""
    scale = 10.0 ** rng.uniform(-3, 3)
    tris, points, normals = [], [], []
    for _ in range(int(rng.integers(1, 7))):
        local = _shape(rng)
        m = _rotation(rng) * rng.choice([-1, 1], 3) * 10.0 ** rng.uniform(-1, 1, 3)
        world = (local @ m.T + rng.normal(0, 1.5, 3)) * scale
        tris.append(world.reshape(-1, 3, 3))
        corners = world.reshape(-1, 3)
        take = rng.random(len(corners)) < 0.5
        n = np.cross(world[:, 1] - world[:, 0], world[:, 2] - world[:, 0])
        n = np.repeat(n, 3, axis=0)[take]
        if rng.random() < 0.2:
            n = rng.normal(size=n.shape) * (rng.random(len(n)) < 0.8)[:, None]  # some zero
        points.append(corners[take])
        normals.append(n)
    points, normals = np.concatenate(points), np.concatenate(normals)
    if not len(points):
        points, normals = tris[0][0], np.tile([0.0, 0.0, 1.0], (3, 1))
    lights = []
    wanted = {'SLICES': 'AREA', 'VIEW_VOLUME': 'POINT'}.get(method)
    for i in range(int(rng.integers(0, 5)) + (wanted is not None)):
        m = np.eye(4)
        m[:3, :3] = _rotation(rng) * 10.0 ** rng.uniform(-1, 1, 3)
        m[:3, 3] = rng.normal(0, 2, 3) * scale
        kind = wanted if i == 0 and wanted and rng.random() < 0.9 else KINDS[rng.integers(4)]
        size = tuple(rng.choice([0.0, 0.1, 1.0], 2) * scale)
        lights.append(Light(kind, m, tuple(rng.random(3)), float(rng.choice([0.0, 10.0, 500.0])),
                            radius=float(rng.random() * scale * 0.1), size=size,
                            shape=SHAPES[rng.integers(4)], spot_size=float(rng.uniform(0.1, 3.1)),
                            spot_blend=float(rng.random()), name=f'Light {i}'))
    camera = None
    if rng.random() < 0.9:
        eye = rng.normal(0, 4, 3) * scale
        if rng.random() < 0.8:
            m = _look_at(eye, points.mean(axis=0))
        else:
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = _rotation(rng), eye
        camera = ViewCamera(m, float(rng.uniform(0.2, 2.5)), float(rng.uniform(0.5, 2.5)))
    tris = np.concatenate(tris)
    return SceneData(tris, rng.random((len(tris), 3)), points, normals, tuple(lights),
                     tuple(rng.random(3)), float(rng.choice([0.0, 1.0, 3.0])), camera)


def random_settings(rng):
    method = ('SKY', 'SLICES', 'VIEW_VOLUME')[rng.integers(3)]
    return BakeSettings(
        method=method, resolution=int(rng.integers(8, 48)),
        sky_model=('CONES', 'TRACED')[rng.integers(2)], k=float(rng.uniform(0, 0.3)),
        slices_model=('TRACED', 'SLICES')[rng.integers(2)],
        steps=int(rng.integers(1, 8)), cones=int(rng.integers(1, 10)),
        bleeding=bool(rng.random() < 0.3), slice_count=int(rng.integers(2, 24)),
        slice_resolution=int(rng.integers(8, 96)), rays=int(rng.integers(1, 20)),
        light_regions=int(rng.integers(1, 5)), shadow_filter=float(rng.choice([0.0, 1.0, 3.0])),
        ray_pattern=('HAMMERSLEY', 'GRID')[rng.integers(2)],
        slice_refresh=('ALL', 'HALF', 'QUARTER')[rng.integers(3)],
        view_slice_count=int(rng.integers(2, 16)), view_resolution=int(rng.integers(8, 64)),
        view_filter=('NONE', 'SPLAT')[rng.integers(2)],
        view_outside=('EXACT', 'CLAMP')[rng.integers(2)])


def check(engine, scene, settings):
    """('baked' | 'refused' | 'failed', what went wrong when failed). Each scene is baked
    twice, the second time over what the first kept (the live preview's path)."""
    for attempt in range(2):
        try:
            result = engine.bake(scene, settings)
        except VolumeGIError as error:
            if attempt:
                return 'failed', f"the second bake was refused: {error}"
            return ('refused', '') if str(error).strip() else ('failed', 'an empty message')
        except Exception:  # noqa: BLE001 (any other exception is what the fuzzer looks for)
            return 'failed', traceback.format_exc()
        colors = np.asarray(result.colors)
        if colors.shape != (len(scene.receiver_points), 3):
            return 'failed', (f"colours of shape {colors.shape} for "
                              f"{len(scene.receiver_points)} receivers")
        if not np.isfinite(colors).all():
            return 'failed', f"{int((~np.isfinite(colors)).sum())} non-finite colour values"
        if colors.min() < 0:
            return 'failed', f"negative colour {colors.min():g}"
    return 'baked', ''


def run(count, seed=0, engine=None, out=sys.stdout):
    """Bake ``count`` random scenes; returns ({outcome: count}, [(case, method, message)]
    of the failures, seconds)."""
    engine = engine or Engine()
    outcomes, failures = {'baked': 0, 'refused': 0, 'failed': 0}, []
    start = time.perf_counter()
    for case in range(count):
        rng = np.random.default_rng([seed, case])
        settings = random_settings(rng)
        scene = random_scene(rng, settings.method)
        outcome, problem = check(engine, scene, settings)
        outcomes[outcome] += 1
        if problem:
            failures.append((case, settings.method, problem))
            print(f"case {case} ({settings.method}): {problem}", file=out, flush=True)
    return outcomes, failures, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--count', type=int, default=1000)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    outcomes, failures, seconds = run(args.count, args.seed)
    print(f"{args.count} random scenes in {seconds:.0f} s: {outcomes['baked']} baked, "
          f"{outcomes['refused']} refused with a message, {outcomes['failed']} failed")
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
