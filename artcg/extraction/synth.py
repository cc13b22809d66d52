"""Synthetic hair meshes with ground-truth guide strands, in several constructions.

Every style is rooted on a head sphere (:data:`HEAD_CENTER`, :data:`HEAD_RADIUS`;
metres, Y up, the face toward +Z) and comes with ground-truth flow lines: polylines
running root -> tip the way the hair flows. Deterministic per seed; the ``cards``
construction is also the embedded default data of ``train.py``.

Constructions (:data:`KINDS`):

``cards``
    Strips of W x L quads rooted on the scalp: hair falls from the roots with
    varied length, parting, wave, curl, volume and an optional fringe. Truth:
    every lengthwise edge loop of every card, root first.
``shell``
    A helmet: ONE connected quad sheet over the crown, a polar grid of rings
    (ring 0 at a small polar angle round the crown, down to the hairline) times
    N = 4m sectors, closed in azimuth. The crown pole is capped with an m x m
    quad patch whose 4m boundary vertices ARE ring 0 (a "quad-ball" cap: the
    square grid mapped onto the spherical cap by the elliptical square-to-disc
    map, so its four corners are valence-3 vertices on ring 0 and every face is
    a quad). The sheet may continue below the hairline, hanging with gravity
    (a bob, shorter over the forehead as a fringe). Its only boundary is the
    tip ring. Truth: each of the N meridians, ring 0 (the crown end) first.
``shell_cards``
    A ``shell`` plus a few ``cards`` laid over it (a real library's usual
    mix: a base layer for coverage, cards for volume and silhouette).
``parting_cap``
    ONE connected quad sheet over the head whose grid lines cross a parting
    (a great-circle arc from the forehead to the back of the crown, tilted
    sideways by the style's parting angle). The parting is a column of
    INTERIOR vertices and edges; each cross line runs down to both sides and
    may continue hanging. Truth: each cross line split at the parting into
    two polylines, both rooted on the parting.
``hanging_sheet``
    Two sheets (one per side) whose top boundary edge lies along the parting,
    10-30 quads across, draping over the scalp and hanging with gravity to a
    free tip edge (long hair). Truth: each lengthwise edge loop, root on the
    parting.
``tube``
    A ponytail (one tube from the back of the head) or two pigtails: closed
    tubes of rings of M in {4, 6, 8} vertices, quads around, the root end left
    open (it sits in the hair), the tip closed by a ladder of M/2 - 1 quads.
    Truth: one polyline per tube along its centre line (the ring centres).
``braid``
    One plait from the back or two pigtail plaits, each of three ``tube``
    strands interwoven round a hanging axis. Truth: each strand's centre line.

Kept out of the default mix, by name only (:data:`PLAIT_KINDS`; :data:`ALL_KINDS` holds every kind):

``plait_nape``
    A real plait: a quad cap over the head, a fan of lines round a tie low
    at the back (the nape), each from the hairline to the tie, rising there
    over the foot of a plait of three closed ``tube`` strands that start
    under its last rows, stand a little off the head and weave round a
    hanging axis, touching and sinking a little into each other where they
    cross (1.6-1.8 strand radii apart). Truth: the cap's lines, hairline
    first (part ``"plait_cap"``), and each strand's centre line (``"tube"``).
``plait_crown``
    The same gathered at the crown: the cap closed round the head, its last
    ring round the foot of the plait, which stands out of it and falls down
    the back. The cap's hair runs up to the tie, against the scalp's flow
    potential.

Style ``k`` of a set uses ``kinds[k % len(kinds)]``; its hair depends only on
the seed, ``k`` and the kind, so a mixed set holds the same hair as the
single-kind sets it mixes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..files import atomic_write

HEAD_CENTER = np.array([0.0, 1.65, 0.0])  # metres, a real head's size
HEAD_RADIUS = 0.1
# how fast a strand turns downward: about two radians over its length, so hair falls instead of sticking out
GRAVITY = 2.0
# bump when generated hair changes, so cached default data (artcg.extraction.dataset.synthetic_dataset) is rebuilt
VERSION = 3
KINDS = ("cards", "shell", "shell_cards", "parting_cap", "hanging_sheet", "tube", "braid")
# constructions kept out of the default mix (KINDS), available by name
PLAIT_KINDS = ("plait_nape", "plait_crown")
ALL_KINDS = KINDS + PLAIT_KINDS
# sheets and tubes keep this far off the head sphere (head radii): enough that their faces, not only their
# vertices, stay outside it despite the chord sag of quads ~20 degrees across
MARGIN = 0.02
DOWN = np.array([0.0, -1.0, 0.0])


@dataclass
class SynthHair:
    """One synthetic hairstyle.

    Attributes
    ----------
    name : str
    vertices : (V, 3) float, metres, Y up, face toward +Z
    faces : (F, 4) quads, or (F, 3) triangles when triangulated
    truth : list of (k, 3) float, ground-truth flow lines, root first
    style : dict, the parameters drawn for the style
    kind : str, the construction (one of :data:`ALL_KINDS`)
    parts : list of str, per truth polyline the construction it follows
        (``"cards"``, ``"shell"``, ``"parting_cap"``, ``"hanging_sheet"``,
        ``"plait_cap"`` or ``"tube"``); a tube's truth is its centre line, not mesh vertices
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: list
    style: dict
    kind: str = "cards"
    parts: list = field(default_factory=list)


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




