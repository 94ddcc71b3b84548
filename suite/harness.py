"""Suite scenes in a live Blender: build, set up for one method, capture, fold receivers back
to vertices, and the key that ties a stored reference to the scene it was made from.

``start()`` installs the extension into an isolated Blender user folder and must run before
anything imports bpy.
"""

import hashlib

import numpy as np

from tools.blender_env import install
from tools.build_extension import ROOT

USER_DIR = ROOT / 'out' / 'suite_user'
REFERENCES = ROOT / 'suite' / 'references'


class Harness:
    """The installed extension's engine and capture, over the suite's scenes. ``module`` is
    the extension as Blender installed it; by default it is installed now into USER_DIR."""

    def __init__(self, module=None):
        self.module = module or install(USER_DIR)
        import bpy
        self.bpy = bpy
        self.addon = self.module.volume_gi_addon
        self.engine = self.addon.Engine()

    def build(self, suite_scene, method):
        """An empty file, the scene built in it, and only what ``method`` measures left on:
        the sky sees the world and its suns; the light methods see their lights and a black
        world; the view volume's lights cast no shadows (its reference is the exact
        unshadowed sum). Returns the mesh objects that receive."""
        bpy = self.bpy
        bpy.ops.wm.read_homefile(use_empty=True)
        suite_scene.build(bpy)
        scene = bpy.context.scene
        for obj in scene.objects:
            if obj.type == 'LIGHT':
                obj.hide_render = ((method == 'SKY' and obj.data.type != 'SUN') or
                                   (method == 'SLICES' and obj.data.type != 'AREA'))
                obj.volume_gi.use = not obj.hide_render  # nor chosen (capture reads 'use')
            elif obj.type == 'MESH':
                obj.visible_shadow = method != 'VIEW_VOLUME'
        if method != 'SKY' and scene.world is not None and scene.world.node_tree is not None:
            scene.world.node_tree.nodes['Background'].inputs['Strength'].default_value = 0.0
        bpy.context.view_layer.update()
        return sorted((obj for obj in scene.objects if obj.type == 'MESH'), key=lambda o: o.name)

    def capture(self):
        """The evaluated scene as the Bake operator captures it (a Capture)."""
        return self.module.ops.capture.capture(self.bpy.context.evaluated_depsgraph_get())

    @staticmethod
    def stack(captured, per_object):
        """Cycles' {object name: (V, 3)} in the order of ``captured.to_domain``."""
        return np.concatenate([per_object[r.object.name] for r in captured.receivers])


GRAIN = 1e-4  # metres (and normal components): finer differences do not change a reference


def _rows(array):
    """(N, K) rows rounded to GRAIN, as a sorted, hashable int64 array."""
    q = np.round(np.asarray(array, np.float64).reshape(len(array), -1) / GRAIN).astype(np.int64)
    return q[np.lexsort(q.T[::-1])] if len(q) else q


def canonical_order(captured):
    """A permutation of the captured vertices (``captured.to_domain`` order) that sorts them
    by object name, then position: the order references are stored in. Blender versions
    order vertices and objects differently; positions and names do not change."""
    positions = captured.to_domain(captured.scene.receiver_points.astype(np.float64))
    names = np.concatenate([np.full(r.corners.vertex_count, r.object.name, dtype=object)
                            for r in captured.receivers])
    q = np.round(positions / GRAIN).astype(np.int64)
    rank = {name: i for i, name in enumerate(sorted(set(names)))}
    return np.lexsort((q[:, 2], q[:, 1], q[:, 0], np.array([rank[n] for n in names])))


def scene_key(captured, method, samples):
    """What a reference depends on, independent of the order of triangles, vertices and
    objects: the captured geometry (to GRAIN), receivers, lights, world, method and sample
    count. A stored reference whose key differs is stale."""
    data = captured.scene
    digest = hashlib.blake2b(digest_size=12)
    corners = np.round(data.triangles / GRAIN).astype(np.int64).reshape(-1, 3)
    triangle = np.repeat(np.arange(len(data.triangles)), 3)  # corners sorted per triangle:
    tris = corners[np.lexsort((*corners.T[::-1], triangle))].reshape(-1, 9)
    for rows in (np.column_stack([tris, np.round(data.triangle_albedo / GRAIN)]),
                 np.column_stack([data.receiver_points, data.receiver_normals])):
        digest.update(_rows(rows).tobytes())
    for light in sorted(data.lights, key=lambda light: light.name):
        digest.update(repr((light.kind, np.round(light.matrix, 4).tolist(),
                            np.round(light.color, 4).tolist(), round(light.power, 4),
                            light.size, light.shape, round(light.spot_size, 4),
                            round(light.spot_blend, 4)) +
                           ((round(light.angle, 6),) if light.kind == 'SUN' else ())).encode())
    digest.update(repr((np.round(data.world_color, 4).tolist(), round(data.world_strength, 4),
                        method, samples)).encode())
    if data.world_map is not None:
        digest.update(np.round(data.world_map, 4).tobytes())
    return digest.hexdigest()


def reference_path(name, method):
    return REFERENCES / f'{name}.{method.lower()}.npz'


def save_reference(name, method, captured, key, values, half_difference, meta):
    """Store (V, 3) ``values`` and ``half_difference`` (in capture order) canonically."""
    order = canonical_order(captured)
    REFERENCES.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(reference_path(name, method), key=key,
                        values=values[order].astype(np.float16),
                        half_difference=half_difference[order].astype(np.float16), **meta)


def load_reference(name, method, captured, samples):
    """(values (V, 3), half the difference of its two seeds (V, 3), its metadata dict), in
    the capture's vertex order; None when missing or stale."""
    path = reference_path(name, method)
    if not path.exists():
        return None
    with np.load(path) as data:
        if str(data['key']) != scene_key(captured, method, samples):
            return None
        order = canonical_order(captured)
        values, half = np.empty(data['values'].shape), np.empty(data['values'].shape)
        values[order], half[order] = data['values'], data['half_difference']
        meta = {k: data[k].item() for k in data.files
                if k not in ('values', 'half_difference', 'key')}
        return values, half, meta
