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

Optionally (``pass_over``) such a root first looks for a strand that passes
over it, lying on the scalp within the vicinity, and takes that strand's
remainder from the nearest point on: cap-like sheets that start at one
hairline and run across the crown then cover the crown too.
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


def pass_over(polylines, roots, real, scalp, vicinity, on_scalp, min_length):
    """Remainders of strands passing over roots that have no strand (see the module docstring).

    Parameters
    ----------
    polylines : list of (k_i, 3) arrays, root first (repaired strands)
    roots : (S, 3); real : (S,) bool, roots that already have a strand
    vicinity : float, mesh units: how close (on the sphere) a strand point must pass
    on_scalp : float, mesh units: the point must lie this close to the scalp (not hang below it)
    min_length : float, mesh units: shorter remainders are not taken

    Returns
    -------
    dict {root index: (m, 3) remainder polyline}
    """
    if not polylines or real.all():
        return {}
    pts = np.concatenate(polylines)
    owner = np.repeat(np.arange(len(polylines)), [len(p) for p in polylines])
    start = np.concatenate([[0], np.cumsum([len(p) for p in polylines])[:-1]])
    index = np.arange(len(pts)) - start[owner]
    keep = (scalp.distance(pts) <= on_scalp) & (index < np.array([len(p) for p in polylines])[owner] - 1)
    if not keep.any():
        return {}
    pts, owner, index = pts[keep], owner[keep], index[keep]
    tree = cKDTree(scalp.project(pts))
    missing = np.flatnonzero(~real)
    dist, hit = tree.query(roots[missing], distance_upper_bound=vicinity)
    out = {}
    for g, d, h in zip(missing.tolist(), dist.tolist(), hit.tolist()):
        if not np.isfinite(d):
            continue
        rest = polylines[owner[h]][index[h]:]
        if np.linalg.norm(np.diff(rest, axis=0), axis=1).sum() >= min_length:
            out[g] = rest
    return out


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
