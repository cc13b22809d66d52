"""The predictive mean and variance of a trained model, frozen into an ONNX graph.

The graph maps ``latent`` (B, q) to

* ``strands`` (B, S, P, 3): mesh units, normalisation undone inside the graph;
* ``variance`` (B,): predictive variance of each strand coordinate, mesh units squared;
* ``likelihood`` (B,): the normalised likelihood ``1 - v / k(x, x)`` in [0, 1]

exactly as :meth:`artcg.model.hair_model.HairModel.predict` defines them (and ``plausibility``
(B,)). Everything that needs a factorisation is done once at export: the mean's weights on the
training styles, ``k(x, X) K^-1`` as ``(k(x, X) L^-T) L^-1`` (made convex in the graph), and
a variance factor F (``L^-T`` for the GP-LVM, K = L L^T), so
``v = k(x, x) - |k(x, X) F|^2``, a sum of squares that stays accurate in float32
where ``k K^-1 k`` would cancel badly). The graph is then kernel arithmetic, two matrix products and a few
element-wise ops: standard ONNX, opset 18, no Cholesky, solve, inverse, cdist
or ``com.microsoft`` ops.
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
import logging
import math
import os
import warnings

import numpy as np
import torch
from torch import nn

from .. import __version__
from ..files import atomic_write
from .gp import convex_weights
from .kernels import Stationary
from ..config import resolved
from ..geometry.material import hair_material
from .plots import manifold_image

OPSET = 18  # >= 17 asked for; 18 is what the torch.export-based exporter emits natively
# the variance each model kind writes into the graph (likelihood_definition states the one exported)
LATENT_VARIANCE = {
    "gplvm": "v = k(x,x) - k(x,X) K^-1 k(X,x), K = k(X,X) + noise I (the GP-LVM's exact predictive variance)",
    "bayesian": "v = k(x,x) - k(x,Z) (Kmm^-1 - Sigma) k(Z,x), Sigma = (Kmm + Psi2 / noise)^-1 (the Bayesian "
                "GP-LVM's sparse predictive variance over inducing inputs Z)",
}
VARIANCE_FEATURES = {
    "world": "each strand coordinate",
    "root_frame": "each root-frame feature (offsets, segment lengths, reach-scaled directions; lengths)",
}


def likelihood_definition(model):
    """The ``likelihood_definition`` metadata string for this model kind."""
    return (f"likelihood = 1 - v / k(x,x) in [0, 1], the share of the prior variance the training styles "
            f"explain at x: 1 at a training style, 0 far from all; {LATENT_VARIANCE[model.gplvm.kind]}, "
            "normalised units")


def variance_definition(model):
    """The ``variance_definition`` metadata string for this model's representation."""
    return (f"variance = scale^2 * v: predictive variance of {VARIANCE_FEATURES[model.representation.kind]}, "
            "mesh units squared")
PLAUSIBILITY_DEFINITION = (
    "plausibility = the share of real strands (length > 0) that, before the decoder held them to "
    "their root's bounds, were no longer than the longest training strand of the root and its 8 "
    "nearest roots, and rose above their first point no higher than the highest of those, by more "
    "than 0.1 scalp radii (../shared/fidelity.md's overshoot); 1: the decoder changed nothing")
FORBIDDEN_OPS = {"Cholesky", "Inverse", "Solve", "CDist", "Det"}


class ExportError(RuntimeError):
    """Export refused (parity or validity); the message gives the measured figures."""


def frozen_kernel(kernel):
    """A copy of ``kernel`` with its positive hyperparameters evaluated once.

    The raw parameters are replaced by their constrained values and each
    positivity transform by the identity, so the exported graph holds the
    hyperparameters as plain constants (no Softplus per call); stationary kernels
    take exact differences (see ``Stationary.exact_distances``).
    """
    frozen = copy.deepcopy(kernel).requires_grad_(False)
    for module in frozen.modules():
        if hasattr(module, "positive"):
            with torch.no_grad():
                for _, p in module.named_parameters(recurse=False):
                    p.copy_(module.positive(p))
            module.positive = nn.Identity()
        if hasattr(module, "exact_distances"):
            module.exact_distances = True
    return frozen


