"""Bake into image textures: every texel of each receiving mesh's UV map is a receiver, lit by
the same engine as vertices (volume_gi_addon.texels), and the images are written all or
nothing (docs/design.md, Image textures).

Where the light goes follows Cycles: the faces of a material whose active node is an Image
Texture with an image bake into that image (meshes and materials may share one, an atlas);
the other faces into an image Volume GI makes for the object, named after it and the method.
"""

import os
from typing import NamedTuple

import bpy
import numpy as np

from ..volume_gi_addon import VolumeGIError
from ..volume_gi_addon.texels import dilate, rasterise

# Image ID property: set on the images Volume GI made (a later bake may resize and refill
# them; an image of that name it did not make is refused).
IMAGE_MARK = 'volume_gi_image'
SUFFIX = {'SKY': 'Sky', 'SLICES': 'Slices', 'VIEW_VOLUME': 'View'}
SAVE_FORMATS = {'OPEN_EXR': ('.exr', '32'), 'PNG': ('.png', '16')}


class Part(NamedTuple):
    """Triangles ``triangles`` of receiver ``receiver`` (a capture's ReceiverSlice index)
    with corner UVs ``uv`` (T, 3, 2)."""

    receiver: int
    triangles: np.ndarray
    uv: np.ndarray


class Target(NamedTuple):
    """One image to bake: ``image`` the user's (an active Image Texture node's), or None for
    one Volume GI makes or refills, named ``name``; ``parts`` the triangles baked into it."""

    image: object
    name: str
    width: int
    height: int
    parts: list


def uv_layer(mesh, name=''):
    """The UV map ``name`` of ``mesh``, or without a name the one it renders with; None if
    it has none of that name (or no UV map at all)."""
    if name:
        return mesh.uv_layers.get(name)
    for layer in mesh.uv_layers:
        if layer.active_render:
            return layer
    return mesh.uv_layers.active


def active_image(material):
    """The image of ``material``'s active node when that is an Image Texture (the image a
    Cycles bake writes), else None."""
    tree = getattr(material, 'node_tree', None)
    node = tree.nodes.active if tree is not None else None
    if node is not None and node.bl_idname == 'ShaderNodeTexImage':
        return node.image
    return None


def image_name(obj, method):
    return f"{obj.name}_VolumeGI_{SUFFIX[method]}"


def _corner_uvs(layer, loops):
    data = np.empty(len(layer.uv) * 2, np.float32)
    layer.uv.foreach_get('vector', data)
    return data.reshape(-1, 2)[loops]


def plan(captured, props, method):
    """The Targets of an image bake of ``captured`` (made with surfaces) with ``props``
    (scene.volume_gi). Raises VolumeGIError, before anything is written, for meshes without
    the UV map, an unsaved file when images are to be saved, or an image of Volume GI's name
    that it did not make (unless Overwrite)."""
    missing = [r.object.name for r in captured.receivers if uv_layer(r.object.data,
                                                                     props.uv_map) is None]
    if missing:
        which = f"UV map '{props.uv_map}'" if props.uv_map else "UV map"
        raise VolumeGIError(
            f"{len(missing)} meshes have no {which}: {', '.join(missing[:5])}"
            f"{' ...' if len(missing) > 5 else ''}. Unwrap them (UV > Lightmap Pack, or the "
            "Add Lightmap UVs button) or bake to vertex colours")
    if props.save_images != 'NONE' and not bpy.data.filepath:
        raise VolumeGIError("Save the .blend file first: baked images are saved beside it")
    targets = {}
    for index, receiver in enumerate(captured.receivers):
        obj, surface = receiver.object, receiver.surface
        uv = _corner_uvs(uv_layer(obj.data, props.uv_map), surface.loops)
        images = [active_image(slot.material) for slot in obj.material_slots] or [None]
        names = [image.name if image is not None else image_name(obj, method)
                 for image in images]
        slot = np.clip(surface.material, 0, len(images) - 1)
        for name in sorted({names[i] for i in np.unique(slot)}):
            same = [i for i in range(len(images)) if names[i] == name]
            if name not in targets:
                targets[name] = _target(images[same[0]], name, props)
            faces = np.flatnonzero(np.isin(slot, same))
            targets[name].parts.append(Part(index, faces, uv[faces]))
    return list(targets.values())


def _target(image, name, props):
    if image is not None:
        width, height = image.size
        if not width or not height:
            raise VolumeGIError(f"Image '{image.name}' has no pixels (a missing file?)")
        return Target(image, name, int(width), int(height), [])
    existing = bpy.data.images.get(name)
    if existing is not None and not existing.get(IMAGE_MARK) and not props.overwrite_attribute:
        raise VolumeGIError(f"An image '{name}' exists that Volume GI did not make; rename it, "
                            "or tick Overwrite to replace its pixels")
    return Target(None, name, props.image_size, props.image_size, [])


