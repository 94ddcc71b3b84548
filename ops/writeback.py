"""Write baked colours into a mesh's FLOAT_COLOR attribute, per vertex or per face corner."""

import numpy as np

from ..volume_gi_addon import VolumeGIError


def check_target(mesh, name):
    """Raise VolumeGIError if ``name`` cannot hold baked colours on ``mesh`` (before any bake)."""
    if not name.strip():
        raise VolumeGIError("Set an attribute name to bake into")
    if name.startswith('.'):
        raise VolumeGIError(f"Attribute names starting with '.' are internal to Blender: {name!r}")
    existing = mesh.attributes.get(name)
    if existing is not None and existing.is_required:
        raise VolumeGIError(f"'{name}' is a built-in attribute of mesh '{mesh.name}'; "
                            "choose another name")


def write_colors(mesh, name, colors, domain='POINT'):
    """Store ``colors`` (N, 3) linear RGB as ``name`` with alpha 1: N = vertex count for the
    'POINT' domain, face-corner count for 'CORNER'.

    An attribute of that name but another type or domain is replaced; others are untouched.
    The result becomes the active and render colour attribute so Solid view shows it.
    """
    check_target(mesh, name)
    colors = np.asarray(colors, dtype=np.float32).reshape(-1, 3)
    count, what = (len(mesh.vertices), 'vertices') if domain == 'POINT' else \
        (len(mesh.loops), 'face corners')
    if len(colors) != count:
        raise VolumeGIError(f"{len(colors)} colours for {count} {what} of mesh '{mesh.name}'")
    attributes = mesh.attributes
    attr = attributes.get(name)
    if attr is not None and (attr.data_type != 'FLOAT_COLOR' or attr.domain != domain):
        attributes.remove(attr)
        attr = None
    if attr is None:
        attr = attributes.new(name, 'FLOAT_COLOR', domain)
    rgba = np.ones((len(colors), 4), dtype=np.float32)
    rgba[:, :3] = colors
    attr.data.foreach_set('color', rgba.ravel())
    # Set by name: removing an attribute above may have shifted the indices.
    mesh.color_attributes.active_color_name = name
    mesh.color_attributes.default_color_name = name
    mesh.update()
