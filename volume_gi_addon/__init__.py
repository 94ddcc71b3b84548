"""Volume GI engine: numpy + pyopencl, no bpy. See README.md for the techniques."""

from .engine import Engine
from .result import BakeResult
from .errors import VolumeGIError
from .scene import Light, SceneData, SceneObject, ViewCamera
from .settings import METHODS, BakeSettings

__all__ = ['BakeResult', 'BakeSettings', 'Engine', 'Light', 'METHODS', 'SceneData', 'SceneObject', 'ViewCamera', 'VolumeGIError']