class Texelled(NamedTuple):
    """The receivers of one Target: its Texels per part, concatenated in part order."""

    target: Target
    texels: list

    @property
    def count(self):
        return sum(len(t.texel) for t in self.texels)


def receivers(engine, captured, targets):
    """((M, 3) world points, (M, 3) unit normals, [Texelled]) of every texel of ``targets``.
    Raises VolumeGIError when no texel is touched (UVs outside the image, or with no area)."""
    points, normals, out = [], [], []
    for target in targets:
        texels = []
        for part in target.parts:
            surface = captured.receivers[part.receiver].surface
            t = rasterise(engine, part.uv, target.width, target.height)
            texels.append(t)
            points.append(t.interpolate(surface.points[part.triangles]))
            n = t.interpolate(surface.normals[part.triangles])
            normals.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30))
        out.append(Texelled(target, texels))
    if not sum(item.count for item in out):
        raise VolumeGIError("No texel lies on a face: the UV maps are outside the 0-1 square "
                            "or have no area")
    return np.concatenate(points), np.concatenate(normals), out


def _overlap_warning(item):
    """A warning when faces share texels, within a part or between the parts of one image."""
    inside = sum(t.overlapping for t in item.texels)
    if len(item.texels) > 1:
        texel = np.concatenate([t.texel for t in item.texels])
        inside += len(texel) - len(np.unique(texel))
    if not inside:
        return ''
    return (f"Image '{item.target.name}': {inside} texels lie on more than one face "
            "(overlapping UVs); each takes one of them. Lightmap Pack gives every face its own")


def _to_srgb(linear):
    linear = np.clip(linear, 0.0, 1.0)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


class _SavedImage:
    """What an image bake may change on an image it did not make now, to put back: its size,
    pixels, mark, file path and source, and colour space."""

    def __init__(self, image):
        self.image = image
        self.size = tuple(image.size)
        self.pixels = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(self.pixels)
        self.mark = image.get(IMAGE_MARK)
        self.filepath, self.source = image.filepath_raw, image.source
        self.colorspace = image.colorspace_settings.name

    def restore(self):
        image = self.image
        if image.source != self.source or image.filepath_raw != self.filepath:
            image.filepath_raw, image.source = self.filepath, self.source
        if image.colorspace_settings.name != self.colorspace:
            image.colorspace_settings.name = self.colorspace
        if tuple(image.size) != self.size:
            image.scale(*self.size)
        image.pixels.foreach_set(self.pixels)
        if image.packed_file is not None:
            image.pack()
        if self.mark is None:
            image.pop(IMAGE_MARK, None)
        image.update()


def _image(target, made, saved):
    """The bpy image ``target`` bakes into, made or resized now if need be."""
    image = target.image or bpy.data.images.get(target.name)
    if image is None:
        image = bpy.data.images.new(target.name, target.width, target.height, alpha=True,
                                    float_buffer=True)
        image[IMAGE_MARK] = True
        image.use_fake_user = True  # no material uses it yet: a saved .blend would drop it
        image.file_format = 'OPEN_EXR'  # what it is packed as
        made.append(image)
        return image
    saved.append(_SavedImage(image))
    if tuple(image.size) != (target.width, target.height):
        image.scale(target.width, target.height)
    if target.image is None:  # Volume GI's name, replaced with Overwrite: its image from now on
        image[IMAGE_MARK] = True
    return image


def write_images(engine, texelled, colors, margin, save='NONE', scene=None):
    """Write ``colors`` (M, 3, the order of ``receivers``) into the images, each texel the
    light of its sample point and ``margin`` rings around the islands filled from them; texels
    farther out keep what they held (a new image's are transparent black). With ``save``
    ('OPEN_EXR' or 'PNG') each image Volume GI makes is saved beside the .blend and becomes
    that file; without, they are packed into the .blend. A material's own image is left for
    its owner to save, as Cycles leaves it (or repacked, if it was packed). All
    or nothing: on any failure every image is put back and no file is left written. Returns
    the warnings."""
    warnings, made, saved, files = [], [], [], []
    start = 0
    try:
        for item in texelled:
            target = item.target
            image = _image(target, made, saved)
            w, h = target.width, target.height
            rgba = np.zeros(w * h * 4, np.float32)
            if image not in made:
                image.pixels.foreach_get(rgba)
            rgba = rgba.reshape(h, w, 4)
            baked = np.zeros((h, w, 4), np.float32)
            filled = np.zeros(h * w, bool)
            for t in item.texels:
                rows = colors[start:start + len(t.texel)]
                start += len(t.texel)
                baked.reshape(-1, 4)[t.texel] = np.column_stack([rows, np.ones(len(rows))])
                filled[t.texel] = True
            baked, filled = dilate(engine, baked, filled.reshape(h, w), margin)
            if not image.is_float:
                if image.colorspace_settings.name == 'sRGB':
                    baked[..., :3] = _to_srgb(baked[..., :3])
                if (baked[filled][:, :3] > 1).any():
                    warnings.append(f"Image '{image.name}' holds 8 bits per channel: light "
                                    "above 1 was clipped; bake into a 32-bit float image")
            rgba[filled] = baked[filled]
            image.pixels.foreach_set(rgba.ravel())
            image.update()
            warning = _overlap_warning(item)
            if warning:
                warnings.append(warning)
            if save != 'NONE' and target.image is None:
                _save(image, save, scene, files)
            elif target.image is None or image.packed_file is not None:
                image.pack()  # the light is kept in the .blend
    except BaseException:
        for item in reversed(saved):
            item.restore()
        for image in made:
            bpy.data.images.remove(image)
        for path, before in reversed(files):
            _put_back(path, before)
        raise
    return warnings