class Decoder(nn.Module):
    """latent (B, q) -> strands (B, S, P, 3), variance (B,), likelihood (B,), with constants precomputed.

    Parameters
    ----------
    model : artcg.model.hair_model.HairModel
    dtype : torch.float32 or torch.float64
    """

    def __init__(self, model, dtype=torch.float32):
        super().__init__()
        post = model.posterior
        S, P = model.shape
        self.S, self.P = S, P
        with torch.no_grad():
            self.kernel = frozen_kernel(post.kernel).to(dtype)
            self.register_buffer("X", post.inputs.to(dtype))                              # X or inducing Z
            # the mean's weights on the training styles, k(x, X) K^-1, as (k(x, X) L^-T) L^-1 for the
            # GP-LVM: the first factor is the variance's w, bounded by sqrt(k(x, x)), so float32 keeps
            # its precision where K^-1 (large and alternating at a small noise) would cancel; the
            # sparse model's are k(x, Z) blend. They are made convex in the graph (gp.convex_weights).
            self.whitened = model.gplvm.kind == "gplvm"
            self.convex = post.convex
            blend = post.factor.T if self.whitened else post.blend                        # (r, n)
            alpha = post.Y * model.scale                                                  # (n, d) the styles
            if self.convex:  # one product gives the prior mean's weight too: 1 - sum(a) = w (-blend 1) + 1
                blend = torch.cat([blend, -blend.sum(1, keepdim=True)], 1)
                alpha = torch.cat([alpha, torch.zeros_like(alpha[:1])])                     # its row: 0 (+ mean)
                self.register_buffer("rest", torch.eye(blend.shape[1], dtype=dtype)[-1])
            # a stationary kernel's k(x, x) is one constant: the graph need not build it per latent
            probe = torch.linspace(-3.0, 3.0, 5 * model.latent_dim, dtype=torch.float64).reshape(5, -1)
            diag = frozen_kernel(post.kernel).to(torch.float64).diag(probe)                # (5,)
            self.constant_prior = bool((diag == diag[0]).all())
            # the representation's linear part is applied here, once, to the mean and to alpha's rows,
            # so the products below yield lifted values and the graph runs only its non-linear finish;
            # one (alpha, mean) pair per lifted part, so the graph need not split one product's output.
            # Convex weights sum to 1, so alpha's rows hold the styles' own lifted values (the mean
            # added) and no mean is added after the product: a segment length is then a sum of
            # non-negative products, never below 0 even in float32 (no Relu, no Add)
            self.to_strands = model.representation.decoder(dtype)                        # its finish: lifted -> world
            lift = model.representation.decoder(torch.float64).lift
            mean = torch.from_numpy(np.asarray(model.mean, np.float64))
            alpha = lift(alpha.double() + mean) if self.convex else lift(alpha.double(), offset=False)
            parts = self.to_strands.lifted_parts(alpha.shape[-1])
            alpha = alpha.split(parts, dim=-1)                                            # (n, part) each
            mean = lift(mean).split(parts)                                                # (part,) each
            self.parts = len(parts)
            for i, (a, m) in enumerate(zip(alpha, mean)):
                self.register_buffer(f"alpha{i}", a.contiguous().to(dtype))
                if not self.convex:
                    self.register_buffer(f"mean{i}", m.contiguous().to(dtype))
            # the kernel's variance and the prior are folded into the constant matrices, so the graph
            # multiplies by neither: Ks = variance * Ku (Ku: the kernel at variance 1), and with a
            # constant prior k(x, x) w' = Ku (variance F / sqrt(k(x, x))) = w / sqrt(k(x, x)), so
            # |w'|^2 is the explained share itself; the whitened blend takes w' back with
            # blend sqrt(k(x, x)), the sparse one Ku with blend variance
            gain = 1.0
            if isinstance(self.kernel, Stationary):
                gain = float(self.kernel.variance)
                self.kernel.raw_variance.fill_(1.0)
            unit = 1.0 / math.sqrt(float(diag[0])) if self.constant_prior else 1.0
            factor = post.factor.double() * (gain * unit)
            blend = blend.double() * (1.0 / unit if self.whitened else gain)  # blends w' / Ku
            self.register_buffer("blend", blend.contiguous().to(dtype))
            self.register_buffer("factor", factor.contiguous().to(dtype))                # (n, r)
            self.register_buffer("prior_units", (diag[0] * model.scale ** 2).to(dtype))  # k(x, x) scale^2
            self.register_buffer("scale2", torch.tensor(model.scale ** 2, dtype=dtype))
            # a stationary kernel's scaled distances as two products: latent (B, q) -> (B, n q)
            # differences x / l - X / l by one Gemm, their squares summed per style by one MatMul,
            # where broadcasting (B, 1, q) against (n, q) costs an Unsqueeze, a Sub, a Div and a
            # ReduceSum; onnxruntime's time goes by nodes more than by arithmetic on these sizes.
            # Exact: each output of the first product is one non-zero term
            self.spread_distances = isinstance(self.kernel, Stationary)
            if self.spread_distances:
                n, q = self.X.shape
                inv = 1.0 / self.kernel.lengthscale.double().expand(q)                   # (q,)
                spread = torch.zeros(q, n, q, dtype=torch.float64)
                spread[torch.arange(q), :, torch.arange(q)] = inv[:, None]
                self.register_buffer("spread", spread.reshape(q, n * q).to(dtype))       # (q, n q)
                self.register_buffer("X_scaled", (-(post.inputs.double() * inv)).reshape(-1).to(dtype))
                gather = torch.eye(n, dtype=torch.float64).repeat_interleave(q, 0)         # (n q, n)
                # the profile's constant (RBF's -1/2) folded into the sum: one Mul fewer
                fold, self.profile = self.kernel.folded_profile()
                self.register_buffer("gather", (gather * fold).to(dtype))

            # an affine kernel (linear, bias): k(x, X) = x A + k(0, X), so the products that follow it are
            # composed once in float64, w = x (A F) + k(0, X) F and the mean's weights likewise: float32
            # would otherwise add k(x, X) F's terms of size |x| |X| / sqrt(noise) to weights in [0, 1]
            self.affine = bool(getattr(self.kernel, "affine", False)) and not self.spread_distances
            if self.affine:
                k64 = frozen_kernel(post.kernel).to(torch.float64)
                X64 = post.inputs.double()
                q = X64.shape[1]
                k0 = k64(torch.zeros(1, q, dtype=torch.float64), X64)                       # (1, n)
                A = k64(torch.eye(q, dtype=torch.float64), X64) - k0                          # (q, n)
                wA, w0 = A @ factor, (k0 @ factor)[0]                                         # (q, r), (r,)
                cA, c0 = (wA @ blend, w0 @ blend) if self.whitened else (A @ blend, k0[0] @ blend)
                if self.convex:
                    c0 = c0 + self.rest.double()
                for name, value in (("w_slope", wA), ("w_offset", w0), ("c_slope", cA), ("c_offset", c0)):
                    self.register_buffer(name, value.contiguous().to(dtype))

    def kernel_row(self, latent):
        """k(latent, X) (B, n) at the folded variance (see ``__init__``)."""
        if not self.spread_distances:
            return self.kernel(latent, self.X)
        d = latent @ self.spread + self.X_scaled                                        # (B, n q)
        return self.profile((d * d) @ self.gather)

    def forward(self, latent):
        if self.affine:  # the kernel's row composed with the products that follow it (see __init__)
            w = latent @ self.w_slope + self.w_offset                          # (B, r)
            c = latent @ self.c_slope + self.c_offset
            c = convex_weights(c, with_rest=True) if self.convex else c
        else:
            Ks = self.kernel_row(latent)                                   # (B, n), at the folded variance
            w = Ks @ self.factor                                           # (B, r)
            if self.convex:  # (B, n + 1) weights on the styles and the prior mean
                c = convex_weights((w if self.whitened else Ks) @ self.blend + self.rest, with_rest=True)
            else:            # (B, n) weights on the styles
                c = (w if self.whitened else Ks) @ self.blend
        # convex weights blend the training lengths: no strand can be longer than its root's bound
        strands, plausibility = self.to_strands.finish_parts(
            *(c @ getattr(self, f"alpha{i}") if self.convex else c @ getattr(self, f"alpha{i}") + getattr(self, f"mean{i}")
              for i in range(self.parts)),
            plausibility=True, lengths_within=self.convex)                        # (B, S, P, 3), (B,)
        explained = (w * w).sum(-1)
        if self.constant_prior:  # explained / k(x, x) itself: v = k(x, x) (1 - likelihood) where v > 0
            likelihood = torch.clamp(explained, max=1.0)
            return strands, self.prior_units * (1.0 - likelihood), likelihood, plausibility
        prior = self.kernel.diag(latent)  # not a stationary kernel: its variance was not folded
        v = (prior - explained).clamp_min(0.0)
        return strands, v * self.scale2, (1.0 - v / prior.clamp_min(1e-30)).clamp(0.0, 1.0), plausibility


