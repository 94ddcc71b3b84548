"""The suite's scenes: each builder makes its scene in the current, emptied bpy file, and
``_scene`` registers it (suite.scene) and gives it the world its methods want.

Receivers are tessellated finely enough for vertex colours to resolve the light (cells of 5 to
15 cm) yet small enough for Cycles references (a few thousand to 30k vertices a scene), except
where a scene says otherwise. Planes face +Z before they are rotated; boxes, lathed solids,
spheres and meshes face outward.

  .venv/bin/python -m suite.scenes [NAME ...] [--bake SAMPLES]   # build, print sizes
"""

import argparse
import functools
import math
import time
from collections import Counter
from pathlib import Path

import bpy  # first: bmesh and mathutils come with it
import bmesh
import numpy as np
from mathutils import Euler, Matrix, Vector

from suite import SCENES, scene

DATA = Path(__file__).resolve().parents[2] / 'shared' / 'data'
GREY = (0.8, 0.8, 0.8)
RED = (0.63, 0.065, 0.05)
GREEN = (0.14, 0.45, 0.091)
FINE = 0.05  # cell edge (m) of the receivers of scenes a few metres across
SMOOTH_ANGLE = math.radians(50)  # edges sharper than this shade flat

# The courtyard: ground, low walls round a square with a gap in the south wall, columns.
YARD_HALF = 5.0  # the walls' centre lines are at x, y = +-YARD_HALF
WALL_HEIGHT, WALL_THICKNESS = 0.8, 0.2
COLUMNS = ((-3.0, -3.0), (3.0, -3.0), (-3.0, 3.0), (3.0, 3.0))
COLUMN_RADIUS, COLUMN_HEIGHT = 0.2, 2.5
SUNK = 0.1  # walls and columns reach this far below the ground: no faces shared with it

# A room of inward-facing planes, by side: (rotation, centre as a multiple of the half size
# from the room's middle, the axes of the room its plane's local x and y span).
ROOM_SIDES = {
    'Floor': ((0.0, 0.0, 0.0), (0, 0, -1), (0, 1)),
    'Ceiling': ((math.pi, 0.0, 0.0), (0, 0, 1), (0, 1)),
    'Back Wall': ((math.pi / 2, 0.0, 0.0), (0, 1, 0), (0, 2)),
    'Front Wall': ((-math.pi / 2, 0.0, 0.0), (0, -1, 0), (0, 2)),
    'Left Wall': ((0.0, math.pi / 2, 0.0), (-1, 0, 0), (2, 1)),
    'Right Wall': ((0.0, -math.pi / 2, 0.0), (1, 0, 0), (2, 1)),
}


# --- geometry -------------------------------------------------------------------------------

def _cuts(length, cell):
    return max(1, math.ceil(length / cell - 1e-9))


def _grid_arrays(size, cell):
    """Vertices and quads of a size[0] x size[1] rectangle in z = 0 centred at the origin,
    facing +Z, in cells no longer than ``cell``."""
    nx, ny = _cuts(size[0], cell), _cuts(size[1], cell)
    x, y = np.meshgrid(np.linspace(-size[0] / 2, size[0] / 2, nx + 1),
                       np.linspace(-size[1] / 2, size[1] / 2, ny + 1), indexing='ij')
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing='ij')
    corner = (i * (ny + 1) + j).ravel()
    return verts, np.stack([corner, corner + ny + 1, corner + ny + 2, corner + 1], axis=1)


def _box_arrays(size, cell):
    """Vertices and quads of an axis-aligned box centred at the origin: six grids, unwelded."""
    verts, quads = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3  # u x v = +axis
            if sign < 0:
                u, v = v, u
            grid, faces = _grid_arrays((size[u], size[v]), cell)
            face = np.zeros_like(grid)
            face[:, u], face[:, v], face[:, axis] = grid[:, 0], grid[:, 1], sign * size[axis] / 2
            quads.append(faces + sum(len(part) for part in verts))
            verts.append(face)
    return np.concatenate(verts), np.concatenate(quads)


