"""Evaluated Blender scene -> volume_gi_addon.SceneData (plain numpy arrays, world space)."""

import hashlib
import math
from typing import NamedTuple

import numpy as np

from ..volume_gi_addon import Light, SceneData, SceneObject, ViewCamera, VolumeGIError
from ..volume_gi_addon.grid import bounds
from ..volume_gi_addon.scene import coordinate_problem
from ..volume_gi_addon.receivers import corner_receivers
from .world import BLACK, world_light

# Object types whose evaluated geometry converts to a mesh, so they occlude light.
MESH_LIKE = {'MESH', 'CURVE', 'SURFACE', 'META', 'FONT'}
NO_MATERIAL_ALBEDO = (0.8, 0.8, 0.8)
# The volumes span every occluder. When the whole scene is this many times wider than the box
# holding 98 % of its vertices, a few far objects coarsen every voxel: say which.
STRETCH = 4.0
PERCENTILE_SAMPLE = 50_000  # triangle corners it is measured on, at most about


class Surface(NamedTuple):
    """The triangles of a receiving mesh as it is baked, for an image bake: per triangle its
    corners' face-corner (loop) indices of the original mesh, world positions and unit shading
    normals, and its material slot."""

    loops: np.ndarray  # (T, 3) int
    points: np.ndarray  # (T, 3, 3) float64
    normals: np.ndarray  # (T, 3, 3) float64
    material: np.ndarray  # (T,) int


class ReceiverSlice(NamedTuple):
    """Rows ``start:start+count`` of the receiver arrays are the receivers of ``object.data``:
    its distinct (vertex, corner normal) pairs, which ``corners`` folds back into vertices or
    face corners (volume_gi_addon.receivers). ``surface``: its Surface, when asked for."""

    object: object  # original (not evaluated) bpy Object
    start: int
    count: int
    corners: object  # CornerReceivers
    surface: Surface = None


class Capture(NamedTuple):
    scene: SceneData
    receivers: list  # of ReceiverSlice
    warnings: list  # of str, for the operator's report

    def to_domain(self, colors, domain='POINT'):
        """(R, 3) values at the receivers -> (V, 3) per vertex ('POINT', as a Cycles vertex
        bake averages face corners) or per face corner ('CORNER') of every receiving object,
        concatenated in the order of ``receivers``."""
        return np.concatenate([r.corners.to_domain(colors[r.start:r.start + r.count], domain)
                               for r in self.receivers])


def _matrix(m):
    return np.array(m, dtype=np.float64).reshape(4, 4)


def _to_world(points, matrix):
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _normals_to_world(normals, matrix):
    # Normals follow the inverse-transpose so non-uniform scale keeps them perpendicular;
    # row vectors times inv(M) is (inv(M)^T n)^T. pinv, because an object scaled to zero on
    # one axis must not stop the bake.
    world = normals @ np.linalg.pinv(matrix[:3, :3])
    length = np.linalg.norm(world, axis=1, keepdims=True)
    return world / np.maximum(length, 1e-30)


def _vertex_arrays(mesh):
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    normal = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get('co', co)
    mesh.vertex_normals.foreach_get('vector', normal)
    return co.reshape(n, 3).astype(np.float64), normal.reshape(n, 3).astype(np.float64)


def _corner_arrays(mesh):
    """(vertex of each face corner (C,), its shading normal (C, 3)), in mesh space."""
    c = len(mesh.loops)
    vertex = np.empty(c, dtype=np.int32)
    normal = np.empty(c * 3, dtype=np.float32)
    mesh.loops.foreach_get('vertex_index', vertex)
    mesh.corner_normals.foreach_get('vector', normal)
    return vertex, normal.reshape(c, 3).astype(np.float64)


def _principled_base_color(tree):
    output = tree.get_output_node('ALL')
    candidates = []
    if output is not None and output.inputs['Surface'].is_linked:
        candidates.append(output.inputs['Surface'].links[0].from_node)
    candidates.extend(tree.nodes)
    for node in candidates:
        if node.bl_idname == 'ShaderNodeBsdfPrincipled':
            base = node.inputs['Base Color']
            return None if base.is_linked else tuple(base.default_value[:3])
    return None


