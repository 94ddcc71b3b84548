"""What every technique's bake returns, and so what the Engine returns."""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class BakeResult:
    """colors: (N, 3) float32 linear RGB per receiver, in the units of docs/design.md ("Units").

    timings: stage -> seconds; warnings: strings for the operator's report; info: sizes and
    choices worth showing (grid dims, voxel size, cache hits, slice phase, ...)."""

    colors: np.ndarray
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    info: dict = field(default_factory=dict)


def silent(fraction, text):
    """The progress callback of a bake nobody watches."""
