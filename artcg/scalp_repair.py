"""Scalp repair after prediction: decoded strands are moved out of the head (generation, not extraction).

numpy only, so hosts (the Blender add-on vendors this file) repair strands the
same way as ``artcg generate``. ``scalp`` is an :class:`artcg.scalp.Scalp` (or
anything with its ``inside``, ``lift`` and ``radius``).
"""

from __future__ import annotations

import numpy as np


def push_outside(strands, scalp, margin=0.02, smooth=3):
    """Scalp repair after prediction: no strand point inside the head (or the sphere).

    Points inside are moved to the surface plus ``margin`` (scalp radii); then
    the moved strands are smoothed ``smooth`` times (each interior point halfway
    to its neighbours' midpoint, roots kept) and pushed out again, so a repaired
    strand bends smoothly around the head instead of kinking at the surface.

    Parameters
    ----------
    strands : (S, P, 3) or (B, S, P, 3) array, mesh units
    scalp : Scalp (with a head mesh: tested against the head surface)

    Returns
    -------
    (repaired strands, same shape; report dict with ``inside_before`` and
    ``inside_after``, fractions of all points)
    """
    x = np.array(strands, np.float64)
    shape = x.shape
    x = x.reshape(-1, shape[-2], 3)
    m = margin * scalp.radius
    inside = scalp.inside(x.reshape(-1, 3)).reshape(x.shape[:2])
    before = float(inside.mean())
    touched = inside.any(1)
    if touched.any():
        y = x[touched]
        for it in range(smooth + 1):
            flat = y.reshape(-1, 3)
            bad = scalp.inside(flat)
            flat[bad] = scalp.lift(flat[bad], m)
            y = flat.reshape(y.shape)
            if it == smooth:
                break
            mid = 0.5 * (y[:, :-2] + y[:, 2:])
            y[:, 1:-1] += 0.5 * (mid - y[:, 1:-1])
        x[touched] = y  # the loop ends on a lift: nothing is left inside
    after = float(scalp.inside(x.reshape(-1, 3)).mean())
    return x.reshape(shape), {"inside_before": before, "inside_after": after}
