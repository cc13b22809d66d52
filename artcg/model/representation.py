"""How the GP-LVM sees strands: world points, or segments in each root's scalp frame.

A GP's predictive mean is a weighted sum of training outputs, so the output
representation decides what a blend of two hairstyles looks like. In world
coordinates (``"world"``) the half-way point between a strand hanging left and
one hanging right is a strand through the middle, often through the head.

``"root_frame"`` describes a strand (P points) at root s by

* ``offset`` (3): its first point minus the grid root, in the root's local
  frame (tangent, bitangent, normal; :func:`artcg.geometry.scalp.root_frames`);
* per segment k (P - 1 of them): its ``length`` l_k and its direction u_k as a
  rotation away from that segment's *typical direction* d_sk (the normalised
  mean of the training directions there; the root's outward normal where no
  training strand reaches): the sphere's log map at d_sk,
  v_k = theta_k * (u.e1, u.e2) / |(u.e1, u.e2)|, theta_k the angle between u
  and d_sk, (e1, e2, d_sk) an orthonormal frame (``axes``). v_k is multiplied
  by ``reach`` (S, P-1), the mean training length of that segment, so every
  coordinate is a length (a direction change of dtheta moves a segment's end
  by about reach * dtheta).

So a blend of two strands rotates one toward the other and mixes their
lengths. The log map is singular only at -d_sk, a direction opposite to every
training strand there (measured against the root's normal instead, hair
falling from the crown down the back sits near that singularity, and blends
turned into birds' nests). Strands with no hair (length 0) take the typical
direction (v = 0), so blending toward "no hair" gives shorter hair of the same
lie, never spikes. The map is exact both ways for P >= 2 and lengths > 0;
decoding clamps negative lengths (a GP can extrapolate there) to 0.

Feature layout per strand: ``[offset (3), lengths (P-1), reach * v (P-1, 2)]``,
3 P values, the same count as world points, so ``d = S * P * 3`` either way.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from ..geometry.scalp import root_frames
from .plausibility import NEIGHBOURS, OVERSHOOT, neighbourhoods

KINDS = ("world", "root_frame")
MIN_REACH = 1e-3  # scalp radii: roots bald in every training style keep a (tiny) direction weight


class Representation:
    """Strands (m, S, P, 3) <-> features (m, S * P * 3), both ways, for one root grid.

    Parameters
    ----------
    kind : "world" or "root_frame"
    roots : (S, 3) grid roots, mesh units
    scalp_center : (3,)
    scalp_radius : float, mesh units
    axes : (S, P-1, 3, 3) array, optional
        Per segment the frame (e1, e2, typical direction) of its log map
        (``root_frame``); default: from ``strands`` in :meth:`fit`.
    reach : (S, P-1) array, optional, mesh units
    """

    def __init__(self, kind, roots, scalp_center, scalp_radius, axes=None, reach=None):
        if kind not in KINDS:
            raise ValueError(f"unknown representation {kind!r}; use one of {', '.join(KINDS)}")
        self.kind = kind
        self.roots = np.asarray(roots, np.float64)
        self.center = np.asarray(scalp_center, np.float64)
        self.radius = float(scalp_radius)
        self.frames = root_frames(self.roots - self.center)            # (S, 3, 3) rows t, b, n
        self.axes = None if axes is None else np.asarray(axes, np.float64)
        self.reach = None if reach is None else np.asarray(reach, np.float64)
        self.rise_max = None    # (S,) set by fit_bounds: how high a decoded strand may rise above its root
        self.length_max = None  # (S,) and how long it may be, by the training strands of its neighbourhood

    def fit_bounds(self, strands):
        """Bound decoded strands by the training strands (m, S, P, 3): see :func:`strand_bounds`."""
        self.length_max, self.rise_max = strand_bounds(strands, self.roots)
        return self

    # -------------------------------------------------------------- fitting

    def fit(self, strands):
        """Take ``axes`` and ``reach`` from training strands (m, S, P, 3); returns self."""
        if self.kind == "root_frame":
            e = np.diff(np.asarray(strands, np.float64), axis=2)               # (m, S, P-1, 3) world
            lengths = np.linalg.norm(e, axis=-1)
            real = lengths > self.radius * 1e-9
            u = np.where(real[..., None], e / np.maximum(lengths, 1e-300)[..., None], 0.0)
            self.axes = segment_axes(u.sum(0), self.frames)
            count = np.maximum(real.sum(0), 1)
            self.reach = np.maximum((lengths * real).sum(0) / count, MIN_REACH * self.radius)
        return self

    def arrays(self):
        """What the model file must store to rebuild this representation (name -> array)."""
        if self.kind == "world":
            return {}
        return {"representation.axes": self.axes, "representation.reach": self.reach}

    # -------------------------------------------------------------- strands -> features

    def _segments(self, strands):
        """Segment lengths (m, S, P-1) and log-map directions (m, S, P-1, 2); v = 0 for zero segments."""
        s = np.asarray(strands, np.float64)
        e = np.einsum("skij,mskj->mski", self.axes, np.diff(s, axis=2))  # (e1, e2, typical) coordinates
        lengths = np.linalg.norm(e, axis=-1)
        u = e / np.maximum(lengths, 1e-300)[..., None]
        theta = np.arccos(np.clip(u[..., 2], -1.0, 1.0))
        side = np.linalg.norm(u[..., :2], axis=-1)
        v = u[..., :2] * (theta / np.maximum(side, 1e-300))[..., None]
        v = np.where((side > 1e-12)[..., None], v, 0.0)  # along the typical direction (or exactly against it)
        return lengths, np.where((lengths > self.radius * 1e-9)[..., None], v, 0.0)

    def encode(self, strands):
        """Features (m, S * P * 3) of strands (m, S, P, 3) in mesh units."""
        s = np.asarray(strands, np.float64)
        m = len(s)
        if self.kind == "world":
            return s.reshape(m, -1)
        if self.axes is None:
            raise ValueError("the root-frame representation is not fitted; call fit(training strands) first")
        lengths, v = self._segments(s)
        offset = np.einsum("sij,msj->msi", self.frames, s[:, :, 0] - self.roots)
        feats = np.concatenate([offset, lengths, (v * self.reach[..., None]).reshape(m, len(self.roots), -1)],
                               axis=-1)
        return feats.reshape(m, -1)

    # -------------------------------------------------------------- features -> strands

    def decoder(self, dtype=torch.float64):
        """A torch module: features (B, d) -> strands (B, S, P, 3); the one decoding implementation."""
        return FeatureDecoder(self, dtype)

    def decode(self, feats):
        """Strands (m, S, P, 3) of features (m, d), numpy in and out."""
        with torch.no_grad():
            return self.decoder()(torch.as_tensor(np.asarray(feats, np.float64))).numpy()




def strand_bounds(strands, roots, neighbours=NEIGHBOURS):
    """(length_max (S,), rise_max (S,)): the longest real training strand (length > 0) and the
    highest rise (along +Y, mesh units) of one above its own root, its first point, at each root's
    neighbourhood: the root, its ``neighbours - 1`` nearest roots and every root tied with the last
    of them (:func:`artcg.model.plausibility.neighbourhoods`, the neighbourhood ../shared/fidelity.md
    measures overshoot against).

    Blends of a strand swept up (a ponytail, a crown plait) and one hanging down turn through
    "up" on the way: without the rise bound the map grows antennae from the crown. Roots whose
    neighbourhood has no real training strand get 0.
    """
    s = np.asarray(strands, np.float64)
    length = np.linalg.norm(np.diff(s, axis=2), axis=-1).sum(-1)              # (m, S)
    rise = np.where(length > 0, (s[..., 1] - s[..., :1, 1]).max(-1), 0.0)     # (m, S)
    near = neighbourhoods(roots, neighbours)                                  # (S, K), padded with the root
    return np.maximum(length.max(0), 0.0)[near].max(-1), np.maximum(rise.max(0), 0.0)[near].max(-1)


def segment_axes(direction_sum, root_frames_):
    """Per segment the log-map frame (S, P-1, 3, 3): rows e1, e2 and the typical direction.

    Parameters
    ----------
    direction_sum : (S, P-1, 3) sum of the unit directions of the real training segments
    root_frames_ : (S, 3, 3) rows tangent, bitangent, normal of each root
    """
    t, b, n = (np.broadcast_to(root_frames_[:, None, i], direction_sum.shape) for i in range(3))
    norm = np.linalg.norm(direction_sum, axis=-1, keepdims=True)
    d = np.where(norm > 1e-9, direction_sum / np.maximum(norm, 1e-300), n)   # no hair reaches: the normal
    # e1: the root tangent made perpendicular to d (the bitangent where the tangent is parallel to it)
    e1 = t - (t * d).sum(-1, keepdims=True) * d
    alt = b - (b * d).sum(-1, keepdims=True) * d
    e1 = np.where(np.linalg.norm(e1, axis=-1, keepdims=True) > 1e-6, e1, alt)
    e1 = e1 / np.linalg.norm(e1, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(d, e1), d], axis=-2)


class FeatureDecoder(torch.nn.Module):
    """features (B, S * P * 3) -> world strands (B, S, P, 3), with the frames as graph constants.

    Decoding is a linear part, :meth:`lift`, then a non-linear :meth:`finish`.
    ``lift`` takes features to the start points and the log-map vectors in world
    coordinates; the exported decoder applies it once to its constants (the
    mean and the rows of alpha), so the graph's matrix products yield lifted
    values directly (one product per part of :meth:`lifted_parts`, so the graph
    does not split them). ``finish`` is plain ONNX: element-wise maths, Relu,
    Sin, Cos and one CumSum along each strand.

    Lifted values are laid out point-major: start (3, S), tangent vectors
    (P-1, 3, S), lengths (P-1, S). Every product then broadcasts over whole
    runs of S roots, and the CumSum along the strand adds whole (3, S) blocks
    (onnxruntime runs a CumSum over a last axis of P, or products over a last
    axis of 3, several times slower).
    """

    def __init__(self, rep, dtype=torch.float64):
        super().__init__()
        S = len(rep.roots)
        self.kind = rep.kind
        self.S = S
        self.register_buffer("roots", torch.as_tensor(rep.roots, dtype=dtype))
        self.bounded = rep.rise_max is not None
        if self.bounded:  # the overshoot thresholds of a plausible strand, and the rise it is held to
            slack = OVERSHOOT * rep.radius
            self.register_buffer("rise_max", torch.as_tensor(rep.rise_max, dtype=dtype))
            self.register_buffer("up", torch.tensor([0.0, 1.0, 0.0], dtype=dtype).reshape(3, 1))
            self.register_buffer("rise_cap", torch.as_tensor(rep.rise_max + 1e-30, dtype=dtype))
            self.register_buffer("rise_limit", torch.as_tensor(rep.rise_max + slack, dtype=dtype))
            self.register_buffer("length_limit", torch.as_tensor(rep.length_max + slack, dtype=dtype))
        if rep.kind == "root_frame":
            P = rep.reach.shape[1] + 1
            self.P = P
            self.register_buffer("frame", torch.as_tensor(rep.frames, dtype=dtype))          # (S, 3 axes, 3 comp)
            a = torch.as_tensor(rep.axes, dtype=dtype)                                        # (S, P-1, 3 axes, 3 comp)
            self.register_buffer("tangent", a[:, :, :2] / torch.as_tensor(rep.reach, dtype=dtype)[..., None, None])
            self.register_buffer("typical", a[:, :, 2].permute(1, 2, 0).contiguous())        # (P-1, 3, S)

    def lifted_parts(self, size):
        """Lengths of the parts of a lifted vector of length ``size``: start (3 S), tangent vectors
        (3 S (P-1)), lengths (S (P-1)); for ``world`` one part, the points (``size``)."""
        if self.kind == "world":
            return [size]
        return [3 * self.S, 3 * self.S * (self.P - 1), self.S * (self.P - 1)]

    def lift(self, feats, offset=True):
        """The linear part: features (..., S * P * 3) -> lifted (..., lifted_size()).

        ``offset=False`` leaves out the roots, for lifting the columns of a
        linear map (alpha) rather than a point.
        """
        if self.kind == "world":
            return feats
        S, P = self.S, self.P
        f = feats.reshape(*feats.shape[:-1], S, 3 * P)
        start = torch.einsum("...sa,sac->...cs", f[..., 0:3], self.frame)                  # (..., 3, S) world
        if offset:
            start = start + self.roots.T
        v = f[..., P + 2:].reshape(*f.shape[:-1], P - 1, 2)                                 # reach * log map
        t = torch.einsum("...ska,skac->...kcs", v, self.tangent)                            # (..., P-1, 3, S)
        lengths = f[..., 3:P + 2].transpose(-1, -2)                                         # (..., P-1, S)
        lead = feats.shape[:-1]
        return torch.cat([start.reshape(*lead, -1), t.reshape(*lead, -1), lengths.reshape(*lead, -1)], -1)

    def finish(self, lifted, plausibility=False):
        """The non-linear part: lifted (B, lifted_size()) -> strands (B, S, P, 3) (and, with
        ``plausibility``, :meth:`plausible_share` of the strands before the bound)."""
        parts = torch.split(lifted, self.lifted_parts(lifted.shape[-1]), dim=-1)
        return self.finish_parts(*parts, plausibility=plausibility)

    def finish_parts(self, *parts, plausibility=False, lengths_within=False):
        """:meth:`finish` of a lifted vector given as its :meth:`lifted_parts`, each (B, length).

        ``lengths_within``: the caller knows every strand is within its root's length bound (the
        lifted values are a convex blend of the training styles' and their mean's: a segment length
        is then a convex blend of the training ones at its root, never longer than the longest nor
        below 0), so the plausibility figure tests only the rise and the lengths need no Relu; the
        figures are the same, with fewer graph nodes.
        """
        B = parts[0].shape[0]
        points = None
        if self.kind == "world":
            points = parts[0].reshape(B, self.S, -1, 3).permute(0, 2, 3, 1)                # (B, P, 3, S)
            start = rel = lengths = None
        else:
            start, rel, lengths = self._points(*parts, within=lengths_within)
        points, share = self._held(start, rel, lengths, plausibility, lengths_within, points)
        strands = points.permute(0, 3, 1, 2)                                                 # (B, S, P, 3)
        return (strands, share) if plausibility else strands

    def _points(self, start, t, lengths, within=False):
        """Root-frame parts -> the first points (B, 1, 3, S), the others relative to them (B, P-1, 3,
        S) and the segment lengths (B, P-1, 1, S), point-major."""
        B, S, P = start.shape[0], self.S, self.P
        start = start.reshape(B, 1, 3, S)
        t = t.reshape(B, P - 1, 3, S)                                        # log map, world components
        lengths = (lengths if within else torch.relu(lengths)).reshape(B, P - 1, 1, S)
        # |t| is the angle theta: the tangent axes are orthonormal. Clamped > 0, so sin(theta) / theta
        # stays finite (an added epsilon was dropped by the ONNX optimiser, giving 0 / 0 at bald roots)
        theta = torch.sqrt((t * t).sum(2, keepdim=True).clamp_min(1e-12))
        # exp map at the typical direction d: u = t / theta * sin theta + d cos theta, times the length
        seg = (t * (torch.sin(theta) / theta) + self.typical * torch.cos(theta)) * lengths
        return start, torch.cumsum(seg, dim=1), lengths

    def _held(self, start, rel, lengths=None, plausibility=False, lengths_within=False, points=None):
        """Points (B, P, 3, S) from the first points ``start`` (B, 1, 3, S) and the others relative to
        them ``rel`` (B, P-1, 3, S), held to the roots' bounds, and the share of real strands that
        were within them (``plausibility``; else None). A strand rising above its root (its first
        point) higher than the root's ``rise_max`` is squeezed vertically: every height above the
        root scaled by rise_max / rise, so it keeps its shape and reaches exactly as high as the
        training strands around it (continuous in the input; strands within the bound are
        unchanged). Plausible: no longer than the longest training strand of the root's
        neighbourhood and rising no higher than the highest, by more than :data:`OVERSHOOT` scalp
        radii (../shared/fidelity.md); with ``lengths_within`` only the rise is tested (see
        :meth:`finish_parts`). Point-major, so the graph works on whole (P, S) planes: no slicing or
        concatenating along the last axis of 3; (B, 1, 1, S) per strand, so nothing is unsqueezed
        to broadcast back. ``points`` (B, P, 3, S): the points whole, when the caller has them (world
        points; ``start`` and ``rel`` are then None): heights, segments and the held points are taken
        from them."""
        if not self.bounded:
            points = torch.cat([start, start + rel], 1) if points is None else points
            return points, torch.ones(points.shape[0], dtype=points.dtype) if plausibility else None
        if points is None:
            B = rel.shape[0]
            above = torch.relu(rel[:, :, 1:2])                                               # (B, P-1, 1, S)
        else:  # heights above the root from the y plane alone
            B, y = points.shape[0], points[:, :, 1:2]
            above = torch.relu(y[:, 1:] - y[:, :1])
        # the highest point as a (P-1, 1) max pool over (B, 1, P-1, S): onnxruntime's MaxPool is
        # several times faster than its ReduceMax over a middle axis
        rise = F.max_pool2d(above.reshape(B, 1, -1, self.S), (above.shape[1], 1))            # (B, 1, 1, S)
        share = None
        if plausibility:
            if lengths is None:
                seg = points[:, 1:] - points[:, :-1]                     # (world points: no lengths)
                length = torch.sqrt((seg * seg).sum(2, keepdim=True)).sum(1, keepdim=True)
            elif lengths_within:
                # a convex blend's first segment is a convex blend of the training strands' first
                # segments, positive exactly where one of the blended strands is real (the points
                # of a real training strand are distinct): real by that segment, without a sum
                length = lengths[:, :1]                                                      # (B, 1, 1, S)
            else:
                length = lengths.sum(1, keepdim=True)                                        # (B, 1, 1, S)
            real = torch.sign(length)                                                        # lengths >= 0
            # both limits exceed 0.1 r, so a strand over one of them is real
            over = rise > self.rise_limit
            if not lengths_within:
                over = over | (length > self.length_limit)
            share = 1.0 - over.to(above.dtype).sum((1, 2, 3)) / real.sum((1, 2, 3)).clamp_min(1.0)
        # rise_max / rise - 1 in [-1, 0] over the bound (-(1 - keep)), clipped to 0 within it; rise_cap
        # is rise_max plus 1e-30, so a strand that does not rise (rise +0 or -0: Relu keeps a -0)
        # gives +-inf, clipped to 0 or -1, each times heights of 0; never 0 / 0
        shrink = ((self.rise_cap - rise) / rise).clamp(-1.0, 0.0)
        # the height change on the y plane only: a product with the up axis (1, 3, 1), which
        # onnxruntime broadcasts faster than it pads a (B, P-1, 1, S) plane with zeros for x and z
        if points is not None:  # one pad: zeros for x and z, and a zero row for the root
            return points + F.pad(shrink * above, (0, 0, 1, 1, 1, 0)), share
        return torch.cat([start, start + (rel + (shrink * above) * self.up)], 1), share

    def plausible_share(self, strands):
        """(B,) the share of real strands (length > 0) of strands (B, S, P, 3) within their roots'
        bounds (:meth:`_held`); 1 for a model without bounds."""
        points = strands.permute(0, 2, 3, 1)
        return self._held(None, None, plausibility=True, points=points)[1]

    def bound(self, strands):
        """Strands (B, S, P, 3) held to their roots' rise bounds (:meth:`_held`)."""
        points = strands.permute(0, 2, 3, 1)
        return self._held(None, None, points=points)[0].permute(0, 3, 1, 2)

    def forward(self, feats):
        return self.finish(self.lift(feats))
