"""Plain-array description of a scene, as captured from Blender (or made by hand in tests).

Everything is in Blender world space: Z up, metres. Colours are linear RGB.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import VolumeGIError


MAX_COORDINATE = 1e7  # metres: past this, float32 steps are over a metre


def coordinate_problem(array):
    """'' when every coordinate in ``array`` is finite and within MAX_COORDINATE of the
    origin, else what is wrong (for an error message)."""
    a = np.asarray(array)
    if not np.isfinite(a).all():
        return "NaN or infinite coordinates"
    if a.size and float(np.abs(a).max()) > MAX_COORDINATE:
        return f"coordinates over {MAX_COORDINATE:g} m from the origin"
    return ''


@dataclass(frozen=True)
class Light:
    """One light. ``matrix`` is its 4x4 world matrix; the light shines along its local -Z."""

    kind: str  # 'POINT', 'SPOT', 'SUN' or 'AREA'
    matrix: np.ndarray  # (4, 4) float64
    color: tuple  # linear RGB
    power: float  # watts for point/spot/area, W/m^2 (irradiance) for sun
    radius: float = 0.0  # point/spot soft radius, metres
    size: tuple = (0.0, 0.0)  # area light extent along local X and Y, metres
    shape: str = 'SQUARE'  # area: 'SQUARE', 'RECTANGLE', 'DISK', 'ELLIPSE'
    spot_size: float = 0.0  # full cone angle, radians
    spot_blend: float = 0.0
    angle: float = 0.0  # sun: angular diameter of its disc, radians
    name: str = ''

    @property
    def toward(self):
        """(3,) float64 unit world vector against the light's direction (toward a sun)."""
        d = np.asarray(self.matrix, np.float64)[:3, 2]
        return d / max(np.linalg.norm(d), 1e-30)


def sun_irradiance(normals, suns):
    """(N, 3) float32 exact value of sun lights: strength S W/m^2 gives S/pi on a facing
    surface (Cycles' diffuse bake, colour off); normals (N, 3) unit world vectors."""
    out = np.zeros((len(normals), 3), np.float64)
    for sun in suns:
        facing = np.maximum(np.asarray(normals, np.float64) @ sun.toward, 0.0)
        out += facing[:, None] * (sun.power / math.pi) * np.asarray(sun.color, np.float64)
    return out.astype(np.float32)


def equirect_directions(rows, columns):
    """Unit directions (rows * columns, 3) of the texel centres of an equirectangular map
    in Blender's layout (row 0 at the bottom, the nadir; u = 1/2 - atan2(y, x) / 2 pi
    across, v = 1 - acos(z) / pi up), and each texel's solid angle (rows * columns,)."""
    v = (np.arange(rows) + 0.5) / rows
    u = (np.arange(columns) + 0.5) / columns
    theta = (1.0 - v)[:, None] * math.pi  # from the zenith
    phi = (0.5 - u)[None, :] * 2 * math.pi
    sin = np.sin(theta)
    dirs = np.stack(np.broadcast_arrays(sin * np.cos(phi), sin * np.sin(phi), np.cos(theta)),
                    axis=-1).reshape(-1, 3)
    area = np.broadcast_to(sin * (math.pi / rows) * (2 * math.pi / columns),
                           (rows, columns)).reshape(-1)
    return dirs, area


MAP_COLUMNS = 64  # a world map is kept at most this wide (and half as high): 5.6 deg texels


