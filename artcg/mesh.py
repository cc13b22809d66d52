"""Mesh stage: read a hair mesh into vertices and quads (first pipeline stage).

OBJ keeps its polygons, so an all-quad OBJ comes back as exactly its own
quads; its face records are read here because trimesh triangulates on load.
Every other format (GLB/glTF, PLY, STL, OFF, ...) is read with trimesh, its
vertices are welded (glTF splits them at UV seams) and its quads recovered
from the triangles by :mod:`artcg.quads`. Triangles left over in an OBJ are
paired the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import trimesh

from .files import InputError
from .quads import recover_quads

UP_AXES = ("y", "z")
MAX_COORDINATE = 1e9  # a head is ~0.1-1e3 units across in any unit; squares of 1e9 stay finite


class MeshError(InputError):
    """A mesh file could not be read; the message names the file and the problem."""


@dataclass
class HairMesh:
    """A hair mesh in artcg's frame: Y up, the face looking toward +Z.

    Attributes
    ----------
    vertices : (V, 3) float64, mesh units
    quads : (Q, 4) int64, vertex indices
    triangles : (R, 3) int64, triangles that could not be paired into quads
    ngons : int, polygons with more than four sides (skipped: they break the grid)
    recovered : int, how many of the quads were recovered from triangles
    path : str
    degenerate : int, quads with a repeated corner or no area (kept: they do not break the grid)
    """

    vertices: np.ndarray
    quads: np.ndarray
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    ngons: int = 0
    recovered: int = 0
    path: str = ""
    degenerate: int = 0

    @property
    def quad_share(self):
        """Share of the faces that are quads (after pairing triangles): near 1 for hair cards."""
        faces = len(self.quads) + len(self.triangles) + self.ngons
        return len(self.quads) / faces if faces else 0.0

    def isolated_quads(self):
        """Quads that share no edge with another quad: hair cards are strips, a polygon soup is not."""
        if len(self.quads) == 0:
            return 0
        edges = np.sort(np.stack([self.quads, np.roll(self.quads, -1, axis=1)], axis=-1), axis=-1).reshape(-1, 2)
        _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
        shared = (counts[inverse.ravel()] > 1).reshape(-1, 4).any(axis=1)
        return int((~shared).sum())


def to_y_up(vertices, up="y"):
    """Rotate (N, 3) points from a ``up``-axis frame into artcg's Y-up frame.

    Z-up sources (Blender's convention, face toward -Y) map as
    (x, y, z) -> (x, z, -y), the inverse of the dissertation's OBJ-to-Blender
    swap (section 3.3).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if up == "y":
        return v
    if up == "z":
        return np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1)
    raise ValueError(f"up must be one of {UP_AXES}, got {up!r}")


