"""Strand grooms: generated strands as curves with widths, root UVs and guide flags, in and out of files.

A :class:`Groom` is the guide strands that have hair plus child strands interpolated between them
(:mod:`artcg.geometry.children`), with per-vertex widths tapering root to tip, each curve's root UV on
the scalp and its root-to-tip parameter. It is written as

- USD (``.usda`` text, ``.usdc`` / ``.usd`` binary; usd-core, ``import pxr``): one ``UsdGeom.BasisCurves``
  ``/artcg/hair`` under the default prim ``/artcg``, stage up axis Y and ``metersPerUnit`` from
  ``groom.meters_per_unit``; ``widths`` per vertex, ``extent``; ``type`` cubic with ``basis``
  catmullRom and ``wrap`` pinned (the curve passes through every strand point, root and tip
  included) or linear; primvars ``rootUV`` (uniform float2), ``rootToTip`` (vertex float),
  ``guide`` (uniform int, 1 for a guide) and ``guideIndex`` (uniform int, the guide a curve
  belongs to); the head mesh ``/artcg/head`` when one is given.
- Alembic (``.abc``; alembic3d, ``import alembic3d``), as Unreal's groom importer reads it: one
  ``ICurves`` ``hair`` with widths per vertex and the arbitrary geometry parameters
  ``groom_version`` ("1.0", constant string), ``groom_width`` (vertex float), ``groom_root_uv``
  (uniform float2), ``groom_guide`` (uniform int16, 1 for a guide) and ``groom_group_id``
  (uniform int32, 0: one group), and artcg's own ``artcg_guide_index`` (uniform int32, as USD's
  ``guideIndex``; Unreal ignores it). Alembic has no unit: points are mesh units, Y up (Alembic's
  convention, Maya's).

Reading (:func:`read_curves`) takes ``.abc``, ``.usd*`` and Blender ``.blend`` hair curves back to
polylines in artcg's Y-up frame, for strand grooms as training data; with ``guides=True`` also each curve's
root index on the scalp grid where the file flags it as a guide and says its index (artcg's grooms:
USD ``guide`` + ``guideIndex``, Alembic ``groom_guide`` + ``artcg_guide_index``).

Root UV on the scalp: u = 0.5 + azimuth / 360 degrees (azimuth around +Y, 0 toward the face, +Z, and
90 toward +X), v = 1 - polar / 180 degrees (polar angle from +Y): the crown is v = 1.

numpy only at import; pxr, alembic3d and bpy are imported by the functions that need them, with an
error saying what to install.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..files import InputError, atomic_path
from .children import arc_parameter, child_strands, has_hair

GROOM_EXTENSIONS = (".abc", ".usd", ".usda", ".usdc", ".blend")
GUIDE_INDEX_ABC = "artcg_guide_index"  # Alembic: each curve's guide (root) index, as USD's guideIndex primvar
BASES = ("catmull_rom", "linear")


class GroomError(InputError):
    """A groom file cannot be read or holds no usable curves; the message names the file and the problem."""


@dataclass
class Groom:
    """Curves of a strand groom, in artcg's frame (Y up), mesh units.

    Attributes
    ----------
    strands : (C, P, 3) float64, curve points, root first: the guides that have hair, then the children
    widths : (C, P) float64, diameter at each point, mesh units
    t : (C, P) float64, root-to-tip parameter (arc-length fraction)
    root_uv : (C, 2) float64, the root's UV on the scalp (see the module docstring)
    guide : (C,) bool, the curve is a guide (a decoded strand), not a child
    guide_index : (C,) int, the guide (index into the decoder's S strands) each curve is or belongs to
    group : (C,) int, Unreal's groom group (0: one group)
    basis : "catmull_rom" (cubic through the points) or "linear"
    meters_per_unit : float, metres in one mesh unit
    head : (vertices (V, 3), triangles (F, 3)) or None, the head mesh to write beside the hair
    """

    strands: np.ndarray
    widths: np.ndarray
    t: np.ndarray
    root_uv: np.ndarray
    guide: np.ndarray
    guide_index: np.ndarray
    group: np.ndarray
    basis: str = "catmull_rom"
    meters_per_unit: float = 1.0
    head: Optional[tuple] = None

    def __len__(self):
        return len(self.strands)


def scalp_uv(points, center):
    """(N, 2) UV on the scalp sphere of (N, 3) points (see the module docstring), from the centre (3,)."""
    d = np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(center, np.float64).reshape(3)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    u = 0.5 + np.arctan2(d[:, 0], d[:, 2]) / (2 * np.pi)
    v = 1.0 - np.arccos(np.clip(d[:, 1], -1.0, 1.0)) / np.pi
    return np.stack([u, v], axis=1)


def strand_widths(t, radius, groom):
    """(..., P) strand diameters, mesh units, at root-to-tip parameters t (..., P): ``groom.width`` scalp radii
    at the root, tapering linearly to ``groom.tip`` of that at the tip (every groom product's taper: the USD and
    Alembic writers, the Blender add-on's hair curves)."""
    return float(groom["width"]) * float(radius) * (1.0 - (1.0 - float(groom["tip"])) * np.asarray(t, np.float64))


def make_groom(strands, center, radius, groom, min_length, head=None, triangles=None):
    """The groom of repaired strands: the guides with hair plus ``groom.strands`` children.

    Parameters
    ----------
    strands : (S, P, 3) float, the generator's repaired strands, mesh units
    center : (3,) float, radius : float, the scalp sphere, mesh units
    groom : dict, a resolved config's ``groom`` table (strands, width, tip, basis, seed, clump,
        meters_per_unit)
    min_length : float, scalp radii: shorter guides are bald (config ``repair.min_length``)
    head : (vertices (V, 3), triangles (F, 3)), optional, artcg frame, written with the hair
    triangles : (T, 3) int, optional, the guide roots' triangulation (:func:`artcg.geometry.children.scalp_triangles`)

    Returns
    -------
    Groom
    """
    s = np.asarray(strands, np.float64)
    real = has_hair(s, radius, min_length)
    ch = child_strands(s, center, radius, groom["strands"], groom["seed"], groom["clump"], min_length, triangles)
    guides = s[real]
    all_ = np.concatenate([guides, ch.strands]) if len(ch) else guides
    t = np.concatenate([arc_parameter(guides), ch.t]) if len(ch) else arc_parameter(guides)
    widths = strand_widths(t, radius, groom)
    n_g = len(guides)
    return Groom(all_, widths, t, scalp_uv(all_[:, 0], center),
                 np.concatenate([np.ones(n_g, bool), np.zeros(len(ch), bool)]),
                 np.concatenate([np.flatnonzero(real), ch.guide]).astype(np.int64),
                 np.zeros(len(all_), np.int64), groom["basis"], float(groom["meters_per_unit"]), head)


def _need(module, package, path, what):
    try:
        return __import__(module, fromlist=["_"])
    except ImportError:
        raise InputError(f"{path}: {what} needs the {package} package: pip install {package}") from None


# --- writing ---------------------------------------------------------------------------------------------

def write_usd(groom, path):
    """Write a :class:`Groom` as USD (the suffix picks .usda text or .usdc / .usd binary), atomically."""
    path = os.fspath(path)
    _need("pxr", "usd-core", path, "writing USD")
    atomic_path(path, lambda tmp: _usd(groom, tmp), os.path.splitext(path)[1].lower())


def _usd(groom, filename):
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(filename)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, groom.meters_per_unit)
    root = UsdGeom.Xform.Define(stage, "/artcg")
    stage.SetDefaultPrim(root.GetPrim())
    curves = UsdGeom.BasisCurves.Define(stage, "/artcg/hair")
    n, p = groom.strands.shape[:2]
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(groom.strands.reshape(-1, 3), np.float32))
    widths = Vt.FloatArray.FromNumpy(np.ascontiguousarray(groom.widths.ravel(), np.float32))
    curves.CreatePointsAttr(points)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(n, p, np.int32)))
    curves.CreateWidthsAttr(widths)
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    if groom.basis == "linear":
        curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    else:
        curves.CreateTypeAttr(UsdGeom.Tokens.cubic)
        curves.CreateBasisAttr(UsdGeom.Tokens.catmullRom)
        curves.CreateWrapAttr(UsdGeom.Tokens.pinned)  # through the root and the tip, not only between
    curves.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(points, widths))
    pv = UsdGeom.PrimvarsAPI(curves)
    pv.CreatePrimvar("rootUV", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.uniform).Set(
        Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(groom.root_uv, np.float32)))
    pv.CreatePrimvar("rootToTip", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(
        Vt.FloatArray.FromNumpy(np.ascontiguousarray(groom.t.ravel(), np.float32)))
    pv.CreatePrimvar("guide", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform).Set(
        Vt.IntArray.FromNumpy(groom.guide.astype(np.int32)))
    pv.CreatePrimvar("guideIndex", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform).Set(
        Vt.IntArray.FromNumpy(groom.guide_index.astype(np.int32)))
    if groom.head is not None:
        v, f = (np.asarray(a) for a in groom.head)
        mesh = UsdGeom.Mesh.Define(stage, "/artcg/head")
        vp = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(v, np.float32))
        mesh.CreatePointsAttr(vp)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), f.shape[1], np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(f.ravel(), np.int32)))
        mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(vp))
    stage.GetRootLayer().Save()


