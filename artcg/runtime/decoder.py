"""Decode latent points with an exported ONNX decoder: numpy and onnxruntime only (no torch).

    from artcg.runtime.decoder import Runtime
    rt = Runtime("runs/rbf/decoder.onnx")
    strands, variance, likelihood = rt.decode([[0.3, -1.2]])   # (1, S, P, 3), (1,), (1,)
    latent = rt.pixel_to_latent(u, v)                           # mouse position on the manifold image

Everything a host needs is in the file's metadata (see ``Runtime.meta``): roots,
scalp sphere, training names and latent points, the manifold image's window
and pixel mapping, and the definitions of variance and likelihood.
"""

from __future__ import annotations

import json
import os

import numpy as np
import onnxruntime as ort

from ..files import InputError
from ..model.manifold import Window

# latents per session.run in a batch: the decoder's intermediates then stay in cache (measured by
# benchmarks/decode.py: 32 rows per run decode a 4,096 batch about 1.3x faster than one run)
BATCH_CHUNK = 32
_JSON_KEYS = ("roots", "scalp_center", "training_names", "training_latent", "manifold", "config")


class Runtime:
    """An ONNX decoder session.

    Parameters
    ----------
    path : str, the .onnx file written by ``export.py``
    threads : int, onnxruntime intra-op threads (1 is fastest for single latents)
    """

    def __init__(self, path, threads=1):
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise InputError(f"{path}: no such decoder file; write one with python export.py RUN_DIR")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise InputError(f"{path}: onnxruntime cannot load this file ({type(exc).__name__}: {exc})") from None
        raw = self.session.get_modelmeta().custom_metadata_map
        if raw.get("format") != "artcg-decoder-1":
            raise InputError(f"{path}: not an artcg decoder (metadata format {raw.get('format')!r})")
        try:
            self._read_metadata(path, raw)
        except (KeyError, TypeError, ValueError, RecursionError, OverflowError) as exc:
            raise InputError(f"{path}: its metadata is damaged ({type(exc).__name__}: {str(exc)[:200]}); "
                             "re-export it with python export.py RUN_DIR") from None

    def _read_metadata(self, path, raw):
        """Every metadata field a host uses: present, of its type, consistent with the graph."""
        self.meta = {k: (json.loads(v) if k in _JSON_KEYS else v) for k, v in raw.items()}
        self.path = path
        self.latent_dim = int(raw["latent_dim"])
        self.shape = (int(raw["roots_count"]), int(raw["points_per_strand"]))
        if not (1 <= self.latent_dim <= 64 and 1 <= self.shape[0] <= 100000 and 2 <= self.shape[1] <= 1000):
            raise ValueError(f"latent_dim {self.latent_dim}, roots_count and points_per_strand {self.shape} "
                             "out of range")
        self.roots = np.asarray(self.meta["roots"], np.float64)
        self.scalp_center = np.asarray(self.meta["scalp_center"], np.float64)
        self.scalp_radius = float(raw["scalp_radius"])
        if self.roots.shape != (self.shape[0], 3) or self.scalp_center.shape != (3,):
            raise ValueError(f"roots {self.roots.shape} or scalp_center {self.scalp_center.shape} of the wrong shape")
        if not (np.isfinite(self.roots).all() and np.isfinite(self.scalp_center).all()
                and np.isfinite(self.scalp_radius) and self.scalp_radius > 0):
            raise ValueError("roots, scalp_center and scalp_radius must be finite, the radius positive")
        self.noise = float(raw.get("noise_units", "nan"))
        self.names = [str(n) for n in self.meta["training_names"]]
        self.training_latent = np.asarray(self.meta["training_latent"], np.float64)
        if self.training_latent.shape != (len(self.names), self.latent_dim):
            raise ValueError(f"training_latent {self.training_latent.shape} does not match {len(self.names)} names "
                             f"and latent_dim {self.latent_dim}")
        self.dtype = np.dtype(raw["dtype"])
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype {raw['dtype']!r} is not float32 or float64")
        inputs = self.session.get_inputs()
        want = {np.float32: "tensor(float)", np.float64: "tensor(double)"}[self.dtype.type]
        if len(inputs) != 1 or inputs[0].type != want:
            raise ValueError(f"the graph takes {[(i.name, i.type) for i in inputs]}, not one {want} latent input")
        self.window = Window.from_dict(self.meta["manifold"])
        self._input = inputs[0].name
        self._largest = float(np.finfo(self.dtype).max)
        outputs = [o.name for o in self.session.get_outputs()]
        # decoders exported before the plausibility output have three outputs
        self.has_plausibility = len(outputs) > 3 and outputs[3] == "plausibility"
        self._outputs = outputs[:4 if self.has_plausibility else 3]

    def decode(self, latent, plausibility=False):
        """Decode latent points.

        Parameters
        ----------
        latent : array-like (B, q) or (q,), real numbers

        plausibility : bool
            Also return the plausibility (B,) in [0, 1] (the metadata's ``plausibility_definition``):
            NaN from a decoder exported before it had one.

        Returns
        -------
        strands (B, S, P, 3) mesh units; variance (B,) mesh units squared; likelihood (B,) in (0, 1]
        (and plausibility (B,))
        """
        out = self._decode(latent)
        if not plausibility:
            return out[:3]
        return out if self.has_plausibility else (*out, np.full(len(out[0]), np.nan))

    def _decode(self, latent):
        z = np.asarray(latent)
        if z.dtype.kind not in "fiu":
            raise TypeError(f"latent must be real numbers, got dtype {z.dtype}")
        if z.ndim == 1:
            z = z[None, :]
        if z.ndim != 2 or z.shape[1] != self.latent_dim or z.shape[0] == 0:
            raise ValueError(f"latent must be (B, {self.latent_dim}) with B >= 1, got shape {np.shape(latent)}")
        largest = np.abs(z).max()  # NaN if any is NaN
        if not np.isfinite(largest):
            raise ValueError("latent contains NaN or infinite values")
        if largest > self._largest:
            raise ValueError(f"latent values beyond the {self.dtype} range of this decoder")
        z = np.ascontiguousarray(z, dtype=self.dtype)
        first = self._run(z[:BATCH_CHUNK])  # checks the graph's outputs against the metadata
        if len(z) <= BATCH_CHUNK:
            return first
        # the other chunks: onnxruntime writes each chunk's outputs straight into its rows of the
        # result (I/O binding), so a large batch is neither copied nor held twice while concatenating
        out = tuple(np.empty((len(z),) + f.shape[1:], f.dtype) for f in first)
        for o, f in zip(out, first):
            o[:BATCH_CHUNK] = f
        binding = self.session.io_binding()
        for i in range(BATCH_CHUNK, len(z), BATCH_CHUNK):
            part = z[i:i + BATCH_CHUNK]
            binding.bind_cpu_input(self._input, part)
            for name, o in zip(self._outputs, out):
                rows = o[i:i + len(part)]
                binding.bind_output(name, "cpu", 0, o.dtype.type, list(rows.shape), rows.ctypes.data)
            self.session.run_with_iobinding(binding)
        return out

    def _run(self, z):
        """One session.run, its outputs checked against the metadata's S and P."""
        out = self.session.run(None, {self._input: z})
        B, (S, P) = len(z), self.shape
        got = [getattr(o, "shape", None) for o in out[:len(self._outputs)]]
        want = [(B, S, P, 3), (B,), (B,)] + [(B,)] * (len(self._outputs) - 3)
        if len(out) < len(self._outputs) or got != want:
            raise InputError(f"{self.path}: the graph returned outputs of shapes {got}, but its metadata "
                             f"says strands (B, {S}, {P}, 3), variance (B,), likelihood (B,); the file is "
                             "damaged or not from this export, re-export it with python export.py RUN_DIR")
        return tuple(out[:len(self._outputs)])

    def pixel_to_latent(self, u, v):
        """Latent point (q,) at image coordinates (u, v) of the manifold image.

        (u, v) are pixels from the image's top-left corner, as a mouse reports
        them; pixel (i, j) covers [i, i+1) x [j, j+1), its centre is (i + 0.5, j + 0.5).
        """
        return self.window.to_latent([[u, v]])[0]

    def latent_to_pixel(self, latent):
        """Image coordinates (u, v) of latent point (q,) on the manifold image."""
        u, v = self.window.to_pixel(latent)[0]
        return float(u), float(v)

    def likelihood_grid(self, n=128):
        """Normalised likelihood (n, n) at the pixel centres of an n x n grid over the manifold window
        (row 0 the top, like the manifold image)."""
        latent = self.window.grid(n).astype(self.dtype)
        # a thousand at a time: each decode also returns its strands (S x P x 3 apiece)
        lik = np.concatenate([self.decode(latent[i:i + 1024])[2] for i in range(0, len(latent), 1024)])
        return np.asarray(lik, np.float64).reshape(n, n)

    def manifold_image_path(self):
        """Path of the manifold image written beside the decoder, or None."""
        return self._beside("manifold_image")

    def hair_texture_path(self):
        """Path of the hair-card texture written beside the decoder (cards.color .. tip_color), or None."""
        return self._beside("hair_texture")

    def _beside(self, key):
        name = self.meta.get(key)
        return os.path.join(os.path.dirname(os.path.abspath(self.path)), os.path.basename(name)) if name else None