def material_albedo(material):
    """Linear RGB albedo: the Principled BSDF's unlinked Base Color, else the viewport colour."""
    if material is None:
        return NO_MATERIAL_ALBEDO
    if material.node_tree is not None:
        color = _principled_base_color(material.node_tree)
        if color is not None:
            return color
    return tuple(material.diffuse_color[:3])


def _albedo_table(obj, mesh):
    """(M, 3) float32 albedo of each material slot of the evaluated object (its slots resolve
    object- versus data-linked materials), one default row without materials."""
    materials = [slot.material for slot in obj.material_slots] or list(mesh.materials)
    return np.array([material_albedo(m) for m in materials] or [NO_MATERIAL_ALBEDO],
                    dtype=np.float32)


def _triangle_arrays(mesh):
    """(the vertex of each triangle corner (T, 3), each triangle's material index (T,))."""
    mesh.calc_loop_triangles()
    t = len(mesh.loop_triangles)
    corners = np.empty(t * 3, dtype=np.int32)
    mat_index = np.empty(t, dtype=np.int32)
    mesh.loop_triangles.foreach_get('vertices', corners)
    mesh.loop_triangles.foreach_get('material_index', mat_index)
    return corners.reshape(t, 3), mat_index


def _light(obj, matrix):
    data = obj.data
    kwargs = dict(kind=data.type, matrix=matrix, color=tuple(data.color), power=float(data.energy),
                  name=obj.original.name)
    if data.type in {'POINT', 'SPOT', 'AREA'}:
        kwargs['radius'] = float(data.shadow_soft_size)
    if data.type == 'AREA':
        size_y = data.size_y if data.shape in {'RECTANGLE', 'ELLIPSE'} else data.size
        kwargs.update(size=(float(data.size), float(size_y)), shape=data.shape)
    if data.type == 'SPOT':
        kwargs.update(spot_size=float(data.spot_size), spot_blend=float(data.spot_blend))
    if data.type == 'SUN':
        kwargs['angle'] = float(data.angle)
    return Light(**kwargs)


def _camera(depsgraph):
    """(the scene camera as a ViewCamera (horizontal field of view, render aspect), or None
    without a perspective one; a note saying why there is none, for the view volume's error)."""
    scene = depsgraph.scene
    if scene.camera is None:
        return None, "the scene has no camera: set one in Scene Properties"
    if scene.camera.data.type != 'PERSP':
        kind = scene.camera.data.type.lower().replace('ortho', 'orthographic')
        return None, (f"the scene camera '{scene.camera.name}' is {kind}, and a volume spaced "
                      "in 1/depth needs a perspective one: set its Type to Perspective")
    obj = scene.camera.evaluated_get(depsgraph)
    cam = obj.data
    render = scene.render
    aspect = (render.resolution_x * render.pixel_aspect_x) / (render.resolution_y *
                                                              render.pixel_aspect_y)
    fit = cam.sensor_fit
    if fit == 'AUTO':  # the sensor width spans the image's longer side
        fit = 'HORIZONTAL' if aspect >= 1 else 'VERTICAL'
    if fit == 'HORIZONTAL':
        sensor = cam.sensor_width
        fov_x = 2 * math.atan(sensor / (2 * cam.lens))
    else:  # the sensor spans the image height; widen by the aspect
        sensor = cam.sensor_height if cam.sensor_fit == 'VERTICAL' else cam.sensor_width
        fov_x = 2 * math.atan(aspect * sensor / (2 * cam.lens))
    return ViewCamera(_matrix(obj.matrix_world), fov_x, aspect), ''