def _lathe_arrays(profile, cell, closed=False):
    """Vertices and quads of ``profile`` ((r, z) points, bottom to top on the outside, so the
    surface faces outward) turned about Z in steps no longer than ``cell``; unwelded, so
    points on the axis become as many vertices as there are steps."""
    profile = np.asarray(profile, dtype=np.float64)
    steps = max(16, _cuts(2 * math.pi * profile[:, 0].max(), cell))
    angle = np.linspace(0.0, 2 * math.pi, steps, endpoint=False)
    r, a = np.meshgrid(profile[:, 0], angle, indexing='ij')
    verts = np.stack([r * np.cos(a), r * np.sin(a),
                      np.repeat(profile[:, 1:], steps, axis=1)], axis=-1).reshape(-1, 3)
    rows = len(profile) if closed else len(profile) - 1
    i, j = np.meshgrid(np.arange(rows), np.arange(steps), indexing='ij')
    i1, j1 = (i + 1) % len(profile), (j + 1) % steps
    quads = np.stack([i * steps + j, i * steps + j1, i1 * steps + j1, i1 * steps + j], axis=-1)
    return verts, quads.reshape(-1, 4)


def _cylinder_arrays(radius, height, cell):
    """A closed cylinder standing on z = 0, its caps in rings."""
    ring = np.linspace(0.0, radius, _cuts(radius, cell) + 1)
    side = np.linspace(0.0, height, _cuts(height, cell) + 1)
    profile = ([(r, 0.0) for r in ring] + [(radius, z) for z in side[1:]]
               + [(r, height) for r in ring[::-1][1:]])
    return _lathe_arrays(profile, cell)


def _torus_arrays(major, minor, cell):
    """A torus lying in z = 0 about the origin."""
    angle = np.linspace(0.0, 2 * math.pi, max(12, _cuts(2 * math.pi * minor, cell)),
                        endpoint=False)
    return _lathe_arrays(np.stack([major + minor * np.cos(angle), minor * np.sin(angle)], 1),
                         cell, closed=True)


def _mesh(name, verts, faces):
    """A mesh of the arrays, coincident vertices welded (faces they collapse lose corners)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts, dtype=np.float64).tolist(), [],
                     np.asarray(faces).tolist())
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bmesh.ops.remove_doubles(bm, verts=bm.verts, dist=1e-5)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _bmesh_mesh(name, make):
    """A mesh of what ``make(bm)`` builds into an empty bmesh."""
    bm = bmesh.new()
    make(bm)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _icosphere(name, radius, subdivisions):
    return _bmesh_mesh(name, lambda bm: bmesh.ops.create_icosphere(
        bm, subdivisions=subdivisions, radius=radius))


def _subdivided(mesh, levels):
    """``mesh`` after ``levels`` of Catmull-Clark subdivision (it replaces ``mesh``)."""
    holder = bpy.data.objects.new(mesh.name, mesh)
    bpy.context.scene.collection.objects.link(holder)
    modifier = holder.modifiers.new('Subdivision', 'SUBSURF')
    modifier.levels = modifier.render_levels = levels
    depsgraph = bpy.context.evaluated_depsgraph_get()
    result = bpy.data.meshes.new_from_object(holder.evaluated_get(depsgraph))
    name = mesh.name
    bpy.data.objects.remove(holder)
    bpy.data.meshes.remove(mesh)
    result.name = name
    return result


def _standing(mesh, length):
    """``mesh`` scaled so its longer horizontal side is ``length``, moved so the middle of its
    bounding box's bottom is the origin."""
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get('co', co)
    co = co.reshape(-1, 3)
    lo, hi = co.min(axis=0), co.max(axis=0)
    scale = length / (hi[:2] - lo[:2]).max()
    base = Vector(((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]))
    mesh.transform(Matrix.Scale(scale, 4) @ Matrix.Translation(-base))
    return mesh


def _imported(name, path, length):
    """The mesh of a Y-up OBJ file, Z-up, standing at the origin, ``length`` long."""
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing (shared/ beside the checkout)")
    before = set(bpy.data.objects)
    bpy.ops.wm.obj_import(filepath=str(path), forward_axis='NEGATIVE_Z', up_axis='Y')
    (obj,) = set(bpy.data.objects) - before
    mesh = obj.data
    mesh.transform(obj.matrix_basis)  # the importer turns the object, not the mesh, Z-up
    mesh.materials.clear()
    bpy.data.objects.remove(obj)
    mesh.name = name
    return _standing(mesh, length)


def _suzanne(length, levels):
    """Suzanne (eyes and all) subdivided ``levels`` times, standing at the origin, facing -Y."""
    return _standing(_subdivided(_bmesh_mesh('Suzanne', bmesh.ops.create_monkey), levels), length)


# --- objects, materials, world, lights, camera -----------------------------------------------

def _material(name, rgb=GREY):
    """The material ``name`` (made on first use): a Principled BSDF of Base Color ``rgb``."""
    material = bpy.data.materials.get(name)
    if material is None:
        material = bpy.data.materials.new(name)
        material.diffuse_color = (*rgb, 1.0)
        if material.node_tree is None:  # Blender 4.x makes node-less materials
            material.use_nodes = True
        material.node_tree.nodes['Principled BSDF'].inputs['Base Color'].default_value = (*rgb, 1)
    return material


