"""Automatic quality (docs/design.md, Automatic quality): with ``quality='AUTO'`` the
settings that size a bake are chosen from the scene, no finer than it needs; 'CUSTOM' bakes
the settings as they are.

The rules were chosen on the scene suite (suite/) from its measured curves and checked on
scenes outside it; each choice comes with the reason, for the bake's report.
"""

import numpy as np

from .grid import bounds

# SKY: the traced sky reads its volume only for the covered test and its rays' offsets, so
# the voxel need be no finer than the finest triangles: FINE_VOXEL of the 10th-percentile
# triangle (the edge of a right isosceles triangle of its area), within SKY_RESOLUTION.
SKY_RESOLUTION = (64, 96)
FINE_VOXEL = 3.0
FINE_SAMPLE = 65536  # triangles the percentile is measured on (an even stride through them)
# Rays per receiver: at least the default's, more while receivers x rays stays under the
# budget (a few receivers are cheap to trace well), at most the upper bound.
SKY_RAYS_BUDGET, SKY_CONES = 65536, (16, 64)
SLICES_RAYS_BUDGET, SLICES_RAYS = 131072, (32, 128)


def chosen(settings):
    """The names of the settings Auto chooses for ``settings`` (a BakeSettings, or the
    scene's properties, which the panel greys out by it): the traced models' sizes only,
    none with Custom."""
    if settings.quality != 'AUTO':
        return ()
    if settings.method == 'SKY' and settings.sky_model == 'TRACED':
        return ('resolution', 'cones')
    if settings.method == 'SLICES' and settings.slices_model == 'TRACED':
        return ('rays',)
    return ()


def choose(scene, settings):
    """(settings, reasons): ``settings`` with its sizes chosen for ``scene`` (a validated
    SceneData) when its quality is 'AUTO', else unchanged with no reasons; ``reasons`` are
    short sentences, one per choice. The traced models only: the talk's (the sky's cones,
    the slices' stack) are a look whose sizes are the user's."""
    names = chosen(settings)
    if not names:
        return settings, []
    changes, reasons = {}, []
    receivers = len(scene.receiver_points)
    if 'resolution' in names:
        extent, fine = _extent_and_fine_triangle(scene.triangles)  # (validated: some)
        low, high = SKY_RESOLUTION
        resolution = int(np.clip(8 * np.ceil(extent / (FINE_VOXEL * fine) / 8), low, high))
        changes['resolution'] = resolution
        reasons.append(f"resolution {resolution}: the finest tenth of the triangles is "
                       f"{fine * 100:.2g} cm across in {extent:.3g} m")
    if 'cones' in names:
        cones = _rays(receivers, SKY_RAYS_BUDGET, SKY_CONES)
        changes['cones'] = cones
        reasons.append(f"{cones} cones: {receivers:,} receivers")
    if 'rays' in names:
        rays = _rays(receivers, SLICES_RAYS_BUDGET, SLICES_RAYS)
        changes['rays'] = rays
        reasons.append(f"{rays} rays per light: {receivers:,} receivers")
    return settings.replace(**changes), reasons


def _rays(receivers, budget, bounds):
    """The most rays, a power of two within ``bounds``, that ``receivers`` x rays keeps
    within ``budget`` (the lower bound where none does)."""
    low, high = bounds
    rays = low
    while rays * 2 <= high and receivers * rays * 2 <= budget:
        rays *= 2
    return rays


def _extent_and_fine_triangle(triangles):
    """The triangles' longest extent (metres) and the edge of a right isosceles triangle of
    their 10th-percentile area, measured on at most FINE_SAMPLE of them."""
    t = np.asarray(triangles, np.float32)
    lo, hi = bounds(t)
    extent = float((hi - lo).max())
    sample = t[::max(1, len(t) // FINE_SAMPLE)]
    areas = 0.5 * np.linalg.norm(np.cross(sample[:, 1] - sample[:, 0],
                                          sample[:, 2] - sample[:, 0]), axis=1)
    return extent, float(np.sqrt(2.0 * np.percentile(areas, 10)))
