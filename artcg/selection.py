"""Scalp-vector stage: selection operators map strands onto the root grid.

Dissertation section 3.3.5. Every grid root takes one strand from those whose
root lies within ``vicinity`` of it (strand roots are first projected onto
the scalp sphere, since cards hover above the skin):

* ``nearest``: the strand whose root is nearest;
* ``average``: the mean of all strands in the vicinity;
* ``unique``: the strand that maximises its minimum distance to the strands
  already taken by other roots (roots in grid order; the first takes its
  nearest), so neighbouring roots don't all repeat one strand.

A root with no strand in its vicinity gets a *collapsed strand*: all P points
at the root. That is the documented "no hair here" value.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

OPERATORS = ("nearest", "average", "unique")


def select_strands(resampled, roots, scalp, operator="nearest", vicinity=0.3):
    """Generative input from resampled strands.

    Parameters
    ----------
    resampled : (M, P, 3) float
        Strands resampled to P points, root first, mesh units.
    roots : (S, 3) float
        Grid roots on the scalp sphere.
    scalp : artcg.scalp.Scalp
    operator : {"nearest", "average", "unique"}
    vicinity : float
        Search radius around each root, mesh units.

    Returns
    -------
    strands : (S, P, 3) float
    real : (S,) bool, True where a real strand was selected
    """
    if operator not in OPERATORS:
        raise ValueError(f"selection operator must be one of {OPERATORS}, got {operator!r}")
    roots = np.asarray(roots, np.float64)
    resampled = np.asarray(resampled, np.float64)
    n_roots = len(roots)
    n_points = resampled.shape[1] if resampled.ndim == 3 else 1
    out = np.repeat(roots[:, None, :], max(n_points, 1), axis=1)
    real = np.zeros(n_roots, bool)
    if len(resampled) == 0:
        return out, real
    tree = cKDTree(scalp.project(resampled[:, 0]))
    groups = tree.query_ball_point(roots, vicinity)
    taken = []  # flattened strands already selected (unique operator)
    for g, cand in enumerate(groups):
        if not cand:
            continue
        cand = np.asarray(cand)
        if operator == "average":
            out[g] = resampled[cand].mean(axis=0)
        elif operator == "nearest" or not taken:
            d = np.linalg.norm(scalp.project(resampled[cand, 0]) - roots[g], axis=1)
            out[g] = resampled[cand[np.argmin(d)]]
        else:
            flat = resampled[cand].reshape(len(cand), -1)
            # mean per-point distance to every strand taken so far
            sep = cKDTree(np.asarray(taken)).query(flat)[0] / np.sqrt(n_points)
            out[g] = resampled[cand[np.argmax(sep)]]
        real[g] = True
        taken.append(out[g].reshape(-1))
    return out, real


def mirror_strands(strands, center):
    """Reflect strands left-right (x -> 2 cx - x) about the scalp centre.

    Parameters
    ----------
    strands : list of (k_i, 3) float arrays
    center : (3,) float

    Returns
    -------
    list of (k_i, 3) float arrays
    """
    out = []
    for s in strands:
        m = np.array(s, np.float64, copy=True)
        m[:, 0] = 2.0 * center[0] - m[:, 0]
        out.append(m)
    return out
