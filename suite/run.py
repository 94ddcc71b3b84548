"""Speed against accuracy on every suite scene: each method that applies, a sweep of its
quality settings, and Cycles at 1 to 256 samples in the same run, all scored against the
stored references (make them first: python -m suite.reference).

  .venv/bin/python -m suite.run [SCENE ...] [--method M] [--runs N]   # update those rows

Writes bench/results/suite.json and suite.csv, a chart per scene and method in docs/suite/,
the summary chart docs/suite_summary.png and the README table bench/results/suite.md.
Times are medians of --runs warm bakes (kernels compiled, nothing kept between runs).
"""

import argparse
import csv
import dataclasses
import json
import math
import os
import platform
import statistics
import time

import numpy as np

from bench.chart import cycles_line
from tools.build_extension import ROOT

from . import metrics
from .harness import Harness, load_reference

RESULTS = ROOT / 'bench' / 'results'
CHARTS = ROOT / 'docs' / 'suite'
SUMMARY = ROOT / 'docs' / 'suite_summary.png'
CYCLES_SAMPLES = (1, 4, 16, 64, 256)
CYCLES_BUDGET = 90.0  # seconds: a sample count projected past this is not baked
CYCLES_REPEAT, CYCLES_REPEAT_UNDER = 3, 5.0  # bakes shorter than this (s) are timed 3 times
# Quality settings swept per method; the BakeSettings defaults are among them, and first
# Auto quality (the panel's default), which chooses from the scene.
AUTO = dict(quality='AUTO')
SWEEPS = {
    'SKY': [AUTO] + [dict(cones=c) for c in (8, 16, 32, 64)] + [dict(resolution=r) for r in (64, 128)] +
           [dict(sky_model='CONES', cones=9, resolution=r) for r in (64, 128, 192)],
    'SLICES': [AUTO] + [dict(rays=n) for n in (16, 32, 64)] +
              [dict(slices_model='SLICES', slice_count=c, slice_resolution=r)
               for c, r in ((16, 128), (32, 256), (64, 256), (64, 512))],
    'VIEW_VOLUME': [AUTO] + [dict(view_resolution=r, view_slice_count=s)
                    for r, s in ((80, 8), (160, 16), (320, 32))],
}


def median_time(fn, runs):
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - start)
    return value, float(statistics.median(times))


def ours(harness, captured, method, reference, scored, norm, runs):
    """Every swept setting of ``method``: median bake time and errors (per scored vertex);
    for Auto also the settings it chose that differ from the defaults ('effective'). The
    timed bakes go round the settings ``runs`` times, so that a slow spell of the machine
    falls on all of them alike (one setting's runs back to back moved Auto against the
    defaults by 20 % either way)."""
    engine, defaults = harness.engine, harness.addon.BakeSettings()
    defaults_here = defaults.replace(method=method)
    sweep = [defaults.replace(method=method, **change) for change in SWEEPS[method]]

    def bake(settings):
        engine.clear_cache(method)
        return engine.bake(captured.scene, settings)
    for settings in sweep:
        bake(settings)  # kernels compiled, buffers in the pool: a warm bake, as an artist's second
    times, results = [[] for _ in sweep], [None] * len(sweep)
    for _ in range(runs):
        for i, settings in enumerate(sweep):
            start = time.perf_counter()
            results[i] = bake(settings)
            times[i].append(time.perf_counter() - start)
    rows = []
    for change, settings, result, seconds in zip(SWEEPS[method], sweep, results, times):
        chosen = harness.addon.quality.choose(captured.scene, settings)[0]
        effective = {f.name: getattr(chosen, f.name) for f in dataclasses.fields(chosen)
                     if f.name != 'quality' and
                     getattr(chosen, f.name) != getattr(defaults_here, f.name)}
        values = captured.to_domain(result.colors)[scored]
        rows.append(dict(settings=change, seconds=float(statistics.median(seconds)),
                         default=all(getattr(defaults, k) == v for k, v in change.items()),
                         auto=change == AUTO, chose=result.info.get('auto', []),
                         effective=effective, receivers=len(result.colors),
                         **metrics.errors(values, reference, norm)))
    return rows


