"""The scene suite: scenes built independently of the ones each technique was tuned on,
covering the ways the methods fail, with stored references and one command that measures
speed against accuracy on all of them (docs/design.md, Measuring accuracy).

  .venv/bin/python -m suite.reference   # (re)make the stored Cycles / exact references
  .venv/bin/python -m suite.run         # bake, time and score everything; charts

A scene is a function that builds into an empty bpy file, registered with ``@scene``.
"""

from dataclasses import dataclass
from typing import Callable

METHODS = ('SKY', 'SLICES', 'VIEW_VOLUME')


@dataclass(frozen=True)
class SuiteScene:
    """name: short id; build(bpy): makes the scene in the current (empty) file: meshes with
    materials, a uniform world for the sky, lights for the light methods, a camera for the
    view volume; methods: which of METHODS it measures; what: the failure mode it covers;
    samples: Cycles samples of its reference (more where light comes through openings);
    focus: a world box ((lo), (hi)) whose vertices alone are scored (inside a room whose
    outside would otherwise dominate the error), or None for every vertex."""

    name: str
    build: Callable
    methods: tuple
    what: str
    samples: int = 1024
    focus: tuple = None

    def reference_samples(self, method):
        """Cycles samples of the reference of ``method``: 0 for the view volume, whose
        reference is the exact sum."""
        return 0 if method == 'VIEW_VOLUME' else self.samples

    def scored(self, points):
        """Which of the (V, 3) vertex positions the suite scores."""
        import numpy as np
        points = np.asarray(points)
        if self.focus is None:
            return np.ones(len(points), bool)
        lo, hi = (np.asarray(b, float) for b in self.focus)
        return np.all((points >= lo) & (points <= hi), axis=1)


SCENES = {}


def scene(methods, what, samples=1024, focus=None):
    """Register the decorated builder as a suite scene named after it."""
    def register(build):
        SCENES[build.__name__] = SuiteScene(build.__name__, build, tuple(methods), what, samples,
                                            focus)
        return build
    return register
