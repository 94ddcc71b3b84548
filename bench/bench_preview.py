"""Live-preview update loop: how long from a change in the scene to the written attribute.

For each scene and method the preview is started, then each kind of change is made
``--runs`` times, each followed by ``view_layer.update()`` (in background mode that is when
Blender runs the depsgraph handler, which bakes and writes before it returns): a light moves
a few centimetres, a setting changes, a rigid object moves. Every update is timed from the
change to the written attribute.

Run from the repository root:  .venv/bin/python -m bench.bench_preview [--runs N]
Prints medians, worsts and updates per second against the targets (a light move >= 20 per
second, an object move >= 10, no update over twice the median), and after each kind of
change how many timer updates the preview took to catch up with a full bake (a traced
model refreshes a share of its receivers per update: Preview Budget); writes
bench/results/preview.json and the README's table, bench/results/preview.md.
"""

import argparse
import json
import os
import platform
import statistics
import time

from tools.blender_env import install
from tools.build_extension import ROOT

RESULTS = ROOT / 'bench' / 'results' / 'preview.json'
TABLE = ROOT / 'bench' / 'results' / 'preview.md'  # the README's table
TARGETS = {'light': 20.0, 'object': 10.0}  # updates per second


def _demo(bpy, module):
    """The demo room, with two point lights for the view volume."""
    module.ops.demo.build_demo_scene(bpy.context.scene)
    for index, location in enumerate(((1.0, -1.5, 1.2), (-1.5, 0.5, 2.0))):
        light = bpy.data.objects.new(f'Point {index}', bpy.data.lights.new(f'Point {index}',
                                                                           'POINT'))
        light.location = location
        bpy.context.scene.collection.objects.link(light)
    objects = {o.name: o for o in bpy.context.scene.objects}
    return objects['Volume GI Demo Key Light'], objects['Point 0'], objects['Sphere']


def _yard(bpy, harness_scene):
    """The suite's tilted light over the courtyard (about 21k receivers), with a point light,
    a camera and a white sky."""
    from suite import scenes  # imported after install(): it imports bpy
    harness_scene.build(bpy)
    scenes._camera('Camera', (0.0, -9.0, 6.0), (0.0, 0.0, 0.5))
    scene = bpy.context.scene
    light = bpy.data.objects.new('Point', bpy.data.lights.new('Point', 'POINT'))
    light.location = (0.5, 0.5, 1.5)
    scene.collection.objects.link(light)
    scene.world.node_tree.nodes['Background'].inputs['Strength'].default_value = 1.0
    objects = {o.name: o for o in scene.objects}
    return objects['Area Light'], light, objects['Torus']


SETTING = {'SKY': ('k', 0.05, 0.07), 'SLICES': ('light_regions', 4, 3),
           'VIEW_VOLUME': ('view_filter', 'NONE', 'SPLAT')}


def _changes(bpy, module, props, method, area, point, mover):
    """name -> a function making the i-th change of that kind."""
    light = point if method == 'VIEW_VOLUME' else area
    name, a, b = SETTING[method]

    def move_light(i):
        light.location.x += 0.03 if i % 2 else -0.03

    def setting(i):
        setattr(props, name, a if i % 2 else b)
        module.ops.preview.poll()  # the timer's check: a setting sends the depsgraph nothing

    def move_object(i):
        mover.location.x += 0.03 if i % 2 else -0.03
    return {'light': move_light, 'setting': setting, 'object': move_object}


def _time_loop(bpy, module, change, runs):
    """Seconds per update, and the median of each stage of the bakes they made."""
    scene = bpy.context.scene
    last = module.ops.bake.last_bake
    walls, stages = [], []
    for i in range(runs + 2):
        before = last(scene)
        start = time.perf_counter()
        change(i)
        bpy.context.view_layer.update()
        wall = time.perf_counter() - start
        if i >= 2:  # the first two warm what the kind of change needs
            walls.append(wall)
            after = last(scene)
            stages.append(after['timings'] if after is not before else {})
    names = sorted({stage for timings in stages for stage in timings})
    return walls, {stage: statistics.median([t.get(stage, 0.0) for t in stages])
                   for stage in names}


