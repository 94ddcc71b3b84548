"""The self-contained zip: Blender installs its bundled wheels, and pyopencl with PoCL then
runs from the extension's own site-packages, not from this virtual environment."""

import json
import subprocess
import sys
import textwrap
import zipfile

from tools.build_extension import BUNDLED, build_with_wheels

INSTALL = textwrap.dedent('''
    import json, os, sys
    os.environ['BLENDER_USER_RESOURCES'] = sys.argv[1]
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.extensions.package_install_files(filepath=sys.argv[2], repo='user_default',
                                             enable_on_install=True)
    print(json.dumps(bpy.utils.user_resource('EXTENSIONS', path='.local')))
''')
PROBE = textwrap.dedent('''
    import sys
    sys.path.insert(0, sys.argv[1])
    import pyopencl
    print(pyopencl.__file__)
    print([d.name for p in pyopencl.get_platforms() for d in p.get_devices()])
''')


def test_bundled_wheels_install_and_run_from_the_extension(tmp_path):
    zip_path = build_with_wheels(tmp_path / 'build')
    names = zipfile.ZipFile(zip_path).namelist()
    bundled = {n.split('/')[-1].split('-')[0].lower() for n in names if n.endswith('.whl')}
    assert bundled == {b.replace('-', '_') for b in BUNDLED}
    assert not any('numpy' in n for n in names)

    out = subprocess.run([sys.executable, '-c', INSTALL, str(tmp_path / 'user'), str(zip_path)],
                         capture_output=True, text=True, check=True).stdout
    local = json.loads(out.strip().splitlines()[-1])
    site = next((tmp_path / 'user').rglob('site-packages'))
    assert str(site).startswith(local) and (site / 'pyopencl').is_dir()
    probe = subprocess.run([sys.executable, '-c', PROBE, str(site)], capture_output=True,
                           text=True, check=True).stdout.splitlines()
    assert probe[0].startswith(str(site)), probe[0]
    assert 'pthread' in probe[1] or 'cpu' in probe[1].lower(), probe[1]