def metadata(model, dtype_name, manifold_image=None):
    """``metadata_props`` of the exported graph: everything a host needs besides the graph."""
    S, P = model.shape
    return {
        "artcg_version": __version__,
        "format": "artcg-decoder-1",
        "kernel": model.kernel_spec,
        "latent_dim": str(model.latent_dim),
        "dtype": dtype_name,
        "roots_count": str(S),
        "points_per_strand": str(P),
        "roots": json.dumps(np.asarray(model.roots).round(7).tolist()),
        "scalp_center": json.dumps(np.asarray(model.scalp_center).tolist()),
        "scalp_radius": repr(float(model.scalp_radius)),
        # Gaussian noise variance per strand coordinate, mesh units squared: with ``variance`` it gives
        # the full predictive variance, which projection (artcg project) needs
        "noise_units": repr(float(model.posterior.noise * model.scale ** 2)),
        "training_names": json.dumps(list(model.names)),
        "training_latent": json.dumps(np.asarray(model.X).round(9).tolist()),
        "manifold": json.dumps(model.manifold.as_dict()),
        "manifold_image": manifold_image or "",
        "manifold_pixel_mapping": ("image coordinates (u, v) in pixels from the top-left corner of the "
                                   "size x size manifold image (pixel (i, j) covers [i, i+1) x [j, j+1)) <-> "
                                   "latent[dims[0]] = bounds[0] + u * step, latent[dims[1]] = bounds[3] - v * step, "
                                   "other dimensions = fixed; brightness = likelihood at the pixel centre"),
        "outputs": "strands (B, S, P, 3) mesh units, Y up, root first; variance (B,); likelihood (B,); "
                   "plausibility (B,)",
        "plausibility_definition": PLAUSIBILITY_DEFINITION,
        "likelihood_definition": likelihood_definition(model),
        "variance_definition": variance_definition(model),
        # the resolved config: lets a host extract new meshes onto the same roots (artcg project)
        "config": json.dumps(model.config, sort_keys=True),
    }


