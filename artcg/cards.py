"""Hair cards from strands: a tapered ribbon along each real strand, lying on the scalp.

Vectorised over all strands of a hairstyle (S, P, 3). Each ribbon's side
direction is ``tangent x radial``: perpendicular to the strand and to the
direction from the scalp centre, so the card lies tangent to the scalp (the
dissertation's proposed improvement over Blender's bevelled curves, section
3.5), and its sign is kept consistent along the strand, so cards never twist.
UVs: u across the card (0 .. 1), v along it from 0 at the root to 1 at the tip.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

PROFILES = ("linear", "quadratic", "constant")


@dataclass
class Cards:
    """Card geometry as arrays (no mesh object): what hosts and exporters consume.

    vertices (V, 3) mesh units; quads (F, 4) vertex indices, counter-clockwise seen
    from the side the ``normals`` (V, 3) point to; uv (V, 2); strand (F,) index of
    the strand each quad belongs to; width (S_real, K) card width at each sample.
    """

    vertices: np.ndarray
    quads: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    strand: np.ndarray
    width: np.ndarray

    @property
    def triangles(self):
        """(2F, 3) triangles of the quads (diagonal 0-2)."""
        q = self.quads
        tris = np.empty((2 * len(q), 3), np.int64)
        tris[0::2], tris[1::2] = q[:, [0, 1, 2]], q[:, [0, 2, 3]]
        return tris

    def to_trimesh(self):
        """A ``trimesh.Trimesh`` with UVs (triangulated: trimesh holds triangles)."""
        import trimesh
        from trimesh.visual import TextureVisuals

        return trimesh.Trimesh(self.vertices, self.triangles, vertex_normals=self.normals,
                               visual=TextureVisuals(uv=self.uv), process=False)


def arclength_fraction(strands, seg=None):
    """(S, K) arc length from the root over total length: 0 at the root, 1 at the tip.

    ``seg`` (S, K-1): segment lengths, when the caller has them already.
    """
    if seg is None:
        seg = _norm(np.diff(strands, axis=1))[..., 0]
    v = np.concatenate([np.zeros((len(seg), 1)), np.cumsum(seg, axis=1)], axis=1)
    return v / np.maximum(v[:, -1:], 1e-12)


def resample_arclength(strands, k):
    """Strands (S, P, 3) resampled to k points evenly spaced by arc length (vectorised)."""
    S, P, _ = strands.shape
    seg = np.linalg.norm(np.diff(strands, axis=1), axis=-1)                   # (S, P-1)
    cum = np.concatenate([np.zeros((S, 1)), np.cumsum(seg, axis=1)], axis=1)  # (S, P)
    total = np.maximum(cum[:, -1:], 1e-12)
    target = np.linspace(0.0, 1.0, k)[None, :] * total                         # (S, k)
    # segment index of each target, found per strand by counting cumulative lengths below it
    idx = np.clip((cum[:, None, :] <= target[:, :, None]).sum(-1) - 1, 0, P - 2)  # (S, k)
    rows = np.arange(S)[:, None]
    a, b = strands[rows, idx], strands[rows, idx + 1]
    t = ((target - cum[rows, idx]) / np.maximum(seg[rows, idx], 1e-12))[..., None]
    return a + np.clip(t, 0.0, 1.0) * (b - a)


def _norm(v):
    return np.sqrt(np.einsum("...c,...c->...", v, v))[..., None]


def _unit(v):
    return v / np.maximum(_norm(v), 1e-12)


def ribbon_frames(strands, scalp_center):
    """Per-point tangent, side and normal directions (each (S, K, 3)) of ribbons on the scalp.

    side = tangent x radial (tangent to the scalp), its sign propagated along the
    strand so consecutive sides agree (no twist); normal = side x tangent
    (pointing away from the head).
    """
    t = _unit(np.gradient(strands, axis=1))
    radial = _unit(strands - np.asarray(scalp_center))
    side = np.cross(t, radial)
    n = _norm(side)
    weak = n[..., 0] < 1e-9
    if weak.any():
        # a strand heading straight out of the scalp has no defined side: borrow a horizontal one
        alt = np.cross(t[weak], [0.0, 1.0, 0.0])
        alt_n = _norm(alt)
        side[weak] = np.where(alt_n > 1e-9, alt, [1.0, 0.0, 0.0])
        n[weak] = np.where(alt_n > 1e-9, alt_n, 1.0)
    side = side / n
    # no twist: flip any side pointing against its predecessor (cumulative, vectorised)
    agree = np.sign(np.einsum("skc,skc->sk", side[:, 1:], side[:, :-1]))
    agree[agree == 0] = 1.0
    flips = np.concatenate([np.ones((len(side), 1)), np.cumprod(agree, axis=1)], axis=1)
    side *= flips[..., None]
    normal = _unit(np.cross(side, t))
    # normals away from the head: flip the whole card (and its side, keeping handedness) if needed
    out = np.sign(np.einsum("skc,skc->s", normal, radial))
    out[out == 0] = 1.0
    out = out[:, None, None]
    return t, side * out, normal * out


def taper(v, profile="linear", tip=0.25):
    """Width factor along a card, 1 at the root (v = 0) to ``tip`` at the tip (v = 1)."""
    if profile == "linear":
        return 1.0 - (1.0 - tip) * v
    if profile == "quadratic":
        return 1.0 - (1.0 - tip) * v ** 2
    if profile == "constant":
        return np.ones_like(v)
    raise ValueError(f"unknown taper profile {profile!r}; use one of {', '.join(PROFILES)}")


def hair_cards(strands, scalp_center, scalp_radius, width=0.15, tip=0.25, profile="linear",
               segments=None, crossed=False, min_length=0.08):
    """Hair-card geometry for one hairstyle.

    Parameters
    ----------
    strands : (S, P, 3) array, mesh units, root first
    scalp_center : (3,), scalp_radius : float, mesh units
    width : float
        Card width at the root, scalp radii.
    tip : float
        Width at the tip as a fraction of the root width.
    profile : "linear", "quadratic" or "constant"
        How the width goes from root to tip.
    segments : int, optional
        Quads along each card (level of detail); default P - 1 (one per strand segment).
    crossed : bool
        Add a second ribbon at 90 degrees around each strand (volume seen edge-on).
    min_length : float
        Strands shorter than this (scalp radii) are "no hair" (collapsed) and get no card.

    Returns
    -------
    Cards
    """
    strands = np.asarray(strands, np.float64)
    if strands.ndim != 3 or strands.shape[-1] != 3 or strands.shape[1] < 2:
        raise ValueError(f"strands must be (S, P >= 2, 3), got {strands.shape}")
    if not np.isfinite(strands).all():
        raise ValueError("strands contain NaN or infinite values")
    seg_all = _norm(np.diff(strands, axis=1))[..., 0]                              # (S, P-1)
    real = seg_all.sum(1) >= min_length * scalp_radius
    s = strands[real]
    k = strands.shape[1] if segments is None else int(segments) + 1
    if k < 2:
        raise ValueError(f"segments must be >= 1, got {segments}")
    if segments is not None:
        s = resample_arclength(s, k)
    n = len(s)
    empty = Cards(np.zeros((0, 3)), np.zeros((0, 4), np.int64), np.zeros((0, 2)), np.zeros((0, 3)),
                  np.zeros(0, np.int64), np.zeros((0, k)))
    if n == 0:
        return empty
    _, side, normal = ribbon_frames(s, scalp_center)
    v = arclength_fraction(s, seg_all[real] if segments is None else None)        # (n, k) 0 at root, 1 at tip
    w = width * scalp_radius * taper(v, profile, tip)                             # (n, k)
    ribbons = [(side, normal)] + ([(normal, -side)] if crossed else [])
    verts, norms, uvs, quads, owner = [], [], [], [], []
    base = 0
    strand_ids = np.flatnonzero(real)
    for across, facing in ribbons:
        half = 0.5 * w[..., None] * across
        left, right = s - half, s + half                                           # (n, k, 3) each
        verts.append(np.stack([left, right], axis=2).reshape(-1, 3))               # per strand: k rows x 2
        norms.append(np.repeat(facing, 2, axis=1).reshape(-1, 3))
        uvs.append(np.stack([np.stack([np.zeros_like(v), v], -1), np.stack([np.ones_like(v), v], -1)],
                            axis=2).reshape(-1, 2))
        i = base + (np.arange(n)[:, None] * k + np.arange(k - 1)[None, :]) * 2      # (n, k-1) left vertex
        # (left_j, right_j, right_j+1, left_j+1): its normal is across x tangent = ``facing``
        quads.append(np.stack([i, i + 1, i + 3, i + 2], axis=-1).reshape(-1, 4))
        owner.append(np.repeat(strand_ids, k - 1))
        base += n * k * 2
    return Cards(np.concatenate(verts), np.concatenate(quads), np.concatenate(uvs), np.concatenate(norms),
                 np.concatenate(owner), w)


def write_cards(cards, path):
    """Write cards as OBJ (quads and UVs kept), GLB/glTF or PLY (triangles, via trimesh), atomically."""
    from .files import atomic_write

    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".obj":
        def write(f):
            f.write(b"# artcg hair cards\n")
            f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in cards.vertices).encode())
            f.write("".join(f"vt {u:.6f} {v:.6f}\n" for u, v in cards.uv).encode())
            f.write("".join(f"vn {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in cards.normals).encode())
            f.write("".join("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in q) + "\n"
                            for q in cards.quads).encode())
        atomic_write(path, write, ext)
    elif ext in (".glb", ".gltf", ".ply"):
        mesh = cards.to_trimesh()
        data = mesh.export(file_type=ext[1:])
        atomic_write(path, lambda f: f.write(data if isinstance(data, bytes) else data.encode()), ext)
    else:
        raise ValueError(f"{path}: unknown card format {ext!r}; use .obj, .glb, .gltf or .ply")
