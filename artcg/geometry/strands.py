"""Strands stage: the repair operator and resampling to P points.

Dissertation sections 3.3.3 (repair operator) and 3.3.4 (parametrising a
strand polyline), with the proposed curvature-concentrated sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class RepairReport:
    rooted: int = 0  # strands whose root lies near the scalp
    reversed: int = 0  # of those, strands rooted at their far end (hair gathered up off the head)
    attached: int = 0  # floating segments joined to a rooted strand
    discarded_floating: int = 0
    dropped_short: int = 0


def polyline_length(points):
    """Arc length of a (k, 3) polyline."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def repair(strands, scalp_distance, root_vicinity, attach_vicinity, min_length, report=None, floating_out=None):
    """Repair operator: root, attach floating segments, drop short strands.

    A strand is *rooted* when its first point lies within ``root_vicinity``
    of the scalp, or when only its last point does (it is then reversed: hair
    gathered up off the head to a tie, whose lowest flow potential is at the
    tie, grows from the scalp; a piece continuing another strand is not). A
    floating strand whose nearer end lies within
    ``attach_vicinity`` of a rooted strand's tip is appended to it (reversed
    if its far end was the near one); this repeats until nothing more
    attaches, so chains of segments grow tip by tip. The rest is discarded,
    and finally strands shorter than ``min_length`` are dropped.

    Parameters
    ----------
    strands : list of (k_i, 3) float arrays, root first
    scalp_distance : callable, (N, 3) -> (N,) mesh units
    root_vicinity, attach_vicinity, min_length : float, mesh units
    report : RepairReport, optional
    floating_out : list, optional
        Receives the floating strands left (discarded), root first, at least ``min_length`` long: hair
        that starts off the head, which a flow line may still run into
        (:func:`artcg.extraction.selection.continue_lines`).

    Returns
    -------
    list of (k_i, 3) float arrays, root first
    """
    report = report if report is not None else RepairReport()
    if not strands:
        return []
    # strands come root first from the loops stage (rooted at their lowest flow
    # potential), so their order is kept: a sheet lying on the scalp has both ends
    # about as near the scalp, and only the flow says which is the root
    ends = np.array([[s[0], s[-1]] for s in strands])
    starts, tips = ends[:, 0], ends[:, 1]
    d_start = scalp_distance(starts)
    strands, continues = _continuations(strands, starts, tips, d_start, 0.1 * attach_vicinity)
    strands, d_start, grows_back = _grown_back(strands, scalp_distance(tips), d_start, continues, root_vicinity)
    report.reversed = int(grows_back.sum())
    rooted, floating = [], []
    for s, ds, cont in zip(strands, d_start, continues):
        (rooted if ds <= root_vicinity and not cont else floating).append(s)
    report.rooted = len(rooted)
    rooted, floating = _attach_floating(rooted, floating, attach_vicinity, report)
    report.discarded_floating = len(floating)
    if floating_out is not None:
        floating_out.extend(s for s in floating if polyline_length(s) >= min_length)
    out = [s for s in rooted if polyline_length(s) >= min_length]
    report.dropped_short = len(rooted) - len(out)
    return out


def _continuations(strands, starts, tips, d_start, touch):
    """Strands that continue another strand: (strands, continues (n,) bool).

    A piece that touches another strand's tip (within ``touch``: a tenth of the attach vicinity, so
    dense clumps of separate short cards are not chained) continues that strand (a cut card) even when
    hair hangs close enough to the head to look rooted itself. A piece whose far end touches a tip runs
    the other way and is returned reversed. ``starts``, ``tips`` (n, 3) and ``d_start`` (n,) are of the
    strands as given.
    """
    n = len(strands)
    continues = np.zeros(n, bool)
    if n < 2:
        return strands, continues
    tree = cKDTree(tips)
    for end in (0, 1):
        pts = starts if end == 0 else tips
        dist, owner = tree.query(pts, k=2)
        pick = np.where(owner[:, 0] == np.arange(n), 1, 0)
        dist, owner = dist[np.arange(n), pick], owner[np.arange(n), pick]
        # ...but a copy of that strand (overlapping cards, both rooted at the same
        # spot) touches its tip too: a continuation starts somewhere else
        same_start = np.linalg.norm(starts - starts[owner], axis=1) <= touch
        hit = (dist <= touch) & (d_start > d_start[owner]) & ~same_start & ~continues
        if end == 1:  # its far end touches a tip: it runs the other way
            strands = [s[::-1] if h else s for s, h in zip(strands, hit)]
        continues |= hit
    return strands, continues


