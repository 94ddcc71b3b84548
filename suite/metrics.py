"""Error of a bake against a reference, per receiver: the numbers every suite row reports.

All are relative to the reference's mean (or a given ``norm``: the mean over the whole scene
when only part of it is scored, so a dark room's errors are in units of the scene's light,
not of its own near-zero mean), so scenes of any brightness compare: relative RMSE,
the RMSE left after one best global scale (what an exposure knob could fix), the 95th
percentile and the maximum of the per-receiver error, and the mean error over the receivers
in shadow (reference below a quarter of its mean). The per-receiver error is that of the
luminance (Rec. 709 weights), so a colour shift and a brightness error count alike.
"""

import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722])
SHADOW = 0.25  # receivers whose reference is below this share of the mean are "in shadow"


def luminance(rgb):
    return np.asarray(rgb, np.float64).reshape(-1, 3) @ LUMA


def errors(ours, reference, norm=None, worst=5):
    """Metrics of ``ours`` against ``reference``, both (N, 3) linear RGB at the same receivers,
    relative to ``norm`` (default: the reference's mean luminance). Returns a dict of floats
    (and 'worst': the indices of the ``worst`` largest errors)."""
    o, r = luminance(ours), luminance(reference)
    mean = float(r.mean() if norm is None else norm)
    if not mean > 0:
        raise ValueError("The reference is black everywhere: relative errors are undefined")
    diff = o - r
    scale = float(o @ r / (o @ o)) if o @ o > 0 else 0.0
    err = np.abs(diff) / mean
    shadow = r < SHADOW * r.mean()
    return {
        'relative_rmse': float(np.sqrt(np.mean(diff ** 2)) / mean),
        'scaled_rmse': float(np.sqrt(np.mean((scale * o - r) ** 2)) / mean),
        'best_scale': scale,
        'p95': float(np.percentile(err, 95)),
        'max': float(err.max()),
        'shadow_mean': float(err[shadow].mean()) if shadow.any() else 0.0,
        'shadow_share': float(shadow.mean()),
        'bias': float((o.mean() - r.mean()) / mean),
        'worst': [int(i) for i in np.argsort(err)[::-1][:worst]],
    }


def noise(mean, half_difference):
    """A reference's own noise, from the mean of two bakes with different seeds and half
    their difference: each bake's error has the spread of the difference over sqrt 2, their
    mean's that over 2, so the relative RMSE of the mean against the truth is about
    RMS(half difference) / mean."""
    m, h = luminance(mean), luminance(half_difference)
    return float(np.sqrt(np.mean(h ** 2)) / m.mean()) if m.mean() > 0 else 0.0
