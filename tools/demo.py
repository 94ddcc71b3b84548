"""End-to-end demo: build and install the extension, bake the demo scene, render it.

Run from the repository root: .venv/bin/python -m tools.demo
Writes out/demo.blend and out/demo.png (Workbench, baked colours shown unshaded).
"""

import subprocess
import sys
import time

from .blender_env import install
from .build_extension import ROOT

OUT = ROOT / 'out'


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

    start = time.perf_counter()
    bpy.ops.volume_gi.bake()
    timings['bake'] = time.perf_counter() - start

    name = bpy.context.scene.volume_gi.attribute_name
    meshes = [obj.data for obj in bpy.context.scene.objects if obj.type == 'MESH']
    colors = []
    for mesh in meshes:
        rgba = np.empty(len(mesh.vertices) * 4, dtype=np.float32)
        mesh.attributes[name].data.foreach_get('color', rgba)
        colors.append(rgba.reshape(-1, 4)[:, :3])
    colors = np.concatenate(colors)
    blend = OUT / 'demo.blend'
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False)

    png = OUT / 'demo.png'
    start = time.perf_counter()
    subprocess.run([sys.executable, '-m', 'tools.render_workbench', str(blend), str(png)],
                   cwd=ROOT, check=True)
    timings['render (subprocess)'] = time.perf_counter() - start

    print(f"\n{len(meshes)} meshes, {len(colors)} vertices baked into '{name}'; "
          f"RGB mean per vertex: min {colors.mean(axis=1).min():.3f} mean {colors.mean():.3f} "
          f"max {colors.mean(axis=1).max():.3f}")
    for stage, seconds in timings.items():
        print(f"{stage:>20}: {seconds:6.2f} s")
    print(f"{blend}\n{png}")


if __name__ == '__main__':
    main()
