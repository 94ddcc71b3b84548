"""Frozen bake settings, built by the operator from ``scene.volume_gi`` (or by hand)."""

from dataclasses import dataclass, fields, replace

from .errors import VolumeGIError

METHODS = ('SKY', 'SLICES', 'VIEW_VOLUME')
QUALITIES = ('AUTO', 'CUSTOM')
SKY_MODELS = ('CONES', 'TRACED')
SLICES_MODELS = ('TRACED', 'SLICES')
RAY_PATTERNS = ('HAMMERSLEY', 'GRID')
SLICE_REFRESH = {'ALL': 1, 'HALF': 2, 'QUARTER': 4}  # share of the slices each bake redoes
VIEW_FILTERS = ('NONE', 'SPLAT')
VIEW_OUTSIDE = ('EXACT', 'CLAMP')
MAX_SKY_FILTER = 2.0  # beyond, the filter's support outgrows the neighbours kept
MAX_SHADOW_FILTER = 14.0  # texels (cl/slices.cl SPAN: the texels a lookup's filter may touch)
# Inclusive bounds of the integer settings that size a bake: validation, the memory check's
# search for a size that fits, and the Blender properties all read them here.
LIMITS = {'resolution': (8, 1024), 'steps': (1, 10), 'slice_count': (2, 512),
          'slice_resolution': (8, 2048), 'light_regions': (1, 4), 'view_slice_count': (2, 256),
          'view_resolution': (8, 4096), 'rays': (1, 256)}


