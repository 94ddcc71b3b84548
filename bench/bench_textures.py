"""Image-texture bake benchmark: a 1024² atlas and one 1024² image per object, sky light, on
the 46k-triangle scene, timed through the operator after the kernels are compiled.

Run from the repository root:  .venv/bin/python -m bench.bench_textures [--runs N]
Prints medians per stage and the ratio to the target (1024², 50k triangles, <= 2 s);
writes bench/results/textures.json.
"""

import argparse
import json
import os
import platform
import statistics
import time

from tools.blender_env import install
from tools.build_extension import ROOT

RESULTS = ROOT / 'bench' / 'results' / 'textures.json'
TARGET_SECONDS = 2.0
SIZE = 1024


def median(values):
    return float(statistics.median(values))


def _atlas(bpy, objects):
    """One material on every object whose active Image Texture node holds one SIZE² float
    image, and one Lightmap Pack over all of them, so they share it without overlapping."""
    image = bpy.data.images.new('Atlas', SIZE, SIZE, float_buffer=True)
    material = bpy.data.materials.new('Atlas')
    if material.node_tree is None:  # Blender 4.x
        material.use_nodes = True
    node = material.node_tree.nodes.new('ShaderNodeTexImage')
    node.image = image
    material.node_tree.nodes.active = node
    for obj in objects:
        obj.data.materials.clear()
        obj.data.materials.append(material)
        obj.select_set(True)
    with bpy.context.temp_override(selected_objects=objects, active_object=objects[0],
                                   object=objects[0]):
        bpy.ops.uv.lightmap_pack(PREF_CONTEXT='ALL_FACES', PREF_PACK_IN_ONE=True,
                                 PREF_NEW_UVLAYER=True)


def _time_bakes(bpy, module, runs):
    """Median per-stage timings of ``runs`` operator bakes (volumes kept between them, as
    when an artist re-bakes), and of the same with the volumes rebuilt each time."""
    scene = bpy.context.scene
    last = module.ops.bake.last_bake
    engine = module.ops.bake.get_engine()
    assert bpy.ops.volume_gi.bake() == {'FINISHED'}  # compiles the kernels
    rows = {}
    for label, clear in (('volumes_kept', False), ('volumes_rebuilt', True)):
        samples = []
        for _ in range(runs):
            if clear:
                engine.clear_cache('SKY')
            start = time.perf_counter()
            assert bpy.ops.volume_gi.bake() == {'FINISHED'}
            timings = dict(last(scene)['timings'], wall=time.perf_counter() - start)
            samples.append(timings)
        rows[label] = {stage: median([t.get(stage, 0.0) for t in samples])
                       for stage in samples[0]}
        rows[label]['worst_wall'] = max(t['wall'] for t in samples)
    rows['texels'] = last(scene)['receivers']
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5, help='bakes per timing (median)')
    args = parser.parse_args()
    module = install(ROOT / 'out' / 'bench_user')

    import bpy

    from . import scenes

    results = {'machine': {'cpu_count': os.cpu_count(), 'platform': platform.platform()},
               'runs': args.runs, 'size': SIZE, 'target_seconds': TARGET_SECONDS, 'cases': {}}
    for case in ('atlas', 'per_object'):
        objects = scenes.dense(bpy)
        props = bpy.context.scene.volume_gi
        props.target, props.image_size = 'IMAGE_TEXTURES', SIZE
        if case == 'atlas':
            _atlas(bpy, objects)
        else:
            assert bpy.ops.volume_gi.lightmap_uvs() == {'FINISHED'}
        depsgraph = bpy.context.evaluated_depsgraph_get()
        triangles = sum(len(o.evaluated_get(depsgraph).data.loop_triangles) for o in objects)
        row = _time_bakes(bpy, module, args.runs)
        row.update(triangles=triangles, objects=len(objects))
        results['cases'][case] = row
        kept = row['volumes_kept']
        stages = '  '.join(f"{k} {v * 1e3:.0f}" for k, v in kept.items() if k != 'worst_wall')
        print(f"{case}: {len(objects)} objects, {triangles} triangles, {row['texels']} texels "
              f"in {SIZE}² image{'s' * (case != 'atlas')}\n"
              f"  volumes kept    ms: {stages}\n"
              f"  volumes rebuilt: wall {row['volumes_rebuilt']['wall']:.2f} s "
              f"(worst {row['volumes_rebuilt']['worst_wall']:.2f} s)\n"
              f"  median wall {kept['wall']:.2f} s = {kept['wall'] / TARGET_SECONDS:.2f} x the "
              f"{TARGET_SECONDS:.0f} s target")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1))
    print(RESULTS)


if __name__ == '__main__':
    main()