def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _push_out(p, center, floor):
    """Points (..., 3) nearer than ``floor`` (metres, broadcast to (...)) to ``center``, moved radially onto it."""
    d = p - center
    dn = np.linalg.norm(d, axis=-1, keepdims=True)
    floor = np.asarray(floor, np.float64)[..., None]
    return np.where(dn < floor, center + d / dn * floor, p)


def _drape(p0, t0, step, n, center, floor, gravity=GRAVITY):
    """Continue strands from their last points under gravity, sliding over a sphere instead of entering it.

    Parameters
    ----------
    p0, t0 : (S, 3) last points (metres) and headings (any length)
    step : (S,) segment length, metres
    n : int, segments to add
    floor : (S,) or (n, S) radius about ``center`` (metres) the new points stay outside
    gravity : float, about how many radians the heading turns down over the ``n`` segments

    Returns
    -------
    (n, S, 3) the new points, ``p0`` excluded
    """
    floor = np.broadcast_to(np.asarray(floor, np.float64), (n, len(p0)))
    p, t = np.asarray(p0, np.float64), _unit(np.asarray(t0, np.float64))
    out = np.empty((n, len(p), 3))
    for i in range(n):
        t = _unit(t + (gravity / n) * DOWN)
        q = _push_out(p + step[:, None] * t, center, floor[i])
        t = _unit(q - p)  # pushed out onto the sphere: the heading follows the surface
        out[i] = p = q
    return out


def _cut_rows(cuts, n, p):
    """[] or [row]: where to cut a piece of ``n`` rows, drawn from the ``cuts`` stream with probability ``p``."""
    if cuts is not None and cuts.random() < p:
        return [int(cuts.integers(n // 3, 2 * n // 3 + 1))]
    return []


def _grid_mesh(grid, wrap=False, cut_rows=()):
    """A vertex grid as quads, optionally cut across into pieces.

    Parameters
    ----------
    grid : (R, C, 3) vertices; rows follow the flow (row 0 at the root), columns run across it
    wrap : bool
        Close the columns into rings (column C-1 joins column 0).
    cut_rows : rows (0 < row < R-1) where the grid is cut: each is duplicated,
        ending one piece and starting the next.

    Returns
    -------
    vertices (V, 3), quads (F, 4) indexing them (quad ``(i, j), (i+1, j),
    (i+1, j+1), (i, j+1)``), and the indices (C,) of row 0 and of row R-1.
    """
    R, C = grid.shape[:2]
    j = np.arange(C) if wrap else np.arange(C - 1)
    jn = (j + 1) % C
    bounds = [0, *sorted(cut_rows), R - 1]
    verts, quads, base = [], [], 0
    for a, z in zip(bounds[:-1], bounds[1:]):
        g = grid[a:z + 1]
        idx = base + np.arange(g.shape[0] * C).reshape(g.shape[0], C)
        quads.append(np.stack([idx[:-1, j], idx[1:, j], idx[1:, jn], idx[:-1, jn]], axis=-1).reshape(-1, 4))
        verts.append(g.reshape(-1, 3))
        base += g.shape[0] * C
    return np.concatenate(verts), np.concatenate(quads), np.arange(C), idx[-1]


def _grid_normals(grid, wrap=False):
    """(R-1, C', 3) unnormalised normals of :func:`_grid_mesh`'s quads (diagonal cross products)."""
    g = np.concatenate([grid, grid[:, :1]], 1) if wrap else grid
    return np.cross(g[1:, 1:] - g[:-1, :-1], g[:-1, 1:] - g[1:, :-1])


def _outward(grid, inner, wrap=False):
    """``grid`` with its columns reversed if its quads face ``inner`` ((3,) or (R, 1, 3) points) on the whole."""
    n = _grid_normals(grid, wrap)
    mid = (grid[1:] + grid[:-1]) / 2
    mid = (mid + np.concatenate([mid[:, 1:], mid[:, :1]], 1)) / 2 if wrap else (mid[:, 1:] + mid[:, :-1]) / 2
    inner = np.asarray(inner, np.float64)
    inner = (inner[1:] + inner[:-1]) / 2 if inner.ndim == 3 else inner
    return grid if np.sum(n * (mid - inner)) > 0 else grid[:, ::-1]


class _Mesh:
    """Accumulates one hairstyle: vertices, quads, truth polylines and each polyline's part."""

    def __init__(self):
        self.verts, self.quads, self.truth, self.parts, self.n = [], [], [], [], 0

    def add(self, verts, quads=None):
        """Append vertices (V, 3) and quads indexing them (from 0); returns the index of the first vertex."""
        base = self.n
        self.verts.append(np.asarray(verts, np.float64).reshape(-1, 3))
        if quads is not None:
            self.quads.append(np.asarray(quads) + base)
        self.n += len(self.verts[-1])
        return base

    def add_truth(self, lines, part):
        for line in lines:
            self.truth.append(line.copy())
            self.parts.append(part)


# ---------------------------------------------------------------- cards


def _cards(mesh, style, rng, cuts, center, radius, keep=None):
    """Add the cards of a style; ``keep`` (probability) thins them, each fringe card kept."""
    dirs, fringe = _card_roots(style, rng)
    if keep is not None:
        mask = fringe | (rng.random(len(dirs)) < keep)
        dirs, fringe = dirs[mask], fringe[mask]
    for d, f in zip(dirs, fringe):
        grid = _card(d, f, style, rng, center, radius)  # (L+1, W+1, 3)
        mesh.add_truth((grid[:, j] for j in range(grid.shape[1])), "cards")
        v, q, _, _ = _grid_mesh(grid, cut_rows=_cut_rows(cuts, grid.shape[0], 0.35))
        mesh.add(v, q)


# ---------------------------------------------------------------- shell


def _rot_x(deg):
    a = np.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])


def _sphere_dirs(theta, phi):
    """Unit vectors (..., 3) at polar angle ``theta`` from +Y and azimuth ``phi`` from +Z toward +X, radians."""
    theta, phi = np.broadcast_arrays(theta, phi)
    return np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)], -1)


