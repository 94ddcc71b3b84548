"""Bake a .blend headless with Volume GI, for scripts and render farms.

In Blender:
    blender --background scene.blend --python tools/bake_file.py -- --method SKY --output baked.blend
With the bpy module (from the repository, after ./setup.sh):
    .venv/bin/python tools/bake_file.py scene.blend --method SLICES --slice-count 64 --output baked.blend
Into image textures (packed into the saved file, or with --save-images open_exr beside it):
    .venv/bin/python tools/bake_file.py scene.blend --target image_textures --image-size 2048

Settings not given keep what the file has (the scene's Volume GI panel). Run from the
repository, the script builds the extension and installs it when Blender does not have it
enabled: with the bpy module into an isolated user folder (out/bake_file_user), inside
Blender into the user's own extensions. It prints the bake's per-stage timings and exits 0
when the file is baked and saved, 1 with a message for a missing or unreadable file or a
failed bake, 2 for a bad flag.
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if sys.path and Path(sys.path[0] or '.').resolve() == ROOT / 'tools':
    sys.path.pop(0)  # run as a script: tools/cycles.py would shadow Blender's Cycles add-on
MODULE = 'bl_ext.user_default.volume_gi'
# flag -> (scene.volume_gi property, type)
SETTINGS = {'method': ('method', str), 'quality': ('quality', str),
            'resolution': ('resolution', int), 'k': ('k', float),
            'sky_model': ('sky_model', str), 'bleeding': ('bleeding', bool),
            'slices_model': ('slices_model', str), 'slice_count': ('slice_count', int), 'slice_resolution': ('slice_resolution', int),
            'light_regions': ('light_regions', int),
            'view_resolution': ('view_resolution', int),
            'view_slice_count': ('view_slice_count', int),
            'attribute': ('attribute_name', str), 'domain': ('domain', str),
            'target': ('target', str), 'image_size': ('image_size', int),
            'margin': ('margin', int), 'uv_map': ('uv_map', str),
            'save_images': ('save_images', str), 'only_selected': ('only_selected', bool)}
# given in any case
ENUMS = ('method', 'quality', 'sky_model', 'slices_model', 'domain', 'target', 'save_images')
# Sizes Auto quality would choose: given without --quality, they bake as given (Custom).
SIZES = ('resolution',)


def on_off(text):
    if text.lower() not in ('on', 'off'):
        raise argparse.ArgumentTypeError(f"{text!r} is not on or off")
    return text.lower() == 'on'


def parser(with_file):
    p = argparse.ArgumentParser(prog='bake_file.py', description=__doc__.splitlines()[0])
    if with_file:
        p.add_argument('blend', help='the .blend to bake')
    for flag, (_, kind) in SETTINGS.items():
        p.add_argument('--' + flag.replace('_', '-'), dest=flag, type=on_off if kind is bool else kind,
                       metavar='on|off' if kind is bool else kind.__name__.upper())
    p.add_argument('--output', help='where to save the baked file (default: over the input)')
    return p


def fail(message):
    print(f"bake_file.py: error: {message}", file=sys.stderr, flush=True)
    return 1


def _enable_in_blender(bpy):
    """Inside a Blender binary: install the freshly built extension unless it is enabled."""
    import addon_utils
    if addon_utils.check(MODULE)[1]:
        return
    sys.path.insert(0, str(ROOT))
    from tools.build_extension import build
    bpy.ops.extensions.package_install_files(filepath=str(build(ROOT / 'build')),
                                             repo='user_default', enable_on_install=True)


def bake(bpy, args, blend):
    """Apply the flags, bake through the operator and save; returns the exit status."""
    props = bpy.context.scene.volume_gi
    if args.quality is None and any(getattr(args, flag) is not None for flag in SIZES):
        args.quality = 'custom'
    for flag, (name, _) in SETTINGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        try:
            setattr(props, name, value.upper() if name in ENUMS else value)
        except (TypeError, ValueError) as error:
            return fail(f"--{flag.replace('_', '-')} {value}: {error}")
    start = time.perf_counter()
    try:
        bpy.ops.volume_gi.bake()  # reports its per-stage timings (printed in background)
    except RuntimeError as error:
        return fail(f"the bake failed: {str(error).strip().removeprefix('Error: ')}")
    baked = time.perf_counter() - start
    output = Path(args.output or blend).resolve()
    output.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(output), check_existing=False)
    print(f"bake_file.py: {props.method} bake of {blend} in {baked:.2f} s, saved {output}",
          flush=True)
    return 0


def main(argv=None):
    inside = 'bpy' in sys.modules  # run by a Blender binary with --python
    if inside:
        import bpy
        argv = sys.argv[sys.argv.index('--') + 1:] if '--' in sys.argv else []
        args = parser(with_file=False).parse_args(argv)
        blend = bpy.data.filepath
        if not blend:
            return fail("open a .blend: blender --background scene.blend --python "
                        "tools/bake_file.py -- FLAGS")
        _enable_in_blender(bpy)
        return bake(bpy, args, blend)
    args = parser(with_file=True).parse_args(argv)
    blend = Path(args.blend)
    if not blend.is_file():
        return fail(f"no such file: {blend}")
    sys.path.insert(0, str(ROOT))
    from tools.blender_env import install
    install(ROOT / 'out' / 'bake_file_user')
    import bpy
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend.resolve()))
    except RuntimeError as error:
        return fail(f"cannot open {blend}: {str(error).strip()}")
    return bake(bpy, args, str(blend.resolve()))


if __name__ == '__main__':
    sys.exit(main())
