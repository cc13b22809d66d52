"""Synthetic hair-card meshes with ground-truth guide strands.

Each style is a set of cards (strips of W x L quads) rooted on a head
sphere: hair falls from the roots with varied length, parting, wave, curl,
volume and an optional fringe. Every lengthwise edge loop of every card is a
ground-truth guide polyline, root first. Deterministic per seed; also the
embedded default data of ``train.py``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import trimesh

from .files import atomic_write

HEAD_CENTER = np.array([0.0, 1.65, 0.0])  # metres, a real head's size
HEAD_RADIUS = 0.1
# how fast a strand turns downward: about two radians over its length, so hair falls instead of sticking out
GRAVITY = 2.0
# bump when generated hair changes, so cached default data (artcg.dataset.synthetic_dataset) is rebuilt
VERSION = 2


@dataclass
class SynthHair:
    """One synthetic hairstyle.

    Attributes
    ----------
    name : str
    vertices : (V, 3) float, metres, Y up, face toward +Z
    faces : (F, 4) quads, or (F, 3) triangles when triangulated
    truth : list of (k, 3) float, every lengthwise edge loop, root first
    style : dict, the parameters drawn for the style
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: list
    style: dict


def _style(rng):
    return {
        "length": float(rng.uniform(0.6, 3.2)),  # strand length, head radii
        "parting": float(rng.uniform(-35.0, 35.0)),  # degrees of azimuth
        "wave_amp": float(rng.choice([0.0, rng.uniform(0.03, 0.12)])),
        "wave_freq": float(rng.uniform(1.5, 4.0)),  # waves along the strand
        "curl": float(rng.choice([0.0, rng.uniform(0.5, 2.5)])),  # turns along the strand
        "curl_radius": float(rng.uniform(0.03, 0.08)),
        "volume": float(rng.uniform(0.02, 0.18)),  # lift off the scalp, head radii
        "fringe": bool(rng.random() < 0.5),
        "polar_max": float(rng.uniform(95.0, 120.0)),  # how far down the back hair grows
        "width_quads": int(rng.integers(1, 4)),
        "length_quads": int(rng.integers(6, 13)),
        "card_width": float(rng.uniform(0.10, 0.16)),  # head radii
    }


def _card_roots(style, rng):
    """Root directions (unit, Y up) and a fringe flag per card."""
    dirs, fringe = [], []
    for theta in np.arange(12.0, style["polar_max"], 14.0):
        n_phi = max(3, int(round(24 * np.sin(np.radians(theta)))))
        for phi in np.linspace(-180.0, 180.0, n_phi, endpoint=False) + rng.uniform(0, 360.0 / n_phi):
            phi = (phi + 180.0) % 360.0 - 180.0
            front = abs(phi) < 55.0
            if front and theta > 50.0:
                continue  # the face
            is_fringe = front and theta > 30.0
            if is_fringe and not style["fringe"]:
                continue
            t, p = np.radians(theta), np.radians(phi)
            dirs.append([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)])
            fringe.append(is_fringe)
    return np.array(dirs), np.array(fringe)


def _card(root_dir, is_fringe, style, rng, center, radius):
    """(L+1, W+1, 3) vertex grid of one card."""
    up = np.array([0.0, 1.0, 0.0])
    n = root_dir
    e_phi = np.cross(up, n)
    if np.linalg.norm(e_phi) < 1e-6:
        e_phi = np.array([1.0, 0.0, 0.0])
    e_phi /= np.linalg.norm(e_phi)
    e_theta = np.cross(e_phi, n)  # points down the head
    # hair falls away from the parting: comb sideways by the parting's side
    phi = np.degrees(np.arctan2(n[0], n[2]))
    side = np.sign(phi - style["parting"]) or 1.0
    comb = 0.35 * side * e_phi if abs(phi - style["parting"]) < 90 else 0.0
    length = style["length"] * radius * (0.35 if is_fringe else 1.0) * rng.uniform(0.85, 1.15)
    W, L = style["width_quads"], style["length_quads"]
    width = style["card_width"] * radius
    lift = style["volume"] * radius
    ds = length / L
    t = e_theta + comb + 0.6 * n
    t /= np.linalg.norm(t)
    b = e_phi.copy()
    centre = center + (radius + 0.25 * lift) * n
    rows = []
    for i in range(L + 1):
        s = i / L
        wave = style["wave_amp"] * radius * np.sin(2 * np.pi * style["wave_freq"] * s)
        ang = 2 * np.pi * style["curl"] * s
        normal = np.cross(b, t)
        curl = style["curl_radius"] * radius * s * (np.cos(ang) * normal + np.sin(ang) * b)
        c = centre + wave * b + curl
        row = c + np.outer(np.linspace(-0.5, 0.5, W + 1), width * b)
        # keep the card outside the head, with a little room for volume
        d = row - center
        dn = np.linalg.norm(d, axis=1, keepdims=True)
        floor = radius + 0.2 * lift + 0.01 * radius
        row = np.where(dn < floor, center + d / dn * floor, row)
        rows.append(row)
        # step on: gravity bends the strand down, volume keeps it off the head
        out = (centre - center) / np.linalg.norm(centre - center)
        t = t + (GRAVITY / L) * np.array([0.0, -1.0, 0.0]) + (lift / length) * out * 0.3
        t /= np.linalg.norm(t)
        b = b - (b @ t) * t
        b /= np.linalg.norm(b)
        centre = centre + ds * t
        dc = np.linalg.norm(centre - center)
        if dc < radius + lift:
            centre = center + (centre - center) / dc * (radius + lift)
    return np.array(rows)


