"""Scene-level bake settings; names match volume_gi_addon.settings.BakeSettings field for field
(but the per-machine ones, which live in the preferences: ops/prefs.py)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..volume_gi_addon import BakeSettings
from ..volume_gi_addon.settings import LIMITS, MAX_SHADOW_FILTER, MAX_SKY_FILTER

# The engine's defaults are the one source: a property here only adds UI limits and text.
DEFAULT = BakeSettings()
# The live preview's trace budget per update (ms): chosen with bench/bench_preview.py for 20
# updates a second on its scenes (docs/design.md, Live preview). A bake's own is 0: all.
PREVIEW_BUDGET_MS = 20.0


def _sized(name):
    """Default and bounds of a setting that sizes a bake, from the engine's own."""
    return dict(default=getattr(DEFAULT, name), min=LIMITS[name][0], max=LIMITS[name][1])


class VolumeGILightSettings(bpy.types.PropertyGroup):
    """Hung on every Object as ``Object.volume_gi``; only lights read it."""

    use: BoolProperty(
        name="Use in Volume GI",
        description="Let this light contribute to Volume GI bakes that use lights",
        default=True,
    )


class VolumeGISceneSettings(bpy.types.PropertyGroup):
    method: EnumProperty(
        name="Method",
        description="How light is gathered",
        items=[('SKY', "Sky light (SDF)",
                "Occlusion of the world light traced through a signed distance volume"),
               ('SLICES', "Irradiance slices",
                "Direct light of area lights, with sharp and soft shadows from slices "
                "parallel to each light"),
               ('VIEW_VOLUME', "View volume",
                "Direct light of many point, spot and area lights, unshadowed, at a fixed cost "
                "through a volume that follows the scene camera")],
        default=DEFAULT.method,
    )
    quality: EnumProperty(
        name="Quality",
        description="Who sizes the bake: chosen from the scene, or the settings below",
        items=[('AUTO', "Auto", "Choose the resolution, cones and rays from the scene's size, "
                "its finest triangles and its receivers, no finer than it needs; the last "
                "bake says what was chosen and why"),
               ('CUSTOM', "Custom", "Bake the settings below as they are")],
        # Not the engine's: a script's BakeSettings bakes what it says; a user starts on Auto.
        default='AUTO',
    )
    resolution: IntProperty(
        name="Resolution",
        description="Voxels along the longest side of the scene's bounds",
        **_sized('resolution'), soft_min=32, soft_max=256,
    )
    sky_model: EnumProperty(
        name="Sky Model",
        description="How the sky's visibility is traced through the distance volume",
        items=[('TRACED', "Traced", "Rays traced against the triangles to the scene's bounds, "
                "one per cone over the hemisphere: closed rooms are dark and openings let the "
                "sky in"),
               ('CONES', "Cones (talk)", "The talk's sum of distance samples along a few "
                "cones near the surface: fast, an ambient-occlusion look; enclosed spaces "
                "come out too bright")],
        default=DEFAULT.sky_model,
    )
    k: FloatProperty(
        name="k",
        description="Extinction per voxel of the summed distances: higher gives darker, "
                    "tighter occlusion",
        default=DEFAULT.k, min=0.0, soft_max=1.0, step=1, precision=3,
    )
    d0: FloatProperty(
        name="First Distance",
        description="First sample distance along the normal, in voxels; each later sample "
                    "doubles it",
        default=DEFAULT.d0, min=0.01, soft_min=0.25, soft_max=4.0,
    )
    steps: IntProperty(
        name="Steps",
        description="Samples per cone; sample i reads blur level i, so more steps see "
                    "farther occluders",
        **_sized('steps'),
    )
    sky_skew: FloatProperty(
        name="Sky Skew",
        description="Bend traces from the surface normal toward +Z, where the sky is: the "
                    "trace axis is the normal plus this much of +Z (1 tilts a wall's by 45°)",
        default=DEFAULT.sky_skew, min=0.0, max=1.0, subtype='FACTOR',
    )
    cones: IntProperty(
        name="Cones",
        description="Cones over the hemisphere: more are smoother and more accurate, and "
                    "cost in proportion (the talk's model: 1 traces along the skewed normal "
                    "only)",
        default=DEFAULT.cones, min=1, soft_max=16, max=64,
    )
    sky_filter: FloatProperty(
        name="Filter",
        description="The traced model: average each point's rays with its neighbours' on "
                    "the same surface, over a width that shrinks near occluders (1: as "
                    "chosen on the scene suite; 0: off, each point its own rays, noisier)",
        default=DEFAULT.sky_filter, min=0.0, max=MAX_SKY_FILTER, subtype='FACTOR',
    )
    cone_angle: FloatProperty(
        name="Cone Angle",
        description="Angle between the skewed normal and the outer cones, in degrees",
        default=DEFAULT.cone_angle, min=0.0, max=90.0,
    )
    normal_offset: FloatProperty(
        name="Normal Offset",
        description="The talk's model: start each trace this far along the normal, in "
                    "voxels, so that a surface does not shadow itself",
        default=DEFAULT.normal_offset, min=0.0, soft_max=4.0,
    )
    bleeding: BoolProperty(
        name="Colour Bleeding",
        description="Tint occlusion by the albedo of nearby surfaces (fake bounce light)",
        default=DEFAULT.bleeding,
    )
    bleed_strength: FloatProperty(
        name="Bleed Strength",
        description="Distance offset per unit albedo, in voxels",
        default=DEFAULT.bleed_strength, min=0.0, soft_max=4.0,
    )
    slices_model: EnumProperty(
        name="Slices Model",
        description="How each receiver's view of an area light's points is found",
        items=[('TRACED', "Traced", "Each receiver's way to each point of the light traced "
                "against the triangles: exact shadows of the light's points, contact and "
                "self-shadowing included"),
               ('SLICES', "Slices (talk)", "The talk's stack of slices parallel to the light, "
                "visibility carried from slice to slice: a fixed cost per light whatever the "
                "receivers, and a partial refresh for the live preview; shadows within a few "
                "texels of their casters are approximate")],
        default=DEFAULT.slices_model,
    )
    slice_count: IntProperty(
        name="Slices",
        description="The stack's slices per area light, parallel to it: each vertex's way "
                    "to the light is traced exactly for one slice spacing, so fewer slices "
                    "trace farther (truer, more work per vertex) and more read more of the "
                    "stack",
        **_sized('slice_count'), soft_max=128,
    )
    slice_resolution: IntProperty(
        name="Slice Resolution",
        description="Texels along each slice's longer side: more give sharper contact shadows",
        **_sized('slice_resolution'), soft_min=32, soft_max=512,
    )
    rays: IntProperty(
        name="Rays",
        description="Points on the light, each seen or not from every vertex (and, with "
                    "the stack, from every texel of every slice): more give smoother "
                    "penumbrae, at more time (and the stack's memory)",
        **_sized('rays'), soft_max=64,
    )
    light_regions: IntProperty(
        name="Light Regions",
        description="Split each area light into n x n parts, each receiver weighing the "
                    "points of each by the light that part gives it: more follow shadow edges "
                    "near the light more closely",
        **_sized('light_regions'),
    )
    ray_pattern: EnumProperty(
        name="Ray Pattern",
        description="Where each texel's rays meet the light; both patterns are fixed, so "
                    "bakes never flicker",
        items=[('HAMMERSLEY', "Stratified", "Hammersley points in each region"),
               ('GRID', "Grid", "A regular grid in each region, as the talk's block of rays")],
        default=DEFAULT.ray_pattern,
    )
    shadow_filter: FloatProperty(
        name="Shadow Filter",
        description="Box filter over this many texels when reading the slices: hides texel "
                    "steps along hard shadow edges, softens contact shadows",
        default=DEFAULT.shadow_filter, min=0.0, max=MAX_SHADOW_FILTER, soft_max=4.0,
    )
    slice_refresh: EnumProperty(
        name="Preview Refresh",
        description="Share of the slices the live preview redoes per update (the Bake button "
                    "always redoes all of them)",
        items=[('ALL', "All", "Every update redoes every slice"),
               ('HALF', "Half", "Every other slice per update: faster, shadows lag a little"),
               ('QUARTER', "Quarter", "A quarter of the slices per update, as the talk's demo "
                "did: fastest, shadows lag behind moving lights")],
        default=DEFAULT.slice_refresh,
    )
    preview_budget_ms: FloatProperty(
        name="Preview Budget (ms)",
        description="How long each live-preview update may trace (the traced sky and slices): "
                    "after a change the vertices are re-traced a share per update, spread "
                    "over the scene, the others keeping their last shadow until later updates "
                    "catch up. 0 re-traces every vertex each update; the Bake button always "
                    "does",
        default=PREVIEW_BUDGET_MS, min=0.0, soft_max=200.0,
    )
    view_slice_count: IntProperty(
        name="View Slices",
        description="Slices parallel to the camera's image, evenly spaced in 1/depth",
        **_sized('view_slice_count'), soft_max=64,
    )
    view_resolution: IntProperty(
        name="View Resolution",
        description="Voxels across the image; the height follows the camera's aspect",
        **_sized('view_resolution'), soft_min=32, soft_max=640,
    )
    view_filter: EnumProperty(
        name="Filter",
        description="Filtering against aliasing between the few slices",
        items=[('NONE', "None", "Sample each light at the slices as it is"),
               ('SPLAT', "Blur at Splat", "Spread each light over a slice spacing in depth: "
                "steadier as lights move, slightly less accurate")],
        default=DEFAULT.view_filter,
    )
    view_outside: EnumProperty(
        name="Outside View",
        description="What receivers outside the camera's view get",
        items=[('EXACT', "Exact", "The exact unshadowed sum over the lights (slower)"),
               ('CLAMP', "Clamp", "The volume's value at its nearest point")],
        default=DEFAULT.view_outside,
    )
    target: EnumProperty(
        name="Bake To",
        description="Where the baked light is stored",
        items=[('VERTEX_COLORS', "Vertex Colors", "A colour attribute of each mesh: one value "
                "per vertex or face corner"),
               ('IMAGE_TEXTURES', "Image Textures", "An image per object through its UV map "
                "(or the image of each material's active Image Texture node, as Cycles)")],
        default='VERTEX_COLORS',
    )
    image_size: IntProperty(
        name="Image Size",
        description="Width and height of the images Volume GI makes, in pixels (a material's "
                    "own image keeps its size)",
        default=1024, min=16, max=8192, soft_max=4096,
    )
    margin: IntProperty(
        name="Margin",
        description="Pixels filled around each UV island from its edge, so filtering and "
                    "mipmaps do not bleed in the background",
        default=16, min=0, max=64, subtype='PIXEL',
    )
    uv_map: StringProperty(
        name="UV Map",
        description="UV map to bake through; empty uses each mesh's active render UV map",
        default="",
    )
    save_images: EnumProperty(
        name="Save Images",
        description="Also write the baked images beside the .blend, in a volume_gi folder",
        items=[('NONE', "Don't Save", "Keep the images in the .blend only (pack or save them "
                "before closing)"),
               ('OPEN_EXR', "OpenEXR", "32-bit float: the light as it is"),
               ('PNG', "PNG 16-bit", "sRGB encoded, light above 1 clipped")],
        default='NONE',
    )
    domain: EnumProperty(
        name="Domain",
        description="Where the attribute stores the light",
        items=[('POINT', "Vertex", "One value per vertex: the mean of its face corners, as a "
                "Cycles vertex bake gives"),
               ('CORNER', "Face Corner", "One value per face corner, each lit with its own "
                "shading normal: hard edges stay hard")],
        default='POINT',
    )
    attribute_name: StringProperty(
        name="Attribute",
        description="Colour attribute (per vertex) that receives the baked light",
        default="VolumeGI",
    )
    overwrite_attribute: BoolProperty(
        name="Overwrite",
        description="Bake into a colour attribute or image of that name that Volume GI did "
                    "not make (its colours are lost); UV maps and other attributes are never "
                    "replaced",
        default=False,
    )
    only_selected_lights: BoolProperty(
        name="Only Selected Lights",
        description="Use only the selected lights (that are also enabled for Volume GI)",
        default=False,
    )
    show_overlay: BoolProperty(
        name="Show Volumes",
        description="Draw the last bake's volumes in the 3D Viewport: the sky's voxel grid, "
                    "each area light's slices (or, traced, its regions), the view volume's "
                    "slices",
        default=False,
    )
    only_selected: BoolProperty(
        name="Only Selected",
        description="Bake only the selected meshes; every visible object still occludes",
        default=False,
    )
