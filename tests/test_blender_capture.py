"""ops.capture: evaluated Blender scene -> world-space arrays."""

import math

import numpy as np
import pytest

from blender_scenes import CUBE_VERTS, grid_plane, mapped_world, mesh_object, plane, uniform_world


@pytest.fixture
def capture(volume_gi, bpy):
    def run(only_selected=False):
        return volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get(), only_selected)
    return run


def _matrix(obj):
    return np.array(obj.matrix_world, dtype=float)


def _rows(a):
    """Rows sorted lexicographically, to compare point sets regardless of order."""
    a = np.round(np.asarray(a, dtype=float).reshape(-1, 3), 5)
    return a[np.lexsort(a.T[::-1])]


def test_transformed_object_triangles_and_receivers_are_in_world_space(bpy, capture):
    obj = mesh_object(bpy, 'Box', location=(1.0, 2.0, 3.0), rotation=(0.3, 0.2, 0.1),
                      scale=(2.0, 1.0, 0.5))
    # matrix_world set through the data API is stale until evaluation; capture must not care.
    got = capture()
    bpy.context.view_layer.update()
    m = _matrix(obj)
    world = CUBE_VERTS @ m[:3, :3].T + m[:3, 3]
    assert not np.allclose(world, CUBE_VERTS)

    assert got.scene.triangles.shape == (12, 3, 3)
    assert np.allclose(np.unique(_rows(got.scene.triangles), axis=0), _rows(world), atol=1e-5)
    # Flat-shaded: every vertex is a receiver once per face normal it meets (3 on a cube).
    assert [(r.object.name, r.start, r.count) for r in got.receivers] == [('Box', 0, 24)]
    assert np.allclose(np.unique(np.round(got.scene.receiver_points, 4), axis=0),
                       np.unique(np.round(world, 4), axis=0), atol=1e-3)
    local_n = np.array([p.normal for p in obj.data.polygons])
    expected = local_n @ np.linalg.inv(m[:3, :3])  # rows: (M^-T n)^T
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    nearest = np.abs(got.scene.receiver_normals[:, None, :] - expected[None]).max(axis=2).min(axis=1)
    assert nearest.max() < 1e-5, "each receiver has one of the faces' world normals"


def test_smooth_vertices_are_one_receiver_each_and_hard_edges_split(bpy, capture):
    obj = mesh_object(bpy, 'Box', location=(1.0, 2.0, 3.0), rotation=(0.3, 0.2, 0.1),
                      scale=(2.0, 1.0, 0.5))
    for polygon in obj.data.polygons:
        polygon.use_smooth = True
    got = capture()
    bpy.context.view_layer.update()
    m = _matrix(obj)
    assert got.receivers[0].count == 8
    local_n = np.empty(24, dtype=np.float32)
    obj.data.vertex_normals.foreach_get('vector', local_n)
    local_n = local_n.reshape(8, 3)
    expected = local_n @ np.linalg.inv(m[:3, :3])  # rows: (M^-T n)^T
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    naive = local_n @ m[:3, :3].T
    naive /= np.linalg.norm(naive, axis=1, keepdims=True)
    assert np.allclose(got.scene.receiver_normals, expected, atol=1e-5)
    assert not np.allclose(got.scene.receiver_normals, naive, atol=1e-3)  # scale is non-uniform
    # One flat face on the smooth cube: its four vertices get its normal as well.
    obj.data.polygons[0].use_smooth = False
    obj.data.update()
    assert capture().receivers[0].count == 12


def test_collection_instances_occlude_but_do_not_receive(bpy, capture):
    source = bpy.data.collections.new('Source')  # not linked to the scene: seen only via instances
    mesh_object(bpy, 'Instanced Box', collection=source)
    for x in (-5.0, 5.0):
        empty = bpy.data.objects.new(f'Instance {x}', None)
        empty.instance_type = 'COLLECTION'
        empty.instance_collection = source
        empty.location = (x, 0.0, 0.0)
        bpy.context.scene.collection.objects.link(empty)
    plane(bpy, 'Floor')
    got = capture()
    assert len(got.scene.triangles) == 12 + 12 + 2
    centres = got.scene.triangles.mean(axis=1)
    assert np.sum(centres[:, 0] < -4) == 12 and np.sum(centres[:, 0] > 4) == 12
    assert [r.object.name for r in got.receivers] == ['Floor']
    assert len(got.scene.receiver_points) == 4


