"""The extraction measures of ../shared/fidelity.md: reference ribbons, root coverage, crown rays,
silhouette IoU, completeness and accuracy of extracted strands against their source mesh.

``benchmarks/fidelity.py`` runs them per mesh (and documents how each definition is read); tests use
them from here. Every length is divided by the scalp radius r; c is the scalp centre.
"""

from __future__ import annotations

import itertools
import logging
import math
import time

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..geometry.render import RIBBON_WIDTH, mask_view, ribbon_arrays, view_window

IOU_VIEWS = ("front", "back", "left", "right", "top")
ROOT_ANGLE = 10.0            # degrees: source hair "over" a root
ROOT_SHELL = (0.8, 3.0)      # scalp radii from c
ROOT_SAMPLES = 50000
CROWN_SAMPLES = 8000         # head surface samples, before keeping the hair region
RAY_BELOW = 0.05             # rays start this far below the head surface (r)
RAY_REACH = 2.0              # ... and end this far from c (r)
COMPLETENESS_SAMPLES = 3000
MASK_SIZE = 256
COLLAPSED = 1e-9             # r: lengths below this are 0 (rounding of collapsed strands)


# ---------------------------------------------------------------- geometry


def strand_lengths(strands):
    """(S,) polyline length of each strand (S, P, 3)."""
    s = np.asarray(strands, np.float64)
    return np.linalg.norm(np.diff(s, axis=1), axis=-1).sum(1)


def real_mask(strands, radius, min_length=0.0):
    """(S,) bool: strand length > ``min_length`` scalp radii (0: the extraction's "real").

    Lengths below COLLAPSED r count as 0: a collapsed strand that went through
    float arithmetic (a model's mean + scale * Y) keeps ~1e-16 of length.
    """
    return strand_lengths(strands) > max(min_length, COLLAPSED) * radius


def source_surface(mesh):
    """The source surface as a trimesh.Trimesh: quads split into (0, 1, 2), (0, 2, 3), plus the triangles.

    ``mesh``: an artcg.geometry.mesh.HairMesh (or a trimesh.Trimesh, returned as it is).
    """
    if isinstance(mesh, trimesh.Trimesh):
        return mesh
    return trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), mesh.faces, process=False)


def reference_ribbons(strands, center, radius, min_length=0.0, width=RIBBON_WIDTH):
    """trimesh.Trimesh of the reference ribbons of the real strands (length > ``min_length`` r)."""
    s = np.asarray(strands, np.float64)
    v, f, _ = ribbon_arrays(s[real_mask(s, radius, min_length)], center, radius, width)
    return trimesh.Trimesh(v, f, process=False)


def cards_mesh(cards):
    """trimesh.Trimesh of artcg.geometry.cards.Cards (quads split on the 0-2 diagonal)."""
    return trimesh.Trimesh(np.asarray(cards.vertices, np.float64).reshape(-1, 3), cards.triangles, process=False)


def surface_points(mesh, count, seed=0, even=True):
    """(count, 3) points on a mesh surface: even (Poisson-disc-like rejection) or area-uniform."""
    if len(mesh.faces) == 0 or mesh.area <= 0:
        return np.zeros((0, 3))
    if even:
        log = logging.getLogger("trimesh")
        level = log.level
        log.setLevel(logging.ERROR)
        try:
            radius = math.sqrt(mesh.area / (3 * count))
            for _ in range(8):
                pts, _ = trimesh.sample.sample_surface_even(mesh, count, radius=radius, seed=seed)
                if len(pts) >= count:
                    return np.asarray(pts[:count], np.float64)
                radius *= 0.75
        finally:
            log.setLevel(level)
    return np.asarray(trimesh.sample.sample_surface(mesh, count, seed=seed)[0], np.float64)


def _pairs(tree, points, radii):
    """Flattened (point index, tree index) pairs of a ball query with per-point radii."""
    lists = tree.query_ball_point(points, radii)
    counts = np.fromiter(map(len, lists), np.int64, len(lists))
    flat = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(counts.sum()))
    return np.repeat(np.arange(len(points)), counts), flat