def _shell_style(rng):
    mode = "hairline" if rng.random() < 0.6 else "cap"
    helmet = mode == "hairline" and rng.random() < 0.5
    return {
        "shell_mode": mode,  # "hairline": the tip ring follows the hairline; "cap": it stops above the forehead
        "cap_quads": int(rng.integers(5, 9)),  # m: the crown patch is m x m quads, the sheet has 4m sectors
        "rings": int(rng.integers(6, 11)),  # quads from ring 0 to the hairline
        "crown_angle": float(rng.uniform(10.0, 16.0)),  # polar angle of ring 0, degrees
        "crown_tilt": float(rng.uniform(0.0, 15.0)),  # the crown pole tipped back, degrees
        "crown_twist": float(rng.uniform(0.0, 90.0)),  # azimuth of the patch's corners, degrees
        "hairline_front": float(rng.uniform(42.0, 55.0)),  # polar angle at the forehead, degrees ("hairline")
        "cap_angle": float(rng.uniform(50.0, 65.0)),  # polar angle of the whole tip ring, degrees ("cap")
        "hang": 0.0 if helmet else float(rng.uniform(0.4, 1.4) if mode == "hairline" else rng.uniform(1.2, 2.2)),
        "hang_rows": int(rng.integers(3, 9)),
        "fringe_fraction": float(rng.uniform(0.25, 0.5)),  # hang over the forehead relative to the back
    }


def _shell(mesh, style, cuts, center, radius, lift_scale=1.0):
    """Add a helmet shell: a closed polar grid of 4m sectors capped at the crown by an m x m quad patch.

    The patch's grid points (a, b) in [-1, 1]^2 go onto the unit disc by the
    elliptical map (x sqrt(1 - z^2/2), z sqrt(1 - x^2/2)), which sends the
    square's boundary onto the circle; the disc then goes onto the spherical
    cap azimuthally (disc radius 1 = polar angle ``crown_angle``). The 4m
    boundary points, in order round the square, set the sectors' azimuths, so
    the patch boundary IS ring 0: the crown is a pole of four valence-3
    vertices (the patch corners), not a boundary.
    """
    m = style["cap_quads"]
    tilt = _rot_x(-style["crown_tilt"])  # +Y -> (0, cos, -sin): the crown sits behind the top of the head
    pole = tilt @ np.array([0.0, 1.0, 0.0])
    s = np.linspace(-1.0, 1.0, m + 1)
    X, Z = np.meshgrid(s, s, indexing="ij")
    dx, dz = X * np.sqrt(1 - Z ** 2 / 2), Z * np.sqrt(1 - X ** 2 / 2)
    i = np.arange(m)
    o, e = np.zeros(m, int), np.full(m, m)
    rim = np.concatenate([np.c_[i, o], np.c_[e, i], np.c_[m - i, e], np.c_[o, m - i]])  # (4m, 2) round the square
    phi = np.unwrap(np.arctan2(dx[rim[:, 0], rim[:, 1]], dz[rim[:, 0], rim[:, 1]]))
    if phi[-1] < phi[0]:  # sectors go round with increasing azimuth, so quads face outward
        rim, phi = rim[::-1], phi[::-1]
    twist = np.radians(style["crown_twist"])
    phi = phi + twist
    th0 = np.radians(style["crown_angle"])
    if style["shell_mode"] == "hairline":
        end = style["hairline_front"] + (style["polar_max"] - style["hairline_front"]) * (1 - np.cos(phi)) / 2
    else:
        end = np.full_like(phi, style["cap_angle"])
    end = np.radians(end + style["crown_tilt"] * np.cos(phi))  # undo the tilt raising the front, lowering the back
    u = np.arange(style["rings"] + 1) / style["rings"]
    theta = th0 + u[:, None] * (end - th0)  # (rings + 1, 4m)
    lift = lift_scale * style["volume"] * radius
    rad = radius * (1 + MARGIN) + lift * (1 - 0.5 * u)  # more volume on top
    grid = center + rad[:, None, None] * (_sphere_dirs(theta, phi) @ tilt.T)
    if style["hang"] > 0:
        # a bob: hang on below the hairline, shortest over the forehead
        H, f = style["hang_rows"], style["fringe_fraction"]
        length = style["hang"] * radius * (f + (1 - f) * (1 - np.cos(phi)) / 2)
        tail = _drape(grid[-1], grid[-1] - grid[-2], length / H, H, center, rad[-1], 1.5 * GRAVITY)
        grid = np.concatenate([grid, tail])
    v, q, first, _ = _grid_mesh(grid, wrap=True, cut_rows=_cut_rows(cuts, len(grid), 0.5))
    base = mesh.add(v, q)
    # the crown patch: rim vertices are ring 0's, the (m-1)^2 inner ones are new
    cap = center + rad[0] * (_sphere_dirs(th0 * np.hypot(dx, dz), np.arctan2(dx, dz) + twist) @ tilt.T)
    index = np.full((m + 1, m + 1), -1)
    index[rim[:, 0], rim[:, 1]] = base + first
    index[1:m, 1:m] = mesh.add(cap[1:m, 1:m]) + np.arange((m - 1) ** 2).reshape(m - 1, m - 1)
    quads = np.stack([index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]], -1).reshape(-1, 4)
    if np.sum(_grid_normals(cap) @ pole) < 0:
        quads = quads[:, ::-1]
    mesh.quads.append(quads)
    mesh.add_truth((grid[:, j] for j in range(grid.shape[1])), "shell")
    return {"sectors": 4 * m, "shell_rows": len(grid), "pole": pole.tolist()}


