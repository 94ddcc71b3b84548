"""Colour bleeding, measured: the sky light with and without its colour bleeding against
Cycles' diffuse bake with the light bounced off other surfaces (direct and indirect passes,
colour pass off), on the suite's scenes with coloured surfaces beside white ones.

Run from the repository root:  .venv/bin/python -m bench.bench_bleeding
Prints a table and writes bench/results/bleeding.json. The indirect references are baked
once (REFERENCE_SAMPLES, two seeds) and kept in suite/references as <scene>.sky_indirect.
"""

import json
import time

import numpy as np

from tools.build_extension import ROOT

RESULTS = ROOT / 'bench' / 'results' / 'bleeding.json'
BLEEDING_SCENES = ('open_box', 'courtyard')
REFERENCE_SAMPLES = 512
METHOD = 'SKY_INDIRECT'  # the references' name: the sky scene, bounced light included
STRENGTHS = (None, 0.5, 1.0, 2.0)  # bleeding off, then bleed_strength


def chroma(rgb):
    """(V, 3) chromaticity r, g, b over their sum; a third each for grey and for black."""
    rgb = np.maximum(np.asarray(rgb, np.float64), 0.0)
    total = rgb.sum(axis=1, keepdims=True)
    return np.where(total > 1e-6, rgb / np.maximum(total, 1e-6), 1 / 3)


def indirect_reference(harness, suite_scene):
    """(values, its metadata): Cycles with bounced light, stored like the suite's."""
    from suite import metrics
    from suite.harness import load_reference, save_reference, scene_key
    from tools.cycles import bake_diffuse_direct
    objects = harness.build(suite_scene, 'SKY')
    captured = harness.capture()
    stored = load_reference(suite_scene.name, METHOD, captured, REFERENCE_SAMPLES)
    if stored is not None:
        return stored[0], stored[2]
    start = time.perf_counter()
    first, second = (harness.stack(captured, bake_diffuse_direct(
        harness.bpy, objects, samples=REFERENCE_SAMPLES, seed=seed, indirect=True)[0])
        for seed in (1, 2))
    values, half = (first + second) / 2, (first - second) / 2
    meta = dict(samples=REFERENCE_SAMPLES, noise=metrics.noise(values, half),
                seconds=time.perf_counter() - start, receivers=len(values))
    save_reference(suite_scene.name, METHOD, captured,
                   scene_key(captured, METHOD, REFERENCE_SAMPLES), values, half, meta)
    return values, meta


def main():
    from suite.harness import Harness, load_reference
    harness = Harness()
    from suite import SCENES, metrics
    import suite.scenes  # noqa: F401  (registers the scenes)
    rows = []
    for name in BLEEDING_SCENES:
        suite_scene = SCENES[name]
        bounced, meta = indirect_reference(harness, suite_scene)
        harness.build(suite_scene, 'SKY')
        captured = harness.capture()
        direct = load_reference(name, 'SKY', captured, suite_scene.reference_samples('SKY'))[0]
        scored = suite_scene.scored(captured.to_domain(captured.scene.receiver_points))
        norm = metrics.luminance(bounced).mean()
        # Tints are compared where the reference has light to have a colour (over 5 % of
        # its mean): a black receiver has none.
        lit = scored & (metrics.luminance(bounced) > 0.05 * norm)
        truth_tint = np.abs(chroma(bounced) - 1 / 3).sum(axis=1)[lit].mean()
        for strength in STRENGTHS:
            settings = harness.addon.BakeSettings(method='SKY', bleeding=strength is not None,
                                                  bleed_strength=strength or 1.0)
            ours = captured.to_domain(harness.engine.bake(captured.scene, settings).colors)
            error = metrics.errors(ours[scored], bounced[scored], norm)
            rows.append(dict(
                scene=name, bleeding=strength, receivers=int(scored.sum()),
                reference_samples=meta['samples'], reference_noise=meta['noise'],
                bounced_over_direct=float(metrics.luminance(bounced)[scored].mean() /
                                          metrics.luminance(direct)[scored].mean()),
                truth_tint=float(truth_tint),
                relative_rmse=float(error['relative_rmse']),
                scaled_rmse=float(error['scaled_rmse']),
                tint_error=float(np.abs(chroma(ours) - chroma(bounced)).sum(axis=1)[lit].mean()),
                tint=float(np.abs(chroma(ours) - 1 / 3).sum(axis=1)[lit].mean())))
            r = rows[-1]
            print(f"{name:12} bleeding {('off' if strength is None else strength):>4}  "
                  f"rel. RMSE {r['relative_rmse']:.3f}  after best scale {r['scaled_rmse']:.3f}  "
                  f"tint error {r['tint_error']:.4f}  (our tint {r['tint']:.4f}, Cycles' "
                  f"{r['truth_tint']:.4f}; bounced light x{r['bounced_over_direct']:.2f})",
                  flush=True)
    RESULTS.write_text(json.dumps(rows, indent=1))



if __name__ == '__main__':
    main()
