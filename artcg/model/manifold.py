"""The manifold window: the square of latent space the manifold image shows, and latent <-> pixel.

Numpy only, so every host (plots, runtime, generate, ``artcg preview``, the
parity check, the web page through the decoder's metadata) maps mouse
positions the same way. The window is computed once, in training, and saved
with the model (``model.json["manifold"]``, the decoder's ``manifold``
metadata), as the dict of :meth:`Window.as_dict`.

Image coordinates (u, v) are pixels from the image's top-left corner, as a
mouse reports them; pixel (i, j) covers [i, i+1) x [j, j+1) and its centre is
(i + 0.5, j + 0.5). They map to ``latent[dims[0]] = x0 + u * step`` and
``latent[dims[1]] = y1 - v * step``; other latent dimensions are held at
``fixed`` (the training mean).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def relevant_dims(relevance, q):
    """The two most relevant latent dimensions, in order: (0, 0) for q = 1, (0, 1) without relevance.

    Parameters
    ----------
    relevance : (q,) array or None, e.g. ARD inverse lengthscales (larger = more relevant)
    """
    if q == 1:
        return (0, 0)
    if relevance is None:
        return (0, 1)
    order = np.argsort(-np.asarray(relevance, np.float64), kind="stable")
    return (int(order[0]), int(order[1]))


@dataclass(frozen=True)
class Window:
    """A square latent window shown as a ``size`` x ``size`` image.

    Attributes
    ----------
    dims : (2,) latent dimensions along the image's columns and rows
    bounds : (x0, x1, y0, y1) latent extent of ``dims`` (x1 - x0 = y1 - y0)
    size : int, image side in pixels
    fixed : (q,) latent point whose other dimensions every pixel keeps
    """

    dims: tuple
    bounds: tuple
    size: int
    fixed: tuple

    @classmethod
    def around(cls, X, relevance, size, margin):
        """The window over training latents X (n, q): their extent in the two most relevant
        dimensions, squared, plus ``margin`` (a fraction of the extent) each side."""
        X = np.asarray(X, np.float64)
        dims = relevant_dims(relevance, X.shape[1])
        lo, hi = X[:, dims].min(0), X[:, dims].max(0)
        centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-6) * (1 + 2 * margin)
        bounds = (centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half)
        return cls(dims, tuple(map(float, bounds)), int(size), tuple(map(float, X.mean(0))))

    @classmethod
    def from_dict(cls, m):
        """The window of a saved ``manifold`` dict (model.json, decoder metadata)."""
        try:
            return cls(tuple(int(d) for d in m["dims"]), tuple(float(b) for b in m["bounds"]), int(m["size"]),
                       tuple(float(f) for f in m["fixed"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"manifold window {m!r} is incomplete ({exc}); re-train or re-export the model") from None

    def as_dict(self):
        """Plain JSON: dims, bounds, size, step, fixed."""
        return {"dims": list(self.dims), "bounds": list(self.bounds), "size": self.size, "step": self.step,
                "fixed": list(self.fixed)}

    @property
    def step(self):
        """Latent units per pixel."""
        return (self.bounds[1] - self.bounds[0]) / self.size

    def to_latent(self, uv):
        """Latent points (m, q) at image coordinates uv (m, 2) of this window's image."""
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        z = np.tile(np.asarray(self.fixed), (len(uv), 1))
        z[:, self.dims[0]] = self.bounds[0] + uv[:, 0] * self.step
        z[:, self.dims[1]] = self.bounds[3] - uv[:, 1] * self.step
        return z

    def to_pixel(self, latent):
        """Image coordinates (m, 2) of latent points (m, q)."""
        z = np.asarray(latent, np.float64).reshape(-1, len(self.fixed))
        return np.stack([(z[:, self.dims[0]] - self.bounds[0]) / self.step,
                         (self.bounds[3] - z[:, self.dims[1]]) / self.step], axis=1)

    def grid(self, n=None):
        """Latent points (n * n, q) at the pixel centres of an n x n image of the window (default: size),
        row-major from the top-left, like the image's pixels."""
        n = self.size if n is None else int(n)
        cells = (np.arange(n) + 0.5) * (self.size / n)
        uu, vv = np.meshgrid(cells, cells)
        return self.to_latent(np.stack([uu.ravel(), vv.ravel()], 1))