def write_abc(groom, path):
    """Write a :class:`Groom` as an Alembic groom for Unreal (see the module docstring), atomically."""
    path = os.fspath(path)
    _need("alembic3d", "alembic3d", path, "writing Alembic")
    atomic_path(path, lambda tmp: _abc(groom, tmp), ".abc")


def _abc(groom, filename):
    # every Alembic object is local here: the archive is closed (written out) when they go on return
    import imath
    from alembic3d import Abc, AbcGeom

    n, p = groom.strands.shape[:2]
    archive = Abc.OArchive(filename)
    curves = AbcGeom.OCurves(archive.getTop(), "hair")
    schema = curves.getSchema()
    vertex, uniform, constant = (AbcGeom.GeometryScope.kVertexScope, AbcGeom.GeometryScope.kUniformScope,
                                 AbcGeom.GeometryScope.kConstantScope)
    width = imath.FloatArrayFromBuffer(np.ascontiguousarray(groom.widths.ravel(), np.float32))
    linear = groom.basis == "linear"
    sample = AbcGeom.OCurvesSchemaSample(
        imath.V3fArrayFromBuffer(np.ascontiguousarray(groom.strands.reshape(-1, 3), np.float32)),
        imath.IntArrayFromBuffer(np.full(n, p, np.int32)),
        AbcGeom.CurveType.kLinear if linear else AbcGeom.CurveType.kCubic,
        AbcGeom.CurvePeriodicity.kNonPeriodic, AbcGeom.OFloatGeomParamSample(width, vertex))
    if not linear:
        sample.setBasis(AbcGeom.BasisType.kCatmullromBasis)
    schema.set(sample)
    arb = schema.getArbGeomParams()
    version = AbcGeom.OStringGeomParam(arb, "groom_version", False, constant, 1)
    names = imath.StringArray(1)
    names[0] = "1.0"
    version.set(AbcGeom.OStringGeomParamSample(names, constant))
    AbcGeom.OFloatGeomParam(arb, "groom_width", False, vertex, 1).set(AbcGeom.OFloatGeomParamSample(width, vertex))
    AbcGeom.OV2fGeomParam(arb, "groom_root_uv", False, uniform, 1).set(AbcGeom.OV2fGeomParamSample(
        imath.V2fArrayFromBuffer(np.ascontiguousarray(groom.root_uv, np.float32)), uniform))
    guide = imath.ShortArray(n)
    for i in np.flatnonzero(groom.guide):  # (no buffer constructor for int16; guides are few)
        guide[int(i)] = 1
    AbcGeom.OInt16GeomParam(arb, "groom_guide", False, uniform, 1).set(AbcGeom.OInt16GeomParamSample(guide, uniform))
    AbcGeom.OInt32GeomParam(arb, "groom_group_id", False, uniform, 1).set(AbcGeom.OInt32GeomParamSample(
        imath.IntArrayFromBuffer(np.ascontiguousarray(groom.group, np.int32)), uniform))
    AbcGeom.OInt32GeomParam(arb, GUIDE_INDEX_ABC, False, uniform, 1).set(AbcGeom.OInt32GeomParamSample(
        imath.IntArrayFromBuffer(np.ascontiguousarray(groom.guide_index, np.int32)), uniform))