def _segment_distance(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _min_by_group(values, groups, n):
    out = np.full(n, np.inf)
    np.minimum.at(out, groups, values)
    return out


def polyline_distance(points, strands, piece=None, chunk=400):
    """(N,) exact distance from each point to the nearest segment of the polylines (S, P, 3).

    Segments are split into pieces no longer than ``piece`` (default: the median
    segment length) only to keep the KD-tree candidate balls tight; the distance
    is to the true segments. inf when there are no segments.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or len(s) == 0 or s.shape[1] < 2:
        return np.full(len(p), np.inf)
    a, b = s[:, :-1].reshape(-1, 3), s[:, 1:].reshape(-1, 3)
    length = np.linalg.norm(b - a, axis=1)
    piece = float(np.median(length)) if piece is None else float(piece)
    k = np.maximum(1, np.ceil(length / max(piece, 1e-12)).astype(np.int64))
    seg = np.repeat(np.arange(len(a)), k)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(k) - k, k)
    t0, t1 = (j / k[seg])[:, None], ((j + 1) / k[seg])[:, None]
    A, B = a[seg] + t0 * (b - a)[seg], a[seg] + t1 * (b - a)[seg]
    mid, half = (A + B) / 2, np.linalg.norm(B - A, axis=1).max() / 2
    # the midpoint is on its segment: the distance to it is an upper bound
    return _exact_min(p, cKDTree(mid), half, lambda q, m: _segment_distance(q, A[m], B[m]), chunk)


def _exact_min(p, tree, reach, distance, chunk):
    """(N,) exact least ``distance(points, pieces)`` over pieces whose anchor (in ``tree``)
    lies within the nearest anchor's distance plus ``reach`` (a piece's size), in chunks."""
    out = np.empty(len(p))
    for lo in range(0, len(p), chunk):
        q = p[lo:lo + chunk]
        i, m = _pairs(tree, q, tree.query(q)[0] + reach + 1e-12)
        out[lo:lo + chunk] = _min_by_group(distance(q[i], m), i, len(q))
    return out


def _point_triangle_distance(p, a, b, c):
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=1)
    ok = nn > 1e-300
    nh = n / np.maximum(nn, 1e-300)[:, None]
    h = np.einsum("ij,ij->i", p - a, nh)
    q = p - h[:, None] * nh
    inside = ok
    for u, v in ((a, b), (b, c), (c, a)):
        inside = inside & (np.einsum("ij,ij->i", np.cross(v - u, q - u), n) >= 0)
    edge = np.minimum(np.minimum(_segment_distance(p, a, b), _segment_distance(p, b, c)), _segment_distance(p, c, a))
    return np.where(inside, np.abs(h), edge)


def mesh_distance(points, mesh, chunk=400):
    """(N,) exact distance from each point to a triangle mesh's surface (inf for no triangles)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    f = np.asarray(mesh.faces, np.int64)
    if len(f) == 0:
        return np.full(len(p), np.inf)
    tri = np.asarray(mesh.vertices, np.float64)[f]
    cen = tri.mean(1)
    reach = np.linalg.norm(tri - cen[:, None], axis=2).max()
    # the centroid is on its triangle: the distance to it is an upper bound
    return _exact_min(p, cKDTree(cen), reach, lambda q, m: _point_triangle_distance(q, tri[m, 0], tri[m, 1], tri[m, 2]),
                      chunk)


