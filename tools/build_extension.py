"""Validate and build the extension zip with Blender's own extension CLI (shipped in the bpy wheel).

Run: .venv/bin/python -m tools.build_extension [OUTPUT_DIR]
"""

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def extension_cli():
    """Path of blender_ext.py inside the installed bpy wheel, found without importing bpy.

    Importing bpy here would fix Blender's user resource dir before callers can isolate it.
    """
    spec = importlib.util.find_spec('bpy')
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("bpy is not installed in this Python")
    bpy_dir = Path(next(iter(spec.submodule_search_locations)))
    found = sorted(bpy_dir.glob('*/scripts/addons_core/bl_pkg/cli/blender_ext.py'))
    if not found:
        raise RuntimeError(f"No blender_ext.py under {bpy_dir}")
    return found[-1]


def _run_cli(*args):
    # The CLI prints its findings; check=True turns a failed validation into an exception.
    subprocess.run([sys.executable, str(extension_cli()), *args], check=True)


def validate(source_dir=ROOT):
    _run_cli('validate', str(source_dir))


def build(output_dir=ROOT / 'build', source_dir=ROOT):
    """Validate, then build ``volume_gi-<version>.zip`` into ``output_dir``; return its path."""
    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    with open(Path(source_dir) / 'blender_manifest.toml', 'rb') as f:
        manifest = tomllib.load(f)
    zip_path = output_dir / f"{manifest['id']}-{manifest['version']}.zip"
    validate(source_dir)
    _run_cli('build', '--source-dir', str(source_dir), '--output-filepath', str(zip_path))
    return zip_path


if __name__ == '__main__':
    print(build(*sys.argv[1:2]))
