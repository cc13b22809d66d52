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
    cand.append(latent_grid(X, grid))
    return np.concatenate(cand)


def latent_grid(X_train, grid):
    """(grid^q, q) a grid over the bounding box of the training latents (n, q), 10 % wider each side;
    none (0, q) for q > 3 or grid < 2."""
    X = np.asarray(X_train, np.float64)
    q = X.shape[1]
    if grid < 2 or q > 3:
        return np.zeros((0, q))
    lo, hi = X.min(0), X.max(0)
    pad = 0.1 * (hi - lo)
    axes = [np.linspace(a, b, grid) for a, b in zip(lo - pad, hi + pad)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, q)


def masked_distance(decoded, target, real, unit=1.0):
    """(B,) mean squared point distance between ``decoded`` (B, S, ..., c) and ``target`` (S, ..., c)
    over the entries S whose ``real`` (S,) is true (the roots whose given strand is real), in ``unit``^2;
    a point is the last axis (c coordinates). torch or numpy, the same expression."""
    sq = ((decoded - target) ** 2).sum(-1)                      # (B, S, ...) squared point distances
    sq = sq.reshape(*sq.shape[:2], -1).mean(-1)                 # (B, S) mean over each root's points
    w = real * 1.0
    return (sq * w).sum(-1) / max(float(w.sum()), 1.0) / unit ** 2


# The last step of a projection chooses what the decoded hair looks like: among the optima of the
# distance objective, the training styles and the midpoints of the nearest ones, the candidate whose
# silhouette best matches the given hair's. A smaller point distance does not give a closer silhouette
# (the distance optimum lands between styles, where strands average out and the outline shrinks), and
# the silhouette is what an artist compares.
SILHOUETTE_VIEWS = ("front", "back", "left", "right", "top")
SILHOUETTE_SIZE = 128     # pixels per side of each view's mask
SILHOUETTE_PAD = 1.3      # window: the given hair and the scalp sphere, x this (room for longer candidates)
REAL_LENGTH = 0.02        # scalp radii: a decoded strand shorter than this draws nothing (a collapsed root)
MIN_LIKELIHOOD = 0.5      # candidates less likely than this are not chosen (the prior)
CHOICE_GRID = 8           # the choice also looks at a CHOICE_GRID^q grid over the training latents
REFINE_EVALUATIONS = 40   # decodes of the local search on the silhouette from the best candidate


def silhouettes(strands, center, radius, windows, size=SILHOUETTE_SIZE):
    """(B, V, size, size) bool masks of the reference ribbons (:data:`artcg.geometry.render.RIBBON_WIDTH`
    scalp radii wide; ../shared/fidelity.md's silhouette of strands) of strands (B, S, P, 3) in the V
    views of ``windows`` ({view: (u0, v0, side)}); strands shorter than :data:`REAL_LENGTH` scalp radii
    draw nothing. Each ribbon is filled as one polygon, its left edge root to tip and back along its
    right: 5x faster than its triangles one by one, the same mask to 0.99-1.0 IoU (where a ribbon
    twists edge-on in a view, its outline crosses itself)."""
    from PIL import Image, ImageDraw  # Pillow: not in Blender, which never projects

    from ..geometry.render import ribbon_arrays, to_pixels

    s = np.asarray(strands, np.float64)
    out = np.zeros((len(s), len(windows), size, size), bool)
    for b, hair in enumerate(s):
        real = hair[np.linalg.norm(np.diff(hair, axis=1), axis=-1).sum(1) > REAL_LENGTH * radius]
        v = ribbon_arrays(real, center, radius)[0].reshape(len(real), hair.shape[1], 2, 3)
        outline = np.concatenate([v[:, :, 0], v[:, ::-1, 1]], axis=1)                  # (n, 2 P, 3)
        for k, (view, window) in enumerate(windows.items()):
            img = Image.new("L", (size, size), 0)
            draw = ImageDraw.Draw(img)
            for polygon in to_pixels(outline, view, window, size).reshape(len(real), -1).tolist():
                draw.polygon(polygon, fill=255, outline=255)
            out[b, k] = np.asarray(img) > 0
    return out


def silhouette_windows(target, center, radius, views=SILHOUETTE_VIEWS, pad=SILHOUETTE_PAD):
    """{view: square window} around the given points (..., 3) and the scalp sphere, x ``pad``."""
    from ..geometry.render import view_window  # Pillow (see silhouettes)

    c = np.asarray(center, np.float64)
    box = c + radius * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
    pts = np.concatenate([np.asarray(target, np.float64).reshape(-1, 3), box])
    return {v: view_window(pts, v, pad) for v in views}