def test_albedo_from_principled_base_colour_and_fallbacks(bpy, capture):
    principled = bpy.data.materials.new('Principled')
    if principled.node_tree is None:  # Blender 4.x
        principled.use_nodes = True
    principled.node_tree.nodes['Principled BSDF'].inputs['Base Color'].default_value = (0.2, 0.4, 0.6, 1)
    principled.diffuse_color = (0.9, 0.9, 0.9, 1)  # must be ignored: the node wins

    linked = bpy.data.materials.new('Linked')
    if linked.node_tree is None:
        linked.use_nodes = True
    tree = linked.node_tree
    rgb = tree.nodes.new('ShaderNodeRGB')
    tree.links.new(rgb.outputs[0], tree.nodes['Principled BSDF'].inputs['Base Color'])
    linked.diffuse_color = (0.1, 0.9, 0.3, 1)

    box = mesh_object(bpy, 'Two Materials')
    box.data.materials.append(principled)
    box.data.materials.append(linked)
    box.data.polygons.foreach_set('material_index', [0, 1, 0, 1, 0, 0])
    mesh_object(bpy, 'No Material', location=(3, 0, 0))

    got = capture()
    albedo = got.scene.triangle_albedo
    first, second = albedo[:12], albedo[12:]
    assert np.sum(np.all(np.isclose(first, (0.2, 0.4, 0.6)), axis=1)) == 8
    assert np.sum(np.all(np.isclose(first, (0.1, 0.9, 0.3)), axis=1)) == 4
    assert np.allclose(second, 0.8)


def test_object_linked_material_slot_wins_over_mesh_material(bpy, capture):
    on_mesh, on_object = bpy.data.materials.new('On Mesh'), bpy.data.materials.new('On Object')
    on_mesh.diffuse_color, on_object.diffuse_color = (1, 0, 0, 1), (0, 0, 1, 1)
    for material in (on_mesh, on_object):
        if material.node_tree is not None:  # Blender 5 gives every new material a Principled
            material.node_tree.nodes.remove(material.node_tree.nodes['Principled BSDF'])
    box = mesh_object(bpy, 'Box')
    box.data.materials.append(on_mesh)
    box.material_slots[0].link = 'OBJECT'
    box.material_slots[0].material = on_object
    assert np.allclose(capture().scene.triangle_albedo, (0, 0, 1))


def test_modifiers_changing_vertex_count_fall_back_to_base_mesh(bpy, capture):
    box = mesh_object(bpy, 'Subdivided')
    box.modifiers.new('Subdivision', 'SUBSURF').levels = 1
    got = capture()
    assert len(got.scene.triangles) == 48  # modifiers apply to occluders
    assert len(got.scene.receiver_points) == 24  # but colours live on the base mesh: 8 x 3 faces
    assert np.allclose(np.unique(_rows(got.scene.receiver_points), axis=0), _rows(CUBE_VERTS))
    assert any("vertex count" in w and 'Subdivided' in w for w in got.warnings)


def test_deforming_modifiers_move_receivers(bpy, capture):
    box = mesh_object(bpy, 'Displaced')
    displace = box.modifiers.new('Displace', 'DISPLACE')
    displace.strength, displace.mid_level = 1.0, 0.0  # no texture: every vertex moves 1 m out
    got = capture()
    radius = np.linalg.norm(got.scene.receiver_points, axis=1)
    assert np.allclose(radius, math.sqrt(0.75) + 1.0, atol=1e-4)
    assert not got.warnings


def test_only_selected_limits_receivers_not_occluders(bpy, capture):
    chosen = mesh_object(bpy, 'Chosen')
    mesh_object(bpy, 'Other', location=(3, 0, 0))
    chosen.select_set(True)
    got = capture(only_selected=True)
    assert [r.object.name for r in got.receivers] == ['Chosen']
    assert len(got.scene.triangles) == 24
    assert len(capture().receivers) == 2


@pytest.mark.parametrize('hide', ['hide_viewport', 'eye icon', 'hide_render'])
def test_hidden_objects_are_ignored(bpy, capture, hide):
    mesh_object(bpy, 'Shown')
    hidden = mesh_object(bpy, 'Hidden', location=(3, 0, 0))
    if hide == 'eye icon':
        hidden.hide_set(True)
    else:
        setattr(hidden, hide, True)
    got = capture()
    assert len(got.scene.triangles) == 12
    assert [r.object.name for r in got.receivers] == ['Shown']
    # Hidden for renders: a Cycles bake leaves it out, and so do we, saying so.
    assert any("hidden for renders" in w and 'Hidden' in w for w in got.warnings) == \
        (hide == 'hide_render')


def test_linked_duplicates_are_baked_once(bpy, capture):
    first = mesh_object(bpy, 'First')
    twin = bpy.data.objects.new('Twin', first.data)
    bpy.context.scene.collection.objects.link(twin)
    twin.location = (3, 0, 0)
    got = capture()
    assert len(got.scene.triangles) == 24
    assert len(got.receivers) == 1
    assert any('shares its mesh' in w for w in got.warnings)