def _surface(mesh, co, corner_normal, matrix):
    """The Surface of ``mesh`` (vertex positions ``co``, corner normals (C, 3)) in world space."""
    mesh.calc_loop_triangles()
    t = len(mesh.loop_triangles)
    loops = np.empty(t * 3, np.int32)
    material = np.empty(t, np.int32)
    mesh.loop_triangles.foreach_get('loops', loops)
    mesh.loop_triangles.foreach_get('material_index', material)
    loops = loops.reshape(t, 3)
    vertex = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get('vertex_index', vertex)
    normals = _normals_to_world(corner_normal[loops.ravel()], matrix).reshape(t, 3, 3)
    return Surface(loops, _to_world(co[vertex[loops.ravel()]], matrix).reshape(t, 3, 3),
                   normals, material)


def _receiver(original, mesh, co, normal, warnings):
    """(the vertex positions and the corner normals of the mesh the receivers are read
    from, that mesh, and the CornerReceivers of the original mesh, where colours are
    written), in mesh space.

    ``mesh`` (with ``co``/``normal``) is the evaluated mesh; it is used when its vertices and
    corners map one to one onto the original's.
    """
    base = original.data
    corners = _corner_arrays(mesh)
    if len(co) != len(base.vertices) or len(corners[0]) != len(base.loops):
        warnings.append(f"'{original.name}': modifiers change the vertex count "
                        f"({len(base.vertices)} -> {len(co)}), so the undeformed mesh is baked")
        mesh = base
        co, normal = _vertex_arrays(base)
        corners = _corner_arrays(base)
    return co, corners[1], mesh, corner_receivers(*corners, normal)


class _Local(NamedTuple):
    """What capture reads from one evaluated object, in its own space: its vertices (V, 3),
    its triangles' corner vertices (T, 3) and material indices (T,), the digest of those
    vertices and triangles (its SceneObject's key: instances of one mesh share it), and
    when it receives, the receivers' positions (R, 3) and CornerReceivers, and the warnings
    reading it gave."""

    co: np.ndarray
    triangles: np.ndarray
    material: np.ndarray
    key: str
    points: np.ndarray = None
    corners: object = None
    warnings: tuple = ()


def _read_local(original, mesh, receives, surfaces):
    """The _Local of an evaluated object from its ``mesh`` (and the Surface of a receiver,
    in world space, when ``surfaces`` is a matrix; else None)."""
    co, normal = _vertex_arrays(mesh)
    triangles, material = _triangle_arrays(mesh)
    key = hashlib.blake2b(co.tobytes() + triangles.tobytes(), digest_size=16).hexdigest()
    if not receives:
        return _Local(co, triangles, material, key), None
    warnings = []
    source_co, corner_normal, source, corners = _receiver(original, mesh, co, normal, warnings)
    surface = None if surfaces is None else _surface(source, source_co, corner_normal, surfaces)
    return _Local(co, triangles, material, key, source_co[corners.vertex], corners,
                  tuple(warnings)), surface


def _fingerprint(mesh):
    """What capture reads from ``mesh`` that an edit can change: its vertices, its corners'
    vertices and normals, its face count and faces' materials (arrays; a bake writing
    colours changes none of them). Read through the attribute API, about a millisecond for
    14k vertices (``loops`` would take 10 ms for the corners' vertices alone)."""
    attribute = mesh.attributes.get
    arrays = [np.array([len(mesh.polygons)])]
    for collection, name, dtype, width in (
            (mesh.vertices, 'co', np.float32, 3),
            (getattr(attribute('.corner_vert'), 'data', ()), 'value', np.int32, 1),
            (mesh.corner_normals, 'vector', np.float32, 3),
            (getattr(attribute('material_index'), 'data', ()), 'value', np.int32, 1)):
        values = np.empty(len(collection) * width, dtype)
        if len(collection):
            collection.foreach_get(name, values)
        arrays.append(values)
    return arrays


def _same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


