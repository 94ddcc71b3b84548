"""Triangle soups of simple shapes, for tests, benchmarks and scripted scenes.

Every function returns (T, 3, 3) float64 world-space corners, counter-clockwise seen from
outside (normals point out), metres.
"""

import numpy as np


def grid_quads(nu, nv):
    """Triangles of an nu x nv grid of quads over the unit square, as (T, 3, 2) uv corners."""
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing='ij')
    corners = np.stack([np.stack([u, v], -1), np.stack([u + 1, v], -1),
                        np.stack([u + 1, v + 1], -1), np.stack([u, v + 1], -1)], axis=2)
    corners = corners.reshape(-1, 4, 2) / np.array([nu, nv], float)
    return np.concatenate([corners[:, [0, 1, 2]], corners[:, [0, 2, 3]]])


def plane(centre=(0, 0, 0), size=(2, 2), divisions=(1, 1)):
    """An open rectangle in z = centre.z facing +Z."""
    uv = grid_quads(*divisions) - 0.5
    xy = uv * np.asarray(size, float)
    z = np.zeros(xy.shape[:2] + (1,))
    return np.concatenate([xy, z], axis=2) + np.asarray(centre, float)


def box(lo, hi, divisions=1):
    """A closed axis-aligned box; each face split into divisions^2 quads."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    uv = grid_quads(divisions, divisions)
    faces = []
    for axis in range(3):
        a, b = (axis + 1) % 3, (axis + 2) % 3
        for side, value in ((1, hi[axis]), (-1, lo[axis])):
            pts = np.zeros(uv.shape[:2] + (3,))
            first, second = (a, b) if side > 0 else (b, a)
            pts[..., first] = lo[first] + uv[..., 0] * (hi[first] - lo[first])
            pts[..., second] = lo[second] + uv[..., 1] * (hi[second] - lo[second])
            pts[..., axis] = value
            faces.append(pts)
    return np.concatenate(faces)


def sphere(centre=(0, 0, 0), radius=1.0, segments=32, rings=16):
    """A closed UV sphere (degenerate pole triangles removed)."""
    uv = grid_quads(segments, rings)
    phi, theta = uv[..., 0] * 2 * np.pi, uv[..., 1] * np.pi
    pts = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                    -np.cos(theta)], axis=-1) * radius + np.asarray(centre, float)
    area = np.linalg.norm(np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0]), axis=1)
    return pts[area > 1e-12 * radius * radius]
