"""Sky light benchmark: stage timings, re-bake time, and speed against accuracy vs Cycles.

Run from the repository root:  .venv/bin/python -m bench.bench_sky [--runs N]
Prints medians, writes bench/results/sky.json and docs/sky_speed_accuracy.png.
"""

import argparse
import json
import os
import platform
import statistics
import time

from bench.chart import cycles_line, labelled_line
from tools.blender_env import install
from tools.build_extension import ROOT
from tools.cycles import bake_diffuse_direct

RESULTS = ROOT / 'bench' / 'results' / 'sky.json'
CHART = ROOT / 'docs' / 'sky_speed_accuracy.png'
STAGES = ('prepare', 'voxelise', 'sdf', 'pyramid', 'bvh', 'covered', 'trace', 'total')
# (sky model, what the sweep varies, its values, the rest): the traced model's rays meet the
# triangles, so its cost and error follow the cones; the talk's follow the resolution.
SWEEPS = (('TRACED', 'cones', (8, 16, 32, 64), dict(resolution=96)),
          ('CONES', 'resolution', (32, 48, 64, 96, 128, 192), dict(cones=9)))
CYCLES_SAMPLES = (4, 16, 64, 256)
REFERENCE_SAMPLES = 1024


def median(values):
    return float(statistics.median(values))


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def stage_medians(engine, scene, settings, runs):
    """Medians of each stage over ``runs`` bakes that each rebuild the volume."""
    samples = []
    for _ in range(runs):
        engine.release()
        samples.append(engine.bake(scene, settings).timings)
    return {stage: median([t[stage] for t in samples]) for stage in STAGES}


def rebake_median(engine, scene, settings, runs):
    """Median total of bakes that change only the cones (volume reused, the trace redone)."""
    engine.bake(scene, settings)
    changes = [dict(cones=settings.cones + 4), dict(cones=settings.cones)]
    totals = []
    for i in range(runs):
        result = engine.bake(scene, settings.replace(**changes[i % len(changes)]))
        assert result.info['cached']
        totals.append(result.timings['total'])
    return median(totals)


def operator_rebake_median(bpy, runs):
    """Median wall time of bpy.ops.volume_gi.bake() when only k changes: capture, cached
    volume (and, in the traced model, which does not read k, the kept trace) and
    write-back, as an artist dragging the k slider gets it."""
    props = bpy.context.scene.volume_gi
    bpy.ops.volume_gi.bake()
    times = []
    for i in range(runs):
        props.k = 0.05 + 0.01 * (i % 3)
        times.append(timed(bpy.ops.volume_gi.bake)[1])
    return median(times)


def relative_rmse(values, reference):
    import numpy as np
    return float(np.sqrt(np.mean((values - reference) ** 2)) / reference.mean())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5, help='repeats per timing (median)')
    args = parser.parse_args()
    module = install(ROOT / 'out' / 'bench_user')

    import bpy

    from . import scenes

    engine_mod = module.volume_gi_addon
    capture = module.ops.capture.capture
    engine = engine_mod.Engine()
    default = engine_mod.BakeSettings()
    results = {'machine': {'cpu_count': os.cpu_count(), 'platform': platform.platform()},
               'runs': args.runs, 'settings': {k: getattr(default, k) for k in
                                               ('sky_model', 'cones', 'normal_offset')},
               'scenes': {}}
    for name in ('demo', 'cornell', 'dense'):
        objects = getattr(scenes, name)(bpy)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        captures = [timed(lambda: capture(depsgraph, only_selected=False)) for _ in range(args.runs)]
        scene = captures[0][0].scene
        row = {'triangles': int(len(scene.triangles)), 'receivers': int(len(scene.receiver_points)),
               'capture': median([t for _, t in captures])}
        _, row['first_bake_with_compile'] = timed(
            lambda: (engine.release(), engine.bake(scene, default.replace(resolution=64))))
        for res in (64, 128):
            settings = default.replace(resolution=res)
            row[f'res{res}'] = stage_medians(engine, scene, settings, args.runs)
            row[f'res{res}']['rebake'] = rebake_median(engine, scene, settings, args.runs)
            row[f'res{res}']['dims'] = list(engine.bake(scene, settings).info['dims'])
        row['operator_rebake'] = operator_rebake_median(bpy, args.runs)
        if name != 'dense':
            row['accuracy'] = accuracy_sweep(bpy, objects, scene, capture, engine, default,
                                             engine_mod, args.runs)
        results['scenes'][name] = row
        print_scene(name, row)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1))
    chart(results)
    print(f"\n{RESULTS}\n{CHART}")