def _read_obj_polygons(path):
    """Vertices and polygon faces of an OBJ file, as written (no triangulation)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read the file ({exc.strerror}).") from None
    if b"\0" in raw[:4096]:
        raise MeshError(f"{path}: this is a binary file, not a text OBJ. Export the mesh as OBJ, GLB or PLY.")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    verts, faces, face_lines = [], [], []
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError:
                raise MeshError(f"{path}:{number}: vertex line is not three numbers: {line.strip()!r}") from None
            if len(parts) < 4:
                raise MeshError(f"{path}:{number}: vertex line has fewer than three coordinates.")
        elif line.startswith("f "):
            try:
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            except ValueError:
                raise MeshError(f"{path}:{number}: face line has a non-integer index: {line.strip()!r}") from None
            # OBJ indices are 1-based; negative ones count back from the last vertex read; 0 is no index
            if 0 in idx:
                raise MeshError(f"{path}:{number}: face index 0: OBJ indices start at 1 (or count back from -1)")
            n_read = len(verts)
            faces.append([i - 1 if i > 0 else n_read + i for i in idx])
            face_lines.append(number)
    if not verts:
        raise MeshError(f"{path}: no vertices found; is this an OBJ mesh?")
    v = np.asarray(verts, dtype=np.float64)
    n = len(v)
    for poly, number in zip(faces, face_lines):
        if len(poly) < 3:
            raise MeshError(f"{path}:{number}: a face needs at least three vertices.")
        if min(poly) < 0 or max(poly) >= n:
            raise MeshError(f"{path}:{number}: face index out of range (the file has {n} vertices).")
    return v, faces


def _read_trimesh(path):
    """Vertices and triangles of any format trimesh reads, welded by position."""
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"{path}: trimesh could not read this file ({type(exc).__name__}: {exc}).") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.vertices) == 0:
        raise MeshError(f"{path}: no mesh geometry found in the file.")
    loaded.merge_vertices(merge_tex=True, merge_norm=True)
    return np.asarray(loaded.vertices, np.float64), np.asarray(loaded.faces, np.int64)


def load_mesh(path, up="y") -> HairMesh:
    """Read a hair mesh file into quads.

    Parameters
    ----------
    path : str or os.PathLike
        OBJ (polygons kept), or anything trimesh reads (triangles, quads recovered).
    up : {"y", "z"}
        Up axis of the source file.

    Returns
    -------
    HairMesh
        In artcg's Y-up frame.

    Raises
    ------
    MeshError
        Missing, empty or malformed file, non-finite coordinates, face indices
        past the vertex count, or no faces.
    """
    path = os.fspath(path)
    if up not in UP_AXES:
        raise ValueError(f"up must be one of {UP_AXES}, got {up!r}")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such file.")
    if os.path.getsize(path) == 0:
        raise MeshError(f"{path}: the file is empty.")

    ngons = 0
    if path.lower().endswith(".obj"):
        vertices, polygons = _read_obj_polygons(path)
        sizes = np.fromiter((len(p) for p in polygons), np.int64, len(polygons))
        quads = np.asarray([p for p in polygons if len(p) == 4], np.int64).reshape(-1, 4)
        tris = np.asarray([p for p in polygons if len(p) == 3], np.int64).reshape(-1, 3)
        ngons = int((sizes > 4).sum())
    else:
        vertices, tris = _read_trimesh(path)
        quads = np.zeros((0, 4), np.int64)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices).all(axis=1)).sum())
        raise MeshError(f"{path}: {bad} vertices have non-finite coordinates (NaN or inf); fix or remove them.")
    if len(vertices) and np.abs(vertices).max() > MAX_COORDINATE:
        raise MeshError(f"{path}: coordinates up to {np.abs(vertices).max():.3g}, beyond {MAX_COORDINATE:g} in "
                        "any unit; check the export's scale.")
    if len(quads) + len(tris) + ngons == 0:
        raise MeshError(f"{path}: the mesh has vertices but no faces; hair cards need quad faces.")

    recovered = 0
    if len(tris):
        # pair triangles with each other only: quads already read stay as they are
        rec = recover_quads(vertices, tris)
        recovered = len(rec.quads)
        quads = np.concatenate([quads, rec.quads])
        tris = rec.triangles
    if len(quads) == 0:
        raise MeshError(f"{path}: no quad faces ({len(tris)} triangles could not be paired into quads, {ngons} "
                        "polygons of more than four sides skipped); artcg reads hair cards, strips of quads.")
    degenerate = _degenerate_quads(vertices, quads)
    if degenerate.all():
        raise MeshError(f"{path}: all {len(quads)} quads are degenerate (a repeated corner or no area); "
                        "hair cards need quads that span an area.")
    return HairMesh(to_y_up(vertices, up), quads, tris, ngons, recovered, path, int(degenerate.sum()))


def _degenerate_quads(vertices, quads):
    """(Q,) bool: quads with fewer than three distinct corners or an area below 1e-12 of the mesh's extent²."""
    q = np.sort(quads, axis=1)
    repeated = (np.diff(q, axis=1) == 0).sum(axis=1) > 1
    c = vertices[quads]
    area = 0.5 * np.linalg.norm(np.cross(c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]), axis=1)
    extent = float(np.ptp(vertices[np.unique(quads)], axis=0).max())
    return repeated | (area <= 1e-12 * extent ** 2)