def test_lights_are_read_after_evaluation(bpy, capture):
    mesh_object(bpy, 'Box')
    point = bpy.data.lights.new('Point', 'POINT')
    point.energy, point.color, point.shadow_soft_size = 100.0, (1.0, 0.5, 0.25), 0.3
    point_obj = bpy.data.objects.new('Point', point)
    bpy.context.scene.collection.objects.link(point_obj)
    point_obj.location = (1.0, 2.0, 3.0)  # moved after linking: stale until evaluated
    area = bpy.data.lights.new('Area', 'AREA')
    area.shape, area.size, area.size_y = 'RECTANGLE', 2.0, 3.0
    bpy.context.scene.collection.objects.link(bpy.data.objects.new('Area', area))
    spot = bpy.data.lights.new('Spot', 'SPOT')
    spot.spot_size, spot.spot_blend = 0.8, 0.25
    bpy.context.scene.collection.objects.link(bpy.data.objects.new('Spot', spot))
    sun = bpy.data.lights.new('Sun', 'SUN')
    sun.energy, sun.angle = 3.0, 0.05
    sun_obj = bpy.data.objects.new('Sun', sun)
    bpy.context.scene.collection.objects.link(sun_obj)
    sun_obj.rotation_euler = (0.0, 0.5, 0.0)

    lights = {light.name: light for light in capture().scene.lights}
    assert set(lights) == {'Point', 'Area', 'Spot', 'Sun'}
    p = lights['Point']
    assert p.kind == 'POINT' and p.power == 100.0 and np.allclose(p.color, (1.0, 0.5, 0.25))
    assert np.allclose(p.matrix[:3, 3], (1.0, 2.0, 3.0)) and p.radius == pytest.approx(0.3)
    assert lights['Area'].kind == 'AREA' and lights['Area'].shape == 'RECTANGLE'
    assert lights['Area'].size == (2.0, 3.0)
    assert lights['Spot'].spot_size == pytest.approx(0.8)
    assert lights['Spot'].spot_blend == pytest.approx(0.25)
    s = lights['Sun']
    assert s.kind == 'SUN' and s.power == 3.0 and s.angle == pytest.approx(0.05)
    assert np.allclose(s.toward, (np.sin(0.5), 0.0, np.cos(0.5)))  # its local +Z


def test_world_colour_and_strength(bpy, capture):
    mesh_object(bpy, 'Box')
    got = capture()
    assert got.scene.world_color == (0.0, 0.0, 0.0) and got.scene.world_strength == 0.0
    uniform_world(bpy, (0.2, 0.3, 0.4), 2.5)
    got = capture()
    assert np.allclose(got.scene.world_color, (0.2, 0.3, 0.4))
    assert got.scene.world_strength == pytest.approx(2.5)
    assert got.scene.world_map is None


def test_an_environment_texture_world_is_read_as_a_map(bpy, capture):
    mesh_object(bpy, 'Box')
    rows, columns = np.meshgrid(np.arange(64), np.arange(128), indexing='ij')
    rgb = np.stack([rows / 63.0, columns / 127.0, np.full(rows.shape, 0.25)], axis=-1)
    mapped_world(bpy, rgb, 3.0)
    got = capture()
    assert got.scene.world_strength == pytest.approx(3.0)
    world_map = got.scene.world_map
    assert world_map.shape == (32, 64, 3)
    expected = rgb.reshape(32, 2, 64, 2, 3).mean(axis=(1, 3))  # 2 x 2 texels each
    assert np.allclose(world_map, expected, atol=1e-6)
    weight = np.sin((np.arange(32) + 0.5) / 32 * np.pi)[:, None, None]  # a row's solid angle
    mean = (expected * weight).sum(axis=(0, 1)) / (weight.sum() * 64)
    assert np.allclose(got.scene.world_color, mean, atol=1e-6)
    assert not any('viewport colour' in w for w in got.warnings)
    # An 8-bit sRGB image is linearised: 0.5 stored is 0.214 of light.
    texture = bpy.context.scene.world.node_tree.nodes['Environment Texture']
    texture.image = bpy.data.images.new('Byte Sky', 16, 8)
    texture.image.pixels.foreach_set(np.full(16 * 8 * 4, 0.5, np.float32))
    got = capture()
    assert got.scene.world_map.shape == (8, 16, 3)
    assert np.allclose(got.scene.world_map, 0.2140, atol=2e-3)


@pytest.mark.parametrize('only_selected', [False, True])
def test_nothing_to_bake_raises(bpy, volume_gi, capture, only_selected):
    light = bpy.data.objects.new('Light', bpy.data.lights.new('Light', 'POINT'))
    bpy.context.scene.collection.objects.link(light)
    if only_selected:
        mesh_object(bpy, 'Unselected')
    # The installed extension's own copy of the engine, not the checkout's volume_gi_addon.
    with pytest.raises(volume_gi.volume_gi_addon.VolumeGIError, match="Nothing to bake"):
        capture(only_selected)



