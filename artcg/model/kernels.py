"""Covariance functions of the GP-LVM, one small ``nn.Module`` each.

Every kernel maps latent points ``x1`` (n1, q) and ``x2`` (n2, q) to a
covariance matrix (n1, n2) with ``forward(x1, x2)`` and gives its diagonal
``diag(x)`` (n,). Hyperparameters live as unconstrained ``raw_*`` parameters;
the :class:`Positive` transform maps them to positive values and is kept out of
the covariance maths. Distances are matmul expressions (no ``torch.cdist``) and
shapes come from the inputs (``ones_like``), so the same code traces to plain
ONNX ops with a dynamic batch.

``make_kernel("rbf+linear", q)`` builds sums; the names are in ``KERNELS``.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F


class Positive(nn.Module):
    """Softplus transform ``value = floor + softplus(raw)`` and its inverse."""

    def __init__(self, floor=0.0):
        super().__init__()
        self.floor = float(floor)

    def forward(self, raw):
        return self.floor + F.softplus(raw)

    def inverse(self, value):
        v = torch.as_tensor(value, dtype=torch.float64) - self.floor
        if (v <= 0).any():
            raise ValueError(f"a positive hyperparameter must exceed its floor {self.floor}, got {value}")
        return v + torch.log(-torch.expm1(-v))  # log(expm1(v)) without overflow


class Bounded(nn.Module):
    """Logistic transform ``value = floor + (ceiling - floor) * sigmoid(raw)`` and its inverse."""

    def __init__(self, floor, ceiling):
        super().__init__()
        if not ceiling > floor:
            raise ValueError(f"a bounded hyperparameter needs ceiling > floor, got {floor} .. {ceiling}")
        self.floor, self.ceiling = float(floor), float(ceiling)

    def forward(self, raw):
        return self.floor + (self.ceiling - self.floor) * torch.sigmoid(raw)

    def inverse(self, value):
        f = (torch.as_tensor(value, dtype=torch.float64) - self.floor) / (self.ceiling - self.floor)
        if ((f <= 0) | (f >= 1)).any():
            raise ValueError(f"a bounded hyperparameter must lie inside ({self.floor}, {self.ceiling}), got {value}")
        return torch.log(f) - torch.log1p(-f)


def _param(value, shape):
    """A raw parameter initialised so that Positive() gives ``value``."""
    value = torch.full(shape, float(value), dtype=torch.float64) if not torch.is_tensor(value) else value
    return nn.Parameter(Positive().inverse(value).reshape(shape).clone())


def sq_dist(x1, x2, zero_diagonal=False):
    """Squared Euclidean distances (n1, n2) as ``|a|^2 + |b|^2 - 2 a.b`` (ONNX-friendly).

    With ``zero_diagonal`` (only meaningful for ``x1 is x2``) the diagonal is
    set exactly to zero, so a square root taken later has no gradient there.
    """
    s1 = (x1 * x1).sum(-1)
    s2 = s1 if x1 is x2 else (x2 * x2).sum(-1)
    d2 = torch.addmm(s1[:, None] + s2[None, :], x1, x2.T, alpha=-2.0).clamp_min(0.0)
    if zero_diagonal:
        d2 = d2 * (1.0 - torch.eye(len(x1), dtype=x1.dtype))
    return d2


class Kernel(nn.Module):
    """Base class: ``forward(x1, x2)`` (n1, n2), ``diag(x)`` (n,), ``relevance()`` (q,) or None."""

    name = "kernel"
    # k(x, X) is an affine function of x for fixed X (linear, bias; white between distinct points)
    affine = False

    def diag(self, x):
        raise NotImplementedError

    def relevance(self):
        """Per-latent-dimension relevance (larger = more relevant), None if not ARD-like."""
        return None

    def __add__(self, other):
        return Sum([self, other])

    def describe(self):
        """Constrained hyperparameter values as plain floats / lists (for JSON)."""
        return {}


class Stationary(Kernel):
    """``variance * profile(r)`` with ``r^2 = sum_j (x_j - x'_j)^2 / lengthscale_j^2``.

    ``lengthscale_min``: a floor under every lengthscale (latent units), so
    neighbouring latent points stay correlated and the space between training
    styles blends them (:func:`artcg.model.training.train_model` sets it from
    ``train.lengthscale_min``). It is added outside the positivity transform,
    ``lengthscale = lengthscale_min + softplus(raw)``, so a frozen kernel keeps it.
    """

    def __init__(self, q, ard=True, variance=1.0, lengthscale=1.0, lengthscale_min=0.0):
        super().__init__()
        self.q, self.ard = q, ard
        self.positive = Positive()
        self.lengthscale_min = float(lengthscale_min)
        self.raw_variance = _param(variance, ())
        self.raw_lengthscale = _param(lengthscale, (q if ard else 1,))  # starts at floor + lengthscale

    @property
    def variance(self):
        return self.positive(self.raw_variance)

    @property
    def lengthscale(self):
        return self.lengthscale_min + self.positive(self.raw_lengthscale)

    # exponential and Matérn take sqrt(r^2): their K(X, X) diagonal must be exactly 0
    zero_diagonal = False
    # the exported decoder sets this: differences are taken before squaring, so float32 keeps
    # its precision where |a|^2 + |b|^2 - 2 a.b would cancel (a small lengthscale against
    # large latent coordinates); (B, n, q) is small at decode time
    exact_distances = False

    def scaled_sq_dist(self, x1, x2):
        ls = self.lengthscale
        if self.exact_distances and x1 is not x2:
            d = (x1[:, None, :] - x2[None, :, :]) / ls
            return (d * d).sum(-1)
        if x1 is x2:
            z = x1 / ls
            return sq_dist(z, z, self.zero_diagonal)
        return sq_dist(x1 / ls, x2 / ls)

    def forward(self, x1, x2):
        return self.variance * self.profile(self.scaled_sq_dist(x1, x2))

    def folded_profile(self):
        """(c, f) with ``profile(r2) == f(c * r2)``: a constant a caller can fold into its own product
        of the squared distances (the exported decoder's), and what is left to apply."""
        return 1.0, self.profile

    def diag(self, x):
        return self.variance * torch.ones_like(x[:, 0])

    def relevance(self):
        return 1.0 / self.lengthscale.expand(self.q)

    def describe(self):
        return {"variance": self.variance.item(), "lengthscale": self.lengthscale.tolist()}


def _r(r2):
    # clamp: gradient of sqrt is infinite at 0; exact zeros (coincident points) get none
    return torch.sqrt(r2.clamp_min(1e-30))


class RBF(Stationary):
    """Exponentiated quadratic: ``variance * exp(-r^2 / 2)``."""

    name = "rbf"

    def profile(self, r2):
        return torch.exp(-0.5 * r2)

    def folded_profile(self):
        return -0.5, torch.exp


class Exponential(Stationary):
    """Ornstein-Uhlenbeck: ``variance * exp(-r)`` (GPy's Exponential)."""

    name = "exponential"

    zero_diagonal = True

    def profile(self, r2):
        return torch.exp(-_r(r2))


class Matern32(Stationary):
    """``variance * (1 + sqrt(3) r) exp(-sqrt(3) r)``."""

    name = "matern32"

    zero_diagonal = True

    def profile(self, r2):
        s = math.sqrt(3.0) * _r(r2)
        return (1.0 + s) * torch.exp(-s)


class Matern52(Stationary):
    """``variance * (1 + sqrt(5) r + 5 r^2 / 3) exp(-sqrt(5) r)``."""

    name = "matern52"

    zero_diagonal = True

    def profile(self, r2):
        s = math.sqrt(5.0) * _r(r2)
        return (1.0 + s + (5.0 / 3.0) * r2) * torch.exp(-s)


class Linear(Kernel):
    """``sum_j variance_j x_j x'_j`` (ARD: one variance per latent dimension)."""

    name = "linear"
    affine = True

    def __init__(self, q, ard=True, variance=1.0):
        super().__init__()
        self.q, self.ard = q, ard
        self.positive = Positive()
        self.raw_variance = _param(variance, (q if ard else 1,))

    @property
    def variance(self):
        return self.positive(self.raw_variance)

    def forward(self, x1, x2):
        return (x1 * self.variance) @ x2.T

    def diag(self, x):
        return (x * x * self.variance).sum(-1)

    def relevance(self):
        return self.variance.expand(self.q)

    def describe(self):
        return {"variance": self.variance.tolist()}


class _ScalarVariance(Kernel):
    """A kernel with one positive ``variance`` and no dependence on distances."""

    def __init__(self, q, ard=True, variance=1.0):
        super().__init__()
        self.positive = Positive()
        self.raw_variance = _param(variance, ())

    @property
    def variance(self):
        return self.positive(self.raw_variance)

    def diag(self, x):
        return self.variance * torch.ones_like(x[:, 0])

    def describe(self):
        return {"variance": self.variance.item()}


class Bias(_ScalarVariance):
    """A constant offset ``variance`` shared by all points."""

    name = "bias"
    affine = True

    def forward(self, x1, x2):
        return self.variance * torch.ones_like(x1[:, :1]) * torch.ones_like(x2[:, 0])


class White(_ScalarVariance):
    """Independent per-point variance: ``variance`` on K(X, X)'s diagonal, 0 between distinct inputs."""

    name = "white"
    affine = True

    def __init__(self, q, ard=True, variance=1e-2):
        super().__init__(q, ard, variance)

    def forward(self, x1, x2):
        if x1 is x2:
            return self.variance * torch.eye(len(x1), dtype=x1.dtype)
        return torch.zeros_like(x1[:, :1]) * torch.zeros_like(x2[:, 0])


class Sum(Kernel):
    """Sum of kernels, e.g. ``rbf+linear``."""

    name = "sum"

    def __init__(self, kernels):
        super().__init__()
        flat = []
        for k in kernels:
            flat.extend(k.parts if isinstance(k, Sum) else [k])
        self.parts = nn.ModuleList(flat)

    @property
    def affine(self):
        return all(k.affine for k in self.parts)

    def forward(self, x1, x2):
        return sum(k(x1, x2) for k in self.parts)

    def diag(self, x):
        return sum(k.diag(x) for k in self.parts)

    def relevance(self):
        # each part's relevance normalised to max 1, so parts with different units can be added
        rel = [r / r.max() for r in (k.relevance() for k in self.parts) if r is not None]
        return sum(rel) if rel else None

    def describe(self):
        return [{"kernel": k.name, **k.describe()} for k in self.parts]


def scale_variances(kernel, factor):
    """Multiply every variance hyperparameter of ``kernel`` (and of a sum's parts) by ``factor``.

    Every kernel here is linear in its variances, so this scales k(x, x') by
    ``factor``: how a fit starts its kernel at the signal variance of the data.
    """
    with torch.no_grad():
        for module in kernel.modules():
            if isinstance(getattr(module, "raw_variance", None), nn.Parameter):
                value = module.positive(module.raw_variance) * factor
                module.raw_variance.copy_(module.positive.inverse(value).reshape(module.raw_variance.shape))
    return kernel


KERNELS = {k.name: k for k in (RBF, Exponential, Linear, Matern32, Matern52, Bias, White)}


def make_kernel(spec, q, ard=True, lengthscale_min=0.0):
    """Kernel from a spec like ``"rbf"`` or ``"rbf+linear+bias"``.

    Parameters
    ----------
    spec : str
        Kernel names joined by ``+``; names in ``KERNELS``.
    q : int
        Latent dimension.
    ard : bool
        One lengthscale (stationary) or variance (linear) per latent dimension.
    lengthscale_min : float
        Floor under the lengthscales of the stationary parts (latent units).
    """
    names = [s.strip().lower() for s in str(spec).split("+")]
    unknown = [n for n in names if n not in KERNELS]
    if unknown or not names:
        raise ValueError(f"unknown kernel {', '.join(unknown) or spec!r} in {spec!r}; "
                         f"use one of {', '.join(KERNELS)} or a sum such as rbf+linear")
    parts = [KERNELS[n](q, ard=ard, lengthscale_min=lengthscale_min) if issubclass(KERNELS[n], Stationary)
             else KERNELS[n](q, ard=ard) for n in names]
    return parts[0] if len(parts) == 1 else Sum(parts)