def _grown_back(strands, d_tip, d_start, continues, root_vicinity):
    """Hair gathered up off the head, reversed to grow from the scalp: (strands, d_start, grows_back).

    A cap tied at the crown into a plait or a ponytail has its lowest flow potential at the tie, off
    the scalp, and its roots at the far end, on it: such a strand, not the continuation of another,
    grows from that end (its scalp distance ``d_tip`` becomes its start's).
    """
    grows_back = (d_start > root_vicinity) & (d_tip <= root_vicinity) & ~continues
    strands = [s[::-1] if g else s for s, g in zip(strands, grows_back)]
    return strands, np.where(grows_back, d_tip, d_start), grows_back


def _attach_floating(rooted, floating, attach_vicinity, report):
    """Append floating strands to the rooted strand whose tip their nearer end lies within
    ``attach_vicinity`` of (one per tip per pass), pass after pass until nothing more attaches, so
    chains of segments grow tip by tip. A segment joined by its far end (so turned) that would then run
    back against the strand's last step is not attached: hair goes on from a tip, it does not double back. Returns (rooted, the floating strands left); counts
    ``report.attached``."""
    while floating and rooted:
        tips = cKDTree(np.array([s[-1] for s in rooted]))
        near_s, tip_s = tips.query(np.array([f[0] for f in floating]))
        near_e, tip_e = tips.query(np.array([f[-1] for f in floating]))
        use_end = near_e < near_s
        dist = np.where(use_end, near_e, near_s)
        tip = np.where(use_end, tip_e, tip_s)
        taken, keep = set(), []
        for i in np.argsort(dist, kind="stable"):
            if dist[i] > attach_vicinity or tip[i] in taken:
                keep.append(floating[i])
                continue
            seg = floating[i][::-1] if use_end[i] else floating[i]
            base = rooted[tip[i]]
            if use_end[i] and (seg[-1] - seg[0]) @ (base[-1] - base[-2]) < 0:
                keep.append(floating[i])  # turned, it would run back along the hair it joins (a tube's
                continue                  # side line by its centre line's tip), not on from its tip
            # a cut card shares its cut vertices: don't repeat the join point
            if np.linalg.norm(seg[0] - base[-1]) <= 1e-9 * max(1.0, np.abs(base).max()):
                seg = seg[1:]
            rooted[tip[i]] = np.concatenate([base, seg])
            taken.add(tip[i])
            report.attached += 1
        if not taken:
            break
        floating = keep
    return rooted, floating


def resample(polyline, n_points, sampling="arclength", curvature_weight=4.0):
    """Resample a polyline to ``n_points`` points, root to tip (section 3.3.4).

    Parameters
    ----------
    polyline : (k, 3) float, k >= 2
    n_points : int >= 2
    sampling : {"arclength", "curvature"}
        ``"arclength"`` spaces the points evenly along the strand;
        ``"curvature"`` concentrates them where the strand bends, spending
        ``curvature_weight`` strand lengths of extra sampling per full turn
        (2 pi radians) of bending.

    Returns
    -------
    (n_points, 3) float; the first and last points are the polyline's ends.
    """
    p = np.asarray(polyline, np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    length = seg.sum()
    if length <= 0:
        return np.repeat(p[:1], n_points, axis=0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if sampling == "arclength":
        warp = s
    elif sampling == "curvature":
        d = np.diff(p, axis=0) / np.maximum(seg, 1e-300)[:, None]
        turn = np.arccos(np.clip(np.einsum("ij,ij->i", d[:-1], d[1:]), -1.0, 1.0))
        # split each vertex's turning angle between its two segments
        seg_turn = np.zeros(len(seg))
        seg_turn[:-1] += 0.5 * turn
        seg_turn[1:] += 0.5 * turn
        warp = np.concatenate([[0.0], np.cumsum(seg + curvature_weight * length * seg_turn / (2 * np.pi))])
    else:
        raise ValueError(f"sampling must be 'arclength' or 'curvature', got {sampling!r}")
    targets = np.linspace(0.0, warp[-1], n_points)
    return np.stack([np.interp(targets, warp, p[:, k]) for k in range(3)], axis=1)