class MeshCache:
    """What capture read from each mesh object, kept between the captures of a live preview
    so that a moved light or a moved rigid object reads no mesh again (docs/design.md, Live
    preview). ``edited(objects)`` takes the evaluated objects the depsgraph reported a
    geometry update for: it compares what their meshes hold now with what was read
    (``_fingerprint``) and forgets those that changed, since a bake's own colour writes come
    as geometry updates too. Instanced geometry is always read again."""

    def __init__(self):
        self._entries = {}  # original object name -> (fingerprint, receives, _Local)

    def clear(self):
        self._entries.clear()

    def edited(self, objects):
        """Whether any of the evaluated ``objects`` that have geometry changed what capture
        reads (one it never read counts as changed); the changed ones are read again at the
        next capture."""
        changed = False
        for obj in objects:
            if obj.type not in MESH_LIKE:
                continue
            name = obj.original.name_full
            entry = self._entries.get(name)
            if entry is None or obj.type != 'MESH' or not _same(_fingerprint(obj.data),
                                                                entry[0]):
                self._entries.pop(name, None)
                changed = True
        return changed

    def local(self, original, receives):
        """The kept _Local of ``original`` when read for the same ``receives``, else None
        (read it, then ``keep``)."""
        entry = self._entries.get(original.name_full)
        return entry[2] if entry is not None and entry[1] == receives else None

    def keep(self, obj, original, receives, local):
        if obj.type == 'MESH':
            self._entries[original.name_full] = (_fingerprint(obj.data), receives, local)

    def forget_missing(self, names):
        """Drop the objects not in ``names`` (deleted or hidden since)."""
        for name in set(self._entries) - set(names):
            del self._entries[name]