# --- reading ---------------------------------------------------------------------------------------------

def read_curves(path, up="y", meters_per_unit=None, guides=False):
    """The curves of a groom file as polylines in artcg's frame (Y up).

    Parameters
    ----------
    path : str, a ``.abc``, ``.usd`` / ``.usda`` / ``.usdc`` or ``.blend`` file
    up : "y" or "z", the up axis of an Alembic file (which does not say; Y by convention). USD says
        its own (the stage's ``upAxis``); Blender is Z up.
    meters_per_unit : float, optional, metres in one mesh unit: a USD stage in other units is scaled to
        it (Alembic and Blender files are taken as they are)
    guides : bool, also return each curve's guide index

    Returns
    -------
    list of (k >= 2, 3) float64 arrays, mesh units, root first (a cubic curve's control points); with
    ``guides``, (that list, (C,) int64): a curve's root index on the scalp grid of the strands it was
    written from, where the file flags it as a guide and gives its index, else -1 (children, other tools'
    curves, ``.blend`` files)

    Raises
    ------
    GroomError naming the file: unreadable, no curves, an empty curves object, NaN or infinite points,
    a curve of fewer than two points, an up axis that is neither Y nor Z
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if not os.path.isfile(path):
        raise GroomError(f"{path}: no such groom file.")
    if ext == ".abc":
        found = _read_abc(path)
        frame = str(up).lower()
    elif ext in (".usd", ".usda", ".usdc"):
        found, frame, scale = _read_usd(path)
        if meters_per_unit and scale:
            found = [(name, pts * (scale / float(meters_per_unit)), counts, index)
                     for name, pts, counts, index in found]
    elif ext == ".blend":
        found, frame = [(*f, None) for f in _read_blend(path)], "z"
    else:
        raise GroomError(f"{path}: not a groom file; use one of {', '.join(GROOM_EXTENSIONS)}")
    if frame not in ("y", "z"):
        raise GroomError(f"{path}: up axis {frame.upper()!r}; artcg reads Y-up or Z-up grooms")
    if not found:
        raise GroomError(f"{path}: the file has no curves (looked for {_KIND[ext]}).")
    lines, indices = [], []
    for name, pts, counts, index in found:
        pts, counts = np.asarray(pts, np.float64).reshape(-1, 3), np.asarray(counts, np.int64).reshape(-1)
        if len(counts) == 0 or len(pts) == 0:
            raise GroomError(f"{path}: {name} is empty (no curves or no points).")
        if (counts < 0).any() or counts.sum() != len(pts):
            raise GroomError(f"{path}: {name}'s curve vertex counts add up to {counts.sum()}, "
                             f"but it has {len(pts)} points.")
        if not np.isfinite(pts).all():
            bad = int(np.searchsorted(np.cumsum(counts), np.flatnonzero(~np.isfinite(pts).all(1))[0], "right"))
            raise GroomError(f"{path}: {name} has NaN or infinite points (curve {bad} first).")
        short = np.flatnonzero(counts < 2)
        if len(short):
            raise GroomError(f"{path}: {name}: curve {short[0]} has {counts[short[0]]} point"
                             f"{'s' * int(counts[short[0]] != 1)}; a strand needs at least 2 "
                             f"({len(short)} such curve{'s' * int(len(short) != 1)}).")
        pts = _y_up(pts, frame)
        lines.extend(np.split(pts, np.cumsum(counts)[:-1]))
        ok = index is not None and len(index) == len(counts)  # a malformed index is no index: the curves stay
        indices.append(np.asarray(index, np.int64) if ok else np.full(len(counts), -1, np.int64))
    return (lines, np.concatenate(indices)) if guides else lines


def _guide_index(guide, index):
    """(C,) guide index where ``guide`` flags a curve (nonzero), else -1; None when either is missing."""
    if guide is None or index is None or len(guide) != len(index):
        return None
    return np.where(np.asarray(guide) != 0, np.asarray(index, np.int64), -1)


_KIND = {".abc": "Alembic ICurves", ".usd": "UsdGeom Curves prims", ".usda": "UsdGeom Curves prims",
         ".usdc": "UsdGeom Curves prims", ".blend": "hair Curves objects"}


def _y_up(points, up):
    """Z-up (x, y, z) -> artcg's (x, z, -y), as :func:`artcg.geometry.mesh.to_y_up` turns meshes."""
    return points if up == "y" else np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)