class Silhouette:
    """The silhouette that :meth:`iou` scores decoded hair against: of the given hair ``mesh`` when
    there is one (vertices (V, 3), triangles (F, 3): what the artist made), else of the given strands
    (S, P, 3) drawn as :func:`silhouettes` draws decoded ones; in :func:`silhouette_windows` around
    the given strands (and the mesh)."""

    def __init__(self, target, center, radius, mesh=None):
        from ..geometry.render import mask_view  # Pillow (see silhouettes)

        self.center, self.radius = np.asarray(center, np.float64), float(radius)
        outline = np.asarray(target, np.float64).reshape(-1, 3)
        if mesh is not None:
            outline = np.concatenate([outline, np.asarray(mesh[0], np.float64).reshape(-1, 3)])
        self.windows = silhouette_windows(outline, center, radius)
        if mesh is None:
            self.mask = silhouettes(np.asarray(target)[None], center, radius, self.windows)   # (1, V, n, n)
        else:
            self.mask = np.stack([mask_view(v, mesh[0], mesh[1], w, SILHOUETTE_SIZE)
                                  for v, w in self.windows.items()])[None]

    def iou(self, decoded):
        """(B,) mean over the views of the IoU of decoded strands (B, S, P, 3) with the given ones."""
        b = silhouettes(decoded, self.center, self.radius, self.windows)
        union = (self.mask | b).sum((-1, -2))
        return np.where(union > 0, (self.mask & b).sum((-1, -2)) / np.maximum(union, 1), 1.0).mean(-1)


def selection_candidates(X_train, train_distance, optima, nearest=NEAREST_STARTS, grid=CHOICE_GRID):
    """(k, q) latents a projection chooses among: the distance objective's ``optima`` (m, q), every
    training latent, the midpoints of every pair of the ``nearest`` training styles by
    ``train_distance`` (n,), and a ``grid``^q grid over the training latents (:func:`latent_grid`):
    the silhouette has optima that the distance does not lead to, often between or beyond styles."""
    X = np.asarray(X_train, np.float64)
    order = np.argsort(np.asarray(train_distance, np.float64), kind="stable")[:nearest]
    mids = [(X[a] + X[b]) / 2 for k, a in enumerate(order) for b in order[k + 1:]]
    return np.concatenate([np.asarray(optima, np.float64).reshape(-1, X.shape[1]), X,
                           np.asarray(mids, np.float64).reshape(-1, X.shape[1]), latent_grid(X, grid)])


def latent_step(X_train):
    """A projection's local step in latent units: a quarter of the median distance from each
    training latent (n, q) to its nearest other one."""
    X = np.asarray(X_train, np.float64)
    if len(X) < 2:
        return 0.1
    d = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.diag(np.full(len(X), np.inf))
    return 0.25 * float(np.median(d.min(1)))


def choose(decode, candidates, target, center, radius, step, mesh=None, evaluations=REFINE_EVALUATIONS):
    """The latent point (q,) whose decode looks most like the given strands (S, P, 3): the candidate
    (k, q) of best silhouette IoU (:class:`Silhouette`) among those with likelihood >=
    :data:`MIN_LIKELIHOOD` (all when none is; ties go to the earlier candidate, the distance optima
    come first), then a Nelder-Mead search from it on the same score, simplex ``step`` latent units,
    at most ``evaluations`` decodes, never below :data:`MIN_LIKELIHOOD`, kept only where it is better.

    ``decode``: latent (B, q) -> (strands (B, S, P, 3) mesh units, likelihood (B,)), the torch model's
    or onnxruntime's; ``mesh``: the given hair's triangles, (vertices (V, 3), faces (F, 3)), if any."""
    from scipy.optimize import minimize  # scipy: not in Blender, which never projects

    sil = Silhouette(target, center, radius, mesh)
    cand = np.asarray(candidates, np.float64)
    decoded, likelihood = decode(cand)
    ok = np.asarray(likelihood) >= MIN_LIKELIHOOD
    look = ok if ok.any() else np.ones(len(cand), bool)   # only those drawn: most of the grid is unlikely
    iou = np.full(len(cand), -1.0)
    iou[look] = sil.iou(decoded[look])
    i = int(np.argmax(iou))
    if evaluations <= 0:
        return cand[i]

    def loss(z):
        d, lik = decode(z[None])
        return -float(sil.iou(d)[0]) if lik[0] >= MIN_LIKELIHOOD or not ok.any() else 1.0
    q = cand.shape[1]
    simplex = np.vstack([cand[i], cand[i] + step * np.eye(q)])
    res = minimize(loss, cand[i], method="Nelder-Mead",
                   options={"initial_simplex": simplex, "maxfev": evaluations, "xatol": 1e-3 * step, "fatol": 1e-4})
    return np.asarray(res.x, np.float64) if res.fun < -iou[i] else cand[i]