def _link(obj, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0)):
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _object(mesh, material=None, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0),
            scale=(1.0, 1.0, 1.0)):
    """An object of ``mesh`` (and its name), smooth but for edges sharper than SMOOTH_ANGLE."""
    mesh.set_sharp_from_angle(angle=SMOOTH_ANGLE)
    mesh.materials.append(material or _material('Grey'))
    return _link(bpy.data.objects.new(mesh.name, mesh), location, rotation, scale)


def _grid(name, size, cell=FINE, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0),
          material=None):
    """A size[0] x size[1] plane (single-sided, zero thickness) of cells up to ``cell``."""
    return _object(_mesh(name, *_grid_arrays(size, cell)), material, location, rotation)


def _box(name, size, cell=FINE, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0),
         material=None):
    """A closed box centred at ``location``, each face a grid of cells up to ``cell``."""
    return _object(_mesh(name, *_box_arrays(size, cell)), material, location, rotation)


def _block(name, lo, hi, cell=FINE, material=None):
    """An axis-aligned closed box from corner ``lo`` to corner ``hi``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return _box(name, hi - lo, cell, (lo + hi) / 2, material=material)


def _ground(size=4.0, cell=FINE):
    return _grid('Ground', (size, size), cell)


def _room_planes(size, cell, sides, materials=None):
    """Inward-facing planes on the ``sides`` (of ROOM_SIDES) of a size[0] x size[1] x size[2]
    room standing on z = 0 about the Z axis, meeting edge to edge."""
    half = np.asarray(size, dtype=np.float64) / 2
    for side in sides:
        rotation, offset, (a, b) = ROOM_SIDES[side]
        _grid(side, (size[a], size[b]), cell,
              (0.0, 0.0, half[2]) + np.asarray(offset) * half, rotation,
              (materials or {}).get(side))


def _world(strength):
    """A uniform white world of ``strength`` (1 for the sky, 0 for scenes lit only by lights)."""
    world = bpy.data.worlds.new('White Sky' if strength else 'Black')
    world.color = (1.0, 1.0, 1.0)
    if world.node_tree is None:  # Blender 4.x makes node-less worlds
        world.use_nodes = True
    background = world.node_tree.nodes['Background']
    background.inputs['Color'].default_value = (1.0, 1.0, 1.0, 1.0)
    background.inputs['Strength'].default_value = strength
    bpy.context.scene.world = world


def _gradient_sky(strength):
    """A world of an equirectangular float image (256 x 128): a blue zenith falling to a
    paler horizon, a warm glow low in the south-west, a dark ground below the horizon."""
    _world(strength)
    world = bpy.context.scene.world
    v = (np.arange(128) + 0.5) / 128
    u = (np.arange(256) + 0.5) / 256
    theta, phi = (1 - v)[:, None] * math.pi, (0.5 - u)[None, :] * 2 * math.pi
    d = np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                                     np.cos(theta)), axis=-1)
    up = np.clip(d[..., 2:], 0.0, 1.0)
    glow = np.clip(-(d[..., :1] + d[..., 1:2]) / math.sqrt(2), 0.0, 1.0) ** 3 * (1 - up) ** 2
    sky = (np.array([0.55, 0.7, 0.9]) * (1 - up) + np.array([0.15, 0.3, 0.9]) * up +
           np.array([1.6, 0.8, 0.3]) * glow)
    rgb = np.where(d[..., 2:] >= 0, sky, 0.05)
    image = bpy.data.images.new('Gradient Sky', 256, 128, float_buffer=True)
    image.pixels.foreach_set(np.concatenate([rgb, np.ones((128, 256, 1))], axis=2)
                             .astype(np.float32).ravel())
    texture = world.node_tree.nodes.new('ShaderNodeTexEnvironment')
    texture.image = image
    world.node_tree.links.new(texture.outputs['Color'],
                              world.node_tree.nodes['Background'].inputs['Color'])


def _sky_texture(strength):
    """A Sky Texture world of Blender's default scattering model, its sun disc on, 25 degrees
    up in the south-south-west."""
    _world(strength)
    tree = bpy.context.scene.world.node_tree
    sky = tree.nodes.new('ShaderNodeTexSky')
    sky.sun_disc = True
    sky.sun_elevation, sky.sun_rotation = math.radians(25.0), math.radians(200.0)
    tree.links.new(sky.outputs['Color'], tree.nodes['Background'].inputs['Color'])


def _aim(location, target):
    """The rotation that points an object's -Z (a light's or camera's view) at ``target``."""
    return (Vector(target) - Vector(location)).to_track_quat('-Z', 'Y').to_euler()


