"""Light records: point, spot and area lights packed as the view-volume kernels read them,
moved into camera space, and given the cut-off radius where each falls below the view's
light level; and suns, which are not local and are added exactly per receiver instead.
The quantities are derived in docs/design.md, View-aligned irradiance volume."""

import math

import numpy as np

KINDS = ('POINT', 'SPOT', 'AREA')
MIN_RADIUS = 1e-3  # metres: closer than this a light is treated as this far (no 1/0), unless
MIN_RADIUS_SHARE = 1e-4  # the receivers' extent gives this share of it instead (radius_floor)
NO_CONE = -2  # cos_half of a light without a cone: below every cosine, so its cone factor is 1
NO_NEAR = 1e30  # 1/Rn^2 of a light with no near field (viewvol/near.py): its window is 0


def radius_floor(points):
    """The distance below which a light is treated as that far, for receivers ``points``
    (N, 3): MIN_RADIUS_SHARE of their box's diagonal (1 mm for a 10 m scene), so that a
    scene scaled by 1e-4 bakes as the unscaled one does (times 1e8)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    extent = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) if len(p) else 0.0
    return MIN_RADIUS_SHARE * extent if extent > 0 else MIN_RADIUS


def pack_lights(lights, min_radius=MIN_RADIUS):
    """Point, spot and area lights as world-space kernel records; suns and others left out.

    lights: iterable of scene.Light. Returns (records (L, 4, 4) float32, suns list, skipped
    names): a record is (position, 1/R^2 = 0), (average intensity RGB, its mean), (emission
    axis, cos_half), (inv_spread, lobe, r_min^2, 1/Rn^2 = NO_NEAR), as cl/viewvol.cl
    documents (plan_volume fills in 1/R^2 and 1/Rn^2); intensity in bake units times m^2
    (average irradiance at 1 m). r_min is the light's radius, at least ``min_radius``
    (radius_floor). Vectorised: 10,000 lights take milliseconds.
    """
    lights = list(lights)
    suns = [light for light in lights if light.kind == 'SUN']
    local = [light for light in lights if light.kind != 'SUN']
    if not local:
        return np.zeros((0, 4, 4), np.float32), suns, []
    m = np.array([light.matrix for light in local], np.float64).reshape(-1, 4, 4)
    kind = np.array([KINDS.index(light.kind) if light.kind in KINDS else -1 for light in local])
    power = np.array([light.power for light in local], np.float64)
    color = np.array([light.color for light in local], np.float64).reshape(-1, 3)
    radius = np.array([light.radius for light in local], np.float64)
    size = np.array([light.spot_size for light in local], np.float64)
    blend = np.array([light.spot_blend for light in local], np.float64)
    ok = (kind >= 0) & (power > 0) & np.isfinite(m).all(axis=(1, 2)) & np.isfinite(color).all(1)
    skipped = [local[i].name or local[i].kind for i in np.flatnonzero(~ok)]
    m, kind, power, color = m[ok], kind[ok], power[ok], color[ok]
    radius, size, blend = radius[ok], size[ok], blend[ok]
    axis = -m[:, :3, 2]
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(length > 0, axis / np.maximum(length, 1e-300), [0.0, 0.0, -1.0])
    area, spot = kind == KINDS.index('AREA'), kind == KINDS.index('SPOT')
    # Average irradiance at 1 m: P/(16 pi^2) for point and spot, P/(4 pi^2) times the cosine
    # lobe for an area light seen as a point (docs/design.md, View-aligned irradiance volume).
    rgb = (power / np.where(area, 4 * math.pi ** 2, 16 * math.pi ** 2))[:, None] * color
    cos_half = np.where(spot, np.cos(0.5 * np.minimum(size, math.pi)), float(NO_CONE))
    spread = (1 - cos_half) * blend
    inv_spread = np.where(spot & (spread > 1e-12), 1.0 / np.maximum(spread, 1e-12),
                          np.where(spot, 1e20, 1.0))
    r_min = np.maximum(radius, min_radius)
    records = np.zeros((len(m), 4, 4), np.float64)
    records[:, 0, :3] = m[:, :3, 3]
    records[:, 1, :3], records[:, 1, 3] = rgb, rgb.mean(axis=1)
    records[:, 2, :3], records[:, 2, 3] = axis, cos_half
    records[:, 3, 0], records[:, 3, 1], records[:, 3, 2] = inv_spread, area, r_min * r_min
    records[:, 3, 3] = NO_NEAR
    return records.astype(np.float32), suns, skipped


def transform_records(records, matrix):
    """Light records (L, 4, 4) with positions and axes moved by the rigid (4, 4) ``matrix``."""
    t = np.asarray(matrix, np.float64)
    out = np.array(records, np.float64)
    out[:, 0, :3] = out[:, 0, :3] @ t[:3, :3].T + t[:3, 3]
    out[:, 2, :3] = out[:, 2, :3] @ t[:3, :3].T
    return out.astype(np.float32)


def cutoff_radii(records, centre, radius, cutoff):
    """(L,) cut-off radius R_i in metres of each light record: where its average irradiance
    Imax_i / r^2 falls to ``cutoff`` times the view level Lv = sum_i Imax_i / max(d_i, D)^2
    (d_i = distance of light i from ``centre``, D = ``radius``: the frustum's bounding
    sphere). cutoff <= 0 gives infinite radii (every light reaches every voxel)."""
    imax = records[:, 1, :3].max(axis=1).astype(np.float64)
    if cutoff <= 0 or len(records) == 0:
        return np.full(len(records), np.inf)
    d2 = np.sum((records[:, 0, :3].astype(np.float64) - centre) ** 2, axis=1)
    level = float(np.sum(imax / np.maximum(d2, radius * radius)))
    return np.sqrt(imax / (cutoff * level))
