"""Planar area lights: their frame, polygon and exact unoccluded irradiance (Lambert's
polygon formula). The slices carry only visibility; this gives the light it scales."""

import math
from dataclasses import dataclass

import numpy as np

# Blender's area light of power P watts and area A has radiance P / (pi A) per unit colour; the
# bake is that radiance times Lambert's form factor (docs/design.md, Units, with the Cycles check).
AREA_RADIANCE_PER_WATT = 1.0 / math.pi  # times 1/A
DISK_SIDES = 16  # disk and ellipse lights become area-preserving 16-gons (see light_frame)


@dataclass(frozen=True)
class LightFrame:
    """A planar light in its own orthonormal frame.

    centre: (3,) world position of the light's centre, metres
    u, v:   (3,) unit world vectors in the light's plane (u along the light's local X)
    n:      (3,) unit emission normal (the light's local -Z); w = (p - centre) . n >= 0 in front
    polygon:(K, 3) world corners of the emitting polygon, counter-clockwise about n
    area:   true area of the light in m^2 (for disks pi/4 * a * b, which the polygon keeps)
    radiance: emitted radiance per unit colour, W / (m^2 sr): P / (pi A) as Cycles has it; the
            baked value is radiance * (1/pi) * integral of cos over the light's solid angle
    """

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    n: np.ndarray
    polygon: np.ndarray
    area: float
    radiance: float
    disk: bool = False
    axes: np.ndarray = None  # (2, 3) world half-extent vectors of the light (local X, Y)

    def to_light(self, points):
        """(..., 3) world points -> (..., 3) light-space (u, v, w), metres."""
        d = np.asarray(points, np.float64) - self.centre
        return np.stack([d @ self.u, d @ self.v, d @ self.n], axis=-1)

    def surface_points(self, spacing, most=64):
        """(M, 3) world points spread over the emitting polygon about ``spacing`` metres
        apart (at most ``most`` along either side of its bounding rectangle)."""
        poly = self.to_light(self.polygon)[:, :2]
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        counts = np.clip(np.ceil((hi - lo) / spacing), 1, most).astype(int)
        axes = [a + (np.arange(k) + 0.5) * (b - a) / k for a, b, k in zip(lo, hi, counts)]
        uv = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 2)
        edges = np.roll(poly, -1, axis=0) - poly  # counter-clockwise: inside is left of all
        left = edges[:, 0] * (uv[:, None, 1] - poly[:, 1]) - edges[:, 1] * (uv[:, None, 0] - poly[:, 0])
        uv = uv[np.all(left >= 0, axis=1)]
        return self.centre + uv[:, :1] * self.u + uv[:, 1:] * self.v


def light_frame(light, sides=DISK_SIDES):
    """The LightFrame of an AREA ``scene.Light``, or None when the light has no area or power.

    The light's world matrix may scale (Blender scales an area light's extent with its object)
    and shear; the polygon follows it. SQUARE/RECTANGLE give 4 corners; DISK/ELLIPSE give a
    ``sides``-gon whose area equals the ellipse's, so the emitted power is kept exactly and
    irradiance differs from the true disk only near its rim.
    """
    m = np.asarray(light.matrix, np.float64)
    sx, sy = (float(s) for s in light.size)
    half_x, half_y = m[:3, 0] * sx / 2, m[:3, 1] * sy / 2
    normal = np.cross(half_x, half_y)
    length = float(np.linalg.norm(normal))
    disk = light.shape in ('DISK', 'ELLIPSE')
    area = 4.0 * length * (math.pi / 4 if disk else 1.0)
    if not (area > 1e-12 and light.power > 0 and np.isfinite(m).all()):
        return None
    n = normal / length
    if np.dot(n, -m[:3, 2]) < 0:  # emission is along local -Z, whatever the handedness
        n = -n
    u = half_x / np.linalg.norm(half_x)
    v = np.cross(n, u)
    if disk:
        a = 2 * math.pi * (np.arange(sides) + 0.5) / sides
        # An inscribed k-gon of radius r has area k/2 r^2 sin(2 pi / k): scale to the ellipse's.
        grow = math.sqrt(math.pi / (sides / 2 * math.sin(2 * math.pi / sides)))
        local = grow * np.stack([np.cos(a), np.sin(a)], axis=1)
    else:
        local = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    polygon = m[:3, 3] + local[:, :1] * half_x + local[:, 1:] * half_y
    if np.dot(np.cross(polygon[1] - polygon[0], polygon[2] - polygon[0]), n) < 0:
        polygon = polygon[::-1]
    radiance = float(light.power) * AREA_RADIANCE_PER_WATT / area
    return LightFrame(m[:3, 3].copy(), u, v, n, np.ascontiguousarray(polygon), area, radiance,
                      disk, np.stack([half_x, half_y]))