def _area_light(name, size, power, location, rotation=(0.0, 0.0, 0.0), size_y=None):
    """A square area light, or a size x size_y rectangle; it shines along its -Z."""
    light = bpy.data.lights.new(name, 'AREA')
    light.energy, light.size = power, size
    if size_y is not None:
        light.shape, light.size_y = 'RECTANGLE', size_y
    return _link(bpy.data.objects.new(name, light), location, rotation)


def _sun(name, strength, elevation, azimuth):
    """A sun light of ``strength`` W/m^2 shining from ``elevation`` above the horizon at
    ``azimuth`` (degrees from +X toward +Y), with Blender's default disc (0.526 degrees)."""
    light = bpy.data.lights.new(name, 'SUN')
    light.energy = strength
    return _link(bpy.data.objects.new(name, light), (0.0, 0.0, 5.0),
                 (0.0, math.radians(90.0 - elevation), math.radians(azimuth)))


def _camera(name, location, target, lens=30.0):
    """A perspective camera at ``location`` looking at ``target``; the scene's camera."""
    camera = bpy.data.cameras.new(name)
    camera.lens = lens
    obj = _link(bpy.data.objects.new(name, camera), location, _aim(location, target))
    bpy.context.scene.camera = obj
    return obj


# --- shared layouts ---------------------------------------------------------------------------

def _open_box_room(cell, box_cell):
    """A 2 m Cornell-like room of planes open towards -Y (red left, green right wall) with a
    tall and a short box inside."""
    _room_planes((2.0, 2.0, 2.0), cell, ('Floor', 'Ceiling', 'Back Wall', 'Left Wall',
                                         'Right Wall'),
                 {'Left Wall': _material('Red', RED), 'Right Wall': _material('Green', GREEN)})
    _box('Tall Box', (0.6, 0.6, 1.2), box_cell, (-0.35, 0.3, 0.6), (0.0, 0.0, math.radians(17)))
    _box('Short Box', (0.6, 0.6, 0.6), box_cell, (0.4, -0.35, 0.3), (0.0, 0.0, math.radians(-17)))


def _courtyard():
    """A yard 10 m across: a 12 m ground, low walls with a 2 m gap in the south one, four
    columns, Suzanne and a torus. Returns the free-standing solids (columns, Suzanne, torus)."""
    _ground(12.0, 0.15)
    inner, outer = YARD_HALF - WALL_THICKNESS / 2, YARD_HALF + WALL_THICKNESS / 2
    low, h = -SUNK, WALL_HEIGHT
    for name, lo, hi in (  # west and east reach into north and south: no shared faces
            ('North Wall', (-outer, inner, low), (outer, outer, h)),
            ('West Wall', (-outer, -YARD_HALF, low), (-inner, YARD_HALF, h)),
            ('East Wall', (inner, -YARD_HALF, low), (outer, YARD_HALF, h)),
            ('South Wall West', (-outer, -outer, low), (-1.0, -inner, h)),
            ('South Wall East', (1.0, -outer, low), (outer, -inner, h))):
        _block(name, lo, hi, 0.15)
    column = _cylinder_arrays(COLUMN_RADIUS, COLUMN_HEIGHT + SUNK, 0.1)
    solids = [_object(_mesh(f'Column {i + 1}', *column), location=(x, y, low))
              for i, (x, y) in enumerate(COLUMNS)]
    solids.append(_object(_suzanne(1.2, 2), _material('Orange', (0.8, 0.35, 0.1)),
                          (0.5, 0.8, 0.0), (0.0, 0.0, math.radians(-20))))
    solids.append(_object(_mesh('Torus', *_torus_arrays(0.6, 0.2, 0.1)),
                          _material('Blue', (0.1, 0.25, 0.7)), (-1.8, -1.5, 0.2)))
    return solids