def parity_latents(model, grid=24, beyond=256, seed=0):
    """Latent points for the parity check: a grid over the manifold window plus random points beyond it."""
    window = model.manifold
    latent = window.grid(grid)
    x0, x1, y0, y1 = window.bounds
    rng = np.random.default_rng(seed)
    far = np.tile(np.asarray(window.fixed), (beyond, 1))
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2
    far[:, window.dims[0]] = cx + rng.uniform(-4, 4, beyond) * half
    far[:, window.dims[1]] = cy + rng.uniform(-4, 4, beyond) * half
    if model.latent_dim > 2:
        others = [d for d in range(model.latent_dim) if d not in window.dims]
        far[:, others] += rng.normal(0, 2 * half, (beyond, len(others)))
    return np.concatenate([latent, far])


def to_onnx(model, dtype="float32"):
    """The decoder as an ``onnx.ModelProto`` (not yet checked or written)."""
    import onnx

    tdtype = {"float32": torch.float32, "float64": torch.float64}[dtype]
    dec = Decoder(model, tdtype).eval()
    example = torch.zeros(2, model.latent_dim, dtype=tdtype)
    # the torch.export-based exporter (needs onnxscript); the batch axis stays dynamic.
    # Its notes about absent torchvision ops and internal deprecations are noise here.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        program = torch.onnx.export(dec, (example,), input_names=["latent"],
                                    output_names=["strands", "variance", "likelihood", "plausibility"],
                                    dynamic_shapes=({0: torch.export.Dim("batch")},),
                                    opset_version=OPSET, dynamo=True, verbose=False)
    return onnx.load_from_string(program.model_proto.SerializeToString())


