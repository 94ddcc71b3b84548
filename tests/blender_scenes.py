"""Small scenes built with the bpy data API for the Blender tests (not a test module)."""

import numpy as np

CUBE_VERTS = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
# Outward-wound quads over CUBE_VERTS (index = 4x + 2y + z with x, y, z in {0, 1}).
CUBE_FACES = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
PLANE_VERTS = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)


def mesh_object(bpy, name, verts=CUBE_VERTS, faces=CUBE_FACES, location=(0, 0, 0),
                rotation=(0, 0, 0), scale=(1, 1, 1), collection=None):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts, dtype=float).tolist(), [], [list(f) for f in faces])
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    return obj


def plane(bpy, name='Plane', size=1.0, location=(0, 0, 0)):
    return mesh_object(bpy, name, PLANE_VERTS * size, [(0, 1, 2, 3)], location=location)


def uniform_world(bpy, rgb=(1.0, 1.0, 1.0), strength=1.0):
    world = bpy.data.worlds.new('World')
    if world.node_tree is None:  # Blender 4.x
        world.use_nodes = True
    background = world.node_tree.nodes['Background']
    background.inputs['Color'].default_value = (*rgb, 1.0)
    background.inputs['Strength'].default_value = strength
    bpy.context.scene.world = world
    return world


def mapped_world(bpy, rgb, strength=1.0):
    """A world whose Background reads an equirectangular Environment Texture of the linear
    (H, W, 3) float image ``rgb`` (row 0 at the bottom, as Blender stores pixels)."""
    world = uniform_world(bpy, (0.5, 0.5, 0.5), strength)
    height, width = rgb.shape[:2]
    image = bpy.data.images.new('Sky Map', width, height, float_buffer=True)
    rgba = np.concatenate([rgb, np.ones((height, width, 1))], axis=2).astype(np.float32)
    image.pixels.foreach_set(rgba.ravel())
    texture = world.node_tree.nodes.new('ShaderNodeTexEnvironment')
    texture.image = image
    world.node_tree.links.new(texture.outputs['Color'],
                              world.node_tree.nodes['Background'].inputs['Color'])
    return world


def read_color(mesh, name):
    attr = mesh.attributes[name]
    rgba = np.empty(len(mesh.vertices) * 4, dtype=np.float32)
    attr.data.foreach_get('color', rgba)
    return rgba.reshape(-1, 4)


def grid_plane(bpy, name, size, cuts, z=0.0):
    """A size x size floor of cuts x cuts quads at height z, facing +Z."""
    u = np.linspace(-size / 2, size / 2, cuts + 1)
    xs, ys = np.meshgrid(u, u, indexing='ij')
    verts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], axis=1)
    idx = np.arange(verts.shape[0]).reshape(cuts + 1, cuts + 1)
    faces = [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1])
             for i in range(cuts) for j in range(cuts)]
    return mesh_object(bpy, name, verts, faces)


def box_under_area_light(bpy, light_size=1.0, kind='AREA'):
    floor = grid_plane(bpy, 'Floor', 4.0, 40)
    mesh_object(bpy, 'Box', location=(0, 0, 0.25), scale=(0.5, 0.5, 0.5))
    light = bpy.data.lights.new('Key', kind)
    light.energy = 200.0
    if kind == 'AREA':
        light.size = light_size
    obj = bpy.data.objects.new('Key', light)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (0.3, 0.2, 2.0)
    bpy.context.view_layer.update()
    return floor, obj