def cycles(harness, objects, captured, reference, scored, norm):
    """Cycles at each sample count (seed 3, not a reference seed), time and errors. Bakes
    under CYCLES_REPEAT_UNDER seconds are timed CYCLES_REPEAT times (the median): one bake's
    time near 1-4 samples varies by 2x from run to run, which flipped verdicts."""
    from tools.cycles import bake_diffuse_direct
    rows = []
    for samples in CYCLES_SAMPLES:
        if rows and rows[-1]['seconds'] * samples / rows[-1]['samples'] > CYCLES_BUDGET:
            break
        baked, seconds = bake_diffuse_direct(harness.bpy, objects, samples=samples, seed=3)
        if seconds < CYCLES_REPEAT_UNDER:
            seconds = statistics.median([seconds] + [
                bake_diffuse_direct(harness.bpy, objects, samples=samples, seed=3)[1]
                for _ in range(CYCLES_REPEAT - 1)])
        rows.append(dict(samples=samples, seconds=seconds,
                         **metrics.errors(harness.stack(captured, baked)[scored], reference,
                                          norm)))
    return rows


def loglog(x, xs, ys):
    """ys(x) by linear interpolation in log-log between the points (xs increasing); None
    outside their range."""
    if not xs or not xs[0] <= x <= xs[-1]:
        return None
    lx, lxs, lys = math.log(x), np.log(xs), np.log(np.maximum(ys, 1e-12))
    return float(math.exp(np.interp(lx, lxs, lys)))


def compare(default, cycles_rows):
    """Cycles' error at our default's time, and how much longer Cycles takes to reach our
    default's error (None where the measured Cycles curve does not reach it)."""
    times = [r['seconds'] for r in cycles_rows]
    errors = [r['relative_rmse'] for r in cycles_rows]
    at_time = loglog(default['seconds'], times, errors)
    order = np.argsort(errors)
    slower = loglog(default['relative_rmse'], list(np.array(errors)[order]),
                    list(np.array(times)[order]))
    return dict(cycles_error_at_our_time=at_time,
                cycles_time_for_our_error=slower,
                speed_ratio=None if slower is None else slower / default['seconds'])


def measure(harness, suite_scene, method, runs):
    objects = harness.build(suite_scene, method)
    captured, capture_s = median_time(harness.capture, 1)
    stored = load_reference(suite_scene.name, method, captured,
                            suite_scene.reference_samples(method))
    if stored is None:
        raise SystemExit(f"No current reference for {suite_scene.name} / {method}: run "
                         f"python -m suite.reference {suite_scene.name}")
    data = captured.scene
    scored = suite_scene.scored(captured.to_domain(data.receiver_points))
    reference, meta = stored[0][scored], dict(stored[2])
    norm = float(metrics.luminance(stored[0]).mean())  # the whole scene's, if part is scored
    meta['noise'] = metrics.noise(reference, stored[1][scored]) * \
        float(metrics.luminance(reference).mean()) / norm
    row = dict(scene=suite_scene.name, method=method, what=suite_scene.what,
               vertices=len(scored), scored=int(scored.sum()),
               receivers=len(data.receiver_points), triangles=len(data.triangles),
               lights=len(data.lights), capture=capture_s, reference=meta,
               norm=norm, ours=ours(harness, captured, method, reference, scored, norm, runs),
               cycles=cycles(harness, objects, captured, reference, scored, norm))
    row.update(compare(next(r for r in row['ours'] if r['default']), row['cycles']))
    return row


def pareto(rows):
    """The rows no other row beats in both time and error, by time."""
    front = []
    for r in sorted(rows, key=lambda r: (r['seconds'], r['relative_rmse'])):
        if not front or r['relative_rmse'] < front[-1]['relative_rmse']:
            front.append(r)
    return front