# ---------------------------------------------------------------- partings


def _parting_frame(tilt):
    """(front, up, side) unit vectors: the parting is the great circle through ``front`` and ``up``.

    ``tilt`` (degrees) leans the parting sideways about the front axis: it
    runs through the front and back of the head and ``tilt`` degrees off the
    top, so a side parting sits off centre everywhere between; ``side`` is the
    parting plane's normal.
    """
    a = np.radians(tilt)
    return np.array([0.0, 0.0, 1.0]), np.array([np.sin(a), np.cos(a), 0.0]), np.array([np.cos(a), -np.sin(a), 0.0])


def _side_grid(style, beta, gamma, rad, sign, center, hang, rows, gravity=GRAVITY):
    """One side of a parting: (R + rows, C, 3) vertices, column k starting on the parting at ``beta[k]``.

    The parting point at angle ``beta`` (radians, from the front axis) is
    ``cos(beta) front + sin(beta) up``; its cross line is the circle about the
    front axis through it, ``cos(beta) front + sin(beta) (cos(gamma) up + sign
    sin(gamma) side)``: it crosses the parting at right angles and runs down
    the side in a plane across the head, so neighbouring lines stay apart (the
    great circles across the parting would all meet at the ear). Rows sit at
    ``gamma`` (R,) radians from the parting and radii ``rad`` (R,) metres, then
    hang ``hang`` (C,) metres more in ``rows`` rows, turning down by ``gravity`` (radians).
    """
    front, up, side = _parting_frame(style["parting_tilt"])
    ring = np.cos(gamma)[:, None, None] * up + sign * np.sin(gamma)[:, None, None] * side  # (R, 1, 3)
    d = np.cos(beta)[None, :, None] * front + np.sin(beta)[None, :, None] * ring
    g = center + rad[:, None, None] * d
    if rows:
        g = np.concatenate([g, _drape(g[-1], g[-1] - g[-2], hang / rows, rows, center, rad[-1], gravity)])
    return g


def _side_reach(style, sign):
    """Radians each side's cross lines run from the parting: a side parting reaches further down its far side."""
    return np.radians(style["side_angle"] + sign * -style["parting_tilt"])


def _parting_style(rng, style):
    return {
        "parting_tilt": float(np.clip(style["parting"], -30.0, 30.0)),  # degrees, from the style's parting
        "parting_front": float(rng.uniform(35.0, 45.0)),  # where the parting starts, degrees from the front axis
        "parting_back": float(rng.uniform(130.0, 150.0)),  # the back of the crown
        "parting_quads": int(rng.integers(10, 19)),  # quads along the parting
        "side_angle": float(rng.uniform(60.0, 85.0)),  # how far down each side the cap reaches, degrees
        "side_quads": int(rng.integers(5, 10)),
        "hang": 0.0 if rng.random() < 0.3 else float(rng.uniform(0.3, 1.5)),  # head radii below the cap
        "hang_rows": int(rng.integers(3, 9)),
    }


def _parting_cap(mesh, style, cuts, center, radius):
    """Add one sheet over the head, continuous across the parting, flowing down both sides."""
    B, G = style["parting_quads"], style["side_quads"]
    beta = np.radians(np.linspace(style["parting_front"], style["parting_back"], B + 1))
    u = np.arange(G + 1) / G
    lift = style["volume"] * radius
    rad = radius * (1 + MARGIN) + lift * (0.2 + 0.8 * u)  # flat at the parting
    rows = style["hang_rows"] if style["hang"] > 0 else 0
    hang = style["hang"] * radius * np.linspace(0.6, 1.0, B + 1)  # longer at the back
    right = _side_grid(style, beta, _side_reach(style, 1.0) * u, rad, 1.0, center, hang, rows)
    left = _side_grid(style, beta, _side_reach(style, -1.0) * u, rad, -1.0, center, hang, rows)
    grid = np.concatenate([left[::-1], right[1:]])  # (2K+1, B+1, 3): left tip .. parting (row K) .. right tip
    grid = _outward(grid, center)
    K = len(right) - 1
    cut = [K + r for r in _cut_rows(cuts, K + 1, 0.5)] + [K - r for r in _cut_rows(cuts, K + 1, 0.5)]
    v, q, _, _ = _grid_mesh(grid, cut_rows=cut)
    mesh.add(v, q)
    mesh.add_truth((grid[K:, j] for j in range(B + 1)), "parting_cap")
    mesh.add_truth((grid[K::-1, j] for j in range(B + 1)), "parting_cap")
    return {"parting_row": K}


def _hanging_style(rng, style):
    return {
        "parting_tilt": float(np.clip(style["parting"], -30.0, 30.0)),
        "parting_front": float(rng.uniform(35.0, 45.0)),
        "parting_back": float(rng.uniform(140.0, 160.0)),  # down the back of the head
        "sheet_quads": int(rng.integers(10, 31)),  # quads across each sheet (along the parting)
        "root_gap": float(rng.uniform(1.5, 3.0)),  # degrees between each sheet's root edge and the parting
        "side_angle": float(rng.uniform(60.0, 85.0)),  # where the sheets leave the scalp, degrees from the parting
        "scalp_rows": int(rng.integers(4, 8)),
        "hang_rows": int(rng.integers(8, 21)),
        "hang": 1.2 + style["length"],  # head radii hanging below the scalp: long hair
    }


