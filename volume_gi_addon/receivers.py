"""Receivers as Cycles bakes them: one per distinct (vertex, shading normal) of a mesh's face
corners, and the corner values folded back into the attribute's domain.

A Cycles vertex-colour bake lights every face corner at its vertex with that corner's normal
(the face normal on flat faces, the split or smooth normal otherwise) and, for a POINT
attribute, averages the corners of each vertex, each corner once (docs/design.md,
Receivers). Lighting each vertex once with its averaged normal instead makes every hard
edge too bright: on a flat-shaded cube under a sun from above, a top vertex gets
cos 54.7 deg = 0.58 of the light where Cycles gives 1/3.
"""

from typing import NamedTuple

import numpy as np

NORMAL_QUANTUM = 2.0 ** -16  # corner normals closer than this per component share a receiver


class CornerReceivers(NamedTuple):
    """vertex: (R,) vertex of each receiver; normal: (R, 3) its unit normal;
    of_corner: (C,) the receiver of each face corner; corner_vertex: (C,) each corner's
    vertex; vertex_count: V."""

    vertex: np.ndarray
    normal: np.ndarray
    of_corner: np.ndarray
    corner_vertex: np.ndarray
    vertex_count: int

    def to_domain(self, values, domain):
        """(R, K) receiver values -> (V, K) for 'POINT' (each vertex the mean of its
        corners; a vertex with no face takes its own receiver) or (C, K) for 'CORNER'."""
        values = np.asarray(values)
        per_corner = values[self.of_corner]
        if domain == 'CORNER':
            return per_corner
        flat = per_corner.reshape(len(per_corner), -1)
        out = np.stack([np.bincount(self.corner_vertex, flat[:, k], self.vertex_count)
                        for k in range(flat.shape[1])], axis=1).reshape(
                            (self.vertex_count,) + values.shape[1:])
        count = np.bincount(self.corner_vertex, minlength=self.vertex_count)
        loose = count == 0
        out[~loose] /= count[~loose].reshape((-1,) + (1,) * (values.ndim - 1))
        # Loose vertices (no face, so no corner) were given a receiver each, at the end.
        out[loose] = values[len(values) - int(loose.sum()):]
        return out.astype(values.dtype)


def corner_receivers(corner_vertex, corner_normal, vertex_normal):
    """The receivers of one mesh. corner_vertex: (C,) int vertex of each face corner;
    corner_normal: (C, 3) unit shading normal of each corner; vertex_normal: (V, 3), used
    only for loose vertices. Smooth vertices (all corners one normal) get one receiver;
    a vertex on a hard edge gets one per distinct normal. Returns CornerReceivers."""
    corner_vertex = np.asarray(corner_vertex, np.int64).reshape(-1)
    corner_normal = np.asarray(corner_normal, np.float64).reshape(-1, 3)
    vertex_normal = np.asarray(vertex_normal, np.float64).reshape(-1, 3)
    key = np.column_stack([corner_vertex, np.round(corner_normal / NORMAL_QUANTUM)])
    _, first, of_corner = np.unique(key, axis=0, return_index=True, return_inverse=True)
    vertex, normal = corner_vertex[first], corner_normal[first]
    loose = np.flatnonzero(np.bincount(corner_vertex, minlength=len(vertex_normal)) == 0)
    return CornerReceivers(np.concatenate([vertex, loose]),
                           np.concatenate([normal, vertex_normal[loose]]),
                           of_corner.reshape(-1), corner_vertex, len(vertex_normal))
