"""The world's light as the sky light reads it (docs/design.md, Worlds).

A uniform Background colour and an equirectangular Environment Texture image are read
directly. Any other world shader (a Sky Texture, a gradient built of nodes, a mapped or
rotated HDRI, mixed shaders, a linked strength) is rendered by Cycles, as Cycles itself will
light the scene, into an equirectangular map from a scene of its own that holds only the
world and a camera. A scattering Sky Texture's sun disc, far smaller than a texel, is
rendered off in that map and measured instead through a narrow camera aimed at it (the
frame with the disc less the frame without): a sun light of that irradiance, which the sky
shadows exactly. A rendered world is kept until its nodes change (``fingerprint``).
"""

import math
import os
import tempfile
from contextlib import contextmanager
from typing import NamedTuple

import bpy
import numpy as np
from mathutils import Vector

from ..volume_gi_addon import Light
from ..volume_gi_addon.scene import MAP_COLUMNS, equirect_mean, shrink_equirect

MAP_SAMPLES = 16  # per texel of the rendered map: the spread within a 5.6 degree texel
DISC_PIXELS, DISC_SAMPLES = 48, 16  # the frame aimed at a sun disc
DISC_FRAME = 3.0  # that frame's width, in disc diameters
DISC_FRAME_MAX = math.radians(120.0)  # a wider disc stays in the map
NO_DISC = {'PREETHAM', 'HOSEK_WILKIE'}  # Sky Texture types without a sun disc


class WorldLight(NamedTuple):
    color: tuple  # linear RGB: the uniform colour, or a map's solid-angle mean
    strength: float
    map: object  # None, or (H, W, 3) float32 radiance per unit strength
    suns: tuple = ()  # Light('SUN') of sun discs measured apart from the map


BLACK = WorldLight((0.0, 0.0, 0.0), 0.0, None)
_kept = {}  # 'key': the fingerprint of the world last rendered, 'light': its WorldLight


def world_light(world, warnings):
    """The WorldLight of ``world`` (a bpy World or None); what it could not read is appended
    to ``warnings``."""
    if world is None:
        return BLACK
    direct = _read_directly(world, warnings)
    if direct is not None:
        return direct
    key = fingerprint(world)
    if _kept.get('key') != key:
        try:
            light = _rendered(world)
        except RuntimeError as error:  # another render under way, or no Cycles
            warnings.append(f"World '{world.name}' could not be rendered to read its light "
                            f"per direction ({str(error).strip()}); baked as its viewport "
                            "colour")
            return WorldLight(tuple(world.color), 1.0, None)
        _kept.update(key=key, light=light)
    return _kept['light']


def _read_directly(world, warnings):
    """The WorldLight of a world with no nodes to evaluate (a uniform colour, or an
    Environment Texture image straight into the Background), else None."""
    tree = world.node_tree
    output = tree.get_output_node('ALL') if tree is not None else None
    if output is None or not output.inputs['Surface'].is_linked:
        return WorldLight(tuple(world.color), 1.0, None)
    node = output.inputs['Surface'].links[0].from_node
    if node.bl_idname != 'ShaderNodeBackground' or node.mute:
        return None
    color, strength = node.inputs['Color'], node.inputs['Strength']
    if strength.is_linked:
        return None
    strength = float(strength.default_value)
    if not color.is_linked:
        return WorldLight(tuple(color.default_value[:3]), strength, None)
    source = color.links[0].from_node
    if source.bl_idname != 'ShaderNodeTexEnvironment' or source.inputs['Vector'].is_linked \
            or source.mute or source.projection != 'EQUIRECTANGULAR':
        return None
    image = source.image
    if image is None or min(image.size[:]) == 0:
        warnings.append(f"World '{world.name}': the environment texture has no image; baked "
                        "as the world's viewport colour")
        return WorldLight(tuple(world.color), strength, None)
    world_map = _environment_map(image)
    return WorldLight(tuple(float(c) for c in equirect_mean(world_map)), strength, world_map)


def _srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _environment_map(image):
    """The (H, W, 3) linear map of an equirectangular image, shrunk (scene.shrink_equirect)."""
    width, height = image.size[:]
    channels = image.channels
    pixels = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(height, width, channels)[..., :3]
    if channels < 3:
        rgb = np.repeat(rgb[..., :1], 3, axis=2)
    # Byte images keep their colour space's values; float buffers are linear already.
    if not image.is_float and image.colorspace_settings.name == 'sRGB':
        rgb = _srgb_to_linear(rgb)
    return shrink_equirect(np.maximum(rgb, 0.0))


# --- what a world's light depends on -----------------------------------------------------------

_SIMPLE = {'BOOLEAN', 'INT', 'FLOAT', 'STRING', 'ENUM'}


def _value(owner, prop):
    value = getattr(owner, prop.identifier)
    if prop.type == 'ENUM' and prop.is_enum_flag:
        return tuple(sorted(value))
    return tuple(value) if getattr(prop, 'is_array', False) else value