def _yard_point_lights(count, seed=0):
    """The courtyard, ``count`` point (about 80 %) and spot (20 %) lights 0.2 to 2.8 m over it
    (every tenth within 0.2 m of the ground, a wall or a column instead), powers of 5 to 50 W
    scaled by 100 / count, and a camera 12 m away, 6 m up."""
    solids = _courtyard()
    _camera('Camera', (0.0, -10.5, 6.0), (0.0, 0.0, 0.5), lens=24.0)
    bpy.context.view_layer.update()
    keep_out = [(np.min(box, axis=0) - 0.05, np.max(box, axis=0) + 0.05)
                for box in ([obj.matrix_world @ Vector(c) for c in obj.bound_box]
                            for obj in solids)]
    rng = np.random.default_rng(seed)
    for k in range(count):
        kind = 'SPOT' if rng.random() < 0.2 else 'POINT'
        light = bpy.data.lights.new(f'{kind.title()} {k:05d}', kind)
        light.color = rng.uniform(0.2, 1.0, 3)
        light.energy = rng.uniform(5.0, 50.0) * 100 / count
        light.shadow_soft_size = 0.02
        rotation = (0.0, 0.0, 0.0)
        if kind == 'SPOT':
            light.spot_size = math.radians(rng.uniform(30.0, 90.0))
            light.spot_blend = rng.uniform(0.0, 0.3)
            rotation = (math.radians(rng.uniform(0.0, 60.0)), 0.0, rng.uniform(0.0, 2 * math.pi))
        location = _near_surface(rng, keep_out) if k % 10 == 0 else _free_position(rng, keep_out)
        _link(bpy.data.objects.new(light.name, light), tuple(location), rotation)


def _near_surface(rng, keep_out):
    """A point 5 to 20 cm from the ground (outside the ``keep_out`` boxes), the inside of the
    north, east or west wall, or a column of the courtyard."""
    surface = rng.integers(3)
    if surface == 0:
        return _free_position(rng, keep_out, (0.05, 0.2))
    d = rng.uniform(0.05, 0.2)
    if surface == 1:
        t, z = rng.uniform(-4.5, 4.5), rng.uniform(0.1, WALL_HEIGHT - 0.1)
        off = YARD_HALF - WALL_THICKNESS / 2 - d
        return ((t, off, z), (off, t, z), (-off, t, z))[rng.integers(3)]
    x, y = COLUMNS[rng.integers(len(COLUMNS))]
    a, r = rng.uniform(0.0, 2 * math.pi), COLUMN_RADIUS + d
    return (x + r * math.cos(a), y + r * math.sin(a), rng.uniform(0.2, COLUMN_HEIGHT - 0.1))


def _free_position(rng, keep_out, heights=(0.2, 2.8)):
    """A point over the yard inside the walls, ``heights`` up, outside the ``keep_out`` boxes."""
    while True:
        p = rng.uniform((-4.7, -4.7, heights[0]), (4.7, 4.7, heights[1]))
        if not any(np.all((lo <= p) & (p <= hi)) for lo, hi in keep_out):
            return p


def _leaves(count, taken, rng):
    """``count`` single-sided 0.3 to 0.8 m sheets tilted up to 45 degrees, their lowest points
    0.1 to 1.2 m over the floor, their bounding boxes 5 cm clear of ``taken`` ((lo, hi) pairs,
    to which they are added) and of each other."""
    while count:
        size = rng.uniform(0.3, 0.8, 2)
        rotation = Euler((*np.radians(rng.uniform(-45.0, 45.0, 2)), rng.uniform(0.0, math.pi)))
        corners = np.array([rotation.to_matrix() @ Vector((x * size[0], y * size[1], 0.0)) / 2
                            for x in (-1, 1) for y in (-1, 1)])
        lowest = rng.uniform(0.1, 1.2)
        centre = np.array((*rng.uniform(-1.3, 1.3, 2), lowest - corners[:, 2].min()))
        lo, hi = centre + corners.min(axis=0) - 0.05, centre + corners.max(axis=0) + 0.05
        if all(np.any(hi < other_lo) or np.any(other_hi < lo) for other_lo, other_hi in taken):
            taken.append((lo, hi))
            _grid(f'Leaf {len(taken) - 1}', size, FINE, tuple(centre), rotation)
            count -= 1


# --- the scenes -------------------------------------------------------------------------------

def _scene(methods, what, samples=1024, focus=None, world=None):
    """``suite.scene`` for a builder that leaves the world to this: ``world(strength)``
    (default white), of strength 1 where the sky is measured and 0 where only lights are;
    then the view layer is updated."""
    def register(build):
        @functools.wraps(build)
        def build_lit(bpy):
            build(bpy)
            (world or _world)(1.0 if 'SKY' in methods else 0.0)
            bpy.context.view_layer.update()
        return scene(methods, what, samples, focus)(build_lit)
    return register


@_scene(methods=('SKY',), what="sky in a room open on one side: occlusion by planes, corners, "
                               "colour bleeding")
