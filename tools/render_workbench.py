"""Render a .blend with Workbench showing colour attributes unshaded, as baked.

Run in its own process (tools/demo.py does): without a working GL a render aborts the process.
Usage: python -m tools.render_workbench BLEND PNG [WIDTH HEIGHT]
"""

import sys
import time


def render(blend, png, width=960, height=540):
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    scene.render.engine = 'BLENDER_WORKBENCH'
    shading = scene.display.shading
    # FLAT lighting and no effects: each pixel is the interpolated attribute value itself.
    shading.light = 'FLAT'
    shading.color_type = 'VERTEX'
    shading.show_shadows = False
    shading.show_cavity = False
    shading.show_object_outline = False
    # Standard view transform so linear values are only sRGB-encoded, not tone-mapped.
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = str(png)
    bpy.ops.render.render(write_still=True)


if __name__ == '__main__':
    start = time.perf_counter()
    blend, png, *size = sys.argv[1:]
    render(blend, png, *map(int, size))
    print(f"render: {time.perf_counter() - start:.2f} s -> {png}")
