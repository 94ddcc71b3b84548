"""View-aligned irradiance volume benchmark: splat and shading time against light count, and
the exact per-light sum's time and the volume's error against it.

Run from the repository root:  .venv/bin/python -m bench.bench_viewvol [--runs N]
Prints medians and ratios and writes bench/results/viewvol.json; the accuracy columns are
relative RMSE against the exact sum and the ratio of mean baked to mean exact light, with
the default cut-off and far field, with the cut-off alone (no far field: the dropped tails)
and without a cut-off (the model's own error), all with the bake's defaults (the near fields
summed exactly, the tails' basis). 'splat' includes the far-field kernels ('far' alone),
'bin' the host's clustering, 'shade' the reading of the volume and the near fields' sum. No Blender needed: the scene is
tests/many_lights.py, a floor under random point, spot and area lights.
"""

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from tests.many_lights import lights, scene
from tests.reference import exact_irradiance
from volume_gi_addon import BakeSettings, Engine, SceneData, viewvol as vv
from volume_gi_addon.viewvol.lights import pack_lights, radius_floor
from volume_gi_addon.viewvol.shading import exact_sum
from volume_gi_addon.viewvol.volume import build_volume, fit_depth_range, resolution

RESULTS = Path(__file__).resolve().parent / 'results' / 'viewvol.json'
LIGHT_COUNTS = (10, 100, 1000, 10000)
RECEIVERS = (20_000, 100_000)
EXACT_SUBSET = 2_000  # receivers timed for the numpy exact sum when it would take minutes


def median(values):
    return float(statistics.median(values))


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
    program = engine.program('viewvol', vv.DEFINES)
    settings, tuning = BakeSettings(method='VIEW_VOLUME'), vv.TUNING
    cutoff = tuning.cutoff
    camera, pts_all, nrm_all = scene(max(RECEIVERS))
    near, far, _ = fit_depth_range(camera, pts_all)
    dims = (*resolution(camera, settings.view_resolution), settings.view_slice_count)

    def volume(records, cutoff, far_field, timings=None):
        """The volume as the bake builds it: near fields and far basis from the tuning."""
        return build_volume(queue, program, records, camera, near, far, dims, cutoff, 1,
                            far_field, timings, (tuning.near_voxels, tuning.near_spacing),
                            tuning.far_basis)
    results = {'machine': {'cpu_count': os.cpu_count(), 'platform': platform.platform(),
                           'device': queue.device.name},
               'runs': args.runs, 'volume': list(dims), 'cutoff': cutoff,
               'near_far': [near, far], 'lights': {}}
    # Warm up: compile the kernels (PoCL caches them, but the first launch still loads).
    vv.bake(SceneData(np.zeros((0, 3, 3)), np.zeros((0, 3)), pts_all[:1000], nrm_all[:1000],
                      tuple(lights(10)), camera=camera), settings, engine)
    for n in LIGHT_COUNTS:
        scene_lights = lights(n)
        floor = radius_floor(pts_all)
        records, t_pack = timed(lambda: pack_lights(scene_lights, floor)[0], args.runs)
        row = {'pack': t_pack}
        stages = []
        for _ in range(args.runs):
            t = {}
            vol = volume(records, cutoff, True, t)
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
            (colors, _, near_lights), row[f'shade_{m}'] = timed(
                lambda: vv.light_receivers(queue, program, vol, pts, nrm), args.runs)
            row[f'near_lights_{m}'] = near_lights
            row[f'total_{m}'] = row['pack'] + row['bin'] + row['splat'] + row[f'shade_{m}']
            # The exact per-light sum (numpy, float64, vectorised), on a subset when long.
            sub = m if n * m <= 2e7 else EXACT_SUBSET
            exact_sub, t_exact = timed(lambda: exact_irradiance(pts[:sub], nrm[:sub],
                                                                scene_lights),
                                       args.runs if n * sub <= 2e6 else 1)
            row[f'exact_numpy_{m}'] = t_exact * m / sub
            row[f'exact_numpy_{m}_extrapolated_from'] = sub
            _, row[f'exact_cl_{m}'] = timed(lambda: exact_sum(queue, program, pts, nrm,
                                                              vol.world_records),
                                            1 if n >= 10000 else min(3, args.runs))
            err = colors[:sub] - exact_sub
            row[f'rel_rmse_{m}'] = float(np.sqrt(np.mean(err ** 2)) / exact_sub.mean())
            row[f'speedup_vs_numpy_{m}'] = row[f'exact_numpy_{m}'] / row[f'total_{m}']
            row[f'speedup_vs_cl_{m}'] = row[f'exact_cl_{m}'] / row[f'total_{m}']
        vol.release()
        # Accuracy without the cut-off (every light into every voxel, the near fields exact:
        # the model's own error, formula (2) and discretisation) and the share of light the cut-off keeps, on the
        # first EXACT_SUBSET receivers.
        pts, nrm = pts_all[:EXACT_SUBSET], nrm_all[:EXACT_SUBSET]
        exact_sub = exact_irradiance(pts, nrm, scene_lights)
        for key, key_cutoff, far_field in (('', cutoff, True), ('_no_far_field', cutoff, False),
                                           ('_no_cutoff', 0.0, True)):
            vol = volume(records, key_cutoff, far_field)
            colors, _, _ = vv.light_receivers(queue, program, vol, pts, nrm)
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