def _hanging_sheets(mesh, style, cuts, center, radius):
    """Add two sheets rooted along the parting (their top boundary), hanging down both sides."""
    W, Ls, H = style["sheet_quads"], style["scalp_rows"], style["hang_rows"]
    beta = np.radians(np.linspace(style["parting_front"], style["parting_back"], W + 1))
    u = np.arange(Ls + 1) / Ls
    gap = np.radians(style["root_gap"])
    lift = style["volume"] * radius
    rad = radius * (1 + MARGIN) + lift * (0.2 + 0.8 * u)
    hang = style["hang"] * radius * np.linspace(0.85, 1.15, W + 1)  # longer at the back
    s = np.arange(1, H + 1) / H
    wave = style["wave_amp"] * radius * 0.5 * s * np.sin(2 * np.pi * style["wave_freq"] * s)
    for sign in (1.0, -1.0):
        gamma = gap + (_side_reach(style, sign) - gap) * u
        grid = _side_grid(style, beta, gamma, rad, sign, center, hang, H, 3 * GRAVITY)  # long hair falls straight
        # wave the hanging part in and out, away from the head's vertical axis
        out = grid[Ls + 1:] - center
        out[..., 1] = 0.0
        grid[Ls + 1:] = _push_out(grid[Ls + 1:] + wave[:, None, None] * _unit(out), center, rad[-1])
        grid = _outward(grid, center)
        v, q, _, _ = _grid_mesh(grid, cut_rows=_cut_rows(cuts, len(grid), 0.5))
        mesh.add(v, q)
        mesh.add_truth((grid[:, j] for j in range(W + 1)), "hanging_sheet")
    return {}


# ---------------------------------------------------------------- tubes


def _tube_style(rng, braid):
    pair = bool(rng.random() < 0.5)  # two pigtails instead of one ponytail
    strand = float(rng.uniform(0.06, 0.09))
    return {
        "tubes": "pair" if pair else "single",
        "ring_vertices": int(rng.choice([4, 6, 8])),
        "tube_radius": strand if braid else float(rng.uniform(0.10, 0.18) if pair else rng.uniform(0.14, 0.25)),
        "tube_length": float(rng.uniform(1.5, 3.5)),  # head radii
        "tube_rings": int(rng.integers(14, 29)),
        "taper": float(rng.uniform(0.2, 0.4) if braid else rng.uniform(0.3, 0.6)),  # radius lost by the tip
        "root_polar": float(rng.uniform(75.0, 100.0) if pair else rng.uniform(60.0, 95.0)),  # degrees
        "root_azimuth": float(rng.uniform(100.0, 130.0) if pair else rng.uniform(170.0, 190.0)),
        "braid_wavelength": float(rng.uniform(18.0, 22.0)),  # strand radii per repeat of the plait
    }


def _frames(c, hint):
    """Tangents, and rotation-minimising normals u, v along a centre line c (n, 3); u starts along ``hint``."""
    t = _unit(np.gradient(c, axis=0))
    u = np.empty_like(c)
    u[0] = _unit(hint - (hint @ t[0]) * t[0])
    for i in range(1, len(c)):  # parallel transport: the ring does not twist round the tube
        u[i] = _unit(u[i - 1] - (u[i - 1] @ t[i]) * t[i])
    return t, u, np.cross(t, u)


def _tube(mesh, c, r, M, cuts, hint):
    """Add a closed tube of rings of ``M`` vertices round centre line ``c`` (n, 3) at radii ``r`` (n,), metres.

    The root ring is left open; the tip ring is closed by a ladder of M/2 - 1
    quads (ring vertices j, j+1, M-2-j, M-1-j), so every face is a quad.
    """
    t, u, v = _frames(c, hint)
    a = 2 * np.pi * np.arange(M) / M
    ring = c[:, None] + r[:, None, None] * (np.cos(a)[:, None] * u[:, None] + np.sin(a)[:, None] * v[:, None])
    ring = _outward(ring, c[:, None], wrap=True)
    vv, q, _, last = _grid_mesh(ring, wrap=True, cut_rows=_cut_rows(cuts, len(ring), 0.5))
    base = mesh.add(vv, q)
    j = np.arange(M // 2 - 1)
    cap = np.stack([j, j + 1, M - 2 - j, M - 1 - j], -1)
    p = ring[-1][cap]
    if np.sum(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]) @ t[-1]) < 0:  # the cap faces along the tube
        cap = cap[:, ::-1]
    mesh.quads.append(base + last[cap])
    mesh.add_truth([c], "tube")