def chart(row):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.2, 3.6), dpi=110)
    cycles_line(ax, row['cycles'])
    front = pareto(row['ours'])
    ax.plot([r['seconds'] for r in front], [r['relative_rmse'] for r in front], '-',
            color='tab:blue', alpha=0.5)
    for r in row['ours']:
        talks = (r['settings'].get('sky_model') == 'CONES' or
                 r['settings'].get('slices_model') == 'SLICES')
        marker = '*' if r['auto'] else 's' if talks else 'o'  # the talk's models: squares
        colour = 'tab:green' if r['auto'] else 'tab:red' if r['default'] else 'tab:blue'
        ax.plot(r['seconds'], r['relative_rmse'], marker, color=colour,
                ms=8 if r['auto'] else 6 if r['default'] else 4)
        ax.annotate('' if r['auto'] else ' '.join(str(v) for v in r['settings'].values()),
                    (r['seconds'], r['relative_rmse']), fontsize=6, color='tab:blue',
                    textcoords='offset points', xytext=(3, -8))
    if row['reference']['noise']:
        ax.axhline(row['reference']['noise'], ls=':', color='k', lw=0.8,
                   label='reference noise')
    ax.plot([], [], 'o', color='tab:red', label='Volume GI default')
    ax.plot([], [], '*', color='tab:green', label='Volume GI Auto')
    ax.plot([], [], 'o', color='tab:blue', label='Volume GI sweep')
    ax.plot([], [], 's', color='tab:blue', label="the talk's model")
    ax.set(xscale='log', yscale='log', xlabel='bake time, s (2-core CPU)',
           ylabel='relative RMSE', title=f"{row['scene']} — {row['method'].lower()}")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=6, loc='best')
    ax.grid(True, which='both', alpha=0.2)
    fig.tight_layout()
    CHARTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(CHARTS / f"{row['scene']}.{row['method'].lower()}.png")
    plt.close(fig)


def summary_chart(rows):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 5.0), dpi=110)
    colours = {'SKY': 'tab:blue', 'SLICES': 'tab:orange', 'VIEW_VOLUME': 'tab:green'}
    for row in rows:
        ours_err = next(r for r in row['ours'] if r['default'])['relative_rmse']
        theirs = row['cycles_error_at_our_time']
        marker = 'o'
        if theirs is None:  # our bake is faster than one Cycles sample: compare with 1 spp
            theirs, marker = row['cycles'][0]['relative_rmse'], 'v'
        ax.plot(theirs, ours_err, marker, color=colours[row['method']])
        ax.annotate(row['scene'], (theirs, ours_err), fontsize=6, textcoords='offset points',
                    xytext=(3, 2))
    lo = min(1e-3, ax.get_xlim()[0], ax.get_ylim()[0])
    hi = max(ax.get_xlim()[1], ax.get_ylim()[1])
    ax.plot([lo, hi], [lo, hi], 'k--', lw=0.8)
    for method, colour in colours.items():
        ax.plot([], [], 'o', color=colour, label=method.lower().replace('_', ' '))
    ax.plot([], [], 'v', color='k', label='ours faster than 1 Cycles sample')
    ax.set(xscale='log', yscale='log', xlabel="Cycles' relative RMSE in the same time",
           ylabel='Volume GI relative RMSE (defaults)',
           title='Below the diagonal Volume GI wins, above it Cycles does')
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7)
    ax.grid(True, which='both', alpha=0.2)
    fig.tight_layout()
    fig.savefig(SUMMARY)
    plt.close(fig)


def fmt(value, spec='.3f'):
    return '—' if value is None else format(value, spec)


# Auto against the defaults: errors within 2 % and times within 10 % (the spread of one
# setting timed twice) count as equal.
SAME_ERROR, SAME_TIME = 1.02, 1.10


def against_defaults(auto, default):
    """'better' (lower error, no slower), 'faster' (the same error in less time), 'same', or
    'worse': Auto's entry against the defaults' (within SAME_ERROR and SAME_TIME), where it
    chose other settings (the table says 'the defaults' where it chose theirs)."""
    error = auto['relative_rmse'] / max(default['relative_rmse'], 1e-12)
    time_ = auto['seconds'] / max(default['seconds'], 1e-12)
    if error > SAME_ERROR or time_ > SAME_TIME:
        return 'worse'
    if error < 1 / SAME_ERROR:
        return 'better'
    return 'faster' if time_ < 1 / SAME_TIME else 'same'


