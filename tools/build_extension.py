"""Validate and build the extension zip with Blender's own extension CLI (shipped in the bpy wheel).

Run: .venv/bin/python -m tools.build_extension [--wheels] [OUTPUT_DIR]

``--wheels`` bundles pyopencl, PoCL and their pure dependencies as the unmodified PyPI wheels
pinned in requirements.txt, so the zip installs into a stock Blender with nothing else to do
(Linux x86-64). Without it (the tests' build) Blender's Python must already have them.
"""

import argparse
import importlib.util
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WHEEL_DIR = ROOT / 'wheels'
# pyopencl's runtime dependencies, less numpy (Blender ships its own; never bundle it).
BUNDLED = ('pyopencl', 'pocl-binary-distribution', 'pytools', 'platformdirs',
           'typing_extensions', 'siphash24')
PLATFORMS = ('manylinux_2_28_x86_64', 'manylinux_2_17_x86_64', 'manylinux2014_x86_64')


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


def build(output_dir=ROOT / 'build', source_dir=ROOT, suffix=''):
    """Validate, then build ``volume_gi-<version><suffix>.zip`` into ``output_dir``; return its path."""
    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    with open(Path(source_dir) / 'blender_manifest.toml', 'rb') as f:
        manifest = tomllib.load(f)
    zip_path = output_dir / f"{manifest['id']}-{manifest['version']}{suffix}.zip"
    validate(source_dir)
    _run_cli('build', '--source-dir', str(source_dir), '--output-filepath', str(zip_path))
    return zip_path


def pinned(names, requirements=ROOT / 'requirements.txt'):
    """'name==version' for each of ``names`` as requirements.txt pins it."""
    pins = {}
    for line in requirements.read_text().splitlines():
        name, _, version = line.partition('==')
        pins[name.strip().lower().replace('_', '-')] = version.strip()
    missing = [n for n in names if n.lower().replace('_', '-') not in pins]
    if missing:
        raise RuntimeError(f"requirements.txt pins no version of {', '.join(missing)}")
    return [f"{n}=={pins[n.lower().replace('_', '-')]}" for n in names]


def download_wheels(dest=WHEEL_DIR):
    """The bundled wheels for CPython 3.11 on Linux x86-64, fetched from PyPI once."""
    dest.mkdir(parents=True, exist_ok=True)
    platforms = [arg for p in PLATFORMS for arg in ('--platform', p)]
    subprocess.run([sys.executable, '-m', 'pip', 'download', '--quiet', '--no-deps',
                    '--only-binary=:all:', '--python-version', '3.11', *platforms,
                    '--dest', str(dest), *pinned(BUNDLED)], check=True)
    wanted = {n.lower().replace('-', '_') for n in BUNDLED}
    return sorted(w for w in dest.glob('*.whl') if w.name.split('-')[0].lower() in wanted)


def build_with_wheels(output_dir=ROOT / 'build'):
    """A self-contained zip: the source staged with the wheels listed in its manifest."""
    wheels = download_wheels()
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp) / 'volume_gi'
        # What .gitignore names stays out: the other Blender releases' venvs (.venv-bpy*)
        # made the stage 4.7 GB, which filled CI's disk.
        shutil.copytree(ROOT, stage, ignore=shutil.ignore_patterns(
            '.git', '.venv*', 'build', 'out', 'wheels', '__pycache__', '.pytest_cache'))
        (stage / 'wheels').mkdir()
        for wheel in wheels:
            shutil.copy2(wheel, stage / 'wheels')
        manifest = (stage / 'blender_manifest.toml').read_text()
        listed = ''.join(f'  "./wheels/{w.name}",\n' for w in wheels)
        # Top-level keys go before the first table; the wheels must not be excluded.
        manifest = manifest.replace('[build]', f'wheels = [\n{listed}]\n\n[build]', 1)
        manifest = manifest.replace('  "/wheels/",\n', '')
        (stage / 'blender_manifest.toml').write_text(manifest)
        return build(output_dir, stage, suffix='-linux-x64')


if __name__ == '__main__':
    parser = argparse.ArgumentParser(description='Build the Volume GI extension zip.')
    parser.add_argument('--wheels', action='store_true',
                        help='bundle pyopencl and PoCL wheels (self-contained, Linux x86-64)')
    parser.add_argument('output_dir', nargs='?', default=ROOT / 'build')
    args = parser.parse_args()
    print(build_with_wheels(args.output_dir) if args.wheels else build(args.output_dir))
