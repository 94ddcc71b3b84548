"""Bakes whose output a refactor must not change: one scene, every method, several settings.

``python -m tests.golden`` (from the repository root) writes tests/data/golden.npz from the
code as it is; tests/test_engine_golden.py bakes the same cases and compares. Regenerate only
when a change is meant to alter what a bake gives, and say so in the commit.
"""

import math
from pathlib import Path

import numpy as np

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, ViewCamera, primitives

PATH = Path(__file__).resolve().parent / 'data' / 'golden.npz'


def scene():
    """A floor, a box resting on it, a sphere above it; an area, a point and a spot light."""
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (24, 24)),
                           primitives.box((-0.6, -0.4, 0.0), (0.2, 0.4, 0.7), 3),
                           primitives.sphere((0.9, 0.5, 0.5), 0.4, 24, 12)])
    albedo = np.tile([0.8, 0.8, 0.8], (len(tris), 1))
    albedo[len(tris) - 24 * 12 * 2:] = [0.8, 0.1, 0.1]
    g = np.linspace(-1.9, 1.9, 40)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, 1e-3)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    a = np.radians(30.0)
    tilt = np.eye(4)
    tilt[:3, :3] = [[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]]
    tilt[:3, 3] = (0.2, -0.5, 2.2)
    point, spot = np.eye(4), np.eye(4)
    point[:3, 3], spot[:3, 3] = (1.2, -1.0, 0.6), (-1.0, 1.0, 1.5)
    lights = (Light('AREA', tilt, (1.0, 0.9, 0.8), 150.0, size=(1.0, 0.6), shape='RECTANGLE',
                    name='Area'),
              Light('POINT', point, (1.0, 1.0, 1.0), 60.0, name='Point'),
              Light('SPOT', spot, (0.5, 0.7, 1.0), 200.0, spot_size=math.radians(70),
                    spot_blend=0.3, name='Spot'))
    camera = ViewCamera.look_at((0.0, -5.0, 3.5), (0.0, 0.0, 0.3))
    return SceneData(tris, albedo, points, normals, lights, (0.9, 0.95, 1.0), 1.3, camera)


CASES = {
    'sky': dict(method='SKY', resolution=64),
    'sky_bleed_cones': dict(method='SKY', resolution=48, bleeding=True, cones=5, k=0.1,
                            steps=6, sky_skew=0.5, cone_angle=30.0, d0=1.5, normal_offset=1.0),
    'slices': dict(method='SLICES', slice_count=24, slice_resolution=96),
    'slices_grid_filter': dict(method='SLICES', slice_count=16, slice_resolution=64, rays=9,
                               light_regions=1, ray_pattern='GRID', shadow_filter=1.5),
    'view': dict(method='VIEW_VOLUME', view_resolution=96, view_slice_count=12),
    'view_splat_clamp': dict(method='VIEW_VOLUME', view_resolution=64, view_slice_count=8,
                             view_filter='SPLAT', view_outside='CLAMP'),
}
# A partial refresh: the same engine bakes QUARTER twice after moving the area light.
REFRESH = dict(method='SLICES', slice_count=16, slice_resolution=64, slice_refresh='QUARTER')


def bake_all(engine=None):
    engine = engine or Engine()
    data = scene()
    out = {name: engine.bake(data, BakeSettings(**case)).colors for name, case in CASES.items()}
    engine.bake(data, BakeSettings(**REFRESH))
    moved = list(data.lights)
    m = moved[0].matrix.copy()
    m[:3, 3] += (0.3, 0.2, 0.0)
    moved[0] = Light('AREA', m, moved[0].color, moved[0].power, size=moved[0].size,
                     shape=moved[0].shape, name='Area')
    from dataclasses import replace
    out['slices_quarter_refresh'] = engine.bake(replace(data, lights=tuple(moved)),
                                                BakeSettings(**REFRESH)).colors
    return out


if __name__ == '__main__':
    arrays = bake_all()
    PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(PATH, **arrays)
    for name, a in arrays.items():
        print(f"{name:24s} mean {a.mean():.5f} max {a.max():.5f}")