def _struct_state(struct, depth, trees, skip=frozenset({'rna_type'})):
    """The simple properties of an RNA struct but those named in ``skip``, and of the structs
    and collections under it to ``depth`` levels (a colour ramp's stops, a curve's points);
    IDs by _id_state."""
    state = []
    for prop in struct.bl_rna.properties:
        if prop.identifier in skip:
            continue
        if prop.type in _SIMPLE:
            state.append(_value(struct, prop))
        elif prop.type == 'POINTER':
            item = getattr(struct, prop.identifier)
            if isinstance(item, bpy.types.ID) or item is None:
                state.append(_id_state(item, trees))
            elif depth > 0:
                state.append(_struct_state(item, depth - 1, trees))
        elif prop.type == 'COLLECTION' and depth > 0:
            state.append(tuple(_struct_state(item, depth - 1, trees)
                               for item in getattr(struct, prop.identifier)))
    return tuple(state)


def _id_state(data, trees):
    if data is None:
        return None
    if isinstance(data, bpy.types.Image):
        return (data.name_full, tuple(data.size), data.filepath_raw, data.source,
                data.is_dirty, data.colorspace_settings.name)
    if isinstance(data, bpy.types.NodeTree):
        return _tree_state(data, trees)
    return data.name_full


# The properties every node has (its place and look in the editor, its sockets, rna_type)
_NODE_BASE = frozenset(p.identifier for p in bpy.types.ShaderNode.bl_rna.properties)


def _tree_state(tree, trees):
    """What a node tree's output depends on: each node's own settings, its inputs' values and
    the links. ``trees``: the groups already in it (a group used twice is read once)."""
    if tree.name_full in trees:
        return tree.name_full
    trees.add(tree.name_full)
    state = []
    for node in tree.nodes:
        inputs = tuple((socket.identifier, _socket_value(socket)) for socket in node.inputs)
        state.append((node.bl_idname, node.name, node.mute,
                      _struct_state(node, 4, trees, skip=_NODE_BASE), inputs))
    links = tuple((link.from_node.name, link.from_socket.identifier, link.to_node.name,
                   link.to_socket.identifier, link.is_muted) for link in tree.links)
    return tuple(state), links


def _socket_value(socket):
    value = getattr(socket, 'default_value', None)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, bpy.types.ID):
        return value.name_full
    return tuple(value)


def fingerprint(world):
    """What ``world``'s light depends on, comparable between captures."""
    return (world.name_full, tuple(world.color),
            None if world.node_tree is None else _tree_state(world.node_tree, set()))


# --- rendering the world ---------------------------------------------------------------------

def _disc_nodes(tree):
    """The names of the Sky Texture nodes whose sun disc is measured apart from the map (one
    too wide for a frame, or turned by a mapped Vector, stays in it)."""
    return [node.name for node in tree.nodes
            if node.bl_idname == 'ShaderNodeTexSky' and not node.mute
            and getattr(node, 'sun_disc', False) and node.sky_type not in NO_DISC
            and node.sun_size * DISC_FRAME <= DISC_FRAME_MAX
            and not getattr(node.inputs.get('Vector'), 'is_linked', False)]


def sun_disc_direction(node):
    """The unit world direction toward a Sky Texture's sun disc, from its elevation and
    rotation (about +Z, from +Y toward +X), before any mapping of its Vector."""
    e, r = node.sun_elevation, node.sun_rotation
    return np.array([math.cos(e) * math.sin(r), math.cos(e) * math.cos(r), math.sin(e)])


def _rendered(world):
    """The WorldLight of ``world`` rendered by Cycles: its map with any sun discs off, and a
    sun light for each disc. Raises RuntimeError when Cycles cannot render now."""
    discs = _disc_nodes(world.node_tree)
    with tempfile.TemporaryDirectory(prefix='volume_gi_world_') as directory:
        with _copy(world, discs, ()) as without, _stage(without) as stage:
            world_map = np.maximum(_equirect(stage, directory), 0.0)
        suns = []
        for name in discs:
            with _copy(world, discs, (name,)) as only:
                sun = _disc_sun(world, only, world.node_tree.nodes[name], directory)
            if sun is not None:
                suns.append(sun)
    return WorldLight(tuple(float(c) for c in equirect_mean(world_map)), 1.0, world_map,
                      tuple(suns))


@contextmanager
def _copy(world, discs, lit):
    """A copy of ``world`` with the sun discs of the Sky Texture nodes ``discs`` off but for
    those in ``lit``, removed afterwards. It has no light sampling: a render of the world
    alone never uses it, and building it takes a sky without a disc 4 times longer."""
    copy = world.copy()
    try:
        copy.cycles.sampling_method = 'NONE'
        for name in discs:
            copy.node_tree.nodes[name].sun_disc = name in lit
        yield copy
    finally:
        bpy.data.worlds.remove(copy)