def _put_back(path, before):
    """Undo a save: the file's old bytes, or no file when there was none (and no folder, when
    the bake made it: ``before`` is 'folder')."""
    if before == 'folder':
        if os.path.isdir(path) and not os.listdir(path):
            os.rmdir(path)
    elif before is None:
        if os.path.exists(path):
            os.remove(path)
    else:
        with open(path, 'wb') as f:
            f.write(before)


def _save(image, file_format, scene, files):
    """Save ``image`` as //volume_gi/<name>.exr (32-bit float) or .png (16-bit, sRGB encoded,
    no view transform) beside the .blend and make the image that file; (path, its bytes
    before or None) is added to ``files``."""
    extension, depth = SAVE_FORMATS[file_format]
    relative = f"//volume_gi/{bpy.path.clean_name(image.name)}{extension}"
    path = bpy.path.abspath(relative)
    before = None
    if os.path.exists(path):
        with open(path, 'rb') as f:
            before = f.read()
    files.append((path, before))
    settings = scene.render.image_settings
    kept = {name: getattr(settings, name) for name in ('file_format', 'color_depth',
                                                       'color_mode', 'color_management')}
    view = settings.view_settings.view_transform
    try:
        if not os.path.isdir(os.path.dirname(path)):
            os.makedirs(os.path.dirname(path))
            files.insert(0, (os.path.dirname(path), 'folder'))  # put back last
        settings.file_format, settings.color_mode = file_format, 'RGBA'
        settings.color_depth = depth
        if file_format == 'PNG':
            settings.color_management = 'OVERRIDE'
            settings.view_settings.view_transform = 'Standard'
        image.save_render(path, scene=scene)
    except (OSError, RuntimeError) as error:
        raise VolumeGIError(f"Could not save image '{image.name}' to {path}: {error}") from error
    finally:
        settings.view_settings.view_transform = view
        for name, value in kept.items():
            setattr(settings, name, value)
    image.filepath_raw = relative
    image.source = 'FILE'  # so the .blend finds the light in the file when it is opened again
    if file_format == 'PNG':
        image.colorspace_settings.name = 'sRGB'  # how the file holds it; in memory it is linear


def meshes_without_uvs(context):
    """The visible meshes a bake would write images for that lack its UV map."""
    props = context.scene.volume_gi
    return [obj for obj in context.view_layer.objects
            if obj.type == 'MESH' and obj.visible_get() and not obj.hide_render
            and (not props.only_selected or obj.select_get())
            and uv_layer(obj.data, props.uv_map) is None]


class VOLUME_GI_OT_lightmap_uvs(bpy.types.Operator):
    """Give the meshes to bake that lack the UV map one, by Lightmap Pack: every face gets its
    own part of the object's image, so nothing overlaps"""

    bl_idname = "volume_gi.lightmap_uvs"
    bl_label = "Add Lightmap UVs"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.mode == 'OBJECT'

    def execute(self, context):
        objects = meshes_without_uvs(context)
        if not objects:
            self.report({'INFO'}, "Every mesh to bake has its UV map")
            return {'CANCELLED'}
        name = context.scene.volume_gi.uv_map or "UVMap"
        for obj in objects:
            obj.data.uv_layers.new(name=name)
        with context.temp_override(selected_objects=objects, selected_editable_objects=objects,
                                   active_object=objects[0], object=objects[0]):
            bpy.ops.uv.lightmap_pack(PREF_CONTEXT='ALL_FACES', PREF_PACK_IN_ONE=False,
                                     PREF_NEW_UVLAYER=False)
        self.report({'INFO'}, f"Lightmap UVs '{name}' added to {len(objects)} meshes")
        return {'FINISHED'}
