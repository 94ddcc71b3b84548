"""Where each texel's rays meet the light: fixed, stratified points per light region, and
the regions' polygons (for each receiver's share of the light from each)."""

import numpy as np


def light_samples(frame, stack, per_region, grid, slice_index, pattern):
    """(grid*grid*per_region, 2) float32 stratified points on the light, in the stack's texel
    units, region-major: region (gx, gy) of a grid x grid split of the light's parameter
    square gets per_region points. An array of slice indices gives one such set per index
    (shape index.shape + (grid*grid*per_region, 2)).

    Within a region: Hammersley points ((k + 1/2)/R, radical inverse of k), shifted per slice
    by a fixed irrational step (toroidally within the region), so successive slices use
    different but fixed points: deterministic (no flicker), and the slices' blurs do not stack
    up aligned. The square maps to the parallelogram of the light's axes; disks go through
    Shirley's concentric map, which keeps areas, so regions stay equal in area.
    ``pattern='GRID'`` instead puts the points on a regular grid of ceil(sqrt(R)) columns,
    the same for every slice (the talk's block of rays).
    """
    k = np.arange(per_region)
    index = np.asarray(slice_index, np.float64)
    if pattern == 'GRID':
        cols = int(np.ceil(np.sqrt(per_region)))
        rows = -(-per_region // cols)
        xi = np.stack([(k % cols + 0.5) / cols, (k // cols + 0.5) / rows], axis=1)
        xi = np.broadcast_to(xi, index.shape + xi.shape)
    else:
        bits = k.astype(np.uint32)
        rad = np.zeros(per_region)
        scale = 0.5
        while bits.any():
            rad += scale * (bits & 1)
            bits >>= 1
            scale *= 0.5
        xi = np.stack([(k + 0.5) / per_region, rad + 0.5 / per_region], axis=1)
        xi = (xi + index[..., None, None] * np.array([0.7548776662466927, 0.5698402909980532])) % 1.0
    gy, gx = np.divmod(np.arange(grid * grid), grid)
    cell = np.stack([gx, gy], axis=1)[:, None, :]
    p = 2 * ((cell + xi[..., None, :, :]) / grid).reshape(index.shape + (-1, 2)) - 1
    if frame.disk:
        p = concentric(p)
    # Light space of centre + p0 * axis0 + p1 * axis1: the axes' (u, v) components.
    axes_uv = np.stack([frame.axes @ frame.u, frame.axes @ frame.v], axis=1)  # (2, 2)
    uv = p @ axes_uv  # the centre is the light-space origin
    return ((uv - stack.origin) / stack.texel).astype(np.float32)


def concentric(p):
    """Shirley's concentric map of points (..., 2) of the square [-1, 1]^2 onto the unit disk
    (area-preserving, so equal cells stay equal in area)."""
    a, b = p[..., 0], p[..., 1]
    big = np.abs(a) > np.abs(b)
    r = np.where(big, a, b)
    phi = np.where(big, (np.pi / 4) * b / np.where(a == 0, 1, a),
                   np.pi / 2 - (np.pi / 4) * a / np.where(b == 0, 1, b))
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def region_polygons(frame, grid, per_edge=4):
    """(grid*grid, K, 3) world polygons of the light's regions, in the channel order of
    light_samples, each counter-clockwise about the emission normal: the cells of the
    parameter square on the light's axes (K = 4), or for disks through the concentric map
    (``per_edge`` points an edge, K = 4 per_edge)."""
    gy, gx = np.divmod(np.arange(grid * grid), grid)
    steps = 1 if not frame.disk else per_edge
    t = np.arange(steps) / steps
    # Around the unit cell counter-clockwise in (p0, p1): bottom, right, top, left edges.
    ring = np.concatenate([np.stack([t, 0 * t], 1), np.stack([1 + 0 * t, t], 1),
                           np.stack([1 - t, 1 + 0 * t], 1), np.stack([0 * t, 1 - t], 1)])
    p = 2 * (np.stack([gx, gy], 1)[:, None, :] + ring[None]) / grid - 1
    if frame.disk:
        p = concentric(p)
    poly = on_light(frame, p)
    return poly[:, ::-1] if mirrored(frame) else poly


def region_corners(frame, grid):
    """((grid + 1)^2, 3) world corners of a rectangle's regions, row-major over its second
    axis: the vertices region_polygons' quadrilaterals share."""
    t = 2 * np.linspace(0.0, 1.0, grid + 1) - 1
    p = np.stack(np.broadcast_arrays(t[None, :], t[:, None]), axis=-1).reshape(-1, 2)
    return on_light(frame, p)


def on_light(frame, p):
    """World points (..., 3) of the light at parameter points p (..., 2): centre + p0 axis0 +
    p1 axis1."""
    return frame.centre + p[..., :1] * frame.axes[0] + p[..., 1:] * frame.axes[1]


def mirrored(frame):
    """True when the light's axes turn clockwise about its emission normal."""
    return np.dot(np.cross(frame.axes[0], frame.axes[1]), frame.n) < 0
