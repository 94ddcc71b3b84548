"""Blender in an isolated user dir with the freshly built extension installed and enabled.

Shared by tools/demo.py and the Blender tests. Call ``install()`` before anything imports bpy:
Blender fixes its user resource dir when bpy is first imported.
"""

import importlib
import os
import shutil
import sys
from pathlib import Path

from .build_extension import ROOT, build

MODULE = 'bl_ext.user_default.volume_gi'
REPO = 'user_default'
MARKER = '.volume_gi_isolated_user_dir'


def install(user_dir, build_dir=ROOT / 'build'):
    """Build the zip, start bpy on an empty ``user_dir``, install and enable; return the module.

    Leaves bpy with the empty factory scene. A fresh user dir already has the 'user_default'
    local repository. Enabled state lives in preferences, which are not saved, so every process
    installs again; and after this no read_factory_settings(), which would disable it.
    """
    user_dir = Path(user_dir).resolve()
    if 'bpy' in sys.modules:
        raise RuntimeError("bpy was imported before install(); its user dir can no longer change")
    # Wipe only dirs made here: a mistaken path must never cost someone their Blender config.
    if (user_dir / MARKER).exists():
        shutil.rmtree(user_dir)
    elif user_dir.exists() and any(user_dir.iterdir()):
        raise RuntimeError(f"{user_dir} is not empty and was not made by install(); not using it")
    user_dir.mkdir(parents=True, exist_ok=True)
    (user_dir / MARKER).touch()
    os.environ['BLENDER_USER_RESOURCES'] = str(user_dir)
    zip_path = build(build_dir)

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if REPO not in {repo.module for repo in bpy.context.preferences.extensions.repos}:
        raise RuntimeError(f"No '{REPO}' extension repository in {user_dir}")
    bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo=REPO,
                                             enable_on_install=True)
    return importlib.import_module(MODULE)