def _tubes(mesh, style, cuts, center, radius, braid=False):
    """Add a ponytail or two pigtails: plain tubes, or plaits of three tube strands each."""
    M, n = style["ring_vertices"], style["tube_rings"]
    r0 = style["tube_radius"] * radius
    length = style["tube_length"] * radius
    # a plait: strand k at a sin(q) across and b sin(2q) deep round the axis, q = 2 pi s / wavelength + 2 pi k / 3;
    # with a = 2.4, b = 1.7 strand radii and a wavelength of 18+ radii the strands keep 2.2 radii apart
    across, deep = 2.4 * r0, 1.7 * r0
    reach = np.hypot(across, deep) if braid else 0.0
    if braid:
        n = max(n, int(np.ceil(12 * length / (style["braid_wavelength"] * r0))))  # 12 rings a repeat
    pair = style["tubes"] == "pair"
    az = np.radians(style["root_azimuth"]) * (np.array([1.0, -1.0]) if pair else np.ones(1))
    roots = _sphere_dirs(np.radians(style["root_polar"]), az)  # (S, 3)
    s = np.arange(n + 1) / n
    r = r0 * (1 - style["taper"] * s)
    floor = radius * (1 + MARGIN) + r[1:] + reach  # the whole tube stays off the head
    c0 = center + (radius * (1 + MARGIN) + r0 + reach) * roots
    # a ponytail is tied against the head and falls; pigtails stand out sideways first
    heading, gravity = (roots + 0.6 * DOWN, 1.5 * GRAVITY) if pair else (0.5 * roots + DOWN, 2 * GRAVITY)
    axes = np.concatenate([c0[None], _drape(c0, heading, np.full(len(roots), length / n), n, center,
                                            floor[:, None], gravity)])  # (n+1, S, 3)
    for k in range(len(roots)):
        c = axes[:, k]
        hint = np.cross(np.array([0.0, 1.0, 0.0]), roots[k])  # across the back of the head
        if not braid:
            _tube(mesh, c, r, M, cuts, hint)
            continue
        _three_strands(mesh, c, hint, r, M, cuts, across, deep, style["braid_wavelength"] * r0)
    return {"tube_rings": n}


def _three_strands(mesh, axis, hint, r, M, cuts, across, deep, wavelength):
    """Three tubes of radius r woven round ``axis`` (k, 3): a plait. Each strand swings ``across`` the
    axis and ``deep`` along it, a third of a ``wavelength`` (arc length) apart, so they cross in turn."""
    _, u, v = _frames(axis, hint)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(axis, axis=0), axis=1))])
    for strand in range(3):
        q = 2 * np.pi * (arc / wavelength + strand / 3)
        _tube(mesh, axis + across * np.sin(q)[:, None] * u + deep * np.sin(2 * q)[:, None] * v, r, M, cuts, hint)


# ---------------------------------------------------------------- plaits

# a plait's strands round its axis: strand k at ACROSS sin(q) across and DEEP sin(2q) deep (tube radii),
# q = 2 pi s / wavelength + 2 pi k / 3: with a wavelength of 12-14 radii the strands come 1.6-1.8 radii
# apart where they cross, so neighbouring tubes touch and sink a little into each other, as a real plait's do
PLAIT_ACROSS, PLAIT_DEEP = 2.0, 1.4
PLAIT_RINGS = 24  # rings per repeat of the plait


def _plait_style(rng, crown):
    return {
        "plait_from": "crown" if crown else "nape",
        "ring_vertices": int(rng.choice([6, 8])),
        "tube_radius": float(rng.uniform(0.08, 0.12)),  # head radii, each of the three strands
        "tube_length": float(rng.uniform(1.8, 3.2)),  # head radii
        "taper": float(rng.uniform(0.2, 0.4)),
        "braid_wavelength": float(rng.uniform(12.0, 14.0)),  # strand radii per repeat
        "tie_polar": float(rng.uniform(18.0, 32.0) if crown else rng.uniform(124.0, 134.0)),  # degrees
        "tie_azimuth": float(rng.uniform(170.0, 190.0)),
        "cap_sectors": int(rng.integers(16, 29) if crown else rng.integers(12, 21)),
        "cap_rows": int(rng.integers(8, 15)),
        "hairline_front": float(rng.uniform(40.0, 50.0)),  # polar angle of the cap's hairline at the front
        "hairline_back": float(rng.uniform(112.0, 120.0)),  # ... and at the back (crown)
        "fan": float(rng.uniform(95.0, 110.0)),  # nape: the cap fans this far (degrees) each way from up
        "standoff": float(rng.uniform(0.1, 0.3)),  # head radii the gathered hair lifts the plait's foot off the head
    }


