"""Irradiance slices benchmark: time per full update and shading, and error against Cycles.

Run from the repository root:  .venv/bin/python -m bench.bench_slices [--runs N]
Prints a table, writes bench/results/slices.json and docs/slices_speed_accuracy.png.

The scene is plain numpy (volume_gi_addon/primitives.py): a 4 m floor (16 x 16 quads) and a
0.5 m box (each face 8 x 8 quads), 1,280 triangles, under a 1 m square area light of 200 W
at (0.3, 0.2, 2.0); the receivers are the 141 x 141 = 19,881 vertices of a finely cut copy of
the floor. The same scene is built in bpy and baked by Cycles (DIFFUSE, direct only, colour
off, black world): the reference every configuration is measured against. Two reference bakes
with different seeds give the reference's own noise.
"""

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np

from bench.chart import cycles_line, labelled_line
from tools.blender_env import install
from tools.build_extension import ROOT
from tools.cycles import bake_diffuse_direct

RESULTS = ROOT / 'bench' / 'results' / 'slices.json'
CHART = ROOT / 'docs' / 'slices_speed_accuracy.png'
SLICE_COUNTS = (16, 32, 64, 128)
RESOLUTIONS = (128, 256)
CYCLES_SAMPLES = (16, 64, 256)
REFERENCE_SAMPLES = 1024
FLOOR, FLOOR_CUTS = 4.0, 140
BOX_LO, BOX_HI = (-0.25, -0.25, 0.0), (0.25, 0.25, 0.5)
LIGHT_AT, LIGHT_SIZE, LIGHT_POWER = (0.3, 0.2, 2.0), 1.0, 200.0


def median(values):
    return float(statistics.median(values))


def scene_arrays():
    """(triangles (T, 3, 3), receiver points (N, 3), normals (N, 3), scene.Light)."""
    from volume_gi_addon import primitives
    from volume_gi_addon.scene import Light
    tris = np.concatenate([primitives.plane((0, 0, 0), (FLOOR, FLOOR), (16, 16)),
                           primitives.box(BOX_LO, BOX_HI, 8)])
    u = np.linspace(-FLOOR / 2, FLOOR / 2, FLOOR_CUTS + 1)
    xs, ys = np.meshgrid(u, u, indexing='ij')
    points = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    m = np.eye(4)
    m[:3, 3] = LIGHT_AT
    light = Light('AREA', m, (1.0, 1.0, 1.0), LIGHT_POWER, size=(LIGHT_SIZE, LIGHT_SIZE),
                  shape='SQUARE', name='Key')
    return tris, points, normals, light


def build_blender_scene(bpy, points):
    """The same scene in bpy; returns the floor object (vertices in ``points``' order)."""
    from volume_gi_addon import primitives
    bpy.ops.wm.read_factory_settings(use_empty=True)
    world = bpy.data.worlds.new('Black')
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes['Background'].inputs['Strength'].default_value = 0.0
    bpy.context.scene.world = world
    n = FLOOR_CUTS + 1
    idx = np.arange(n * n).reshape(n, n)
    faces = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1)
    floor = _mesh(bpy, 'Floor', points, faces.reshape(-1, 4))
    box = primitives.box(BOX_LO, BOX_HI, 1).reshape(-1, 3)
    _mesh(bpy, 'Box', box, np.arange(len(box)).reshape(-1, 3), merge=True)
    light = bpy.data.lights.new('Key', 'AREA')
    light.energy = LIGHT_POWER
    light.size = LIGHT_SIZE
    obj = bpy.data.objects.new('Key', light)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = LIGHT_AT
    bpy.context.view_layer.update()
    return floor


def _mesh(bpy, name, verts, faces, merge=False):
    import bmesh
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts, float).tolist(), [], np.asarray(faces).tolist())
    if merge:  # a triangle soup -> a closed mesh
        bm = bmesh.new()
        bm.from_mesh(mesh)
        bmesh.ops.remove_doubles(bm, verts=bm.verts, dist=1e-6)
        bm.to_mesh(mesh)
        bm.free()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def relative_rmse(values, reference):
    return float(np.sqrt(np.mean((values - reference) ** 2)) / reference.mean())


def _scene_data(scene):
    from volume_gi_addon import SceneData
    tris, points, normals, light = scene
    return SceneData(tris, np.zeros((len(tris), 3)), points, normals, (light,))


def time_config(engine, scene, slice_count, res, runs, regions=2):
    """Medians over ``runs`` bakes (refresh ALL: every one a full update) of each stage."""
    from volume_gi_addon import BakeSettings, slices

    data = _scene_data(scene)
    settings = BakeSettings(method='SLICES', slices_model='SLICES', slice_count=slice_count,
                            slice_resolution=res, light_regions=regions)
    slices.bake(data, settings, engine)  # warm up
    stages, walls, colors = [], [], None
    for _ in range(runs):
        start = time.perf_counter()
        result = slices.bake(data, settings, engine)
        walls.append(time.perf_counter() - start)
        stages.append(result.timings)
        colors = result.colors
        assert not result.warnings, result.warnings
    row = {key: median([t[key] for t in stages]) for key in stages[0]}
    row['full_update'] = median([t['slices_geometry'] + t['slices_propagate'] for t in stages])
    row['bake'] = median(walls)
    return row, colors[:, 0]


