"""Where each texel's rays meet the light: fixed, stratified points per light region."""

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
        a, b = p[..., 0], p[..., 1]
        big = np.abs(a) > np.abs(b)
        r = np.where(big, a, b)
        phi = np.where(big, (np.pi / 4) * b / np.where(a == 0, 1, a),
                       np.pi / 2 - (np.pi / 4) * a / np.where(b == 0, 1, b))
        p = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    # Light space of centre + p0 * axis0 + p1 * axis1: the axes' (u, v) components.
    axes_uv = np.stack([frame.axes @ frame.u, frame.axes @ frame.v], axis=1)  # (2, 2)
    uv = p @ axes_uv  # the centre is the light-space origin
    return ((uv - stack.origin) / stack.texel).astype(np.float32)