def table(rows):
    """The README table: per scene and method, our default against Cycles at equal time,
    and Auto quality against the default."""
    lines = ['| scene | method | vertices scored | our bake | our rel. RMSE | after best scale | p95 | '
             'in shadow | Cycles in the same time | Cycles time for our error | verdict | '
             'Auto: bake | Auto: rel. RMSE | Auto against the default |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        d = next(r for r in row['ours'] if r['default'])
        auto = next(r for r in row['ours'] if r['auto'])
        theirs = row['cycles_error_at_our_time']
        if theirs is None:
            verdict = 'faster than 1 spp'
            if d['relative_rmse'] <= row['cycles'][0]['relative_rmse']:
                verdict += ', and better'
        else:
            verdict = 'win' if d['relative_rmse'] < theirs else 'loss'
        slower = row['cycles_time_for_our_error']
        lines.append(
            f"| {row['scene']} | {row['method'].lower()} | {row['scored']:,} | "
            f"{d['seconds']:.2f} s | {d['relative_rmse']:.3f} | {d['scaled_rmse']:.3f} | "
            f"{d['p95']:.2f} | {d['shadow_mean']:.3f} | {fmt(theirs)} | "
            f"{fmt(slower, '.2f') + ' s' if slower else '—'} | {verdict} | "
            f"{auto['seconds']:.2f} s | {auto['relative_rmse']:.3f} | "
            f"{against_defaults(auto, d) if auto['effective'] else 'the defaults'} |")
    return '\n'.join(lines)


def write(rows, runs):
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = dict(machine=dict(cpu_count=os.cpu_count(), platform=platform.platform(),
                            load_average_at_end=os.getloadavg()), runs=runs, rows=rows)
    (RESULTS / 'suite.json').write_text(json.dumps(out, indent=1))
    with open(RESULTS / 'suite.csv', 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(['scene', 'method', 'who', 'settings', 'seconds', 'relative_rmse',
                         'scaled_rmse', 'p95', 'max', 'shadow_mean', 'bias'])
        for row in rows:
            for who, entries in (('volume_gi', row['ours']), ('cycles', row['cycles'])):
                for e in entries:
                    settings = e.get('settings') or {'samples': e.get('samples')}
                    writer.writerow([row['scene'], row['method'], who, json.dumps(settings),
                                     f"{e['seconds']:.4f}", *(f"{e[k]:.5f}" for k in (
                                         'relative_rmse', 'scaled_rmse', 'p95', 'max',
                                         'shadow_mean', 'bias'))])
    (RESULTS / 'suite.md').write_text(table(rows) + '\n')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('scenes', nargs='*', help='scene names (default: all)')
    parser.add_argument('--runs', type=int, default=3, help='timed bakes per setting (median)')
    parser.add_argument('--method', choices=sorted(SWEEPS),
                        help='only this method of each scene (its rows are updated)')
    args = parser.parse_args()
    harness = Harness()
    from . import scenes  # noqa: F401  (registers the scenes; imports bpy)
    from . import SCENES
    rows = []
    for name in args.scenes or SCENES:
        for method in SCENES[name].methods:
            if args.method and method != args.method:
                continue
            row = measure(harness, SCENES[name], method, args.runs)
            rows.append(row)
            chart(row)
            d = next(r for r in row['ours'] if r['default'])
            auto = next(r for r in row['ours'] if r['auto'])
            print(f"{name:22s} {method:12s} ours {d['relative_rmse']:.3f} in "
                  f"{d['seconds']:.2f} s; Cycles then {fmt(row['cycles_error_at_our_time'])}; "
                  f"Auto {auto['relative_rmse']:.3f} in {auto['seconds']:.2f} s "
                  f"({'; '.join(auto['chose'])})", flush=True)
    if args.scenes or args.method:  # a partial run updates those rows of the last full one
        done = {(r['scene'], r['method']) for r in rows}
        kept = [r for r in json.loads((RESULTS / 'suite.json').read_text())['rows']
                if (r['scene'], r['method']) not in done]
        order = {name: i for i, name in enumerate(SCENES)}
        rows = sorted(kept + rows, key=lambda r: (order[r['scene']],
                                                  SCENES[r['scene']].methods.index(r['method'])))
    write(rows, args.runs)
    summary_chart(rows)
    print(table(rows))


if __name__ == '__main__':
    main()