def radial_hits(center, directions, t0, t1, mesh, chunk=200000):
    """(R,) bool: the segment c + t d, t in [t0, t1], crosses some triangle of the mesh.

    Candidates: a triangle can only be crossed by rays whose direction from c
    lies in the smallest cap (around its centroid's direction) holding its
    corners' directions; triangles too close to c to bound get every ray.
    """
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    t0 = np.broadcast_to(np.asarray(t0, np.float64), len(d))
    t1 = np.broadcast_to(np.asarray(t1, np.float64), len(d))
    hit = np.zeros(len(d), bool)
    f = np.asarray(mesh.faces, np.int64)
    if len(f) == 0 or len(d) == 0:
        return hit
    c = np.asarray(center, np.float64)
    tri = np.asarray(mesh.vertices, np.float64)[f]                  # (F, 3, 3)
    w = tri - c
    cen = w.mean(1)
    cn = np.linalg.norm(cen, axis=1)
    wn = np.linalg.norm(w, axis=2)
    cdir = cen / np.maximum(cn, 1e-300)[:, None]
    cos = np.einsum("fkc,fc->fk", w, cdir) / np.maximum(wn, 1e-300)
    angle = np.arccos(np.clip(cos.min(1), -1, 1))
    bounded = (cn > 1e-12) & (wn.min(1) > 1e-12) & (angle < math.radians(89.0))
    chord = np.where(bounded, 2 * np.sin(np.minimum(angle, math.pi / 2) / 2) + 1e-9, 2.5)
    ti, ri = _pairs(cKDTree(d), np.where(bounded[:, None], cdir, 0.0), chord)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    for lo in range(0, len(ti), chunk):
        fi, r = ti[lo:lo + chunk], ri[lo:lo + chunk]
        o = c + t0[r, None] * d[r]
        D = (t1[r] - t0[r])[:, None] * d[r]
        pv = np.cross(D, e2[fi])
        det = np.einsum("ij,ij->i", e1[fi], pv)
        good = np.abs(det) > 1e-300
        inv = 1.0 / np.where(good, det, 1.0)
        tv = o - tri[fi, 0]
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1[fi])
        v = np.einsum("ij,ij->i", D, qv) * inv
        t = np.einsum("ij,ij->i", e2[fi], qv) * inv
        ok = good & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
        hit[r[ok]] = True
    return hit


# ---------------------------------------------------------------- measures


def root_hair(source, roots, center, radius, samples=ROOT_SAMPLES, seed=0, angle=ROOT_ANGLE, shell=ROOT_SHELL):
    """(S,) bool: grid roots with source hair over them (see the module docstring)."""
    mesh = source_surface(source)
    pts = np.concatenate([np.asarray(mesh.vertices, np.float64), surface_points(mesh, samples, seed, even=False)])
    c = np.asarray(center, np.float64)
    v = pts - c
    dist = np.linalg.norm(v, axis=1)
    keep = (dist >= shell[0] * radius) & (dist <= shell[1] * radius)
    rd = np.asarray(roots, np.float64) - c
    rd /= np.linalg.norm(rd, axis=1, keepdims=True)
    if not keep.any():
        return np.zeros(len(rd), bool)
    tree = cKDTree(v[keep] / dist[keep, None])
    return tree.query_ball_point(rd, 2 * math.sin(math.radians(angle) / 2), return_length=True) > 0


def root_coverage(source, strands, roots, center, radius, hair=None, **kw):
    """Fraction of the roots with source hair over them that got a real strand (nan when none has hair).

    Returns (coverage, roots with hair (int), of those with a real strand (int)).
    """
    hair = root_hair(source, roots, center, radius, **kw) if hair is None else hair
    real = real_mask(strands, radius)
    n = int(hair.sum())
    got = int((hair & real).sum())
    return (got / n if n else float("nan")), n, got


def crown_rays(head, center, radius, count=CROWN_SAMPLES, seed=0, below=RAY_BELOW, reach=RAY_REACH):
    """Rays of the crown coverage: (directions (R, 3), t0 (R,), t1 (R,)), each ray c + t d, t0 <= t <= t1."""
    c = np.asarray(center, np.float64)
    pts = surface_points(head, count, seed)
    v = pts - c
    dist = np.linalg.norm(v, axis=1)
    d = v / np.maximum(dist, 1e-300)[:, None]
    polar = np.degrees(np.arccos(np.clip(d[:, 1], -1, 1)))
    azimuth = np.degrees(np.arctan2(d[:, 0], d[:, 2]))
    face = (np.abs(azimuth) < 50) & (polar > 55)
    t0 = dist - below * radius
    keep = (polar < 90) & ~face & (t0 < reach * radius) & (dist > 0)
    return d[keep], t0[keep], np.full(int(keep.sum()), reach * radius)


def ray_coverage(mesh, rays, center):
    """Fraction of the rays (from :func:`crown_rays`) that hit the mesh."""
    d, t0, t1 = rays
    return float(radial_hits(center, d, t0, t1, mesh).mean()) if len(d) else float("nan")


