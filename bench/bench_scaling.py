"""Scaling curves: warm bake time of each method against triangles (10k to 1M), receivers
(10k to 1M), lights (10 to 10k) and resolution, on synthetic scenes, engine only.

Run from the repository root:  .venv/bin/python -m bench.bench_scaling [--runs N]
Prints medians with each stage's share, writes bench/results/scaling.json and
docs/scaling.png.
"""

import argparse
import json
import math
import os
import platform
import statistics
import time

import numpy as np

from tools.build_extension import ROOT
from volume_gi_addon import BakeSettings, Engine, Light, SceneData, ViewCamera, primitives

RESULTS = ROOT / 'bench' / 'results' / 'scaling.json'
CHART = ROOT / 'docs' / 'scaling.png'
METHODS = ('SKY', 'SLICES', 'VIEW_VOLUME')


def spheres(triangles):
    """About ``triangles`` triangles: a 10 m floor and a 4 x 4 grid of tessellated spheres."""
    floor = primitives.plane((0, 0, 0), (10, 10), (40, 40))
    per = max(8, (triangles - len(floor)) // 16)
    segments = max(8, int(math.sqrt(per)))
    balls = [primitives.sphere((x, y, 0.6), 0.5, segments, max(4, segments // 2))
             for x in (-3, -1, 1, 3) for y in (-3, -1, 1, 3)]
    return np.concatenate([floor] + balls)


def floor_receivers(count):
    side = int(math.ceil(math.sqrt(count)))
    g = np.linspace(-4.9, 4.9, side)
    x, y = np.meshgrid(g, g)
    points = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 1e-3)])[:count]
    return points, np.tile([0.0, 0.0, 1.0], (len(points), 1))


def lights(count, seed=1):
    """One tilted area light, then point and spot lights 0.3-2.5 m over the floor."""
    m = np.eye(4)
    m[:3, 3] = (0.5, -0.5, 3.0)
    out = [Light('AREA', m, (1, 1, 1), 400.0, size=(2.0, 1.5), shape='RECTANGLE', name='Area')]
    rng = np.random.default_rng(seed)
    for i in range(count - 1):
        mi = np.eye(4)
        mi[:3, 3] = (*rng.uniform(-4.5, 4.5, 2), rng.uniform(0.3, 2.5))
        out.append(Light('POINT', mi, tuple(rng.uniform(0.3, 1, 3)), 2000.0 / count,
                         name=f'P{i}'))
    return tuple(out)


CAMERA = ViewCamera.look_at((0.0, -12.0, 8.0), (0.0, 0.0, 0.0))


def scene(triangles=20_000, receivers=20_000, light_count=1):
    tris = spheres(triangles)
    points, normals = floor_receivers(receivers)
    return SceneData(tris, np.full((len(tris), 3), 0.8), points, normals,
                     lights(light_count), camera=CAMERA)


def timed_bake(engine, data, settings, runs):
    """Median of ``runs`` warm bakes (nothing kept between them) and the median stages."""
    engine.bake(data, settings)  # compile, fill the pool
    walls, stages = [], []
    for _ in range(runs):
        engine.release()
        start = time.perf_counter()
        result = engine.bake(data, settings)
        walls.append(time.perf_counter() - start)
        stages.append(result.timings)
    keys = [k for k in stages[0] if k != 'total']
    return float(statistics.median(walls)), {k: float(statistics.median(
        [t.get(k, 0.0) for t in stages])) for k in keys}


CURVES = {
    'triangles': [10_000, 30_000, 100_000, 300_000, 1_000_000],
    'receivers': [10_000, 30_000, 100_000, 300_000, 1_000_000],
    'lights': [10, 100, 1_000, 10_000],
}
RESOLUTIONS = {'SKY': ('resolution', [32, 64, 128, 256]),
               'SLICES': ('slice_resolution', [64, 128, 256, 512]),
               'VIEW_VOLUME': ('view_resolution', [40, 80, 160, 320, 640])}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=3)
    args = parser.parse_args()
    engine = Engine()
    out = dict(machine=dict(cpu_count=os.cpu_count(), platform=platform.platform()),
               runs=args.runs, curves={})
    for method in METHODS:
        base = BakeSettings(method=method)
        curves = out['curves'].setdefault(method, {})
        for axis, values in CURVES.items():
            if axis == 'lights' and method == 'SKY':
                continue  # the sky ignores lights
            if axis == 'lights' and method == 'SLICES':
                values = [1, 4, 16]  # every area light gets its own stack
            rows = []
            for value in values:
                kwargs = {'triangles': dict(triangles=value),
                          'receivers': dict(receivers=value),
                          'lights': dict(light_count=value)}[axis]
                data = scene(**kwargs)
                if method == 'SLICES' and axis == 'lights':
                    data = SceneData(data.triangles, data.triangle_albedo, data.receiver_points,
                                     data.receiver_normals, data.lights[:1] * value,
                                     camera=CAMERA)
                seconds, stages = timed_bake(engine, data, base, args.runs)
                rows.append(dict(value=value, seconds=seconds, stages=stages,
                                 triangles=len(data.triangles),
                                 receivers=len(data.receiver_points), lights=len(data.lights)))
                print(f"{method:12s} {axis:10s} {value:>9,}: {seconds * 1e3:8.1f} ms  " +
                      '  '.join(f"{k} {v * 1e3:.1f}" for k, v in stages.items()), flush=True)
            curves[axis] = rows
        name, values = RESOLUTIONS[method]
        rows = []
        for value in values:
            seconds, stages = timed_bake(engine, scene(), base.replace(**{name: value}),
                                         args.runs)
            rows.append(dict(value=value, seconds=seconds, stages=stages))
            print(f"{method:12s} {name:16s} {value:>5}: {seconds * 1e3:8.1f} ms", flush=True)
        curves['resolution'] = rows
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=1))
    chart(out)
    print(f"\n{RESULTS}\n{CHART}")


def chart(out):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    axes_names = ('triangles', 'receivers', 'lights', 'resolution')
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8), dpi=100)
    colours = {'SKY': 'tab:blue', 'SLICES': 'tab:orange', 'VIEW_VOLUME': 'tab:green'}
    for ax, axis in zip(axes, axes_names):
        for method, curves in out['curves'].items():
            rows = curves.get(axis)
            if rows:
                label = method.lower().replace('_', ' ')
                if axis == 'resolution':
                    label += f" ({RESOLUTIONS[method][0].replace('_', ' ')})"
                ax.plot([r['value'] for r in rows], [r['seconds'] for r in rows], 'o-',
                        color=colours[method], label=label)
        ax.set(xscale='log', yscale='log', xlabel=axis, ylabel='warm bake, s')
        ax.grid(True, which='both', alpha=0.2)
        ax.legend(fontsize=7)
    fig.suptitle('Bake time against scene size, light count and resolution (2-core CPU, '
                 'PoCL; others at 20k triangles, 20k receivers, 1 light)', fontsize=9)
    fig.tight_layout()
    fig.savefig(CHART)


if __name__ == '__main__':
    main()