def open_box(bpy):
    """The Cornell-like room under a white sky: walls in 6.7 cm cells, boxes in 5 cm ones."""
    _open_box_room(2.0 / 30, FINE)


@_scene(methods=('SKY',), what="coarse receivers: a wall of one quad has only four vertices")
def open_box_coarse(bpy):
    """The room of open_box with one quad a wall and boxes of one quad a face."""
    _open_box_room(10.0, 10.0)


@_scene(methods=('SKY',), samples=4096, focus=((-2.0, -1.5, 0.0), (2.0, 1.5, 2.5)),
        what="sky entering a closed room only through a 1 m window in 0.2 m thick walls")
def window_room(bpy):
    """A 4 x 3 x 2.5 m room of 0.2 m solid walls, floor and ceiling, a window in its south
    wall, a crate inside."""
    t, x, y, z = 0.2, 2.0, 1.5, 2.5
    window_x, window_z = (-1.1, -0.1), (0.9, 1.9)
    for name, lo, hi in (  # each piece reaches t / 2 into those it meets: no shared faces
            ('Floor', (-x - t, -y - t, -t), (x + t, y + t, 0.0)),
            ('Ceiling', (-x - t, -y - t, z), (x + t, y + t, z + t)),
            ('North Wall', (-x - t, y, -t / 2), (x + t, y + t, z + t / 2)),
            ('West Wall', (-x - t, -y - t / 2, -t / 2), (-x, y + t / 2, z + t / 2)),
            ('East Wall', (x, -y - t / 2, -t / 2), (x + t, y + t / 2, z + t / 2)),
            ('South Wall West', (-x - t, -y - t, -t / 2), (window_x[0], -y, z + t / 2)),
            ('South Wall East', (window_x[1], -y - t, -t / 2), (x + t, -y, z + t / 2)),
            ('Sill Wall', (window_x[0] - t / 2, -y - t, -t / 2), (window_x[1] + t / 2, -y,
                                                                   window_z[0])),
            ('Lintel Wall', (window_x[0] - t / 2, -y - t, window_z[1]), (window_x[1] + t / 2, -y,
                                                                          z + t / 2))):
        _block(name, lo, hi, 0.125)
    _box('Crate', (0.8, 0.6, 0.5), FINE, (1.0, 0.6, 0.25), (0.0, 0.0, math.radians(10)))


@_scene(methods=('SKY',), focus=((-1.5, -1.5, -0.01), (1.5, 1.5, 2.5)),
        what="walls thinner than a voxel: a closed room of zero-thickness planes is dark "
             "inside (the sky must not leak in)")
def thin_wall_room(bpy):
    """A 3 x 3 x 2.5 m room of single-sided planes facing in, meeting edge to edge (Cycles
    lets no ray through), on a 12 m ground that is its floor, a box inside."""
    _ground(12.0, 0.15)
    _room_planes((3.0, 3.0, 2.5), 0.1, ('Ceiling', 'Back Wall', 'Front Wall', 'Left Wall',
                                        'Right Wall'))
    _box('Box', (0.8, 0.8, 0.8), 0.08, (0.4, 0.3, 0.4), (0.0, 0.0, math.radians(25)))


@_scene(methods=('SKY',), what="outdoor sky over a yard: low walls, columns, a subdivided "
                               "Suzanne with eyes inside her head, a torus")
def courtyard(bpy):
    """The courtyard under a white sky."""
    _courtyard()


@_scene(methods=('SKY',), what="sun and sky over the yard: a sun 35 degrees up casts hard "
                               "shadows of walls, columns and Suzanne")
def sun_courtyard(bpy):
    """The courtyard under a white sky and a sun of 4 W/m^2 from 35 degrees up."""
    _courtyard()
    _sun('Sun', 4.0, 35.0, 60.0)


@_scene(methods=('SKY',), world=_gradient_sky,
        what="a sky of its own colours: a blue zenith, a pale horizon and a warm glow low on "
             "one side (an environment image), over objects on a floor")
def gradient_sky(bpy):
    """The objects of resting_objects under an environment image (no lights)."""
    _resting_objects()


@_scene(methods=('SKY', 'SLICES'), what="contact: objects resting on, sunk into and pressed "
                                        "into surfaces (creases, buried receivers)")
def resting_objects(bpy):
    """A floor with a cube on it, a sphere sunk 20 % of its radius, a cylinder standing and a
    box pressed half into another, under a 1 m, 200 W area light 2.5 m up."""
    _resting_objects()
    _area_light('Area Light', 1.0, 200.0, (0.0, 0.0, 2.5))