@dataclass(frozen=True)
class BakeSettings:
    """All knobs of a bake. Distances marked 'voxels' are in units of the finest voxel size.

    method:         'SKY' (SDF sky light from the world), 'SLICES' (irradiance slices:
                    area lights with soft shadows) or 'VIEW_VOLUME' (many lights, unshadowed,
                    through a volume that follows the camera)
    quality:        'CUSTOM' bakes these settings as they are; 'AUTO' (the panel's default)
                    first chooses the sizes from the scene (quality.choose: the traced
                    sky's resolution and cones, the traced slices' rays) and reports why
    resolution:     voxels along the longest axis of the occluders' bounds
    sky_model:      SKY: 'TRACED' (the default: one ray per cone traced against the
                    triangles through a BVH to the scene's bounds, so enclosed spaces are
                    dark; chosen on the scene suite, docs/design.md) or 'CONES', the talk's
                    sum of SDF samples along a few cones (k, d0, steps, skew, cone angle and
                    the normal offset shape only it)
    k:              extinction per voxel of summed (SDF + d), the talk's k
    d0:             first sample distance along the skewed normal, voxels; then doubles
    steps:          samples per cone; sample i reads pyramid level i
    sky_skew:       bends traces toward +Z: N' = normalize(N + skew Z) (1 tilts a wall's 45 deg)
    cones:          cones over the hemisphere (TRACED: a ray along each cone's axis;
                    CONES: 1 traces N' only, the rest on a ring)
    sky_filter:     TRACED: width of the filter that averages each receiver's rays with
                    its neighbours' on its surface, as a multiple of the suite's choice
                    (docs/design.md, Filtered sky; 0: off, each receiver its own rays)
    cone_angle:     CONES: angle between N' and the outer cones, degrees
    normal_offset:  CONES: start each trace this far along N, voxels, against self-occlusion
    bleeding:       per-channel SDFs offset by albedo (fake bounce light)
    bleed_strength: SDF offset per unit albedo, voxels
    slices_model:   SLICES: 'TRACED' (the default: each receiver's way to each light point
                    traced against the triangles through a BVH; chosen on the scene suite,
                    docs/design.md) or 'SLICES', the talk's stack of slices carrying each
                    point's visibility from the light outward (slice count and resolution,
                    the shadow filter and the refresh shape only it)
    slice_count:    SLICES: slices per area light, parallel to it
    slice_resolution: SLICES: texels along the longer side of each slice
    rays:           SLICES: points on the light, one ray per texel and slice toward each and
                    one visibility bit per texel (rounded up to a multiple of the regions)
    light_regions:  SLICES: the light is split into n x n parts, each receiver weighing its
                    points by the share of the light each part gives it
    ray_pattern:    SLICES: 'HAMMERSLEY' (stratified within each region) or 'GRID' (a
                    regular grid, like the talk's block of rays); the same for every slice
    shadow_filter:  SLICES: box filter on the visibility lookup, texels (0: bilinear only)
    slice_refresh:  SLICES: 'ALL', or 'HALF' / 'QUARTER' of the slices per bake, the rest kept
                    from the previous bakes (the talk's demo updated a quarter per frame; for
                    a live preview: faster, with a short lag behind moving lights)
    trace_budget_ms: the traced models (SKY, SLICES): a bake traces the receivers whose
                    value went stale for about this long and the others keep their last
                    value, later bakes catching up (0: every stale one, as a full bake; the
                    live preview's budget per update)
    view_slice_count: VIEW_VOLUME: slices parallel to the image, evenly spaced in 1/z
    view_resolution:  VIEW_VOLUME: voxels across the image; the height follows the aspect
    view_filter:    VIEW_VOLUME: 'NONE', or 'SPLAT' to blur each light over a slice spacing
                    (less aliasing between few slices, a little less accuracy)
    view_outside:   VIEW_VOLUME: receivers outside the camera's view get the 'EXACT' sum
                    over lights, or 'CLAMP' the value at the nearest point of the volume
    memory_mb:      refuse volumes whose estimated memory exceeds this
    device:         '' for PoCL's CPU device, else a substring of an OpenCL device name
    """

    method: str = 'SKY'
    quality: str = 'CUSTOM'
    resolution: int = 96
    sky_model: str = 'TRACED'
    k: float = 0.06
    d0: float = 1.0
    steps: int = 7
    sky_skew: float = 0.3
    cones: int = 16
    sky_filter: float = 1.0
    cone_angle: float = 45.0
    normal_offset: float = 0.5
    bleeding: bool = False
    bleed_strength: float = 2.0
    slices_model: str = 'TRACED'
    slice_count: int = 64
    slice_resolution: int = 256
    rays: int = 32
    light_regions: int = 4
    ray_pattern: str = 'HAMMERSLEY'
    shadow_filter: float = 1.0
    slice_refresh: str = 'ALL'
    trace_budget_ms: float = 0.0
    view_slice_count: int = 16
    view_resolution: int = 160
    view_filter: str = 'NONE'
    view_outside: str = 'EXACT'
    memory_mb: int = 2048
    device: str = ''

    def __post_init__(self):
        if self.method not in METHODS:
            raise VolumeGIError(f"Unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        for name, (low, high) in LIMITS.items():
            if not low <= getattr(self, name) <= high:
                raise VolumeGIError(f"{name.replace('_', ' ').capitalize()} "
                                    f"{getattr(self, name)} is outside {low}..{high}")
        if self.quality not in QUALITIES:
            raise VolumeGIError(f"Quality must be one of {', '.join(QUALITIES)}")
        if self.sky_model not in SKY_MODELS:
            raise VolumeGIError(f"Sky model must be one of {', '.join(SKY_MODELS)}")
        if self.slices_model not in SLICES_MODELS:
            raise VolumeGIError(f"Slices model must be one of {', '.join(SLICES_MODELS)}")
        if self.ray_pattern not in RAY_PATTERNS or not 0 <= self.shadow_filter <= MAX_SHADOW_FILTER:
            raise VolumeGIError(f"Ray pattern must be one of {', '.join(RAY_PATTERNS)} and the "
                                f"shadow filter 0 to {MAX_SHADOW_FILTER} texels")
        if self.slice_refresh not in SLICE_REFRESH:
            raise VolumeGIError(f"Slice refresh must be one of {', '.join(SLICE_REFRESH)}")
        if self.view_filter not in VIEW_FILTERS or self.view_outside not in VIEW_OUTSIDE:
            raise VolumeGIError(f"View filter must be one of {VIEW_FILTERS} and the outside "
                                f"policy one of {VIEW_OUTSIDE}")
        if self.cones < 1:
            raise VolumeGIError("At least one cone is needed")
        if not 0 <= self.sky_filter <= MAX_SKY_FILTER:
            raise VolumeGIError(f"The sky filter must be 0 to {MAX_SKY_FILTER}")
        if not self.trace_budget_ms >= 0:
            raise VolumeGIError("The trace budget must not be negative")
        if self.d0 <= 0 or self.k < 0 or self.normal_offset < 0:
            raise VolumeGIError("d0 must be positive; k and the normal offset must not be negative")

    def replace(self, **changes):
        return replace(self, **changes)

    @classmethod
    def from_object(cls, props):
        """Copy every same-named attribute of ``props`` (e.g. a Blender PropertyGroup)."""
        return cls(**{f.name: getattr(props, f.name) for f in fields(cls) if hasattr(props, f.name)})
