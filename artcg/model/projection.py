"""What a projection searches and measures, numpy only (the torch model and the onnxruntime-only runtime
share it): its constants, its deterministic starts, and the masked strand distance it minimises."""

from __future__ import annotations

import numpy as np

LIKELIHOOD_WEIGHT = 1.0  # lambda of the likelihood prior, lambda * (1 - likelihood); chosen by leave-one-out (0-3)
NEAREST_STARTS = 4       # candidate starts: the training styles nearest by the masked distance,
GRID_STARTS = 5          # midpoints of every pair of them, and a GRID_STARTS^q grid over the training latents
STARTS = 4               # of those candidates, the best this many are optimised


def start_candidates(X_train, train_distance, nearest=NEAREST_STARTS, grid=GRID_STARTS):
    """(k, q) candidate starts of a projection, deterministic: the ``nearest`` training latents by
    ``train_distance`` (n,) (nearest first), the midpoints of every pair of them, and a ``grid``^q grid
    (q <= 3; none above) over the bounding box of the training latents, 10 % wider each side.

    numpy in and out; the torch and the onnxruntime projections both start here."""
    X = np.asarray(X_train, np.float64)
    order = np.argsort(np.asarray(train_distance, np.float64), kind="stable")[:nearest]
    cand = [X[order]]
    pairs = [(a, b) for k, a in enumerate(order) for b in order[k + 1:]]
    if pairs:
        cand.append(np.array([(X[a] + X[b]) / 2 for a, b in pairs]))
    q = X.shape[1]
    if grid > 1 and q <= 3:
        lo, hi = X.min(0), X.max(0)
        pad = 0.1 * (hi - lo)
        axes = [np.linspace(a, b, grid) for a, b in zip(lo - pad, hi + pad)]
        cand.append(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, q))
    return np.concatenate(cand)


def masked_distance(decoded, target, real, unit=1.0):
    """(B,) mean squared point distance between ``decoded`` (B, S, ..., c) and ``target`` (S, ..., c)
    over the entries S whose ``real`` (S,) is true (the roots whose given strand is real), in ``unit``^2;
    a point is the last axis (c coordinates). torch or numpy, the same expression."""
    sq = ((decoded - target) ** 2).sum(-1)                      # (B, S, ...) squared point distances
    sq = sq.reshape(*sq.shape[:2], -1).mean(-1)                 # (B, S) mean over each root's points
    w = real * 1.0
    return (sq * w).sum(-1) / max(float(w.sum()), 1.0) / unit ** 2