def _transform(points, matrix):
    """(N, 3) points through a 4 x 4 row-vector matrix (USD's and Alembic's convention: p' = [p 1] M)."""
    m = np.asarray(matrix, np.float64).reshape(4, 4)
    return points @ m[:3, :3] + m[3, :3]


def _read_usd(path):
    """([(prim path, points (N, 3), counts (C,), guide index (C,) or None)], up axis, metres per unit or None)."""
    _need("pxr", "usd-core", path, "reading USD")
    from pxr import Usd, UsdGeom

    try:
        stage = Usd.Stage.Open(path)
    except Exception as exc:  # pxr raises Tf.ErrorException with the parser's words
        raise GroomError(f"{path}: USD could not open it ({str(exc).strip().splitlines()[-1]})") from None
    up = str(stage.GetMetadata("upAxis") or "Y").lower()
    mpu = stage.GetMetadata("metersPerUnit") if stage.HasAuthoredMetadata("metersPerUnit") else None
    found = []
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Curves):
            continue
        c = UsdGeom.Curves(prim)
        pts = np.asarray(c.GetPointsAttr().Get() or [], np.float64).reshape(-1, 3)
        counts = np.asarray(c.GetCurveVertexCountsAttr().Get() or [], np.int64)
        world = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        pv = UsdGeom.PrimvarsAPI(prim)
        guide, index = (pv.GetPrimvar(n).Get() if pv.HasPrimvar(n) else None for n in ("guide", "guideIndex"))
        found.append((str(prim.GetPath()), _transform(pts, np.array(world)) if len(pts) else pts, counts,
                      _guide_index(None if guide is None else np.asarray(guide),
                                   None if index is None else np.asarray(index))))
    return found, up, (float(mpu) if mpu else None)