def _catch_up(bpy, module):
    """After the changes stop: the timer's ticks (run here by hand) until the preview holds
    a full bake again, and how long they took."""
    preview, start, ticks = module.ops.preview, time.perf_counter(), 0
    while preview.catching_up(bpy.context.scene):
        preview.poll()
        ticks += 1
    return ticks, time.perf_counter() - start


def markdown(rows):
    """The README's table: per scene, method and change the median and worst update, updates
    a second against the target, and the catch-up after the changes stop."""
    lines = ['| scene (receivers) | method | change | median | worst | updates/s | '
             'target | caught up after |', '|---|---|---|---|---|---|---|---|']
    for r in rows:
        if not r['stages_ms']:  # the handler baked nothing: the method does not see it
            lines.append(f"| {r['scene']} ({r['receivers']:,}) | {r['method'].lower()} | "
                         f"{r['change']} | no bake: the method does not see it | | | | |")
            continue
        target = TARGETS.get(r['change'])
        verdict = '—' if target is None else (
            f"≥ {target:.0f}: {'met' if r['updates_per_s'] >= target else 'missed'}")
        catch = ('at once' if not r['catch_up_updates'] else
                 f"{r['catch_up_updates']} updates, {r['catch_up_s']:.2f} s")
        lines.append(f"| {r['scene']} ({r['receivers']:,}) | {r['method'].lower()} | "
                     f"{r['change']} | {r['median_ms']:.0f} ms | {r['worst_ms']:.0f} ms | "
                     f"{r['updates_per_s']:.1f} | {verdict} | {catch} |")
    return '\n'.join(lines) + '\n'


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=20, help='updates per kind of change')
    args = parser.parse_args()
    module = install(ROOT / 'out' / 'bench_user')

    import bpy

    from suite import SCENES, scenes  # noqa: F401  (scenes registers the suite's scenes)
    builds = {'demo': lambda: _demo(bpy, module),
              'tilted_light_yard': lambda: _yard(bpy, SCENES['tilted_light_yard'])}
    rows = []
    for scene_name, build in builds.items():
        for method in ('SKY', 'SLICES', 'VIEW_VOLUME'):
            bpy.ops.wm.read_homefile(use_empty=True)
            area, point, mover = build()
            props = bpy.context.scene.volume_gi
            props.method = method
            assert bpy.ops.volume_gi.preview() == {'FINISHED'}
            error = module.ops.preview.last_error()
            assert not error, error
            receivers = module.ops.bake.last_bake(bpy.context.scene)['receivers']
            for kind, change in _changes(bpy, module, props, method, area, point, mover).items():
                walls, stages = _time_loop(bpy, module, change, args.runs)
                ticks, seconds = _catch_up(bpy, module)
                median = statistics.median(walls)
                row = dict(scene=scene_name, method=method, receivers=receivers, change=kind,
                           median_ms=1e3 * median, worst_ms=1e3 * max(walls),
                           updates_per_s=1 / median, catch_up_updates=ticks,
                           catch_up_s=seconds, stages_ms={k: 1e3 * v
                                                                for k, v in stages.items()})
                rows.append(row)
                target = TARGETS.get(kind)
                verdict = ('' if target is None else
                           f" (target {target:.0f}/s: {'met' if row['updates_per_s'] >= target else 'missed'})")
                print(f"{scene_name:18s} {method:11s} {kind:8s} median {row['median_ms']:7.1f} ms  "
                      f"worst {row['worst_ms']:7.1f} ms ({max(walls) / median:.1f}x)  "
                      f"{row['updates_per_s']:5.1f}/s{verdict}; caught up in {ticks} updates, "
                      f"{seconds:.2f} s", flush=True)
                print('    ' + ', '.join(f"{k} {v:.1f}" for k, v in row['stages_ms'].items()),
                      flush=True)
            bpy.ops.volume_gi.preview()  # stop
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(dict(machine=platform.processor() or platform.machine(),
                                       cpus=os.cpu_count(), runs=args.runs, rows=rows),
                                  indent=1) + '\n')
    TABLE.write_text(markdown(rows))
    print(f"wrote {RESULTS.relative_to(ROOT)} and {TABLE.relative_to(ROOT)}")


if __name__ == '__main__':
    main()
