import pytest


@pytest.fixture(scope='session')
def volume_gi(tmp_path_factory):
    """The extension as Blender installed it (bl_ext.user_default.volume_gi), in an isolated
    user dir, freshly built from this checkout."""
    from tools.blender_env import install

    return install(tmp_path_factory.mktemp('blender_user'), tmp_path_factory.mktemp('build'))


@pytest.fixture
def bpy(volume_gi):
    """bpy with the extension enabled and an empty scene."""
    import bpy

    # read_homefile keeps preferences (so the extension stays enabled), unlike read_factory_settings.
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy
