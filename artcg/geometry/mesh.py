"""Mesh stage: read a hair mesh into vertices and quads (first pipeline stage).

OBJ keeps its polygons, so an all-quad OBJ comes back as exactly its own
quads; its face records are read here because trimesh triangulates on load.
Every other format (GLB/glTF, PLY, STL, OFF, ...) is read with trimesh, its
vertices are welded (glTF splits them at UV seams) and its quads recovered
from the triangles by :mod:`artcg.geometry.quads`. Triangles left over in an OBJ are
paired the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..files import InputError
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
    def faces(self):
        """(2 Q + R, 3) int64 triangles of the whole surface: each quad split on its 0-2 diagonal, then
        the triangles."""
        q = np.asarray(self.quads, np.int64).reshape(-1, 4)
        return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]], np.asarray(self.triangles, np.int64).reshape(-1, 3)])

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


# OBJ statements (Wavefront OBJ, appendix B1): a last word that only starts one of them was cut off
OBJ_KEYWORDS = ("v", "vt", "vn", "vp", "f", "l", "p", "g", "o", "s", "mg", "usemtl", "mtllib", "cstype", "deg",
                "bmat", "step", "curv", "curv2", "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con",
                "bevel", "c_interp", "d_interp", "lod", "shadow_obj", "trace_obj", "ctech", "stech", "call", "csh")
OBJ_MIN_NUMBERS = {"v": 3, "vn": 3, "vt": 1, "vp": 1}


def _corner_form(token):
    """Which of v/vt/vn a face corner gives: '1/2' -> (True, True), '1//3' -> (True, False, True)."""
    return tuple(bool(part) for part in token.split("/"))


def _cut_off(lines):
    """What is wrong with the last line of an OBJ that ends without a newline, or None.

    Such a file was often cut short (an interrupted export, copy or download): a last line that is an
    incomplete record (a ``v`` of fewer numbers than the line before, an ``f`` of fewer corners or with a
    corner ending in '/', a word that only starts an OBJ statement) is refused rather than read as part
    of the hair. A complete last line, newline or not, reads as written.
    """
    words = lines[-1].split() if lines else []
    if not words:
        return None
    kw, rest = words[0], words[1:]

    def before():  # the words of the previous line of the same statement, or None
        for line in reversed(lines[:-1]):
            w = line.split()
            if w and w[0] == kw:
                return w
        return None

    if kw in OBJ_MIN_NUMBERS:
        what = "vertex" if kw == "v" else kw
        if not rest:
            return f"{what} line with no coordinates"
        try:
            [float(x) for x in rest]
        except ValueError:
            return (f"vertex line is not three numbers: {lines[-1].strip()!r}" if kw == "v"
                    else f"{kw} line is not numbers: {lines[-1].strip()!r}")
        if len(rest) < OBJ_MIN_NUMBERS[kw]:
            return f"{what} line has fewer than three coordinates"
        prev = before()
        if prev is not None and len(prev) > len(words):
            return (f"{kw} line of {len(rest)} number{'s' if len(rest) > 1 else ''} where the {kw} line before "
                    f"has {len(prev) - 1}")
        return None
    if kw == "f":
        if not rest:
            return "face line with no corners"
        for tok in rest:
            if tok.endswith("/"):
                return f"face corner {tok!r} ends in '/'"
            try:
                [int(part) for part in tok.split("/") if part]
            except ValueError:
                return f"face line has a non-integer index: {lines[-1].strip()!r}"
            if _corner_form(tok) != _corner_form(rest[0]):
                return f"face corner {tok!r} is written unlike {rest[0]!r}"
        if len(rest) < 3:
            return "a face needs at least three vertices"
        prev = before()
        if prev is not None and len(prev) > len(words):
            return f"face of {len(rest)} corners where the face before has {len(prev) - 1}"
        if prev is not None and len(prev) > 1 and _corner_form(prev[1]) != _corner_form(rest[0]):
            return f"face corners written as {rest[0]!r}, unlike the face before ({prev[1]!r})"
        return None
    if kw not in OBJ_KEYWORDS:
        started = [k for k in OBJ_KEYWORDS if k.startswith(kw)]
        if started:
            return f"{kw!r} is not an OBJ statement (the start of {started[0]!r}?)"
    return None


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
    lines = text.splitlines()
    if not raw.endswith((b"\n", b"\r")):  # the last line was perhaps cut short: refuse a partial record
        problem = _cut_off(lines)
        if problem:
            raise MeshError(f"{path}:{len(lines)}: {problem}; the file ends in this line without a newline, "
                            "so it looks cut off (an interrupted export, copy or download): export or copy it "
                            "again (if the line is complete as it is, end the file with a newline)")
    verts, faces, face_lines = [], [], []
    for number, line in enumerate(lines, 1):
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