def _resting_objects():
    """resting_objects' floor and objects."""
    _ground()
    _box('Cube', (0.5, 0.5, 0.5), FINE, (-0.8, -0.6, 0.25), (0.0, 0.0, math.radians(15)))
    _object(_icosphere('Sunk Sphere', 0.4, 4), location=(0.7, -0.6, 0.4 - 0.2 * 0.4))
    _object(_mesh('Cylinder', *_cylinder_arrays(0.25, 0.8, FINE)), location=(-0.7, 0.7, 0.0))
    _box('Base Box', (0.8, 0.6, 0.4), FINE, (0.7, 0.7, 0.2))
    _box('Pressed Box', (0.3, 0.3, 0.3), FINE, (0.7, 0.7, 0.4), (0.0, 0.0, math.radians(30)))


@_scene(methods=('SKY', 'SLICES'), what="thin sheets: single-sided leaves at various heights "
                                        "and tilts, and a vertical sheet, casting shadows")
def thin_sheets(bpy):
    """The sheets of _thin_sheets under a 1.5 m, 250 W area light 2.5 m up."""
    _thin_sheets()
    _area_light('Area Light', 1.5, 250.0, (0.0, 0.0, 2.5))


def _thin_sheets():
    """A floor with a 1.2 x 1 m vertical sheet standing on it and seven 0.3 to 0.8 m sheets
    over it."""
    _ground()
    sheet = _grid('Vertical Sheet', (1.2, 1.0), FINE, (0.6, 1.2, 0.5), (math.pi / 2, 0.0, 0.3))
    bpy.context.view_layer.update()
    corners = np.array([sheet.matrix_world @ Vector(c) for c in sheet.bound_box])
    _leaves(7, [(corners.min(axis=0), corners.max(axis=0))], np.random.default_rng(7))


@_scene(methods=('SKY',), world=_sky_texture,
        what="a Sky Texture world: the scattering model's sky and its sun disc, low, over "
             "thin sheets (its nodes rendered into a map, its disc measured as a sun)")
def sky_texture(bpy):
    """The sheets of thin_sheets under a Sky Texture world (no lights)."""
    _thin_sheets()


@_scene(methods=('SKY', 'SLICES'), what="a real closed mesh (Spot the cow) on the ground, "
                                        "a tilted rectangular light close to it")
def spot_cow(bpy):
    """spot.obj 1.2 m long standing on a 4 m ground (head towards +Y), a 1 x 0.6 m, 150 W area
    light about 0.8 m from her, aimed at her middle."""
    _ground()
    _object(_imported('Spot Cow', DATA / 'meshes' / 'spot.obj', 1.2))
    location = (0.8, 0.2, 1.6)  # over her head, 0.75 m from it (corners 0.75 to 1.05 m)
    _area_light('Area Light', 1.0, 150.0, location, _aim(location, (0.0, 0.0, 0.5)), size_y=0.6)


@_scene(methods=('SKY',), what="an open mesh with holes (the Utah teapot): receivers that see "
                               "inside, unclosed surfaces")
def teapot(bpy):
    """teapot.obj 1 m wide on a 4 m ground."""
    _ground()
    _object(_imported('Teapot', DATA / 'meshes' / 'teapot.obj', 1.0))


@_scene(methods=('SLICES',), what="an area light just under the ceiling: the ceiling sees "
                                  "only its edge, walls graze it")
def ceiling_light_box(bpy):
    """The room of open_box lit by a 0.6 m, 150 W area light 1.5 cm under its ceiling."""
    _open_box_room(2.0 / 30, FINE)
    _area_light('Ceiling Light', 0.6, 150.0, (0.0, 0.0, 2.0 - 0.015))


@_scene(methods=('SLICES',), what="a large rectangular light tilted 35 degrees over a yard "
                                  "corner: long, oblique soft shadows")
def tilted_light_yard(bpy):
    """The courtyard lit by a 2 x 1.5 m, 800 W area light 2.5 m over its south-west corner,
    tilted 35 degrees towards the middle."""
    _courtyard()
    _area_light('Area Light', 2.0, 800.0, (-4.0, -4.0, 2.5),
                (math.radians(35), 0.0, math.radians(-45)), size_y=1.5)


@_scene(methods=('SLICES',), what="a wall through the middle of an area light: each half of "
                                  "the light reaches one side only")
def light_crossing_wall(bpy):
    """A floor and a 0.1 m thick, 2.4 m tall wall passing through the middle of a 1.5 m,
    200 W area light 1.8 m up."""
    _ground()
    _block('Wall', (-0.05, -1.5, 0.0), (0.05, 1.5, 2.4))
    _area_light('Area Light', 1.5, 200.0, (0.0, 0.0, 1.8))