def _stretching(objects):
    """A warning naming the objects far from the rest that stretch the scene's bounds more
    than STRETCH times, or ''. ``objects``: (name, (V, 3) world vertices) pairs."""
    corners = np.concatenate([t for _, t in objects])
    sample = corners[::len(corners) // PERCENTILE_SAMPLE + 1]  # as good a percentile, faster
    lo, hi = np.percentile(sample, 1, axis=0), np.percentile(sample, 99, axis=0)
    core = float((hi - lo).max())
    corner_lo, corner_hi = bounds(corners)
    whole = float((corner_hi - corner_lo).max())
    if not whole > STRETCH * max(core, 1e-9):
        return ''
    margin = 0.25 * core
    far = sorted({name for name, t in objects if len(t) and (
        np.any(bounds(t)[0] < lo - margin) or np.any(bounds(t)[1] > hi + margin))})
    return (f"Objects far from the rest stretch the volumes: {', '.join(far[:5])}"
            f"{' ...' if len(far) > 5 else ''}. The scene is {whole:.3g} m across and 98 % of "
            f"its vertices lie within {core:.3g} m, so voxels are about {whole / core:.0f}x "
            "coarser and contact shadows fade; hide far objects for renders (Object "
            "Properties > Visibility) to leave them out")


def capture(depsgraph, only_selected=False, only_selected_lights=False, surfaces=False,
            cache=None, read_world=True):
    """Gather occluders, lights, world and receivers from an evaluated depsgraph.

    Every visible mesh-like object and instance occludes. Receivers are the distinct (vertex,
    corner normal) pairs of visible mesh objects (only the selected ones with
    ``only_selected``), as a Cycles vertex bake lights them; each original mesh is baked once.
    Lights are the visible ones whose ``volume_gi.use`` is on (and, with
    ``only_selected_lights``, that are selected). With ``surfaces`` each receiver carries its
    Surface (an image bake's triangles). A MeshCache as ``cache`` keeps what was read from
    each mesh for the next capture. The world's light (ops.world) is read with
    ``read_world`` (only the sky light sees it), and its sun discs join the lights. Raises
    VolumeGIError when there is nothing to bake.
    """
    view_layer = depsgraph.view_layer
    warnings = []
    tris, albedo, lights, owners, read, vertices, objects = [], [], [], [], [], [], []
    points, normals, receivers = [], [], []
    baked_meshes = {}
    start = first = 0  # the next receiver's and the next triangle's index
    hidden = set()
    for inst in depsgraph.object_instances:
        if not inst.show_self:
            continue
        obj = inst.object
        if obj.original.hide_render or (inst.is_instance and inst.parent.original.hide_render):
            hidden.add(obj.original.name)  # a Cycles bake leaves them out
            continue
        matrix = _matrix(inst.matrix_world)
        if obj.type == 'LIGHT':
            chosen = obj.original.volume_gi.use and (
                not only_selected_lights or obj.original.select_get(view_layer=view_layer))
            if chosen:
                lights.append(_light(obj, matrix))
            continue
        if obj.type not in MESH_LIKE:
            continue
        original = obj.original
        receives = bool(not inst.is_instance and obj.type == 'MESH' and
                        len(original.data.vertices) and
                        (not only_selected or original.select_get(view_layer=view_layer)))
        if receives and original.data in baked_meshes:
            warnings.append(f"'{original.name}' shares its mesh with "
                            f"'{baked_meshes[original.data]}', which alone is baked")
            receives = False
        cached = cache is not None and not inst.is_instance and not surfaces
        local = cache.local(original, receives) if cached else None
        surface = None
        if local is None:
            mesh = obj.to_mesh()
            if mesh is None:
                continue
            try:
                local, surface = _read_local(original, mesh, receives,
                                             matrix if surfaces else None)
                if cached:
                    cache.keep(obj, original, receives, local)
            finally:
                obj.to_mesh_clear()
        world_co = _to_world(local.co, matrix)
        problem = coordinate_problem(world_co)
        if problem:
            raise VolumeGIError(f"Object '{original.name}' has vertices at {problem}; fix "
                                "or delete them (or hide the object for renders)")
        world = world_co[local.triangles]
        table = _albedo_table(obj, obj.data)
        # A mirroring transform turns the winding round; put it back, as Blender's own
        # renderers do, so outward faces stay counter-clockwise (the SDF's sign reads it).
        tris.append(world[:, ::-1] if np.linalg.det(matrix[:3, :3]) < 0 else world)
        objects.append(SceneObject(first, len(world), matrix, local.key))
        first += len(world)
        owners.append(original.name)
        read.append(original.name_full)
        vertices.append(world_co)
        albedo.append(table[np.clip(local.material, 0, len(table) - 1)])
        if not receives:
            continue
        baked_meshes[original.data] = original.name
        warnings.extend(local.warnings)
        p = _to_world(local.points, matrix)
        points.append(p)
        normals.append(_normals_to_world(local.corners.normal, matrix))
        receivers.append(ReceiverSlice(original, start, len(p), local.corners, surface))
        start += len(p)
    if cache is not None:
        cache.forget_missing(read)

    if not receivers:
        which = "selected" if only_selected else "visible"
        raise VolumeGIError(f"Nothing to bake: no {which} mesh objects with vertices")
    if hidden:
        names = sorted(hidden)
        warnings.append(f"{len(names)} objects hidden for renders were left out, as Cycles "
                        f"does: {', '.join(names[:5])}{' ...' if len(names) > 5 else ''}")
    stretched = _stretching(list(zip(owners, vertices)))
    if stretched:
        warnings.append(stretched)
    camera, camera_note = _camera(depsgraph)
    world = depsgraph.scene.world
    # Last: rendering a world adds and removes data, after which the depsgraph is stale.
    world = world_light(world and world.original, warnings) if read_world else BLACK
    scene = SceneData(
        triangles=np.concatenate(tris).astype(np.float32),
        triangle_albedo=np.concatenate(albedo).astype(np.float32),
        receiver_points=np.concatenate(points).astype(np.float32),
        receiver_normals=np.concatenate(normals).astype(np.float32),
        lights=tuple(lights) + world.suns,
        world_color=world.color,
        world_strength=world.strength,
        camera=camera,
        world_map=world.map,
        objects=tuple(objects),
        extra=dict(camera_note=camera_note),
    )
    return Capture(scene, receivers, warnings)
