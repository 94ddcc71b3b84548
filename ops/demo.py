"""A built-in demo scene: a room corner with a red wall, boxes, a sphere and a torus."""

import bmesh
import bpy
import numpy as np
from mathutils import Vector

COLLECTION_NAME = "Volume GI Demo"
# Quads of about this size (metres) make vertex colours look smooth without a heavy mesh.
SPACING = 0.15


def _box(size, spacing):
    """Vertices and quads of an axis-aligned box centred at the origin, each face a fine grid."""
    half = np.asarray(size, dtype=np.float64) / 2
    verts, quads = [], []
    offset = 0
    for axis in range(3):
        for sign in (1.0, -1.0):
            # (u, v) ordered so that u x v points outward: quads wind counter-clockwise.
            u, v = (axis + 1) % 3, (axis + 2) % 3
            if sign < 0:
                u, v = v, u
            nu = max(1, int(np.ceil(2 * half[u] / spacing)))
            nv = max(1, int(np.ceil(2 * half[v] / spacing)))
            gu, gv = np.meshgrid(np.linspace(-half[u], half[u], nu + 1),
                                 np.linspace(-half[v], half[v], nv + 1), indexing='ij')
            face = np.empty((nu + 1, nv + 1, 3))
            face[..., axis] = sign * half[axis]
            face[..., u], face[..., v] = gu, gv
            verts.append(face.reshape(-1, 3))
            i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing='ij')
            corner = offset + i * (nv + 1) + j
            quads.append(np.stack([corner, corner + nv + 1, corner + nv + 2, corner + 1],
                                  axis=-1).reshape(-1, 4))
            offset += (nu + 1) * (nv + 1)
    # The six grids share their border vertices; merge them so the box is closed.
    verts = np.concatenate(verts)
    unique, inverse = np.unique(np.round(verts / (spacing * 1e-3)), axis=0, return_inverse=True)
    merged = np.zeros((len(unique), 3))
    merged[inverse.ravel()] = verts
    return merged, inverse.ravel()[np.concatenate(quads)]


def _torus(major, minor, segments, sides):
    a, b = np.meshgrid(np.linspace(0, 2 * np.pi, segments, endpoint=False),
                       np.linspace(0, 2 * np.pi, sides, endpoint=False), indexing='ij')
    ring = major + minor * np.cos(b)
    verts = np.stack([ring * np.cos(a), ring * np.sin(a), minor * np.sin(b)], axis=-1)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing='ij')
    i1, j1 = (i + 1) % segments, (j + 1) % sides
    quads = np.stack([i * sides + j, i1 * sides + j, i1 * sides + j1, i * sides + j1], axis=-1)
    return verts.reshape(-1, 3), quads.reshape(-1, 4)


def _mesh(name, verts, faces):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.tolist(), [], faces.tolist())
    return mesh


def _icosphere(name, radius, subdivisions):
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=subdivisions, radius=radius)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _material(name, rgb):
    material = bpy.data.materials.new(name)
    material.diffuse_color = (*rgb, 1.0)
    if material.node_tree is None:  # Blender 4.x makes node-less materials
        material.use_nodes = True
    for node in material.node_tree.nodes:
        if node.bl_idname == 'ShaderNodeBsdfPrincipled':
            node.inputs['Base Color'].default_value = (*rgb, 1.0)
    return material


def _object(collection, mesh, material, location, rotation_z=0.0):
    mesh.shade_smooth()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(mesh.name, mesh)
    obj.location = location
    obj.rotation_euler = (0.0, 0.0, rotation_z)
    collection.objects.link(obj)
    return obj


def _world(scene):
    world = bpy.data.worlds.new("Volume GI Demo World")
    world.color = (1.0, 1.0, 1.0)
    if world.node_tree is None:  # Blender 4.x makes node-less worlds
        world.use_nodes = True
    for node in world.node_tree.nodes:
        if node.bl_idname == 'ShaderNodeBackground':
            node.inputs['Color'].default_value = (1.0, 1.0, 1.0, 1.0)
            node.inputs['Strength'].default_value = 1.0
    scene.world = world


def _camera(scene, collection):
    camera = bpy.data.objects.new("Volume GI Demo Camera", bpy.data.cameras.new("Volume GI Demo"))
    camera.data.lens = 30.0
    camera.location = (3.2, -6.4, 3.4)
    # Look at a point above the middle of the floor.
    target = Vector((-0.3, 0.4, 0.8))
    camera.rotation_euler = (target - camera.location).to_track_quat('-Z', 'Y').to_euler()
    collection.objects.link(camera)
    scene.camera = camera
    return camera


def _key_light(collection):
    """A 1.5 m square area light over the room, facing down: what the SLICES method bakes."""
    light = bpy.data.lights.new("Volume GI Demo Key Light", 'AREA')
    light.size, light.energy = 1.5, 100.0  # about 0.8 on the floor below: no clipping
    obj = bpy.data.objects.new(light.name, light)
    obj.location = (0.6, -0.4, 3.6)
    collection.objects.link(obj)
    return obj


def build_demo_scene(scene):
    """Add the demo objects to ``scene`` in a new collection; set its world, camera and light.

    Returns the collection. A uniform white sky of strength 1 for the SKY method, and one
    area light for the SLICES method.
    """
    collection = bpy.data.collections.new(COLLECTION_NAME)
    scene.collection.children.link(collection)
    white = _material("Volume GI White", (0.8, 0.8, 0.8))
    red = _material("Volume GI Red", (0.8, 0.05, 0.05))
    s = SPACING
    # Walls are slabs, not planes: a closed surface has an inside for the signed distance.
    objects = [
        (_mesh("Floor", *_box((7.0, 6.0, 0.2), s)), white, (0.0, 0.0, -0.1), 0.0),
        (_mesh("Back Wall", *_box((7.0, 0.2, 3.0), s)), white, (0.0, 3.1, 1.5), 0.0),
        (_mesh("Red Wall", *_box((0.2, 6.0, 3.0), s)), red, (-3.6, 0.0, 1.5), 0.0),
        (_mesh("Tall Box", *_box((0.9, 0.9, 1.8), s / 1.5)), white, (-2.2, 1.8, 0.9), 0.35),
        (_mesh("Low Box", *_box((1.2, 1.2, 0.6), s / 1.5)), white, (0.9, 1.4, 0.3), -0.3),
        (_icosphere("Sphere", 0.6, 5), white, (-0.6, -0.2, 0.6), 0.0),
        (_mesh("Torus", *_torus(0.6, 0.2, 64, 24)), white, (1.6, -1.0, 0.2), 0.0),
    ]
    for mesh, material, location, rotation_z in objects:
        _object(collection, mesh, material, location, rotation_z)
    _world(scene)
    _camera(scene, collection)
    _key_light(collection)
    return collection


class VOLUME_GI_OT_demo_scene(bpy.types.Operator):
    """Add a demo room (coloured wall, boxes, sphere, torus) under a white sky and an area light, ready to bake"""

    bl_idname = "volume_gi.demo_scene"
    bl_label = "Add Demo Scene"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        collection = build_demo_scene(context.scene)
        vertices = sum(len(o.data.vertices) for o in collection.objects if o.type == 'MESH')
        self.report({'INFO'}, f"Volume GI demo scene: {len(collection.objects)} objects, "
                              f"{vertices} vertices")
        return {'FINISHED'}
