"""Write baked colours into a mesh's FLOAT_COLOR attribute, per vertex or per face corner,
never touching data Volume GI did not make, and all or nothing over the meshes of a bake."""

import numpy as np

from ..volume_gi_addon import VolumeGIError

# Mesh ID property: the names of the colour attributes Volume GI made on that mesh (so a
# later bake may replace them with another type or domain; others are refused).
MARK = 'volume_gi_attributes'
NAME_BYTES = 67  # the longest attribute name Blender 4.2-5.0 keeps, in bytes (68: no attribute)
COLOR_TYPES = ('FLOAT_COLOR', 'BYTE_COLOR')
# Names Blender gives meaning to whether or not a mesh has them yet.
BUILT_IN = frozenset({'position', 'material_index', 'sharp_face', 'sharp_edge', 'crease_vert',
                      'crease_edge', 'bevel_weight_vert', 'bevel_weight_edge', 'normal',
                      'shade_smooth', 'id', 'radius', 'velocity', 'custom_normal'})


def made_here(mesh, name):
    """True when Volume GI made the attribute ``name`` of ``mesh`` (a bake marked it)."""
    return name in tuple(mesh.get(MARK, ()))


def check_target(mesh, name, overwrite=False):
    """Raise VolumeGIError if a bake may not write ``name`` on ``mesh`` (checked for every
    mesh before any is written): an empty, internal, too long or built-in name, a UV map, an
    attribute that holds no colours, or a colour attribute Volume GI did not make (unless
    ``overwrite``)."""
    if not name.strip():
        raise VolumeGIError("Set an attribute name to bake into")
    if name.startswith('.'):
        raise VolumeGIError(f"Attribute names starting with '.' are internal to Blender: {name!r}")
    if len(name.encode()) > NAME_BYTES:
        raise VolumeGIError(f"The attribute name is {len(name.encode())} bytes long; Blender "
                            f"keeps {NAME_BYTES}: choose a shorter one")
    if name in mesh.uv_layers:
        raise VolumeGIError(f"'{name}' is a UV map of mesh '{mesh.name}'; baking would "
                            "replace it: choose another attribute name")
    existing = mesh.attributes.get(name)
    if name in BUILT_IN or (existing is not None and existing.is_required):
        raise VolumeGIError(f"'{name}' is a built-in attribute name of Blender meshes; "
                            "choose another")
    if existing is None or made_here(mesh, name):
        return
    if existing.data_type not in COLOR_TYPES:
        raise VolumeGIError(f"'{name}' is a {existing.data_type.lower()} attribute of mesh "
                            f"'{mesh.name}', not colours; choose another attribute name")
    if not overwrite:
        raise VolumeGIError(f"Mesh '{mesh.name}' has a colour attribute '{name}' that Volume "
                            "GI did not make (painted or imported colours?); choose another "
                            "attribute name, or tick Overwrite to replace it")


def write_colors(mesh, name, colors, domain='POINT', overwrite=False):
    """Store ``colors`` (N, 3) linear RGB as ``name`` with alpha 1: N = vertex count for the
    'POINT' domain, face-corner count for 'CORNER'.

    An attribute of that name but another type or domain is replaced (check_target says when
    that is allowed); others are untouched. The result becomes the active and render colour
    attribute so Solid view shows it, and is marked as made by Volume GI.
    """
    check_target(mesh, name, overwrite)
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
    if not made_here(mesh, name):
        mesh[MARK] = list(mesh.get(MARK, ())) + [name]
    # Set by name: removing an attribute above may have shifted the indices.
    mesh.color_attributes.active_color_name = name
    mesh.color_attributes.default_color_name = name
    mesh.update()


class _Saved:
    """What a bake may change on one mesh, to put back: the attribute (its type, domain and
    colours, or that there was none), the active and render colour attributes, the mark."""

    def __init__(self, mesh, name):
        self.mesh, self.name = mesh, name
        attr = mesh.attributes.get(name)
        self.attr = None
        if attr is not None:
            rgba = np.empty(len(attr.data) * 4, np.float32)
            attr.data.foreach_get('color', rgba)
            self.attr = (attr.data_type, attr.domain, rgba)
        colours = mesh.color_attributes
        self.active, self.default = colours.active_color_name, colours.default_color_name
        self.mark = list(mesh[MARK]) if MARK in mesh else None

    def restore(self):
        mesh, attributes = self.mesh, self.mesh.attributes
        if attributes.get(self.name) is not None:
            attributes.remove(attributes[self.name])
        if self.attr is not None:
            data_type, domain, rgba = self.attr
            attributes.new(self.name, data_type, domain).data.foreach_set('color', rgba)
        colours = mesh.color_attributes
        for field, value in (('active_color_name', self.active),
                             ('default_color_name', self.default)):
            if value in colours:  # none before: Blender clears it with the attribute
                setattr(colours, field, value)
        if self.mark is None:
            mesh.pop(MARK, None)
        else:
            mesh[MARK] = self.mark
        mesh.update()


def write_all(targets, name, domain='POINT', overwrite=False):
    """Write every (mesh, colours) of ``targets`` or none: all are checked first, and a
    failure while writing puts back every mesh already written, then re-raises."""
    meshes = list({mesh.as_pointer(): mesh for mesh, _ in targets}.values())
    for mesh in meshes:
        check_target(mesh, name, overwrite)
    saved = [_Saved(mesh, name) for mesh in meshes]
    try:
        for mesh, colors in targets:
            write_colors(mesh, name, colors, domain, overwrite)
    except BaseException:
        for item in reversed(saved):
            item.restore()
        raise
