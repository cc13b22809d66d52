"""Scalp model: a sphere fitted to a reference head, and the root grid on it.

Dissertation section 3.2: roots sit on a sphere at constant intervals of
polar angle (from the up axis, +Y) and azimuth (around it; 0 is the front,
+Z, and +90 degrees is +X). The sphere is only the grid's parametrisation:
when a head mesh is given, distances "to the scalp" are measured to the head
surface itself, since real hair cards hover above the skin, not a sphere.
"""

from __future__ import annotations

import numpy as np
from ..files import InputError

# trimesh and scipy are imported where a head mesh is used: with a sphere only this
# module needs numpy alone, so hosts such as the Blender add-on can use scalp repair


class Scalp:
    """The scalp sphere, optionally with the reference head surface.

    Parameters
    ----------
    center : (3,) float, mesh units
    radius : float, mesh units
    head : trimesh.Trimesh, optional
        Reference head in artcg's frame; when given, :meth:`distance` measures
        to its surface.
    head_samples : int
        Surface samples used for head distances (resolution ~ sqrt(area / n)).
    """

    def __init__(self, center, radius, head=None, head_samples=60000):
        self.center = np.asarray(center, np.float64).reshape(3)
        self.radius = float(radius)
        if not np.isfinite(self.center).all() or not np.isfinite(self.radius) or self.radius <= 0:
            raise ValueError(f"scalp sphere must have a finite centre and positive radius, got {center}, {radius}")
        self.head = head
        self._tree = None
        if head is not None:
            # vertices plus an even surface sample: a KD-tree query is then a
            # close upper bound on the distance to the surface, and fast
            import trimesh
            from scipy.spatial import cKDTree
            pts, faces = trimesh.sample.sample_surface_even(head, head_samples, seed=0)
            self._samples = np.concatenate([np.asarray(head.vertices), pts])
            normals = np.concatenate([np.asarray(head.vertex_normals), np.asarray(head.face_normals)[faces]])
            # outward normals whatever the file's winding: most should point away from the centroid
            if np.einsum("ij,ij->", self._samples - self._samples.mean(0), normals) < 0:
                normals = -normals
            self._normals = normals
            self._tree = cKDTree(self._samples)
            self._box = np.asarray(head.bounds, np.float64)

    def distance(self, points):
        """(N,) unsigned distance of (N, 3) points to the head surface, or to
        the sphere when no head is given; mesh units."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if self._tree is not None:
            return self._tree.query(p)[0]
        return np.abs(np.linalg.norm(p - self.center, axis=1) - self.radius)

    def height(self, points):
        """(N,) signed height of (N, 3) points above the head (when given) or the sphere, mesh units:
        negative inside.

        For a head, the height of a point within the head's bounding box is its
        distance along the outward normal of its nearest surface sample (the
        sample's tangent plane): robust for open meshes (necks, eye holes)
        where ray-parity tests fail. Outside the box it is +inf: below a cut
        neck, or far under the chin, the nearest sample is on the rim and its
        normal says nothing.
        """
        if self._tree is None:  # the sphere: no normal needed
            d = np.asarray(points, np.float64).reshape(-1, 3) - self.center
            return np.sqrt(np.einsum("ij,ij->i", d, d)) - self.radius
        return self.height_and_normal(points)[0]

    def height_and_normal(self, points):
        """(height (N,), outward normal (N, 3)) with one nearest-sample query."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if self._tree is None:
            d = p - self.center
            n = np.sqrt(np.einsum("ij,ij->i", d, d))
            return n - self.radius, d / np.maximum(n, 1e-12)[:, None]
        lo, hi = self._box
        test = np.flatnonzero(((p >= lo) & (p <= hi)).all(1))
        h, normal = np.full(len(p), np.inf), np.zeros_like(p)
        _, i = self._tree.query(p[test])
        h[test] = np.einsum("ij,ij->i", p[test] - self._samples[i], self._normals[i])
        normal[test] = self._normals[i]
        return h, normal

    def inside(self, points):
        """(N,) bool: inside the head mesh (when given) or the sphere (:meth:`height` < 0)."""
        return self.height(points) < -self.radius * 1e-9

    def outward(self, points):
        """(N, 3) unit outward directions at (N, 3) points: the nearest head sample's normal, or radial."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        if self._tree is None:
            d = p - self.center
            return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        _, i = self._tree.query(p)
        return self._normals[i]

    def lift(self, points, margin):
        """(N, 3) points below ``margin`` (mesh units) moved out along :meth:`outward` to height
        ``margin``; points above it are returned unchanged. The move goes to 0 as a point's height
        reaches the margin, so repair is continuous in the points."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        h, normal = self.height_and_normal(p)
        low = h < margin
        out = p.copy()
        out[low] = p[low] + (margin - h[low])[:, None] * normal[low]
        return out

    def flow_potential(self, points):
        """(N,) how far "downstream" (N, 3) points lie: arc length from the crown plus height above the head.

        ``radius * polar angle`` (from +Y about the centre) grows from the crown down the
        head and on down hanging hair; the distance to the head (or sphere) grows along
        hair standing off it. Hair runs from low to high potential, so each edge loop's
        lowest point is its root (a parting or the crown roots lines on both sides). Mesh units.
        """
        p = np.asarray(points, np.float64).reshape(-1, 3)
        d = p - self.center
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        return self.radius * np.arccos(np.clip(d[:, 1] / n, -1.0, 1.0)) + self.distance(p)

    def project(self, points):
        """(N, 3) points moved radially onto the sphere."""
        d = np.asarray(points, np.float64).reshape(-1, 3) - self.center
        n = np.linalg.norm(d, axis=1, keepdims=True)
        return self.center + self.radius * d / np.maximum(n, 1e-12)


def fit_head_sphere(head, top_fraction=0.55):
    """Fit the scalp sphere to the top of a head mesh.

    Parameters
    ----------
    head : trimesh.Trimesh
        In artcg's frame (Y up).
    top_fraction : float in (0, 1]
        Use the vertices in this top fraction of the head's height (the
        cranium; the face and jaw are not spherical).

    Returns
    -------
    center : (3,) float, radius : float
    """
    import trimesh
    v = np.asarray(head.vertices, np.float64)
    if len(v) < 4:
        raise ValueError("the head mesh needs at least 4 vertices to fit a sphere")
    lo, hi = v[:, 1].min(), v[:, 1].max()
    top = v[v[:, 1] >= hi - top_fraction * (hi - lo)]
    if len(top) < 4:
        top = v
    center, radius, _ = trimesh.nsphere.fit_nsphere(top)
    return np.asarray(center, np.float64), float(radius)


def root_directions(polar_range, polar_count, azimuth_range, azimuth_count):
    """Unit directions of the root grid, polar-major order.

    Parameters
    ----------
    polar_range : (2,) degrees from the up axis (+Y)
    polar_count : int
    azimuth_range : (2,) degrees around +Y, 0 = front (+Z), 90 = +X
    azimuth_count : int
        A full 360-degree range places the roots at 360/count intervals
        (the end point would repeat the start).

    Returns
    -------
    (polar_count * azimuth_count, 3) float
    """
    theta = np.radians(np.linspace(polar_range[0], polar_range[1], polar_count))
    a0, a1 = azimuth_range
    full = abs(a1 - a0) >= 360.0 - 1e-9
    phi = np.radians(np.linspace(a0, a1, azimuth_count, endpoint=not full))
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1)
    return d.reshape(-1, 3)


