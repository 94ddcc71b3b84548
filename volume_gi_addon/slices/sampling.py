"""Where each texel's rays meet the light: fixed, stratified points per light region, and
the regions' polygons (for each receiver's share of the light from each)."""

import numpy as np


def light_samples(frame, stack, count, grid, pattern):
    """The points every texel's rays aim at, the same for every slice (each is a bit plane
    of the stack: propagate): light_points in the stack's texel units, (K, 2) float32, and
    the start of each region's points."""
    uv, starts = light_points(frame, count, grid, pattern)
    return ((uv - stack.origin) / stack.texel).astype(np.float32), starts


def light_points(frame, count, grid, pattern):
    """The light's sample points: ((K, 2) float64 light-space (u, v), metres, (grid^2 + 1,)
    int32 start of each region's points), region-major over a grid x grid split of the
    light's parameter square (unit_points, mapped onto the light)."""
    unit, starts = unit_points(count, grid, pattern)
    p = 2 * unit - 1
    if frame.disk:
        p = concentric(p)
    return p @ axes_uv(frame), starts  # the centre is the light-space origin


def cell_points(count, grid, pattern):
    """unit_points in the units of the grid x grid split ((K, 2) float32, each point's cell
    its floor, exactly in float32 too), as the traced lookup's light_point moves them."""
    unit, starts = unit_points(count, grid, pattern)
    cell = np.minimum((unit * grid).astype(int), grid - 1)
    inside = np.clip(unit * grid - cell, 0.0, 1.0 - 2.0 ** -16)
    return (cell + inside).astype(np.float32), starts


def axes_uv(frame):
    """(2, 2): the light-space (u, v) components of the light's two axes (rows)."""
    return np.stack([frame.axes @ frame.u, frame.axes @ frame.v], axis=1)


def unit_points(count, grid, pattern):
    """The light's sample points on its parameter square: ((K, 2) float64 in [0, 1)^2,
    (grid^2 + 1,) int32 start of each region's points), region-major over a grid x grid
    split.

    'HAMMERSLEY': the K = ``count`` points of the 2-D Hammersley set ((k + 1/2)/K, radical
    inverse of k + 1/(2K)) over the whole light, each then sorted into its region: a (0, m, 2)
    net in base 2, so every point has a column and a row of the light of its own (a shadow
    edge along either axis steps K times across its penumbra, not grid x points-per-region
    times) and, for a K and a grid of powers of two, every region holds the same number.
    'GRID' instead puts K // grid^2 points (at least one) on a regular grid in each region
    (the talk's block of rays), so never more than max(K, grid^2) in all. The square maps to
    the parallelogram of the light's axes; disks go through Shirley's concentric map, which
    keeps areas.
    """
    if pattern == 'GRID':
        per_region = max(1, int(count) // (grid * grid))
        cols = int(np.ceil(np.sqrt(per_region)))
        rows = -(-per_region // cols)
        k = np.arange(per_region)
        xi = np.stack([(k % cols + 0.5) / cols, (k // cols + 0.5) / rows], axis=1)
        gy, gx = np.divmod(np.arange(grid * grid), grid)
        cell = np.stack([gx, gy], axis=1)[:, None, :]
        unit = ((cell + xi[None]) / grid).reshape(-1, 2)
        starts = per_region * np.arange(grid * grid + 1)
    else:
        count = max(1, int(count))
        k = np.arange(count)
        bits = k.astype(np.uint32)
        rad = np.zeros(count)
        scale = 0.5
        while bits.any():
            rad += scale * (bits & 1)
            bits >>= 1
            scale *= 0.5
        unit = np.stack([(k + 0.5) / count, rad + 0.5 / count], axis=1)
        cell = np.minimum((unit * grid).astype(int), grid - 1)
        region = cell[:, 0] + grid * cell[:, 1]
        order = np.argsort(region, kind='stable')
        unit = unit[order]
        starts = np.concatenate([[0], np.cumsum(np.bincount(region, minlength=grid * grid))])
    return unit, starts.astype(np.int32)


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