def _lambert_sum(rx, ry, rz, nrm):
    """sum over polygon edges of theta * (a x b) . n / |a x b| for corner vectors r (K, N)
    per component (corners counter-clockwise about the light's normal), N points."""
    bx, by, bz = np.roll(rx, -1, axis=0), np.roll(ry, -1, axis=0), np.roll(rz, -1, axis=0)
    cx = ry * bz - rz * by
    cy = rz * bx - rx * bz
    cz = rx * by - ry * bx
    sin = np.sqrt(cx * cx + cy * cy + cz * cz)
    theta = np.arctan2(sin, rx * bx + ry * by + rz * bz)
    cn = cx * nrm[:, 0] + cy * nrm[:, 1] + cz * nrm[:, 2]
    ok = sin > 0
    return (np.where(ok, theta * cn / np.where(ok, sin, 1.0), 0.0)).sum(axis=0)


def polygon_form_factor(points, normals, polygon):
    """Lambert's polygon formula: (1/pi) * integral of cos(theta) over the solid angle of
    ``polygon`` seen from each point, with the polygon first clipped to the point's upper
    hemisphere (so polygons partly below the horizon are exact).

    points, normals: (N, 3); polygon: (K, 3) world corners, counter-clockwise seen from the
    points (any other winding gives the negative). Returns (N,) float64 in [0, 1].

    Points that see every corner above their horizon (nearly all, usually) take the plain
    formula on (K, N) component arrays; only the others go through the clipping below.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, np.float64).reshape(-1, 3)
    poly = np.asarray(polygon, np.float64)
    ff = np.empty(len(p))
    # In chunks whose (K, chunk) temporaries stay in cache: 4x faster for a 16-gon.
    chunk = max(256, 32768 // len(poly))
    for start in range(0, len(p), chunk):
        q, n = p[start:start + chunk], nrm[start:start + chunk]
        rx = poly[:, 0:1] - q[:, 0]
        ry = poly[:, 1:2] - q[:, 1]
        rz = poly[:, 2:3] - q[:, 2]
        above = ((rx * n[:, 0] + ry * n[:, 1] + rz * n[:, 2]) >= 0).all(axis=0)
        out = ff[start:start + chunk]
        if above.all():
            out[:] = -_lambert_sum(rx, ry, rz, n) / (2 * math.pi)
        else:
            out[above] = -_lambert_sum(rx[:, above], ry[:, above], rz[:, above],
                                       n[above]) / (2 * math.pi)
            out[~above] = _clipped_form_factor(q[~above], n[~above], poly)
    return np.clip(ff, 0.0, 1.0)


def _clipped_form_factor(p, nrm, polygon):
    """polygon_form_factor for points that see part of the polygon below their horizon."""
    r = np.asarray(polygon, np.float64)[None, :, :] - p[:, None, :]  # (N, K, 3)
    k = r.shape[1]
    d = np.einsum('nkc,nc->nk', r, nrm)
    r1, d1 = np.roll(r, -1, axis=1), np.roll(d, -1, axis=1)
    inside, inside1 = d >= 0, d1 >= 0
    cross = inside != inside1
    t = np.where(cross, d / np.where(cross, d - d1, 1.0), 0.0)
    # Sutherland-Hodgman against the tangent plane in fixed slots: slot 2i the corner i (if
    # above), slot 2i+1 where edge i crosses the plane. Empty slots repeat the previous kept
    # vertex, so they add zero-length edges, which contribute nothing.
    slots = np.empty((len(p), 2 * k, 3))
    slots[:, 0::2] = r
    slots[:, 1::2] = r + t[..., None] * (r1 - r)
    keep = np.empty((len(p), 2 * k), bool)
    keep[:, 0::2], keep[:, 1::2] = inside, cross
    idx = np.where(keep, np.arange(2 * k), -1)
    idx = np.maximum.accumulate(idx, axis=1)
    idx = np.where(idx < 0, idx[:, -1:], idx)  # leading empties repeat the last kept vertex
    none = idx[:, -1] < 0
    idx = np.maximum(idx, 0)
    a = np.take_along_axis(slots, idx[..., None], axis=1)
    b = np.roll(a, -1, axis=1)
    c = np.cross(a, b)
    sin = np.linalg.norm(c, axis=-1)
    theta = np.arctan2(sin, np.einsum('nkc,nkc->nk', a, b))
    term = np.where(sin > 0, theta * np.einsum('nkc,nc->nk', c, nrm) / np.where(sin > 0, sin, 1), 0)
    # Counter-clockwise about the emission normal n means clockwise seen from in front, hence -.
    ff = -term.sum(axis=1) / (2 * math.pi)
    return np.where(none, 0.0, ff)


def rect_irradiance(points, normals, light):
    """Exact unoccluded irradiance of a one-sided Lambertian area light, in docs/design.md units (Units)
    (what Cycles' DIFFUSE direct bake with colour off gives for a white light of colour 1).

    points, normals: (N, 3) world positions (metres) and unit normals; light: a scene.Light of
    kind 'AREA' (or a LightFrame). Rectangles are exact; disks and ellipses use the 16-gon of
    ``light_frame``. Points behind the light's plane get 0. Returns (N,) float32; multiply by
    the light's colour.
    """
    frame = light if isinstance(light, LightFrame) else light_frame(light)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if frame is None:
        return np.zeros(len(points), np.float32)
    front = (points - frame.centre) @ frame.n > 0
    ff = polygon_form_factor(points[front], np.asarray(normals, np.float64).reshape(-1, 3)[front],
                             frame.polygon)
    out = np.zeros(len(points), np.float32)
    out[front] = frame.radiance * ff
    return out