def time_traced(engine, scene, runs):
    """The default, traced model (no stack): median bake and stages, and its colours."""
    from volume_gi_addon import BakeSettings, slices

    data = _scene_data(scene)
    settings = BakeSettings(method='SLICES')
    slices.bake(data, settings, engine)  # warm up
    walls, bakes = [], []
    for _ in range(runs):
        start = time.perf_counter()
        bakes.append(slices.bake(data, settings, engine))
        walls.append(time.perf_counter() - start)
    row = {key: median([b.timings[key] for b in bakes]) for key in bakes[0].timings}
    row['bake'] = median(walls)
    return row, bakes[-1].colors[:, 0]


def partial_update(engine, scene, runs, slice_count=64, res=256):
    """Median wall time of a bake refreshing a quarter of the slices (the talk's demo)."""
    from volume_gi_addon import BakeSettings, slices

    data = _scene_data(scene)
    settings = BakeSettings(method='SLICES', slices_model='SLICES', slice_count=slice_count,
                            slice_resolution=res, slice_refresh='QUARTER')
    slices.bake(data, settings, engine)  # the full update that the quarters then refresh
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        slices.bake(data, settings, engine)
        times.append(time.perf_counter() - start)
    engine.clear_cache('SLICES')
    return median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=7, help='repeats per timing (median)')
    parser.add_argument('--reference-samples', type=int, default=REFERENCE_SAMPLES)
    args = parser.parse_args()
    install(ROOT / 'out' / 'bench_slices_user')
    import bpy

    from volume_gi_addon import BakeSettings, Engine, slices

    engine = Engine()
    scene = scene_arrays()
    tris, points, normals, light = scene
    exact = slices.rect_irradiance(points, normals, light)
    results = {'machine': {'cpu_count': os.cpu_count(), 'platform': platform.platform(),
                           'load_average_at_start': os.getloadavg()},
               'runs': args.runs,
               'scene': {'triangles': int(len(tris)), 'receivers': int(len(points)),
                         'light': f'{LIGHT_SIZE} m square, {LIGHT_POWER} W at {LIGHT_AT}'},
               'settings': {'rays': 16, 'regions': 2}, 'configs': []}

    floor = build_blender_scene(bpy, points)
    reference, ref_seconds = bake_diffuse_direct(bpy, [floor], samples=args.reference_samples)
    reference = reference['Floor'][:, 0]
    second, _ = bake_diffuse_direct(bpy, [floor], samples=args.reference_samples, seed=7)
    # Two independent bakes differ by sqrt(2) times each one's noise.
    ref_noise = relative_rmse(second['Floor'][:, 0], reference) / np.sqrt(2)
    shadow = exact - reference > 0.02 * exact.max()  # where the box's shadow matters
    results['reference'] = {'samples': args.reference_samples, 'seconds': ref_seconds,
                            'relative_rmse_noise': ref_noise,
                            'unshadowed_relative_rmse': relative_rmse(exact, reference),
                            'shadow_vertices': int(shadow.sum())}
    results['cycles'] = []
    for samples in CYCLES_SAMPLES:
        baked, seconds = bake_diffuse_direct(bpy, [floor], samples=samples, seed=1)
        results['cycles'].append({'samples': samples, 'seconds': seconds,
                                  'relative_rmse': relative_rmse(baked['Floor'][:, 0], reference)})

    def shadow_rmse(values):
        return float(np.sqrt(np.mean((values[shadow] - reference[shadow]) ** 2)) /
                     reference[shadow].mean())

    for res in RESOLUTIONS:
        for count in SLICE_COUNTS:
            row, ours = time_config(engine, scene, count, res, args.runs)
            row.update(slice_count=count, slice_res=res, relative_rmse=relative_rmse(ours, reference),
                       shadow_relative_rmse=shadow_rmse(ours),
                       max_abs_error=float(np.abs(ours - reference).max() / exact.max()))
            results['configs'].append(row)
            print(f"  {count:4d} x {res}^2: full update {row['full_update'] * 1e3:7.1f} ms", flush=True)
    results['regions'] = []
    for regions in (1, 2, 3, 4):
        row, ours = time_config(engine, scene, 64, 256, args.runs, regions)
        row.update(regions=regions, relative_rmse=relative_rmse(ours, reference),
                   shadow_relative_rmse=shadow_rmse(ours))
        results['regions'].append(row)
    results['partial_update_64x256_stride4'] = partial_update(engine, scene, args.runs)
    traced, ours = time_traced(engine, scene, args.runs)
    results['traced'] = dict(traced, relative_rmse=relative_rmse(ours, reference),
                             shadow_relative_rmse=shadow_rmse(ours),
                             max_abs_error=float(np.abs(ours - reference).max() / exact.max()))
    # A bake that finds no pooled device buffers (the first of a process) pays their page
    # faults on first touch.
    engine.release()
    start = time.perf_counter()
    slices.bake(_scene_data(scene), BakeSettings(method='SLICES', slices_model='SLICES',
                                                 slice_count=64, slice_resolution=256), engine)
    results['bake_64x256_fresh_buffers'] = time.perf_counter() - start
    results['machine']['load_average_at_end'] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1))
    print_table(results)
    chart(results)
    print(f"\n{RESULTS}\n{CHART}")


