"""Scenes the benchmarks bake, built in a live bpy session (the extension installed)."""

from pathlib import Path

import bmesh

ROOT = Path(__file__).resolve().parent.parent
CORNELL_OBJ = ROOT.parent / 'shared' / 'data' / 'cornell_box' / 'CornellBox-Original.obj'


def meshes(bpy):
    return [obj for obj in bpy.context.scene.objects if obj.type == 'MESH']


def demo(bpy, keep_lights=False):
    """The built-in demo scene (13.7k vertices, 27.5k triangles); without its area light
    unless ``keep_lights``, so a Cycles bake sees the uniform sky alone."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.volume_gi.demo_scene()
    if not keep_lights:
        for obj in [obj for obj in bpy.context.scene.objects if obj.type == 'LIGHT']:
            bpy.data.objects.remove(obj)
    return meshes(bpy)


def cornell(bpy, edge=0.08):
    """The Cornell box, its quads cut so no edge is longer than ``edge`` (of the box's ~2 m):
    vertex colours need vertices. The ceiling light's emission is turned off so Cycles sees
    only the uniform world, the light Volume GI's sky bake models."""
    bpy.ops.wm.read_homefile(use_empty=True)
    if not CORNELL_OBJ.exists():
        raise FileNotFoundError(f"{CORNELL_OBJ} is missing (shared/ beside the checkout)")
    bpy.ops.wm.obj_import(filepath=str(CORNELL_OBJ))
    for mat in bpy.data.materials:
        if mat.node_tree:
            for node in mat.node_tree.nodes:
                if node.type == 'BSDF_PRINCIPLED':
                    node.inputs['Emission Strength'].default_value = 0.0
    for obj in meshes(bpy):
        bm = bmesh.new()
        bm.from_mesh(obj.data)
        longest = max((e.calc_length() for e in bm.edges), default=0.0)
        cuts = int(longest * max(obj.scale) / edge)
        if cuts:
            bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts, use_grid_fill=True)
        bmesh.ops.triangulate(bm, faces=bm.faces[:])
        bm.to_mesh(obj.data)
        bm.free()
    _white_world(bpy)
    return meshes(bpy)


def dense(bpy):
    """The demo scene plus three finely tessellated spheres: 23k vertices and 46k triangles,
    the size the foundation issue's speed target names (about 20k and 50k)."""
    demo(bpy)
    for i, (segments, rings) in enumerate(((96, 48), (80, 40), (64, 32))):
        bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, radius=0.35,
                                             location=(-1.2 + 1.2 * i, 1.4, 0.35))
    return meshes(bpy)


def _white_world(bpy):
    world = bpy.data.worlds.new('White')
    if world.node_tree is None:
        world.use_nodes = True
    bg = world.node_tree.nodes['Background']
    bg.inputs['Color'].default_value = (1, 1, 1, 1)
    bg.inputs['Strength'].default_value = 1.0
    bpy.context.scene.world = world