def view_windows(source, head=None, views=IOU_VIEWS, pad=1.1):
    """{view: square window} over the source hair (and head) vertices, x``pad`` (see render.view_window)."""
    pts = [np.asarray(source_surface(source).vertices, np.float64)]
    if head is not None:
        pts.append(np.asarray(head.vertices, np.float64))
    pts = np.concatenate(pts)
    return {v: view_window(pts, v, pad) for v in views}


def silhouette_iou(mesh_a, mesh_b, windows, size=MASK_SIZE):
    """{view: IoU of the two meshes' silhouettes, ..., "mean": mean over views}.

    A view where both masks are empty counts as 1.
    """
    out = {}
    for view, window in windows.items():
        a = mask_view(view, mesh_a.vertices, mesh_a.faces, window, size)
        b = mask_view(view, mesh_b.vertices, mesh_b.faces, window, size)
        union = int((a | b).sum())
        out[view] = float((a & b).sum() / union) if union else 1.0
    out["mean"] = float(np.mean([out[v] for v in windows]))
    return out


def completeness(source, strands, radius, count=COMPLETENESS_SAMPLES, seed=0, points=None):
    """Mean distance (r) from ``count`` even source-surface points to the nearest real strand polyline.

    inf when there is no real strand.
    """
    s = np.asarray(strands, np.float64)
    s = s[real_mask(s, radius)]
    pts = surface_points(source_surface(source), count, seed) if points is None else points
    if len(s) == 0:
        return float("inf")
    return float(polyline_distance(pts, s).mean() / radius)


def accuracy(source, strands, radius):
    """Mean distance (r) from the points of the real strands to the source surface (nan without strands)."""
    s = np.asarray(strands, np.float64)
    s = s[real_mask(s, radius)]
    if len(s) == 0:
        return float("nan")
    return float(mesh_distance(s.reshape(-1, 3), source_surface(source)).mean() / radius)


def point_distance(a, b, radius):
    """Mean per-point distance (r) between corresponding points of strand sets (S, P, 3)."""
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1).mean() / radius)


def extraction_measures(source, strands, roots, center, radius, head=None, rays=None, windows=None,
                        size=MASK_SIZE):
    """All extraction measures of one mesh: a dict of plain floats and ints (lengths in r).

    Parameters
    ----------
    source : artcg.geometry.mesh.HairMesh or trimesh.Trimesh, the source hair
    strands : (S, P, 3) extracted strands, mesh units, one per root
    roots : (S, 3) the root grid
    head : trimesh.Trimesh, optional (needed for crown rays and the windows when they are not given)
    rays : from :func:`crown_rays`, optional; windows : from :func:`view_windows`, optional
    """
    mesh = source_surface(source)
    rays = crown_rays(head, center, radius) if rays is None else rays
    windows = view_windows(mesh, head) if windows is None else windows
    ribbons = reference_ribbons(strands, center, radius)
    t = {}
    t0 = time.perf_counter()
    cov, n_hair, n_got = root_coverage(mesh, strands, roots, center, radius)
    t["root_coverage"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cov_src, cov_rib = ray_coverage(mesh, rays, center), ray_coverage(ribbons, rays, center)
    t["crown"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    iou = silhouette_iou(mesh, ribbons, windows, size)
    t["iou"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    comp = completeness(mesh, strands, radius)
    t["completeness"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    acc = accuracy(mesh, strands, radius)
    t["accuracy"] = time.perf_counter() - t0
    return {
        "real_strands": int(real_mask(strands, radius).sum()), "roots": int(len(roots)),
        "root_coverage": cov, "roots_with_hair": n_hair, "roots_with_hair_covered": n_got,
        "crown_ratio": cov_rib / cov_src if cov_src > 0 else float("nan"),
        "crown_coverage_source": cov_src, "crown_coverage_ribbons": cov_rib, "crown_rays": int(len(rays[0])),
        "iou": iou["mean"], "iou_views": {k: v for k, v in iou.items() if k != "mean"},
        "completeness": comp, "accuracy": acc, "seconds": t,
    }