def test_only_chosen_lights_are_captured(bpy, capture, volume_gi):
    mesh_object(bpy, 'Box')
    names = ('Key', 'Fill', 'Rim')
    objs = {}
    for name in names:
        obj = bpy.data.objects.new(name, bpy.data.lights.new(name, 'AREA'))
        bpy.context.scene.collection.objects.link(obj)
        objs[name] = obj
    assert all(obj.volume_gi.use for obj in objs.values()), "lights are used by default"
    objs['Fill'].volume_gi.use = False
    got = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get())
    assert {light.name for light in got.scene.lights} == {'Key', 'Rim'}
    objs['Key'].select_set(True)
    objs['Fill'].select_set(True)  # selected but switched off: still out
    got = volume_gi.ops.capture.capture(bpy.context.evaluated_depsgraph_get(),
                                        only_selected_lights=True)
    assert {light.name for light in got.scene.lights} == {'Key'}


def test_a_far_object_that_stretches_the_volumes_is_named(bpy, capture):
    grid_plane(bpy, 'Floor', 4.0, 20)
    mesh_object(bpy, 'Box', location=(0.0, 0.0, 0.5))
    assert not any('stretch the volumes' in w for w in capture().warnings)
    plane(bpy, 'Stray', size=0.1, location=(500.0, 0.0, 0.0))
    warnings = [w for w in capture().warnings if 'stretch the volumes' in w]
    assert len(warnings) == 1 and 'volumes: Stray. The scene is 502 m across' in warnings[0]


@pytest.mark.parametrize('scale', [(1.0, 1.0, 1.0), (-1.0, 1.0, 1.0), (1.5, -2.0, -0.5)])
def test_triangles_wind_outward_under_mirroring_transforms(bpy, capture, scale):
    # The SDF reads a face's winding for the sign next to it; a negative scale must not turn
    # the cube inside out (it darkened a mirrored cube by 27 %).
    mesh_object(bpy, 'Box', location=(1.0, 2.0, 3.0), scale=scale)
    bpy.context.view_layer.update()
    tris = capture().scene.triangles.astype(np.float64)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    outward = np.einsum('ij,ij->i', n, tris.mean(axis=1) - tris.reshape(-1, 3).mean(axis=0))
    assert np.all(outward > 0)


def test_a_mesh_cache_reads_only_what_changed_and_gives_what_a_fresh_capture_gives(
        bpy, volume_gi):
    # The live preview's captures: a moved object, a recoloured material, an edited mesh or a
    # new modifier give exactly the arrays of a capture without the cache; a bake's own
    # colour write (a geometry update too) reads nothing again.
    module = volume_gi.ops.capture
    floor = grid_plane(bpy, 'Floor', 4.0, 8)
    box = mesh_object(bpy, 'Box', location=(0, 0, 0.5), rotation=(0.1, 0.2, 0.3))
    cache = module.MeshCache()
    reads = []
    real = module._read_local
    module._read_local = lambda *a: (reads.append(a[0].name), real(*a))[1]
    try:
        def same_as_fresh():
            depsgraph = bpy.context.evaluated_depsgraph_get()
            cached, fresh = module.capture(depsgraph, cache=cache), module.capture(depsgraph)
            for field in ('triangles', 'triangle_albedo', 'receiver_points',
                          'receiver_normals'):
                assert np.array_equal(getattr(cached.scene, field),
                                      getattr(fresh.scene, field)), field
            assert cached.warnings == fresh.warnings

        def edited():
            depsgraph = bpy.context.evaluated_depsgraph_get()
            return cache.edited([o.evaluated_get(depsgraph) for o in (floor, box)])
        same_as_fresh()
        reads.clear()
        box.location.x += 0.4
        box.rotation_euler.z += 0.5
        bpy.context.view_layer.update()
        same_as_fresh()
        assert reads == ['Floor', 'Box'], "only the uncached capture read the meshes"
        volume_gi.ops.writeback.write_colors(floor.data, 'VolumeGI', np.ones((81, 3)))
        bpy.context.view_layer.update()
        assert not edited(), "our own colours change nothing capture reads"
        box.data.vertices[0].co.z += 0.3
        box.data.update()
        bpy.context.view_layer.update()
        assert edited()
        reads.clear()
        same_as_fresh()
        assert reads == ['Box', 'Floor', 'Box'], "the edited mesh read again, and only it"
        box.modifiers.new('Bevel', 'BEVEL')
        bpy.context.view_layer.update()
        assert edited()
        same_as_fresh()
        material = bpy.data.materials.new('Red')
        material.diffuse_color = (0.9, 0.1, 0.1, 1.0)
        box.data.materials.append(material)
        bpy.context.view_layer.update()
        same_as_fresh()
    finally:
        module._read_local = real