def random_diagonals(quads, rng):
    """(Q, 4) quads -> (2Q, 3) triangles, a random diagonal per quad, in shuffled order."""
    flip = rng.random(len(quads)) < 0.5
    t1 = np.where(flip[:, None], quads[:, [0, 1, 2]], quads[:, [1, 2, 3]])
    t2 = np.where(flip[:, None], quads[:, [0, 2, 3]], quads[:, [1, 3, 0]])
    return np.concatenate([t1, t2])[rng.permutation(2 * len(quads))]


def generate(count, seed=0, triangulate=False, split_cards=False, center=HEAD_CENTER, radius=HEAD_RADIUS):
    """Generate ``count`` synthetic hairstyles, deterministically per seed.

    Parameters
    ----------
    count : int
    seed : int
    triangulate : bool
        Split every quad along a random diagonal (tests quad recovery).
    split_cards : bool
        Cut about a third of the cards into a rooted piece and a floating
        piece (tests the repair operator). The truth polylines stay whole.
    center : (3,) float, radius : float
        The head sphere, metres.

    Returns
    -------
    list of SynthHair
    """
    center = np.asarray(center, np.float64)
    out = []
    for k in range(count):
        rng = np.random.default_rng([seed, k])
        # cuts and diagonals draw from their own streams, so a set made with
        # --split-cards or --triangulate has the same hair as the plain set
        cuts = np.random.default_rng([seed, k, 1])
        diagonals = np.random.default_rng([seed, k, 2])
        style = _style(rng)
        dirs, fringe = _card_roots(style, rng)
        verts, faces, truth = [], [], []
        base = 0
        for d, f in zip(dirs, fringe):
            grid = _card(d, f, style, rng, center, radius)  # (L+1, W+1, 3)
            Lp, Wp = grid.shape[:2]
            truth.extend(grid[:, j].copy() for j in range(Wp))
            cut = int(cuts.integers(Lp // 3, 2 * Lp // 3 + 1)) if split_cards and cuts.random() < 0.35 else None
            pieces = [(0, Lp)] if cut is None else [(0, cut + 1), (cut, Lp)]  # the cut row is duplicated
            for a, z in pieces:
                g = grid[a:z]
                idx = base + np.arange(g.shape[0] * Wp).reshape(g.shape[0], Wp)
                q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
                verts.append(g.reshape(-1, 3))
                faces.append(q)
                base += g.shape[0] * Wp
        v = np.concatenate(verts)
        q = np.concatenate(faces)
        if triangulate:
            q = random_diagonals(q, diagonals)
        out.append(SynthHair(f"synth{k:02d}", v, q, truth, style))
    return out


def head_mesh(center=HEAD_CENTER, radius=HEAD_RADIUS):
    """The head sphere as a triangle mesh."""
    head = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    head.apply_translation(center)
    return head


def write_obj(path, vertices, faces, comment=""):
    """Write an OBJ with polygon faces kept as given (quads stay quads), atomically."""
    def write(f):
        if comment:
            f.write(f"# {comment}\n".encode())
        f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices).encode())
        f.write("".join("f " + " ".join(str(i + 1) for i in face) + "\n" for face in faces).encode())
    atomic_write(path, write)


def write_set(out_dir, count, seed=0, triangulate=False, split_cards=False):
    """Write a synthetic set: NAME.obj, NAME.truth.npz per style, and head.obj.

    ``NAME.truth.npz`` holds ``points`` (M, 3) and ``offsets`` (K+1,): truth
    polyline k is ``points[offsets[k]:offsets[k+1]]``, root first; plus
    ``sphere_center`` (3,) and ``sphere_radius`` ().

    Returns
    -------
    list of the written mesh paths
    """
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for hair in generate(count, seed, triangulate, split_cards):
        path = os.path.join(out_dir, hair.name + ".obj")
        write_obj(path, hair.vertices, hair.faces, f"artcg synthetic hair {hair.name}, seed {seed}, metres, Y up")
        offsets = np.concatenate([[0], np.cumsum([len(t) for t in hair.truth])])
        atomic_write(os.path.join(out_dir, hair.name + ".truth.npz"),
                      lambda f, h=hair, o=offsets: np.savez(f, points=np.concatenate(h.truth), offsets=o,
                                                            sphere_center=HEAD_CENTER,
                                                            sphere_radius=np.float64(HEAD_RADIUS)))
        paths.append(path)
    head = head_mesh()
    write_obj(os.path.join(out_dir, "head.obj"), head.vertices, head.faces, "artcg synthetic head sphere")
    return paths


def load_truth(path):
    """Ground-truth polylines of a synthetic mesh: list of (k, 3) arrays, root first."""
    with np.load(path, allow_pickle=False) as z:
        pts, off = z["points"], z["offsets"]
        return [pts[off[k]:off[k + 1]] for k in range(len(off) - 1)]