def root_frames(directions):
    """Local scalp frames at (N, 3) directions from the scalp centre.

    Returns (N, 3, 3): rows are the tangent (down the head, away from the crown),
    the bitangent (around the head, toward increasing azimuth) and the normal
    (outward). At the crown itself the azimuth is undefined; +X is used.
    """
    n = np.asarray(directions, np.float64).reshape(-1, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    b = np.cross(np.array([0.0, 1.0, 0.0]), n)
    bn = np.linalg.norm(b, axis=1, keepdims=True)
    b = np.where(bn > 1e-9, b / np.maximum(bn, 1e-300), np.array([1.0, 0.0, 0.0]))
    t = np.cross(b, n)
    return np.stack([t, b, n], axis=1)


def root_grid(scalp, roots_config):
    """(S, 3) root positions on the scalp sphere from a ``[roots]`` config table."""
    d = root_directions(roots_config["polar_range"], roots_config["polar_count"],
                        roots_config["azimuth_range"], roots_config["azimuth_count"])
    return scalp.center + scalp.radius * d


def load_head(path, up="y"):
    """A reference head mesh (any format trimesh reads) in artcg's frame."""
    import os

    import trimesh

    from .mesh import MeshError, to_y_up

    from .mesh import MAX_COORDINATE

    path = os.fspath(path)
    if os.path.isdir(path):
        raise MeshError(f"{path}: is a folder; --head takes a head mesh file (OBJ, GLB, PLY, ...).")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such head mesh file.")
    try:
        head = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:
        raise MeshError(f"{path}: trimesh could not read the head mesh ({type(exc).__name__}: {exc}).") from None
    if not isinstance(head, trimesh.Trimesh) or len(head.faces) == 0:
        raise MeshError(f"{path}: the head file has no triangles.")
    if not np.isfinite(head.vertices).all():
        raise MeshError(f"{path}: the head mesh has non-finite vertex coordinates.")
    if np.abs(head.vertices).max() > MAX_COORDINATE:
        raise MeshError(f"{path}: head coordinates up to {np.abs(head.vertices).max():.3g}, beyond "
                        f"{MAX_COORDINATE:g} in any unit; check the export's scale.")
    if not head.area > 1e-12 * float(np.ptp(head.vertices, axis=0).max()) ** 2:
        raise MeshError(f"{path}: the head mesh is degenerate (its triangles have no area).")
    return trimesh.Trimesh(to_y_up(head.vertices, up), head.faces, process=False)


def reference_head(head, cfg):
    """The reference head a command was given (``--head``), in artcg's frame by the config's ``mesh.up``.

    Every command that takes a head loads it here, so a Z-up head is turned Y-up the same way
    the hair meshes of that config are.

    Parameters
    ----------
    head : str, os.PathLike, trimesh.Trimesh or None
    cfg : dict, resolved config (its ``mesh.up``)

    Returns
    -------
    trimesh.Trimesh or None (no head given)
    """
    if head is None or head == "":
        return None
    import trimesh

    return head if isinstance(head, trimesh.Trimesh) else load_head(head, cfg["mesh"]["up"])


def make_scalp(cfg, head=None):
    """The Scalp for a resolved config: the config's sphere, else one fitted to ``head``.

    Parameters
    ----------
    cfg : dict, resolved config
    head : str, os.PathLike or trimesh.Trimesh, optional
    """
    head_mesh = reference_head(head, cfg)
    sc = cfg["scalp"]
    if sc["center"] is not None:
        return Scalp(sc["center"], sc["radius"], head_mesh)
    if head_mesh is None:
        raise InputError("no scalp sphere: pass a reference head mesh (--head HEAD.obj) "
                         "or set scalp.center and scalp.radius in the config")
    center, radius = fit_head_sphere(head_mesh, sc["fit_top_fraction"])
    return Scalp(center, radius, head_mesh)