def _hairline_reach(g, e1, e2, psi, start, style, back):
    """Angles (radians) from ``g`` along sectors ``psi`` to the hairline (polar angle ``hairline_front``
    at the front to ``back`` at the back), at least ``start`` + 20 degrees."""
    alpha = np.radians(np.arange(0.0, 180.0, 0.25))
    d = (np.cos(alpha)[:, None, None] * g + np.sin(alpha)[:, None, None]
         * (np.cos(psi)[None, :, None] * e1 + np.sin(psi)[None, :, None] * e2))  # (A, S, 3)
    polar = np.degrees(np.arccos(np.clip(d[..., 1], -1, 1)))
    az = np.arctan2(d[..., 0], d[..., 2])
    limit = style["hairline_front"] + (back - style["hairline_front"]) * (1 - np.cos(az)) / 2
    below = (polar > limit) & (alpha[:, None] > start)
    first = np.where(below.any(0), below.argmax(0), len(alpha) - 1)
    return np.clip(alpha[first], start + np.radians(20.0), np.radians(160.0))  # not round to g's antipode


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _plait(mesh, style, cuts, center, radius):
    """Add a plait: a cap over the head gathered at a tie (the nape or the crown) into three interwoven tubes.

    The cap is a fan of flow lines round the tie point g: sector lines at angles psi round g (a full
    circle for a crown tie, the upper half-circle for a nape tie), each from the hairline (row 0) to
    ``tie_angle`` from g (its last row, the tie). A nape cap rises near the tie over the plait's start,
    whose three ``tube`` strands begin under its last rows; a crown cap's tie ring wraps the foot of the
    plait, which stands out of it and falls down the back. The strands weave round the plait's axis,
    touching where they cross.
    """
    crown = style["plait_from"] == "crown"
    M, r0 = style["ring_vertices"], style["tube_radius"] * radius
    length = style["tube_length"] * radius
    across, deep = PLAIT_ACROSS * r0, PLAIT_DEEP * r0
    g = _sphere_dirs(np.radians(style["tie_polar"]), np.radians(style["tie_azimuth"]))
    up = np.array([0.0, 1.0, 0.0])
    e1 = _unit(up - (up @ g) * g)  # from g toward the top of the head
    e2 = np.cross(g, e1)
    alpha_tie = (across + 1.5 * r0) / radius  # the tie holds the plait's width
    base = radius * (1 + MARGIN)
    lift = 0.5 * style["volume"] * radius
    if crown:  # the plait stands out of the tie ring
        start = base + lift + 1.2 * r0 + style["standoff"] * radius
        c0 = center + start * g
        heading, gravity = g + 0.8 * np.array([0.0, 0.0, -1.0]), 1.5 * GRAVITY
        tie_radius = start
    else:  # the plait lies against the head (its strands reach ``deep`` toward it) under the cap's end
        start = base + r0 + deep + 0.25 * r0 + style["standoff"] * radius
        a = 1.6 * alpha_tie
        c0 = center + start * (np.cos(a) * g + np.sin(a) * e1)
        heading, gravity = DOWN + 0.2 * g, GRAVITY
        tie_radius = start + deep + r0
    n = max(12, int(np.ceil(PLAIT_RINGS * length / (style["braid_wavelength"] * r0))))
    s = np.arange(n + 1) / n
    r = r0 * (1 - style["taper"] * s)
    floor = base + r[1:] + deep + 0.25 * r0  # the whole plait stays off the head
    if crown:  # standing out of the crown first: the floor rises with it
        floor = np.minimum(floor, start + (floor - start) * np.minimum(1.0, s[1:] * n / 6))
    axis = np.concatenate([c0[None], _drape(c0[None], heading[None], np.full(1, length / n), n, center,
                                            floor[:, None], gravity)[:, 0]])
    # the cap: sector lines from the hairline to the tie
    S, rows = style["cap_sectors"], style["cap_rows"]
    fan = np.radians(style["fan"])
    psi = 2 * np.pi * np.arange(S) / S if crown else np.linspace(-fan, fan, S + 1)
    back = style["hairline_back"] if crown else style["tie_polar"]
    reach = _hairline_reach(g, e1, e2, psi, alpha_tie, style, back)
    if not crown:  # neighbouring lines end near each other: the short ones beside the nape reach round the sides
        for order in (slice(None), slice(None, None, -1)):
            r_ = reach[order]
            for j in range(1, len(r_)):
                r_[j] = max(r_[j], r_[j - 1] - np.radians(12.0))
    u = np.arange(rows + 1) / rows
    alpha = reach[None] + u[:, None] * (alpha_tie - reach[None])  # (rows + 1, sectors)
    d = (np.cos(alpha)[..., None] * g + np.sin(alpha)[..., None]
         * (np.cos(psi)[None, :, None] * e1 + np.sin(psi)[None, :, None] * e2))
    if crown:
        rise = _smoothstep((u - 0.6) / 0.4)[:, None]
    else:  # over the plait's start (1.6 tie angles up) the cap is at its full height
        # (short lines from the sides of the nape start on the scalp too)
        rise = _smoothstep((4.0 * alpha_tie - alpha) / (1.8 * alpha_tie)) * _smoothstep(u / 0.5)[:, None]
    rad = base + lift * (1 - rise) + (tie_radius - base) * rise
    grid = _outward(center + rad[..., None] * d, center, wrap=crown)
    v, q, _, _ = _grid_mesh(grid, wrap=crown, cut_rows=_cut_rows(cuts, len(grid), 0.5))
    mesh.add(v, q)
    mesh.add_truth((grid[:, j] for j in range(grid.shape[1])), "plait_cap")
    # the three strands
    hint = np.cross(up, g)  # across the back of the head
    _three_strands(mesh, axis, hint, r, M, cuts, across, deep, style["braid_wavelength"] * r0)
    return {"tube_rings": n, "tie": g.tolist(), "tie_angle": float(np.degrees(alpha_tie))}


# ---------------------------------------------------------------- sets


def _build(kind, style, rng, cuts, center, radius):
    """(_Mesh, extra style entries) of one style of construction ``kind``."""
    mesh = _Mesh()
    if kind == "cards":
        _cards(mesh, style, rng, cuts, center, radius)
        return mesh, {}
    extra = {}
    if kind in ("shell", "shell_cards"):
        extra.update(_shell_style(rng))
        if kind == "shell_cards":
            extra["hang"] = min(extra["hang"], 0.5)  # the cards carry the length
        style = {**style, **extra}
        extra.update(_shell(mesh, style, cuts, center, radius, 0.5 if kind == "shell_cards" else 1.0))
        if kind == "shell_cards":
            # a few cards laid over the shell: lifted past its volume
            over = {**style, "volume": 0.5 * style["volume"] + MARGIN + 0.04}
            _cards(mesh, over, rng, cuts, center, radius, keep=0.3)
            extra["card_volume"] = over["volume"]
    elif kind == "parting_cap":
        extra.update(_parting_style(rng, style))
        extra.update(_parting_cap(mesh, {**style, **extra}, cuts, center, radius))
    elif kind == "hanging_sheet":
        extra.update(_hanging_style(rng, style))
        extra.update(_hanging_sheets(mesh, {**style, **extra}, cuts, center, radius))
    elif kind in ("tube", "braid"):
        extra.update(_tube_style(rng, kind == "braid"))
        extra.update(_tubes(mesh, {**style, **extra}, cuts, center, radius, kind == "braid"))
    elif kind in PLAIT_KINDS:
        extra.update(_plait_style(rng, kind == "plait_crown"))
        extra.update(_plait(mesh, {**style, **extra}, cuts, center, radius))
    else:
        raise ValueError(f"unknown synthetic hair kind {kind!r}; choose from {', '.join(ALL_KINDS)}")
    return mesh, extra


