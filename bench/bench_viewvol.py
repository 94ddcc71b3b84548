"""View-aligned irradiance volume benchmark: splat and shading time against light count, and
the exact per-light sum's time and the volume's error against it.

Run from the repository root:  .venv/bin/python -m bench.bench_viewvol [--runs N]
Prints medians and ratios and writes bench/results/viewvol.json; the accuracy columns are
relative RMSE against the exact sum and the ratio of mean baked to mean exact light, with
the default cut-off and far field, with the cut-off alone (no far field: the dropped tails)
and without a cut-off (the model's own error). 'splat' includes the far-field kernels
('far' alone), 'bin' the host's clustering. No Blender needed: a floor
seen by a camera 10 m away, lit by random point (70%), spot (20%) and area (10%) lights in a
slab 0.5 to 2.5 m above it (a '2.5D' scene, as the talk assumes).
"""

import argparse
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from volume_gi_addon import Engine, clctx, viewvol as vv
from volume_gi_addon.scene import Light

RESULTS = Path(__file__).resolve().parent / 'results' / 'viewvol.json'
LIGHT_COUNTS = (10, 100, 1000, 10000)
RECEIVERS = (20_000, 100_000)
EXACT_SUBSET = 2_000  # receivers timed for the numpy exact sum when it would take minutes


def median(values):
    return float(statistics.median(values))


def scene(n_receivers, seed=0):
    camera = vv.ViewCamera.look_at((0.0, -10.0, 4.0), (0.0, 0.0, 0.5), fov=math.radians(60))
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-6, 6, 2 * n_receivers), rng.uniform(-4, 8, 2 * n_receivers),
                np.zeros(2 * n_receivers)]
    _, u, v = camera.project(pts)
    pts = pts[(np.abs(u) < 1) & (np.abs(v) < 1)][:n_receivers]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    nrm[::2] += rng.normal(0, 0.4, (len(nrm[::2]), 3))  # half of them tilted
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return camera, pts.astype(np.float32), nrm.astype(np.float32)


