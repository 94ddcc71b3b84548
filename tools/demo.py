"""End-to-end demo: build and install the extension, bake the demo scene with each method,
render each bake and put them side by side.

Run from the repository root: .venv/bin/python -m tools.demo
Writes out/demo.blend (every bake as its own colour attribute, the sky light active) and
out/demo.png (Workbench, baked colours shown unshaded, one panel per method).
"""

import subprocess
import sys
import time

from .blender_env import install
from .build_extension import ROOT

OUT = ROOT / 'out'
# (method, attribute, panel title); the sky light last, so it is the active attribute.
BAKES = (('SLICES', 'VolumeGI Slices', 'Irradiance slices (area light)'),
         ('VIEW_VOLUME', 'VolumeGI View', 'View volume (light as a point, unshadowed)'),
         ('SKY', 'VolumeGI', 'SDF sky light (white world)'))


def main():
    timings = {}
    start = time.perf_counter()
    install(OUT / 'blender_user')
    timings['build + install'] = time.perf_counter() - start

    import bpy
    import numpy as np

    start = time.perf_counter()
    bpy.ops.volume_gi.demo_scene()
    timings['demo scene'] = time.perf_counter() - start
    props = bpy.context.scene.volume_gi
    meshes = [obj.data for obj in bpy.context.scene.objects if obj.type == 'MESH']
    for method, attribute, _ in BAKES:
        props.method, props.attribute_name = method, attribute
        start = time.perf_counter()
        bpy.ops.volume_gi.bake()
        timings[f'bake {method}'] = time.perf_counter() - start
        rgb = np.concatenate([_colors(mesh, attribute) for mesh in meshes])
        print(f"{method}: {len(rgb)} vertices into '{attribute}', RGB mean per vertex "
              f"min {rgb.mean(axis=1).min():.3f} mean {rgb.mean():.3f} "
              f"max {rgb.mean(axis=1).max():.3f}")
    blend = OUT / 'demo.blend'
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False)

    start = time.perf_counter()
    panels = []
    for method, attribute, title in BAKES:
        png = OUT / f'demo_{method.lower()}.png'
        subprocess.run([sys.executable, '-m', 'tools.render_workbench', str(blend), str(png),
                        '--attribute', attribute], cwd=ROOT, check=True)
        panels.append((png, f"{title}\nbaked in {timings[f'bake {method}']:.2f} s "
                            "(first bake of a process: kernels load too)"))
    timings['render (subprocess)'] = time.perf_counter() - start
    side_by_side(panels, OUT / 'demo.png')

    for stage, seconds in timings.items():
        print(f"{stage:>20}: {seconds:6.2f} s")
    print(f"{blend}\n{OUT / 'demo.png'}")


def _colors(mesh, attribute):
    import numpy as np
    rgba = np.empty(len(mesh.vertices) * 4, dtype=np.float32)
    mesh.attributes[attribute].data.foreach_get('color', rgba)
    return rgba.reshape(-1, 4)[:, :3]


def side_by_side(panels, png):
    """One image of the rendered panels in a row, each titled."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.5))
    for ax, (image, title) in zip(axes, panels):
        ax.imshow(plt.imread(image))
        ax.set_title(title, fontsize=10)
        ax.axis('off')
    fig.suptitle('Volume GI demo scene, 13,740 vertices: each method baked by bpy.ops.volume_gi.bake()',
                 fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(png, dpi=100)


if __name__ == '__main__':
    main()
