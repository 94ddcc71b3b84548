"""Receivers as Cycles bakes them: distinct (vertex, corner normal) pairs, folded back."""

import numpy as np

from volume_gi_addon.receivers import corner_receivers


def test_flat_corners_split_smooth_ones_merge_and_points_average_corners():
    # Two quads sharing the edge 1-2: vertices 1 and 2 have a corner on each.
    corner_vertex = [0, 1, 2, 3, 1, 4, 5, 2]
    up, side = [0, 0, 1.0], [1.0, 0, 0]
    flat = corner_receivers(corner_vertex, [up] * 4 + [side] * 4, np.tile(up, (6, 1)))
    assert len(flat.vertex) == 8 and sorted(flat.vertex) == [0, 1, 1, 2, 2, 3, 4, 5]
    smooth = corner_receivers(corner_vertex, [up] * 8, np.tile(up, (6, 1)))
    assert len(smooth.vertex) == 6
    # A value per receiver: its normal's x (0 for up, 1 for side).
    values = flat.normal[:, :1]
    point = flat.to_domain(values, 'POINT')
    assert np.allclose(point[:, 0], [0, 0.5, 0.5, 0, 1, 1])
    corner = flat.to_domain(values, 'CORNER')
    assert np.allclose(corner[:, 0], [0, 0, 0, 0, 1, 1, 1, 1])


def test_a_vertex_on_three_faces_weighs_each_corner_once():
    # A cube corner: three corners with three normals, plus a fourth corner sharing one.
    normals = np.eye(3)[[0, 1, 2, 2]]
    r = corner_receivers([0, 0, 0, 0], normals, [[0.577, 0.577, 0.577]])
    assert len(r.vertex) == 3
    lit = r.normal[:, 0] == 1  # light only the receiver facing +x
    got = r.to_domain(np.where(lit, 1.0, 0.0)[:, None], 'POINT')
    assert np.isclose(got[0, 0], 0.25)  # 1 of the vertex's 4 corners is lit


def test_loose_vertices_get_their_own_receiver():
    r = corner_receivers([0, 1, 2], np.tile([0, 0, 1.0], (3, 1)),
                         [[0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 1.0, 0]])
    assert list(r.vertex) == [0, 1, 2, 3] and np.allclose(r.normal[3], [0, 1, 0])
    got = r.to_domain(np.array([[1.0], [2.0], [3.0], [7.0]]), 'POINT')
    assert np.allclose(got[:, 0], [1, 2, 3, 7])