def generate(count, seed=0, triangulate=False, split_cards=False, center=HEAD_CENTER, radius=HEAD_RADIUS,
             kinds=("cards",)):
    """Generate ``count`` synthetic hairstyles, deterministically per seed.

    Parameters
    ----------
    count : int
    seed : int
    triangulate : bool
        Split every quad along a random diagonal (tests quad recovery).
    split_cards : bool
        Cut pieces across into a rooted piece and a floating one, the cut row
        of vertices duplicated (tests the repair operator): about a third of
        the cards, and each sheet, parting-cap side or tube with probability
        one half. The truth polylines stay whole.
    center : (3,) float, radius : float
        The head sphere, metres.
    kinds : sequence of str, from :data:`ALL_KINDS`
        Constructions; style ``k`` uses ``kinds[k % len(kinds)]``. The default
        ``("cards",)`` gives exactly the set of earlier versions.

    Returns
    -------
    list of SynthHair
    """
    kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    bad = [k for k in kinds if k not in ALL_KINDS]
    if not kinds or bad:
        raise ValueError(f"unknown synthetic hair kinds {bad}; choose from {', '.join(ALL_KINDS)}")
    center = np.asarray(center, np.float64)
    out = []
    for k in range(count):
        rng = np.random.default_rng([seed, k])
        # cuts and diagonals draw from their own streams, so a set made with
        # --split-cards or --triangulate has the same hair as the plain set
        cuts = np.random.default_rng([seed, k, 1])
        diagonals = np.random.default_rng([seed, k, 2])
        kind = kinds[k % len(kinds)]
        style = _style(rng)
        mesh, extra = _build(kind, style, rng, cuts if split_cards else None, center, radius)
        style.update(extra)
        v = np.concatenate(mesh.verts)
        q = np.concatenate(mesh.quads)
        if triangulate:
            q = random_diagonals(q, diagonals)
        out.append(SynthHair(f"synth{k:02d}", v, q, mesh.truth, style, kind, mesh.parts))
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


def write_set(out_dir, count, seed=0, triangulate=False, split_cards=False, kinds=("cards",)):
    """Write a synthetic set: NAME.obj, NAME.truth.npz per style, and head.obj.

    ``NAME.truth.npz`` holds ``points`` (M, 3) and ``offsets`` (K+1,): truth
    polyline k is ``points[offsets[k]:offsets[k+1]]``, root first; plus
    ``sphere_center`` (3,), ``sphere_radius`` (), ``kind`` (), the style's
    construction, and ``parts`` (K,), each polyline's (see :class:`SynthHair`).
    ``kinds`` is as for :func:`generate`.

    Returns
    -------
    list of the written mesh paths
    """
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for hair in generate(count, seed, triangulate, split_cards, kinds=kinds):
        path = os.path.join(out_dir, hair.name + ".obj")
        kind = "" if hair.kind == "cards" else f" ({hair.kind})"  # cards: the header of earlier versions
        write_obj(path, hair.vertices, hair.faces, f"artcg synthetic hair {hair.name}{kind}, seed {seed}, metres, Y up")
        offsets = np.concatenate([[0], np.cumsum([len(t) for t in hair.truth])])
        atomic_write(os.path.join(out_dir, hair.name + ".truth.npz"),
                      lambda f, h=hair, o=offsets: np.savez(f, points=np.concatenate(h.truth), offsets=o,
                                                            sphere_center=HEAD_CENTER,
                                                            sphere_radius=np.float64(HEAD_RADIUS),
                                                            kind=np.array(h.kind), parts=np.array(h.parts)))
        paths.append(path)
    head = head_mesh()
    write_obj(os.path.join(out_dir, "head.obj"), head.vertices, head.faces, "artcg synthetic head sphere")
    return paths


def load_truth(path):
    """Ground-truth polylines of a synthetic mesh: list of (k, 3) arrays, root first."""
    with np.load(path, allow_pickle=False) as z:
        pts, off = z["points"], z["offsets"]
        return [pts[off[k]:off[k + 1]] for k in range(len(off) - 1)]


def truth_kind(path):
    """The construction (one of :data:`ALL_KINDS`) of a synthetic mesh, from its NAME.truth.npz.

    Files written before constructions were recorded hold cards: ``"cards"``.
    """
    with np.load(path, allow_pickle=False) as z:
        return str(z["kind"]) if "kind" in z.files else "cards"


def truth_parts(path):
    """Per truth polyline of a NAME.truth.npz, the construction it follows (list of str, see :class:`SynthHair`)."""
    with np.load(path, allow_pickle=False) as z:
        if "parts" in z.files:
            return [str(p) for p in z["parts"]]
        return ["cards"] * (len(z["offsets"]) - 1)