@_scene(methods=('VIEW_VOLUME',), what="100 point and spot lights over a yard, some within "
                                       "0.2 m of a surface")
def points_100(bpy):
    """The courtyard under 100 lights, seen by the scene camera."""
    _yard_point_lights(100)


@_scene(methods=('VIEW_VOLUME',), what="1,000 point and spot lights over a yard")
def points_1000(bpy):
    """The courtyard under 1,000 lights (a tenth of the power each)."""
    _yard_point_lights(1000)


@_scene(methods=('VIEW_VOLUME',), what="10,000 point and spot lights over a yard")
def points_10000(bpy):
    """The courtyard under 10,000 lights (a hundredth of the power each)."""
    _yard_point_lights(10000)


@_scene(methods=('SKY', 'SLICES'), samples=256,
        what="a dense scene (over 200k triangles): speed and memory at size")
def dense_200k(bpy):
    """A 6 m ground of 6 cm cells, Spot the cow subdivided twice and Suzanne three times,
    under a 2 m, 300 W area light 3 m up."""
    _ground(6.0, 0.06)
    _object(_subdivided(_imported('Spot Cow', DATA / 'meshes' / 'spot.obj', 1.5), 2),
            location=(-0.9, 0.3, 0.0), rotation=(0.0, 0.0, math.radians(30)))
    _object(_suzanne(1.2, 3), location=(1.0, -0.4, 0.0))
    _area_light('Area Light', 2.0, 300.0, (0.0, 0.0, 3.0))


@_scene(methods=('SKY',), what="mirrored objects (negative scale on one axis): normals and "
                               "winding flipped by the transform")
def mirrored(bpy):
    """A cube and a Suzanne each beside its mirror image (scale -1 on one axis) on a floor."""
    _ground()
    rotation = (0.0, 0.0, math.radians(25))
    for mesh, x, z, axis in ((_mesh('Cube', *_box_arrays((0.6, 0.6, 0.6), FINE)), -1.0, 0.3, 0),
                             (_suzanne(0.9, 2), 0.8, 0.0, 1)):
        mirror = mesh.copy()
        mirror.name = f'{mesh.name} Mirrored'
        scale = [1.0, 1.0, 1.0]
        scale[axis] = -1.0
        _object(mesh, location=(x, -0.7, z), rotation=rotation)
        _object(mirror, location=(x, 0.7, z), rotation=rotation, scale=scale)


# --- checking the scenes ----------------------------------------------------------------------

def _summary(bpy):
    """(meshes, vertices, triangles, lights by type, has a camera) of the current scene."""
    objects = bpy.context.scene.objects
    meshes = [obj.data for obj in objects if obj.type == 'MESH']
    for mesh in meshes:
        mesh.calc_loop_triangles()
    lights = Counter(obj.data.type for obj in objects if obj.type == 'LIGHT')
    return (len(meshes), sum(len(m.vertices) for m in meshes),
            sum(len(m.loop_triangles) for m in meshes), dict(lights),
            any(obj.type == 'CAMERA' for obj in objects))


def main(argv=None):
    parser = argparse.ArgumentParser(description="Build each suite scene and print its size.")
    parser.add_argument('names', nargs='*', help="scenes to build (default: all)")
    parser.add_argument('--bake', type=int, metavar='SAMPLES',
                        help="also time a Cycles direct-light bake of its meshes")
    args = parser.parse_args(argv)
    for name in args.names or list(SCENES):
        suite_scene = SCENES[name]
        bpy.ops.wm.read_homefile(use_empty=True)
        start = time.perf_counter()
        suite_scene.build(bpy)
        seconds = time.perf_counter() - start
        meshes, vertices, triangles, lights, camera = _summary(bpy)
        line = (f"{name:20} {'+'.join(suite_scene.methods):16} meshes {meshes:3} vertices "
                f"{vertices:7} triangles {triangles:7} lights {lights or '-'} "
                f"camera {'yes' if camera else 'no'} built in {seconds:.2f} s")
        if args.bake:
            from tools.cycles import bake_diffuse_direct

            objects = [obj for obj in bpy.context.scene.objects if obj.type == 'MESH']
            _, bake_seconds = bake_diffuse_direct(bpy, objects, samples=args.bake)
            line += f", Cycles {args.bake} samples {bake_seconds:.2f} s"
        print(line, flush=True)


if __name__ == '__main__':
    main()