@contextmanager
def _stage(world):
    """A scene of its own that holds only ``world`` and a camera, set to render its light
    linearly; it and its camera are removed afterwards."""
    scene = bpy.data.scenes.new('Volume GI world')
    camera = None
    try:
        scene.world = world
        try:
            scene.render.engine = 'CYCLES'
        except TypeError:  # not among the engines
            raise RuntimeError("the Cycles add-on is not enabled") from None
        cycles = scene.cycles
        cycles.device = 'CPU'
        cycles.use_adaptive_sampling = False
        cycles.use_denoising = False
        cycles.pixel_filter_type = 'BOX'
        scene.render.resolution_percentage = 100
        scene.render.use_compositing = scene.render.use_sequencer = False
        scene.render.image_settings.file_format = 'OPEN_EXR'
        scene.render.image_settings.color_depth = '32'
        scene.view_settings.view_transform = 'Standard'
        scene.view_settings.exposure = 0.0
        scene.view_settings.gamma = 1.0
        camera = bpy.data.objects.new('Volume GI world', bpy.data.cameras.new('Volume GI world'))
        scene.collection.objects.link(camera)
        scene.camera = camera
        yield scene
    finally:
        if camera is not None:
            data = camera.data
            bpy.data.objects.remove(camera)
            bpy.data.cameras.remove(data)
        bpy.data.scenes.remove(scene)


@contextmanager
def _no_new_render_result():
    """Remove a Render Result image that the render made. An artist's stays as it was: it
    shows the render of the artist's scene, and this one renders a scene of its own."""
    before = [image for image in bpy.data.images if image.type == 'RENDER_RESULT']
    try:
        yield
    finally:
        for image in [image for image in bpy.data.images if image.type == 'RENDER_RESULT']:
            if image not in before:
                bpy.data.images.remove(image)


def _shoot(scene, directory, width, height, samples):
    """Render ``scene`` at width x height, ``samples`` a pixel: (height, width, 3) linear
    float32, row 0 at the bottom."""
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.cycles.samples = samples
    path = os.path.join(directory, 'world.exr')
    scene.render.filepath = path
    with _no_new_render_result():
        bpy.ops.render.render(write_still=True, scene=scene.name)
    image = bpy.data.images.load(path, check_existing=False)
    try:
        pixels = np.empty(width * height * image.channels, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    os.remove(path)
    return pixels.reshape(height, width, -1)[..., :3]


def _equirect(scene, directory):
    """The world of ``scene`` as an equirectangular map in Blender's layout (an
    Environment Texture's: scene.equirect_directions)."""
    data = scene.camera.data
    data.type = 'PANO'
    if hasattr(data, 'panorama_type'):
        data.panorama_type = 'EQUIRECTANGULAR'
    else:  # Blender 4.2 keeps it in the Cycles settings
        data.cycles.panorama_type = 'EQUIRECTANGULAR'
    scene.camera.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)  # its centre looks along +X
    return _shoot(scene, directory, MAP_COLUMNS, MAP_COLUMNS // 2, MAP_SAMPLES)


def _disc_sun(world, lit, node, directory):
    """The sun Light of Sky Texture ``node``'s disc: ``lit`` (a world with only that disc on)
    through a square frame DISC_FRAME discs wide aimed at it, less the sky at the frame's
    border (a disc outshines the sky beside it some 1e5 times), summed by solid angle; its
    direction the light's centroid. None when it sheds no light."""
    aim = Vector(sun_disc_direction(node)).to_track_quat('-Z', 'Y')
    rotation = np.array(aim.to_matrix())
    width = node.sun_size * DISC_FRAME
    with _stage(lit) as scene:
        data = scene.camera.data
        data.sensor_fit = 'HORIZONTAL'
        data.angle = width
        scene.camera.rotation_euler = aim.to_euler()
        frame = _shoot(scene, directory, DISC_PIXELS, DISC_PIXELS, DISC_SAMPLES)
    border = np.ones((DISC_PIXELS, DISC_PIXELS), bool)
    border[2:-2, 2:-2] = False
    light = np.maximum(frame - np.median(frame[border], axis=0), 0.0).reshape(-1, 3)
    half = math.tan(width / 2)
    step = 2 * half / DISC_PIXELS
    y, x = np.meshgrid(-half + (np.arange(DISC_PIXELS) + 0.5) * step,
                       -half + (np.arange(DISC_PIXELS) + 0.5) * step, indexing='ij')
    local = np.stack([x.ravel(), y.ravel(), -np.ones(x.size)], axis=1)
    length = np.linalg.norm(local, axis=1)
    solid = step * step / length ** 3
    directions = (local / length[:, None]) @ rotation.T
    weight = light.sum(1) * solid
    if not weight.sum() > 0:
        return None
    toward = (directions * weight[:, None]).sum(0)
    toward /= np.linalg.norm(toward)
    irradiance = (light * (solid * (directions @ toward))[:, None]).sum(0)
    power = float(irradiance.max())
    matrix = np.eye(4)
    matrix[:3, :3] = np.array(Vector(toward).to_track_quat('Z', 'Y').to_matrix())
    return Light(kind='SUN', matrix=matrix, color=tuple(float(c) for c in irradiance / power),
                 power=power, angle=float(node.sun_size),
                 name=f"{world.name}: {node.name} sun disc")