def print_table(results):
    ref = results['reference']
    print(f"\n{results['scene']['triangles']} triangles, {results['scene']['receivers']} "
          f"receivers, {results['scene']['light']}; medians of {results['runs']} runs")
    print(f"Cycles reference {ref['samples']} spp: {ref['seconds']:.1f} s, its own noise "
          f"{ref['relative_rmse_noise']:.4f} rel. RMSE; no shadows at all: "
          f"{ref['unshadowed_relative_rmse']:.4f}")
    print(f"{'slices':>6} {'res':>4} {'geometry':>9} {'propagate':>10} {'full upd.':>10} "
          f"{'shade':>7} {'bake':>8}   {'rel.RMSE':>8} {'shadow':>7} {'max':>6}   (ms)")
    for r in results['configs']:
        print(f"{r['slice_count']:6d} {r['slice_res']:4d} {r['slices_geometry'] * 1e3:9.1f} "
              f"{r['slices_propagate'] * 1e3:10.1f} {r['full_update'] * 1e3:10.1f} "
              f"{r['slices_shade'] * 1e3:7.1f} {r['bake'] * 1e3:8.1f}   "
              f"{r['relative_rmse']:8.4f} {r['shadow_relative_rmse']:7.4f} "
              f"{r['max_abs_error']:6.3f}")
    for c in results['cycles']:
        print(f"Cycles {c['samples']:4d} spp: {c['seconds']:6.2f} s  rel. RMSE {c['relative_rmse']:.4f}")
    for r in results['regions']:
        print(f"64 x 256^2, light in {r['regions']}x{r['regions']} regions: full update "
              f"{r['full_update'] * 1e3:.1f} ms, rel. RMSE {r['relative_rmse']:.4f}, shadow "
              f"{r['shadow_relative_rmse']:.4f}")
    t = results['traced']
    print(f"traced (the default, no stack): bake {t['bake'] * 1e3:.1f} ms, rel. RMSE "
          f"{t['relative_rmse']:.4f}, shadow {t['shadow_relative_rmse']:.4f}, max "
          f"{t['max_abs_error']:.3f}")
    print(f"partial update (64 x 256^2, a quarter of the slices): "
          f"{results['partial_update_64x256_stride4'] * 1e3:.1f} ms; a bake with fresh device "
          f"buffers: {results['bake_64x256_fresh_buffers'] * 1e3:.1f} ms")


def chart(results):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.6))
    for res, marker in zip(RESOLUTIONS, 'os'):
        labelled_line(ax, [r for r in results['configs'] if r['slice_res'] == res],
                      'full_update', 'relative_rmse', lambda r: str(r['slice_count']),
                      marker=marker, label=f'slices, {res}$^2$ texels (labels: slice count)')
    labelled_line(ax, results.get('regions', []), 'full_update', 'relative_rmse',
                  lambda r: f"{r['regions']}x{r['regions']}", offset=(4, -10), marker='D',
                  ls=':', color='purple', label='64 x 256$^2$, light split in n x n regions')
    if 'traced' in results:
        t = results['traced']
        ax.plot(t['bake'], t['relative_rmse'], '*', ms=11, color='tab:red',
                label='traced, the default (its whole bake: no stack)')
    cycles_line(ax, results['cycles'])
    ref = results['reference']
    ax.axhline(ref['relative_rmse_noise'], color='grey', ls=':', lw=1,
               label=f"noise of the {ref['samples']} spp reference")
    ax.axhline(ref['unshadowed_relative_rmse'], color='red', ls='--', lw=1,
               label='no shadows (analytic light only)')
    ax.axvline(0.25, color='green', ls=':', lw=1, label='target: 0.25 s (64 x 256$^2$)')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('full update (geometry + propagation), s (log)')
    ax.set_ylabel(f"relative RMSE vs Cycles {ref['samples']} spp (log)")
    ax.set_title(f"Irradiance slices: {results['scene']['receivers']} floor vertices, "
                 f"{results['scene']['triangles']} triangles, 1 area light", fontsize=9)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7, loc='lower left')
    fig.tight_layout()
    CHART.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(CHART, dpi=110)


if __name__ == '__main__':
    main()
