"""Make the suite's stored references: what every bake in the suite is scored against.

  .venv/bin/python -m suite.reference [SCENE ...] [--force]

Per scene and method: a Cycles DIFFUSE direct bake (colour off, adaptive sampling and
denoising off) at the scene's sample count, twice with different seeds; the mean of the two
is stored, and half their difference, from which the mean's own noise over any set of
vertices follows (metrics.noise). For the view volume, whose lights are
unshadowed, the exact sum over every light at each receiver, folded to vertices as Cycles
would. Stored as float16 in suite/references/<scene>.<method>.npz with the scene's
key; a reference whose scene changed is made again, one that matches is kept (--force
remakes it).
"""

import argparse
import time

import numpy as np

from . import metrics
from .harness import Harness, load_reference, save_reference, scene_key


def exact_unshadowed(captured):
    """Exact sum over the captured lights at each receiver, folded to vertices."""
    from tests.reference import exact_irradiance
    data = captured.scene
    return captured.to_domain(exact_irradiance(data.receiver_points, data.receiver_normals,
                                               data.lights))


def make(harness, suite_scene, method, force=False):
    """Bake and store one reference unless a current one is stored; returns its metadata."""
    from tools.cycles import bake_diffuse_direct
    objects = harness.build(suite_scene, method)
    captured = harness.capture()
    samples = suite_scene.reference_samples(method)
    key = scene_key(captured, method, samples)
    stored = None if force else load_reference(suite_scene.name, method, captured, samples)
    if stored is not None:
        return stored[2]
    start = time.perf_counter()
    if not samples:
        values = exact_unshadowed(captured)
        half_difference = np.zeros_like(values)
    else:
        first, _ = bake_diffuse_direct(harness.bpy, objects, samples=samples, seed=1)
        second, _ = bake_diffuse_direct(harness.bpy, objects, samples=samples, seed=2)
        first, second = harness.stack(captured, first), harness.stack(captured, second)
        values, half_difference = (first + second) / 2, (first - second) / 2
    meta = dict(samples=samples, noise=metrics.noise(values, half_difference),
                seconds=time.perf_counter() - start, receivers=len(values))
    save_reference(suite_scene.name, method, captured, key, values, half_difference, meta)
    return meta


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('scenes', nargs='*', help='scene names (default: all)')
    parser.add_argument('--force', action='store_true', help='remake even current references')
    args = parser.parse_args()
    harness = Harness()
    from . import scenes  # noqa: F401  (registers the scenes; imports bpy)
    from . import SCENES
    for name in args.scenes or SCENES:
        for method in SCENES[name].methods:
            meta = make(harness, SCENES[name], method, args.force)
            print(f"{name:22s} {method:12s} {meta['receivers']:7d} vertices  "
                  f"{meta['samples']:5d} spp  noise {meta['noise']:.4f}  "
                  f"{meta['seconds']:6.1f} s", flush=True)


if __name__ == '__main__':
    main()
