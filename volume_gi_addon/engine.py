"""Engine facade: owns the OpenCL context, caches volumes between bakes."""

from dataclasses import dataclass, field

import numpy as np

from .errors import VolumeGIError


@dataclass
class BakeResult:
    """colors: (N, 3) float32 linear RGB per receiver, in DESIGN.md units."""

    colors: np.ndarray
    timings: dict = field(default_factory=dict)  # stage -> seconds
    warnings: list = field(default_factory=list)  # strings for the operator's report
    info: dict = field(default_factory=dict)  # grid dims, voxel size, cache hit, ...


class Engine:
    """Create once and keep: bakes reuse the OpenCL context, programs and the last volume.

    ``device`` is '' for PoCL's CPU device or a substring of another OpenCL device's name;
    the environment variable VOLUME_GI_CL_DEVICE overrides an empty setting.
    """

    def __init__(self, device=''):
        self.device = device

    def bake(self, scene, settings, progress=None):
        """Light ``scene.receiver_points``; ``progress(fraction, text)`` is called between stages."""
        raise VolumeGIError("engine not implemented yet")