def lights(n, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for kind in rng.choice(['POINT'] * 7 + ['SPOT'] * 2 + ['AREA'], n):
        m = np.eye(4)
        m[:3, 3] = (rng.uniform(-6, 6), rng.uniform(-4, 8), rng.uniform(0.5, 2.5))
        a = rng.uniform(0, 0.5)  # tilt from straight down
        m[:3, 2] = (math.sin(a), 0.0, math.cos(a))  # local +Z; the light shines along -Z
        m[:3, 0] = (math.cos(a), 0.0, -math.sin(a))
        out.append(Light(kind, m, tuple(rng.uniform(0.3, 1.0, 3)), rng.uniform(10, 100),
                         spot_size=rng.uniform(0.8, 2.0), spot_blend=rng.uniform(0, 0.4)))
    return out


def timed(fn, runs):
    out, times = None, []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=7, help='repeats per timing (median)')
    args = parser.parse_args()
    engine = Engine()
    queue = engine.queue
    program = clctx.build_program(queue.context, 'viewvol')
    camera, pts_all, nrm_all = scene(max(RECEIVERS))
    near, far, _ = vv.fit_depth_range(camera, pts_all)
    results = {'machine': {'cpu_count': os.cpu_count(), 'platform': platform.platform(),
                           'device': queue.device.name},
               'runs': args.runs, 'volume': [160, 90, 16], 'cutoff': vv.DEFAULT_CUTOFF,
               'near_far': [near, far], 'lights': {}}
    # Warm up: compile the kernels (PoCL caches them, but the first launch still loads).
    vv.bake_view_volume(queue, program, pts_all[:1000], nrm_all[:1000], lights(10), camera)
    for n in LIGHT_COUNTS:
        scene_lights = lights(n)
        records, t_pack = timed(lambda: vv.pack_lights(scene_lights)[0], args.runs)
        row = {'pack': t_pack}
        stages = []
        for _ in range(args.runs):
            t = {}
            vol = vv.build_volume(queue, program, records, camera, near, far, timings=t)
            stages.append(t)
            entries = vol.bin_entries
            if _ < args.runs - 1:
                vol.release()
        row['bin'] = median([t['bin'] for t in stages])
        row['splat'] = median([t['splat'] for t in stages])  # far field included
        row['far'] = median([t.get('far', 0.0) for t in stages])
        row['clusters'] = vol.clusters
        row['bin_entries'] = entries
        row['voxel_light_pairs'] = entries * 64
        for m in RECEIVERS:
            pts, nrm = pts_all[:m], nrm_all[:m]
            (colors, _), row[f'shade_{m}'] = timed(
                lambda: vv.shade(queue, program, vol, pts, nrm), args.runs)
            row[f'total_{m}'] = row['pack'] + row['bin'] + row['splat'] + row[f'shade_{m}']
            # The exact per-light sum (numpy, float64, vectorised), on a subset when long.
            sub = m if n * m <= 2e7 else EXACT_SUBSET
            exact_sub, t_exact = timed(lambda: vv.exact_irradiance(pts[:sub], nrm[:sub],
                                                                   scene_lights),
                                       args.runs if n * sub <= 2e6 else 1)
            row[f'exact_numpy_{m}'] = t_exact * m / sub
            row[f'exact_numpy_{m}_extrapolated_from'] = sub
            _, row[f'exact_cl_{m}'] = timed(lambda: vv.exact_cl(queue, program, pts, nrm,
                                                                vol.world_records),
                                            1 if n >= 10000 else min(3, args.runs))
            err = colors[:sub] - exact_sub
            row[f'rel_rmse_{m}'] = float(np.sqrt(np.mean(err ** 2)) / exact_sub.mean())
            row[f'speedup_vs_numpy_{m}'] = row[f'exact_numpy_{m}'] / row[f'total_{m}']
            row[f'speedup_vs_cl_{m}'] = row[f'exact_cl_{m}'] / row[f'total_{m}']
        vol.release()
        # Accuracy without the cut-off (every light into every voxel: the model's own error,
        # formula (2) and discretisation) and the share of light the cut-off keeps, on the
        # first EXACT_SUBSET receivers.
        pts, nrm = pts_all[:EXACT_SUBSET], nrm_all[:EXACT_SUBSET]
        exact_sub = vv.exact_irradiance(pts, nrm, scene_lights)
        for key, cutoff, far_field in (('', vv.DEFAULT_CUTOFF, True),
                                       ('_no_far_field', vv.DEFAULT_CUTOFF, False),
                                       ('_no_cutoff', 0.0, True)):
            vol = vv.build_volume(queue, program, records, camera, near, far, cutoff=cutoff,
                                  far_field=far_field)
            colors, _ = vv.shade(queue, program, vol, pts, nrm)
            vol.release()
            err = colors - exact_sub
            row[f'rel_rmse{key}_{EXACT_SUBSET}'] = float(np.sqrt(np.mean(err ** 2))
                                                         / exact_sub.mean())
            row[f'mean_ratio{key}_{EXACT_SUBSET}'] = float(colors.mean() / exact_sub.mean())
        results['lights'][str(n)] = row
        print_row(n, row)
    base = results['lights']['100']
    results['ratio_10000_to_100_total_100k'] = (results['lights']['10000']['total_100000']
                                                / base['total_100000'])
    results['ratio_10000_to_100_splat'] = ((results['lights']['10000']['bin']
                                            + results['lights']['10000']['splat'])
                                           / (base['bin'] + base['splat']))
    print(f"\n10,000 / 100 lights: total (100k receivers) x{results['ratio_10000_to_100_total_100k']:.2f}"
          f", bin+splat x{results['ratio_10000_to_100_splat']:.2f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1))
    print(RESULTS)


def print_row(n, row):
    ms = lambda s: f'{1e3 * s:8.2f}'
    print(f"\n{n} lights: pack {ms(row['pack'])} bin {ms(row['bin'])} splat {ms(row['splat'])} ms"
          f"  ({row['bin_entries']} bin entries; far field {ms(row['far'])} ms, "
          f"{row['clusters']} clusters)")
    for m in RECEIVERS:
        print(f"  {m:>6} receivers: shade {ms(row[f'shade_{m}'])}  total {ms(row[f'total_{m}'])}"
              f"  exact numpy {ms(row[f'exact_numpy_{m}'])} (x{row[f'speedup_vs_numpy_{m}']:.1f})"
              f"  exact CL {ms(row[f'exact_cl_{m}'])} (x{row[f'speedup_vs_cl_{m}']:.1f})"
              f"  rel RMSE {row[f'rel_rmse_{m}']:.3f}")
    k = EXACT_SUBSET
    print(f"  {k} receivers: rel RMSE {row[f'rel_rmse_{k}']:.3f}"
          f" (mean x{row[f'mean_ratio_{k}']:.3f}), without far field {row[f'rel_rmse_no_far_field_{k}']:.3f}"
          f" (mean x{row[f'mean_ratio_no_far_field_{k}']:.3f}), without cut-off {row[f'rel_rmse_no_cutoff_{k}']:.3f}"
          f" (mean x{row[f'mean_ratio_no_cutoff_{k}']:.3f})")


if __name__ == '__main__':
    main()