def accuracy_sweep(bpy, objects, scene, capture, engine, default, engine_mod, runs):
    """Relative RMSE against a 1024-sample Cycles bake, for Volume GI's sky models over their
    sweeps (SWEEPS), and for Cycles itself at fewer samples; each with its median time."""
    import numpy as np
    captured = capture(bpy.context.evaluated_depsgraph_get(), only_selected=False)
    stack = lambda per_object: np.concatenate([per_object[r.object.name]
                                               for r in captured.receivers])
    reference, ref_seconds = bake_diffuse_direct(bpy, objects, samples=REFERENCE_SAMPLES)
    reference = stack(reference)
    out = {'reference_samples': REFERENCE_SAMPLES, 'reference_seconds': ref_seconds,
           'cycles': [], 'volume_gi': []}
    for samples in CYCLES_SAMPLES:
        baked, seconds = bake_diffuse_direct(bpy, objects, samples=samples, seed=1)
        out['cycles'].append({'samples': samples, 'seconds': seconds,
                              'relative_rmse': relative_rmse(stack(baked), reference)})
    for model, knob, values, rest in SWEEPS:
        for value in values:
            settings = default.replace(sky_model=model, **rest, **{knob: value})
            times = []
            for _ in range(max(1, runs // 2)):
                engine.release()
                result, seconds = timed(lambda: engine.bake(scene, settings))
                times.append(seconds)
            out['volume_gi'].append({'resolution': settings.resolution, 'model': model,
                                     'cones': settings.cones,
                                     'seconds': median(times),
                                     'relative_rmse': relative_rmse(
                                         captured.to_domain(result.colors), reference)})
    return out


def print_scene(name, row):
    print(f"\n{name}: {row['triangles']} triangles, {row['receivers']} receivers; "
          f"capture {row['capture'] * 1e3:.1f} ms; first bake incl. kernel compile "
          f"{row['first_bake_with_compile']:.2f} s; operator re-bake (k changed) "
          f"{row['operator_rebake'] * 1e3:.1f} ms")
    for res in (64, 128):
        r = row[f'res{res}']
        stages = '  '.join(f"{s} {r[s] * 1e3:7.1f}" for s in STAGES)
        print(f"  res {res:3d} {'x'.join(map(str, r['dims'])):>12} ms: {stages}  "
              f"re-bake {r['rebake'] * 1e3:6.1f}")
    for entry in row.get('accuracy', {}).get('cycles', []):
        print(f"  Cycles {entry['samples']:4d} spp: {entry['seconds']:6.2f} s  "
              f"rel. RMSE {entry['relative_rmse']:.3f}")
    for entry in row.get('accuracy', {}).get('volume_gi', []):
        print(f"  Volume GI {entry['model']} res {entry['resolution']:3d} cones {entry['cones']}: "
              f"{entry['seconds']:6.3f} s  rel. RMSE {entry['relative_rmse']:.3f}")


def chart(results):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = [n for n, row in results['scenes'].items() if 'accuracy' in row]
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        acc = results['scenes'][name]['accuracy']
        for (model, knob, _, rest), marker in zip(SWEEPS, 'os'):
            fixed = ', '.join(f'{k} {v}' for k, v in rest.items())
            labelled_line(ax, [e for e in acc['volume_gi'] if e['model'] == model], 'seconds',
                          'relative_rmse', lambda e, knob=knob: str(e[knob]), marker=marker,
                          label=f"Volume GI, {model.lower()}, {fixed} (labels: {knob})")
        cycles_line(ax, acc['cycles'])
        row = results['scenes'][name]
        ax.set_xscale('log')
        ax.set_xlabel('bake time, s (log)')
        ax.set_ylabel(f"relative RMSE vs Cycles {acc['reference_samples']} spp")
        ax.set_title(f"{name}: {row['receivers']} vertices, {row['triangles']} triangles")
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle('Sky light: speed against accuracy (2-core CPU, PoCL)')
    fig.tight_layout()
    CHART.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(CHART, dpi=110)


if __name__ == '__main__':
    main()