def _read_abc(path):
    """[(object path, points (N, 3), counts (C,), guide index (C,) or None)] of every ICurves, through its
    parents' transforms."""
    _need("alembic3d", "alembic3d", path, "reading Alembic")
    from alembic3d import Abc, AbcGeom

    try:
        archive = Abc.IArchive(path)
    except Exception as exc:
        raise GroomError(f"{path}: Alembic could not open it ({exc})") from None
    found = []

    def walk(obj, matrix):
        for child in obj.children:
            header = child.getMetaData()
            m = matrix
            if AbcGeom.IXform.matches(header):
                local = AbcGeom.IXform(child, Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue().getMatrix()
                m = np.array([[local[i][j] for j in range(4)] for i in range(4)]) @ matrix
            elif AbcGeom.ICurves.matches(header):
                schema = AbcGeom.ICurves(child, Abc.WrapExistingFlag.kWrapExisting).getSchema()
                sample = schema.getValue()
                pos, counts = sample.getPositions(), sample.getCurvesNumVertices()
                pts = np.array(pos, np.float64).reshape(-1, 3) if pos is not None and len(pos) else np.zeros((0, 3))
                found.append((child.getFullName(), _transform(pts, m),
                              np.array(counts, np.int64) if counts is not None else np.zeros(0, np.int64),
                              _abc_guide_index(AbcGeom, schema)))
            walk(child, m)

    walk(archive.getTop(), np.eye(4))
    return found


def _abc_guide_index(AbcGeom, schema):
    """(C,) guide index of an ICurves schema from ``groom_guide`` and ``artcg_guide_index``, or None."""
    arb = schema.getArbGeomParams()
    if not arb.valid():
        return None
    names = {arb.getPropertyHeader(i).getName() for i in range(arb.getNumProperties())}
    if not {"groom_guide", GUIDE_INDEX_ABC} <= names:
        return None
    guide = np.array(list(AbcGeom.IInt16GeomParam(arb, "groom_guide").getExpandedValue().getVals()))
    index = np.array(AbcGeom.IInt32GeomParam(arb, GUIDE_INDEX_ABC).getExpandedValue().getVals(), np.int64)
    return _guide_index(guide, index)


def _blend_world(obj):
    """(4, 4) object-to-world matrix of a Blender object from its own transform and its parents'. An object
    loaded from a library into no scene has never been evaluated: its ``matrix_world`` is the identity."""
    m = np.array(obj.matrix_basis, np.float64)
    if obj.parent is not None:
        m = _blend_world(obj.parent) @ np.array(obj.matrix_parent_inverse, np.float64) @ m
    return m


def _read_blend(path):
    """[(object name, points (N, 3), counts (C,))] of the hair Curves objects of a .blend, world space,
    Blender's frame (Z up); through bpy, which must be importable in this Python."""
    try:
        import bpy
    except ImportError:
        raise GroomError(f"{path}: reading .blend hair needs Blender's bpy module in this Python "
                         "(pip install bpy==5.0.1, which pins numpy 1.26, so usually its own venv); "
                         "or export the hair from Blender as .abc or .usd, which artcg reads here") from None
    before = set(bpy.data.objects)
    try:
        with bpy.data.libraries.load(path, link=False) as (src, dst):
            dst.objects = list(src.objects)
    except (OSError, RuntimeError) as exc:
        raise GroomError(f"{path}: Blender could not read it ({exc})") from None
    found, loaded = [], [o for o in dst.objects if o is not None and o not in before]
    try:
        for obj in loaded:
            if obj.type != "CURVES":
                continue
            c = obj.data
            pts = np.zeros(len(c.points) * 3)
            if len(c.points):
                c.attributes["position"].data.foreach_get("vector", pts)
            offsets = np.zeros(len(c.curves) + 1, np.int64)
            if len(c.curves):
                c.curve_offset_data.foreach_get("value", offsets)
            m = _blend_world(obj).T  # Blender's matrices act on column vectors
            found.append((obj.name, _transform(pts.reshape(-1, 3), m), np.diff(offsets)))
    finally:
        for obj in loaded:
            data = obj.data
            bpy.data.objects.remove(obj)
            if data is not None and data.users == 0 and isinstance(data, bpy.types.Curves):
                bpy.data.hair_curves.remove(data)
    return found