def check_graph(proto):
    """onnx.checker with full checking, plus artcg's rules: opset >= 17, standard ops only."""
    import onnx

    onnx.checker.check_model(proto, full_check=True)
    domains = {op.domain for op in proto.graph.node if op.domain not in ("", "ai.onnx")}
    bad = FORBIDDEN_OPS.intersection(op.op_type for op in proto.graph.node)
    opset = max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))
    if domains or bad or opset < OPSET:
        raise ExportError(f"graph uses non-standard domains {sorted(domains)} or ops {sorted(bad)}, opset {opset}")
    return sorted({op.op_type for op in proto.graph.node})


def _named_png(stem, kind, img):
    """(``<stem>_<kind>-<content hash>.png``, PNG bytes) of a PIL image."""
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return f"{stem}_{kind}-{hashlib.sha256(buf.getvalue()).hexdigest()[:12]}.png", buf.getvalue()


def export(model, path, dtype="float32", tolerance=1e-4, manifold_png=True):
    """Export, check and verify the decoder; write ``path`` only when parity holds.

    Parameters
    ----------
    model : artcg.model.hair_model.HairModel
    path : str, the .onnx file to write
    dtype : "float32" or "float64"
    tolerance : float
        Maximum allowed |onnxruntime - torch| of strands, in scalp radii.
    manifold_png : bool
        Also write the manifold image beside the ONNX file as ``<stem>_manifold-<hash>.png``,
        and the hair texture of the config's ``cards`` table as ``<stem>_hair-<hash>.png``
        (metadata ``manifold_image`` and ``hair_texture`` name them). They are named by
        content and written before the decoder, so a decoder never names an image that is
        not there or not its own; the previous decoder's images go once the new one is in place.

    Returns
    -------
    dict of measured figures: max strand error (mesh units and scalp radii), max variance and
    likelihood errors, number of latent points checked, op types, file size.

    Raises
    ------
    ExportError when the parity check fails (nothing is written).
    """
    import onnxruntime as ort


    path = os.fspath(path)
    stem = os.path.splitext(os.path.basename(path))[0]
    images = {}  # name -> PNG bytes, named by content: an old decoder keeps naming its own images
    png_name = hair_name = None
    if manifold_png:
        png_name, png = _named_png(stem, "manifold", manifold_image(model))
        hair_name, hair = _named_png(stem, "hair", hair_material(resolved(model.config)["cards"]).texture)
        images = {png_name: png, hair_name: hair}
    proto = to_onnx(model, dtype)
    meta = metadata(model, dtype, png_name)
    meta["hair_texture"] = hair_name or ""
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    ops = check_graph(proto)
    data = proto.SerializeToString()

    latent = parity_latents(model)
    ref_strands, ref_var, ref_lik, ref_plaus = model.predict(latent, plausibility=True)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    strands, var, lik, plaus = sess.run(None, {"latent": latent.astype(dtype)})
    err = float(np.abs(strands - ref_strands).max())
    report = {
        "points_checked": len(latent), "dtype": dtype,
        "max_strand_error_units": err, "max_strand_error_radii": err / model.scalp_radius,
        "tolerance_radii": tolerance,
        "max_variance_error": float(np.abs(var - ref_var).max()),
        "max_likelihood_error": float(np.abs(lik - ref_lik).max()),
        # a share of strands: one strand at a threshold can fall either way in float32
        "max_plausibility_error": float(np.abs(plaus - ref_plaus).max()),
        "ops": ops, "bytes": len(data),
    }
    if not err / model.scalp_radius <= tolerance:
        raise ExportError(f"parity check failed: onnxruntime strands differ from torch by {err:.3g} mesh units "
                          f"= {err / model.scalp_radius:.3g} scalp radii > {tolerance:g} over {len(latent)} latent "
                          f"points; nothing written (try --dtype float64)")
    folder = os.path.dirname(os.path.abspath(path))
    for name, png in images.items():  # the images first, under new names: no reader sees a mismatched pair
        atomic_write(os.path.join(folder, name), lambda f, png=png: f.write(png), ".png")
    atomic_write(path, lambda f: f.write(data), ".onnx")
    for name in os.listdir(folder):  # the previous decoder's images, now named by nothing
        if name.endswith(".png") and name not in images and any(
                name.startswith(f"{stem}_{kind}") for kind in ("manifold-", "hair-", "manifold.", "hair.")):
            os.remove(os.path.join(folder, name))
    report["path"] = path
    return report
