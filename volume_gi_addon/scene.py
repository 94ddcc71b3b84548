"""Plain-array description of a scene, as captured from Blender (or made by hand in tests).

Everything is in Blender world space: Z up, metres. Colours are linear RGB.
"""

from dataclasses import dataclass, field

import numpy as np

from .errors import VolumeGIError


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
    name: str = ''


@dataclass(frozen=True)
class SceneData:
    """Occluders, receivers, lights and world of one bake.

    triangles:        (T, 3, 3) float32, world-space corners of every occluding triangle
    triangle_albedo:  (T, 3) float32, linear diffuse albedo of each triangle
    receiver_points:  (N, 3) float32, world-space points to bake (mesh vertices)
    receiver_normals: (N, 3) float32, unit world-space normals of those points
    world_color:      (3,) linear RGB of a uniform world; world_strength scales it
    """

    triangles: np.ndarray
    triangle_albedo: np.ndarray
    receiver_points: np.ndarray
    receiver_normals: np.ndarray
    lights: tuple = ()
    world_color: tuple = (1.0, 1.0, 1.0)
    world_strength: float = 1.0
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
        if not np.isfinite(points).all() or not np.isfinite(normals).all():
            raise VolumeGIError("Receiver positions or normals contain NaN or infinite values")
        if not np.isfinite(tris).all():
            bad = int((~np.isfinite(tris).reshape(len(tris), -1).all(axis=1)).sum())
            raise VolumeGIError(f"{bad} triangles have NaN or infinite coordinates; "
                                "fix or delete those vertices")
        # Zero-area faces occlude nothing and have no normal: drop them here, once.
        cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        keep = np.einsum('ij,ij->i', cross, cross) > 0.0
        tris, albedo = tris[keep], albedo[keep]
        if len(tris) == 0:
            raise VolumeGIError("The scene has no mesh faces with area to occlude light")
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.where(length > 0, normals / np.maximum(length, 1e-30), [0.0, 0.0, 1.0])
        return SceneData(tris, np.clip(albedo, 0.0, 1.0), points, normals.astype(np.float32),
                         tuple(self.lights), tuple(float(c) for c in self.world_color),
                         float(self.world_strength), dict(self.extra, dropped_faces=int((~keep).sum())))
