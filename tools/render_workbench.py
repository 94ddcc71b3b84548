"""Render a .blend with Workbench showing colour attributes unshaded, as baked.

Run in its own process (tools/demo.py does): without a working GL a render aborts the process.
Usage: python -m tools.render_workbench BLEND PNG [--attribute NAME] [--size W H]
"""

import argparse
import time


def render(blend, png, width=960, height=540, attribute=None):
    """Render ``blend`` to ``png``; with ``attribute``, show that colour attribute of every
    mesh that has it instead of each mesh's active one."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    if attribute:
        for mesh in bpy.data.meshes:
            if attribute in mesh.color_attributes:
                mesh.color_attributes.active_color = mesh.color_attributes[attribute]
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('blend')
    parser.add_argument('png')
    parser.add_argument('--attribute', help='colour attribute to show')
    parser.add_argument('--size', type=int, nargs=2, default=(960, 540), metavar=('W', 'H'))
    args = parser.parse_args()
    start = time.perf_counter()
    render(args.blend, args.png, *args.size, attribute=args.attribute)
    print(f"render: {time.perf_counter() - start:.2f} s -> {args.png}")
