"""The many-lights scene of the view-volume benchmark and tests, numpy only: a floor seen by a
camera 10 m away, lit by random point (70%), spot (20%) and area (10%) lights in a slab 0.5 to
2.5 m above it (a '2.5D' scene, as the talk assumes)."""

import math

import numpy as np

from volume_gi_addon.scene import Light, ViewCamera


def scene(n_receivers, seed=0):
    """(camera, points (N, 3) float32, normals (N, 3) float32): receivers on the floor z = 0
    inside the image, half of their normals tilted from straight up."""
    camera = ViewCamera.look_at((0.0, -10.0, 4.0), (0.0, 0.0, 0.5), fov=math.radians(60))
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
    """n random lights over the floor of ``scene``, tilted up to 0.5 rad from straight down."""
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
