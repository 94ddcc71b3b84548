"""Outlines of what a bake built, as line segments for the viewport overlay (ops/overlay.py):
the sky's voxel grid, each area light's slices (the talk's stack) or its regions' polygons
(the traced model: ``loops``), the view volume's slices. World space, (M, 2, 3) float32, in a bake's
``info['outline']``."""

import numpy as np

MAX_PLANES = 16  # slices outlined per volume at most: the first, the last and between


def box(lo, hi):
    """The 12 edges of the axis-aligned box from ``lo`` to ``hi``."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    corners = np.array([[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)])
    edges = [(i, i | 1 << k) for i in range(8) for k in range(3) if not (i >> k) & 1]
    return corners[np.array(edges)].astype(np.float32)


def loops(corners):
    """Closed loops through each row of ``corners`` (K, C, 3): K * C segments."""
    corners = np.asarray(corners, np.float64)
    return np.stack([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 2, 3).astype(
        np.float32)


def planes(count):
    """Which of ``count`` slices to outline: all up to MAX_PLANES, else that many spread
    evenly, the first and the last among them."""
    return np.unique(np.linspace(0, count - 1, min(count, MAX_PLANES)).round().astype(int))


def light_slices(frame, origin, texel, dims, depths):
    """A stack's slices (slices.SliceStack's ``origin``, ``texel``, ``dims`` and ``depths``
    in the light space of ``frame``) as rectangles."""
    lo = np.asarray(origin, np.float64)
    hi = lo + texel * np.asarray(dims, np.float64)
    uv = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    w = np.asarray(depths, np.float64)[planes(len(depths))]
    corners = (frame.centre + uv[None, :, :1] * frame.u + uv[None, :, 1:] * frame.v +
               w[:, None, None] * frame.n)
    return loops(corners)


def view_slices(camera, near, far, count):
    """The view volume's ``count`` slices between depths ``near`` and ``far`` metres, evenly
    spaced in 1/depth, as the rectangles the camera's image spans there, and the frustum's
    four edges."""
    tx, ty = camera.tangents
    k = planes(count)
    inverse = 1.0 / near + k / max(count - 1, 1) * (1.0 / far - 1.0 / near)
    z = 1.0 / inverse
    image = np.array([[-tx, -ty], [tx, -ty], [tx, ty], [-tx, ty]])
    local = np.concatenate([image[None] * z[:, None, None],
                            -np.broadcast_to(z[:, None, None], (len(z), 4, 1))], axis=2)
    m = np.asarray(camera.matrix, np.float64)
    corners = local @ m[:3, :3].T + m[:3, 3]
    edges = np.stack([corners[0], corners[-1]], axis=1)  # (4, 2, 3): near to far
    return np.concatenate([loops(corners), edges.astype(np.float32)])