def shrink_equirect(image, columns=MAP_COLUMNS):
    """An (H, W, 3) equirectangular image box-averaged to at most ``columns`` x
    ``columns`` / 2 texels (float32); smaller images are returned as they are."""
    image = np.asarray(image, np.float32)
    rows_in, columns_in = image.shape[:2]
    rows, columns = min(rows_in, max(columns // 2, 1)), min(columns_in, columns)
    for axis, n_in, n in ((1, columns_in, columns), (0, rows_in, rows)):
        edges = (np.arange(n) * n_in) // n
        counts = np.diff(np.append(edges, n_in)).astype(np.float32)
        shape = [1, 1, 1]
        shape[axis] = n
        image = np.add.reduceat(image, edges, axis=axis) / counts.reshape(shape)
    return image.astype(np.float32)


def equirect_mean(world_map):
    """(3,) mean radiance of an equirectangular map over the sphere (by solid angle)."""
    rows, columns = world_map.shape[:2]
    _, area = equirect_directions(rows, columns)
    return (np.asarray(world_map, np.float64).reshape(-1, 3) * area[:, None]).sum(0) / area.sum()


@dataclass(frozen=True, eq=False)
class ViewCamera:
    """A perspective camera, independent of Blender.

    matrix: (4, 4) world matrix with Blender's camera convention: looks down its local -Z,
            +Y up, +X right (scale is ignored).
    fov:    horizontal full field of view, radians.
    aspect: image width / height.
    """

    matrix: np.ndarray
    fov: float = math.radians(39.6)  # Blender's default 50 mm lens on a 36 mm sensor
    aspect: float = 16 / 9

    @classmethod
    def from_lens(cls, matrix, lens_mm=50.0, sensor_width_mm=36.0, aspect=16 / 9):
        """Blender's focal length and sensor width (sensor fit horizontal)."""
        return cls(np.asarray(matrix, np.float64), 2 * math.atan(sensor_width_mm / (2 * lens_mm)),
                   aspect)

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), fov=math.radians(39.6), aspect=16 / 9):
        """A camera at ``eye`` looking at ``target`` with ``up`` roughly up the image."""
        eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        if np.linalg.norm(right) < 1e-9:
            right = np.cross((0.0, 1.0, 0.0), back)
        right /= np.linalg.norm(right)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, eye
        return cls(m, float(fov), float(aspect))

    @property
    def tangents(self):
        """(tan of half the horizontal fov, tan of half the vertical fov)."""
        tx = math.tan(0.5 * self.fov)
        return tx, tx / self.aspect

    def view_matrix(self):
        """(4, 4) float64 world -> camera matrix of the camera's rigid part."""
        m = np.asarray(self.matrix, np.float64)
        q, r = np.linalg.qr(m[:3, :3])
        q = q * np.sign(np.diag(r))  # QR's columns may come out negated: keep the axes' sense
        out = np.eye(4)
        out[:3, :3] = q.T
        out[:3, 3] = -q.T @ m[:3, 3]
        return out

    def project(self, points):
        """Camera-space depth z (metres, positive in front) and image coordinates u, v in
        [-1, 1] across the image, for (N, 3) world points. Returns three (N,) arrays."""
        v = self.view_matrix()
        p = np.asarray(points, np.float64) @ v[:3, :3].T + v[:3, 3]
        z = -p[:, 2]
        tx, ty = self.tangents
        with np.errstate(divide='ignore', invalid='ignore'):
            return z, p[:, 0] / (z * tx), p[:, 1] / (z * ty)


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object's triangles in SceneData.triangles, for what is kept in the object's own
    space (the sky's solids: docs/design.md, Covered receivers): ``start`` and ``count``
    index the triangles, ``matrix`` (4, 4) maps its own space to the world, and ``key``
    names its geometry in its own space (equal keys: the same mesh, as instances share)."""

    start: int
    count: int
    matrix: np.ndarray
    key: str


@dataclass(frozen=True)
class SceneData:
    """Occluders, receivers, lights and world of one bake.

    triangles:        (T, 3, 3) float32, world-space corners of every occluding triangle
    triangle_albedo:  (T, 3) float32, linear diffuse albedo of each triangle
    receiver_points:  (N, 3) float32, world-space points to bake (mesh vertices)
    receiver_normals: (N, 3) float32, unit world-space normals of those points
    world_color:      (3,) linear RGB of a uniform world (of a mapped one: its mean, which
                      validated() sets); world_strength scales it
    world_map:        None, or the world's radiance per unit strength as an (H, W, 3)
                      float32 equirectangular map (equirect_directions' layout; validated()
                      shrinks it to at most MAP_COLUMNS wide)
    camera:           the ViewCamera a view-aligned volume follows, or None
    objects:          SceneObjects that partition the triangles in order, or () for one
                      object of them all in world space; what is kept per object follows
                      a rigid object without being made again
    extra:            notes of the capture (e.g. 'camera_note': why there is no camera)
    """

    triangles: np.ndarray
    triangle_albedo: np.ndarray
    receiver_points: np.ndarray
    receiver_normals: np.ndarray
    lights: tuple = ()
    world_color: tuple = (1.0, 1.0, 1.0)
    world_strength: float = 1.0
    camera: ViewCamera = None
    world_map: np.ndarray = None
    objects: tuple = ()
    extra: dict = field(default_factory=dict, compare=False)

    def validated(self):
        """Return a copy with contiguous float32 arrays and degenerate triangles dropped.

        Raises VolumeGIError for input no bake can use: no triangles, no receivers, NaN or
        infinite coordinates, mismatched shapes.
        """
        tris = np.ascontiguousarray(self.triangles, dtype=np.float32).reshape(-1, 3, 3)
        albedo = np.ascontiguousarray(self.triangle_albedo, dtype=np.float32).reshape(-1, 3)
        points = np.ascontiguousarray(self.receiver_points, dtype=np.float32).reshape(-1, 3)
        normals = np.ascontiguousarray(self.receiver_normals, dtype=np.float32).reshape(-1, 3)
        if len(albedo) != len(tris):
            raise VolumeGIError(f"{len(tris)} triangles but {len(albedo)} albedo rows")
        if len(normals) != len(points):
            raise VolumeGIError(f"{len(points)} receiver points but {len(normals)} normals")
        if len(points) == 0:
            raise VolumeGIError("Nothing to bake: no mesh vertices to receive light")
        problem = coordinate_problem(points) or (
            '' if np.isfinite(normals).all() else 'NaN or infinite values')
        if problem:
            raise VolumeGIError(f"Receiver positions or normals have {problem}")
        problem = coordinate_problem(tris)
        if problem:
            flat = tris.reshape(len(tris), -1)
            bad = int((~(np.abs(flat) <= MAX_COORDINATE).all(axis=1)).sum())
            raise VolumeGIError(f"{bad} triangles have {problem}; fix or delete those vertices")
        # Zero-area faces occlude nothing and have no normal: drop them here, once.
        cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        keep = np.einsum('ij,ij->i', cross, cross) > 0.0
        objects = _kept_objects(self.objects, keep)
        tris, albedo = tris[keep], albedo[keep]
        if len(tris) == 0:
            raise VolumeGIError("The scene has no mesh faces with area to occlude light")
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.where(length > 0, normals / np.maximum(length, 1e-30), [0.0, 0.0, 1.0])
        world_map, world_color = self.world_map, tuple(float(c) for c in self.world_color)
        if world_map is not None:
            world_map = np.asarray(world_map, dtype=np.float32)
            if world_map.ndim != 3 or world_map.shape[2] != 3 or min(world_map.shape[:2]) < 1:
                raise VolumeGIError(f"The world map must be (rows, columns, 3), not "
                                    f"{world_map.shape}")
            if not np.isfinite(world_map).all() or world_map.min() < 0:
                raise VolumeGIError("The world map has negative, NaN or infinite values")
            world_map = shrink_equirect(world_map)
            world_color = tuple(float(c) for c in equirect_mean(world_map))
        return SceneData(tris, np.clip(albedo, 0.0, 1.0), points, normals.astype(np.float32),
                         tuple(self.lights), world_color, float(self.world_strength),
                         self.camera, world_map, objects,
                         dict(self.extra, dropped_faces=int((~keep).sum())))


def _kept_objects(objects, keep):
    """``objects`` (SceneObjects over the triangles) once only the triangles ``keep`` (a
    boolean mask) remain, those left with none dropped; () when one of the others has no
    inverse (a flattened object: then nothing is kept per object). Raises VolumeGIError
    unless they partition the triangles in order."""
    if not objects:
        return ()
    starts = np.array([o.start for o in objects])
    counts = np.array([o.count for o in objects])
    if (starts[0] != 0 or np.any(counts < 0) or np.any(starts[1:] != (starts + counts)[:-1])
            or starts[-1] + counts[-1] != len(keep)):
        raise VolumeGIError(f"The {len(objects)} objects do not cover the {len(keep)} "
                            "triangles in order")
    before = np.concatenate([[0], np.cumsum(keep)])
    out = []
    for o, start, count in zip(objects, starts, counts):
        m = np.asarray(o.matrix, np.float64)
        if m.shape != (4, 4):
            raise VolumeGIError(f"An object's matrix is {m.shape}, not 4 x 4 ({o.key})")
        left = int(before[start + count] - before[start])
        if not left:
            continue
        if not np.isfinite(m).all() or not np.linalg.cond(m[:3, :3]) < 1e12:
            return ()
        out.append(SceneObject(int(before[start]), left, m, str(o.key)))
    return tuple(out)
