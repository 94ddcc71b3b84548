"""What the viewport overlay draws: each bake's outline of the volumes it built, in world
space."""

import math
from dataclasses import replace

import numpy as np

from volume_gi_addon import BakeSettings, Engine, Light, SceneData, ViewCamera, outline, \
    primitives, slices, viewvol


def _scene(lights=(), camera=None):
    tris = np.concatenate([primitives.plane((0, 0, 0), (4, 4), (2, 2)),
                           primitives.box((-0.3, -0.3, 0), (0.3, 0.3, 0.6))])
    pts = np.array([[1.0, 1.0, 0.0], [-1.0, 0.5, 0.0]])
    return SceneData(tris, np.full((len(tris), 3), 0.8), pts, [[0, 0, 1]] * 2,
                     lights=lights, camera=camera, world_color=(1, 1, 1), world_strength=1.0)


def _area(rotation=0.4):
    m = np.eye(4)
    c, s = math.cos(rotation), math.sin(rotation)
    m[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    m[:3, 3] = (0.2, 0.1, 2.0)
    return Light('AREA', m, (1, 1, 1), 100.0, size=(1.0, 0.6), shape='RECTANGLE')


def test_box_outline_is_the_twelve_edges():
    edges = outline.box((0, 0, 0), (1, 2, 3))
    assert edges.shape == (12, 2, 3)
    lengths = np.sort(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1))
    assert np.allclose(lengths, [1] * 4 + [2] * 4 + [3] * 4)


def test_the_sky_outlines_its_voxel_grid():
    info = Engine().bake(_scene(), BakeSettings(method='SKY', resolution=24)).info
    edges = info['outline'].reshape(-1, 3)
    tris = _scene().triangles.reshape(-1, 3)
    # The grid holds every triangle, with a margin of a few voxels.
    assert (edges.min(axis=0) < tris.min(axis=0)).all() and \
        (edges.max(axis=0) > tris.max(axis=0)).all()
    assert (edges.max(axis=0) - edges.min(axis=0)).max() < 1.5 * 4.0


def test_area_lights_outline_their_regions_or_their_slices():
    light = _area()
    frame = slices.light_frame(light)
    traced = Engine().bake(_scene((light,)), BakeSettings(method='SLICES', light_regions=2))
    quads = traced.info['outline'].reshape(4, 4, 2, 3)
    # Each region's polygon lies in the light's plane; together they span the light.
    offset = (quads.reshape(-1, 3) - frame.centre) @ frame.n
    assert np.abs(offset).max() < 1e-5
    area = sum(0.5 * np.linalg.norm(np.cross(q[2, 0] - q[0, 0], q[3, 0] - q[1, 0]))
               for q in quads)
    assert np.isclose(area, 0.6, rtol=1e-5)
    stack = Engine().bake(_scene((light,)), BakeSettings(method='SLICES', slices_model='SLICES',
                                                         slice_count=40, slice_resolution=32))
    rects = stack.info['outline'].reshape(-1, 4, 2, 3)
    assert len(rects) == outline.MAX_PLANES
    depth = (rects[:, 0, 0] - frame.centre) @ frame.n
    assert (np.diff(depth) > 0).all() and depth[0] >= 0, "from the light outward"
    assert depth[-1] > 1.5, "down past the floor's receivers"


def test_the_view_volume_outlines_its_slices_as_the_image_spans_them():
    camera = ViewCamera.look_at((0, -5, 3), (0, 0, 0), fov=math.radians(50), aspect=1.5)
    m = np.eye(4)
    m[:3, 3] = (0.5, 0.5, 1.0)
    scene = _scene((Light('POINT', m, (1, 1, 1), 50.0),), camera)
    volume = replace(viewvol.TUNING, exact_where_cheaper=False)  # built, not summed exactly
    info = viewvol.bake(scene.validated(), BakeSettings(method='VIEW_VOLUME', view_slice_count=8),
                        Engine(), tuning=volume).info
    segments = info['outline']
    assert len(segments) == 8 * 4 + 4
    corners = segments[:32, 0].reshape(8, 4, 3)
    view = camera.view_matrix()
    local = corners @ view[:3, :3].T + view[:3, 3]
    depth = -local[..., 2]
    near, far = info['near_far']
    assert np.allclose(depth[0], near, rtol=1e-5) and np.allclose(depth[-1], far, rtol=1e-5)
    tx, ty = camera.tangents
    assert np.allclose(np.abs(local[..., 0]) / depth, tx, rtol=1e-5)
    assert np.allclose(np.abs(local[..., 1]) / depth, ty, rtol=1e-5)
    assert np.allclose(np.diff(1 / depth[:, 0]), np.diff(1 / depth[:, 0])[0], rtol=1e-4)
