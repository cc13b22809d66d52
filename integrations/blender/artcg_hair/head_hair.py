"""Hair curves on the head (issue 32): a Curves object set up the way Blender's own hair tools expect.

The object ``HEAD_HAIR`` holds the generator's S decoded guide strands (all of them, so the topology never
changes and a new latent point only rewrites attribute arrays), in Blender's frame (see ``core``), with

- ``surface`` = the head mesh object and ``surface_uv_map`` = its UV map (made by Smart UV Project when the
  head has none: :func:`ensure_uv_map`);
- each curve moved so its root lies on the head: the strand is translated by the offset from its decoded
  root (on the scalp sphere) to the closest point of the head's surface, so its shape is kept;
- ``surface_uv_coordinate`` (CURVE, FLOAT2) = the UV at that closest point, barycentric in its triangle's
  loop UVs, as Blender's hair tools and its Attach Hair Curves to Surface node read it;
- ``radius`` (POINT) tapering root -> tip by the config's ``groom.width`` / ``groom.tip``
  (:func:`artcg.geometry.groom.strand_widths`, the USD and Alembic writers' taper);
- a geometry-nodes modifier running Blender's "Interpolate Hair Curves" (appended from the
  ``procedural_hair_node_assets.blend`` Blender ships) with its surface set: it grows ``groom.strands``
  children between the guides on the head, where the guides have hair (the head's point attribute
  ``DENSITY`` is its density mask, rewritten when the bald patches change), ``VIEWPORT_CHILDREN`` of them in
  the viewport.

Updates (:meth:`HeadHair.update`) keep the object, its data and its modifiers, and write positions,
radius, UVs and the mask with ``foreach_set``.
"""

import math
import os

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from ._deps import children as childlib
from ._deps import groom as groomlib

HEAD_HAIR = "artcg hair curves"
MODIFIER = "artcg interpolate"
NODE_GROUP = "Interpolate Hair Curves"
ASSETS = os.path.join("assets", "nodes", "procedural_hair_node_assets.blend")
DENSITY = "artcg_hair_density"  # the head's point attribute: 1 where the nearest guide has hair, else 0
UV_MAP = "UVMap"
# the modifier inputs of Blender 5.0's Interpolate Hair Curves (identifiers, stable across its versions)
SURFACE, SURFACE_UV, PART_BY_ISLANDS, DENSITY_IN, DENSITY_MASK, VIEWPORT_AMOUNT, SEED = (
    "Input_2", "Input_18", "Input_26", "Input_15", "Input_14", "Input_17", "Input_16")
# children the viewport shows while the mouse moves (the modifier's Viewport Amount; renders grow all
# groom.strands): Interpolate Hair Curves takes about 9 ms per 1,000 children on this machine, so 2,000 keep
# the viewport interactive (benchmarks/blender_head_hair.py)
VIEWPORT_CHILDREN = 2000


def ensure_uv_map(head):
    """The name of the head mesh's UV map for the hair (the active one); when the head has none, one is made
    by Smart UV Project with fixed settings (deterministic: the same mesh gets the same UVs) and the head's
    custom property ``artcg_uv`` says so."""
    mesh = head.data
    if mesh.uv_layers:
        return (mesh.uv_layers.active or mesh.uv_layers[0]).name
    layer = mesh.uv_layers.new(name=UV_MAP)
    mesh.uv_layers.active = layer
    view_layer = bpy.context.view_layer
    if head.name not in view_layer.objects:
        raise ValueError(f"the head {head.name!r} has no UV map, and it is not in the view layer to make one: "
                         "link it to the scene, or give it a UV map")
    mode = head.mode
    with bpy.context.temp_override(active_object=head, object=head, selected_objects=[head],
                                   selected_editable_objects=[head]):
        previous = view_layer.objects.active
        view_layer.objects.active = head
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.uv.smart_project(angle_limit=math.radians(66.0), margin_method="SCALED", island_margin=0.0,
                                 area_weight=0.0, correct_aspect=True, scale_to_bounds=False)
        bpy.ops.object.mode_set(mode=mode if mode in ("OBJECT", "EDIT") else "OBJECT")
        view_layer.objects.active = previous
    head["artcg_uv"] = "Smart UV Project (angle 66 degrees, no margin): the head had no UV map"
    return layer.name


class Surface:
    """The head's triangles in world space (Blender's frame) with their loop UVs: closest points and their UV.

    Parameters
    ----------
    head : bpy Object of type MESH, with the UV map ``uv_map``
    """

    def __init__(self, head, uv_map):
        mesh = head.data
        mesh.calc_loop_triangles()
        T = len(mesh.loop_triangles)
        if T == 0:
            raise ValueError(f"the head {head.name!r} has no faces: hair curves need a surface")
        co = np.empty(len(mesh.vertices) * 3, np.float64)
        mesh.vertices.foreach_get("co", co)
        m = np.array(head.matrix_world, np.float64)
        self.vertices = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]                          # (V, 3) world
        self.triangles = np.empty(T * 3, np.int32)
        mesh.loop_triangles.foreach_get("vertices", self.triangles)
        self.triangles = self.triangles.reshape(T, 3)
        loops = np.empty(T * 3, np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        uv = np.empty(len(mesh.loops) * 2, np.float64)
        mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
        self.uv = uv.reshape(-1, 2)[loops].reshape(T, 3, 2)                                 # (T, 3, 2)
        self.bvh = BVHTree.FromPolygons(self.vertices.tolist(), self.triangles.tolist(), epsilon=0.0)
        v, t = self.vertices, self.triangles
        self.area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)  # (T,)
        self.key = (head.as_pointer(), tuple(map(tuple, m)), len(mesh.vertices), T, uv_map)

    def closest(self, points):
        """Closest surface points of (N, 3) world points: (location (N, 3), uv (N, 2), triangle (N,))."""
        n = len(points)
        loc, tri = np.empty((n, 3)), np.empty(n, np.int64)
        for i, p in enumerate(points):
            hit, _, index, _ = self.bvh.find_nearest(Vector(p))
            if hit is None:
                raise ValueError("no surface point found near a hair root")
            loc[i], tri[i] = hit, index
        return loc, self.uv_at(loc, tri), tri

    def uv_at(self, points, tri):
        """UV (N, 2) at (N, 3) points on triangles (N,): barycentric weights in the triangle's plane."""
        a, b, c = (self.vertices[self.triangles[tri, k]] for k in range(3))
        v0, v1, v2 = b - a, c - a, points - a
        d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
        d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
        den = d00 * d11 - d01 * d01
        den = np.where(np.abs(den) > 0, den, 1.0)  # a degenerate triangle: its first corner's UV
        wb = (d11 * d20 - d01 * d21) / den
        wc = (d00 * d21 - d01 * d20) / den
        w = np.stack([1.0 - wb - wc, wb, wc], axis=1)
        return np.einsum("nk,nkc->nc", w, self.uv[tri])


def interpolate_node_group():
    """Blender's "Interpolate Hair Curves" node group, appended once from the hair assets Blender ships."""
    for group in bpy.data.node_groups:
        if group.get("artcg_asset") == NODE_GROUP:
            return group
    path = os.path.join(bpy.utils.system_resource("DATAFILES"), ASSETS)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: Blender's hair node assets are missing; the hair curves are built "
                                "without the Interpolate Hair Curves modifier")
    with bpy.data.libraries.load(path, link=False) as (src, dst):
        if NODE_GROUP not in src.node_groups:
            raise FileNotFoundError(f"{path} has no node group {NODE_GROUP!r}")
        dst.node_groups = [NODE_GROUP]
    group = dst.node_groups[0]
    group["artcg_asset"] = NODE_GROUP
    return group


class HeadHair:
    """The hair Curves object on a head, kept in step with a :class:`core.Session`'s hair.

    Parameters
    ----------
    collection : bpy Collection the object is linked to (created on first use)
    head : bpy Object, MESH, the reference head in Blender's frame (artcg's frame through ``core.to_blender``)
    groom : dict, the config's ``groom`` table (width, tip, strands: children the modifier grows, seed)
    radius : float, scalp radius, mesh units (widths are in scalp radii)
    min_length : float, scalp radii: a shorter guide has no hair (config ``repair.min_length``)
    interpolate : bool, add Blender's Interpolate Hair Curves modifier
    """

    def __init__(self, collection, head, groom, radius, min_length, interpolate=True):
        if head is None or head.type != "MESH":
            raise ValueError("hair curves on the head need a head mesh object: choose one in the panel")
        self.head, self.groom, self.radius, self.min_length = head, groom, float(radius), float(min_length)
        self.uv_map = ensure_uv_map(head)
        self.surface = Surface(head, self.uv_map)
        obj = bpy.data.objects.get(HEAD_HAIR)
        if obj is None or obj.type != "CURVES":
            obj = bpy.data.objects.new(HEAD_HAIR, bpy.data.hair_curves.new(HEAD_HAIR))
            collection.objects.link(obj)
        self.obj = obj
        curves = obj.data
        curves.surface = head
        curves.surface_uv_map = self.uv_map
        self.previous = self.state()
        self.nearest = None  # per head vertex: its nearest guide root, and whether one is near at all
        self.mask = None     # the density mask last written on the head
        if interpolate and obj.modifiers.get(MODIFIER) is None:
            mod = obj.modifiers.new(MODIFIER, "NODES")
            mod.node_group = interpolate_node_group()
            mod[SURFACE] = head
            mod[SURFACE_UV + "_use_attribute"] = True
            mod[SURFACE_UV + "_attribute_name"] = self.uv_map
            mod[PART_BY_ISLANDS] = False  # a head's separate parts (eyes, ears) still take the scalp's guides
            mod[DENSITY_MASK + "_use_attribute"] = True
            mod[DENSITY_MASK + "_attribute_name"] = DENSITY
            mod[SEED] = int(groom["seed"])
            mod[VIEWPORT_AMOUNT] = min(1.0, VIEWPORT_CHILDREN / max(1, int(groom["strands"])))

    def state(self):
        """(positions (C, P, 3), radius (C, P), uv (C, 2)) of the object now, Blender's frame; None when empty."""
        c = self.obj.data
        if not len(c.curves):
            return None
        pos = np.empty(len(c.points) * 3, np.float32)
        c.position_data.foreach_get("vector", pos)
        rad = np.empty(len(c.points), np.float32)
        c.attributes["radius"].data.foreach_get("value", rad)
        uv = np.empty(len(c.curves) * 2, np.float32)
        c.attributes["surface_uv_coordinate"].data.foreach_get("vector", uv)
        n = len(c.curves)
        return pos.reshape(n, -1, 3), rad.reshape(n, -1), uv.reshape(n, 2)

    def _write(self, positions, radius, uv):
        c = self.obj.data
        S, P = positions.shape[:2]
        if len(c.curves) != S or len(c.points) != S * P:  # the first update (or another decoder): new topology
            if len(c.curves):
                c.remove_curves()
            c.add_curves([P] * S)
        for name, domain, kind in (("radius", "POINT", "FLOAT"), ("surface_uv_coordinate", "CURVE", "FLOAT2")):
            a = c.attributes.get(name)
            if a is None or a.domain != domain or a.data_type != kind:
                if a is not None:
                    c.attributes.remove(a)
                c.attributes.new(name, kind, domain)
        c.position_data.foreach_set("vector", np.asarray(positions, np.float32).ravel())
        c.attributes["radius"].data.foreach_set("value", np.asarray(radius, np.float32).ravel())
        c.attributes["surface_uv_coordinate"].data.foreach_set("vector", np.asarray(uv, np.float32).ravel())
        c.update_tag()

    def update(self, strands, to_blender):
        """Put the guide strands (S, P, 3), artcg frame, mesh units, on the head (see the module docstring).

        Returns (roots (S, 3), root uv (S, 2)): the roots on the surface (Blender's frame) and their UVs.
        """
        s = to_blender(np.asarray(strands, np.float64))
        if self.surface.key[1] != tuple(map(tuple, np.array(self.head.matrix_world, np.float64))):
            self.surface = Surface(self.head, self.uv_map)  # the head moved: its surface in world space again
            self.nearest = self.mask = None
        loc, uv, _ = self.surface.closest(s[:, 0])
        s = s + (loc - s[:, 0])[:, None]  # each strand moved, unchanged, until its root is on the head
        radius = 0.5 * groomlib.strand_widths(childlib.arc_parameter(s), self.radius, self.groom)
        self._write(s, radius, uv)
        self._density(s, childlib.has_hair(s, self.radius, self.min_length))
        return loc, uv

    def _density(self, strands, hair):
        """The modifier's density mask on the head: 1 at vertices whose nearest guide root has hair (and lies
        within two grid spacings), else 0; and its density, ``groom.strands`` children over the area with hair."""
        roots = strands[:, 0]
        if self.nearest is None:
            v = self.surface.vertices
            d2 = ((v[:, None, :] - roots[None]) ** 2).sum(-1)                               # (V, S)
            near = np.argmin(d2, axis=1)
            rr = ((roots[:, None] - roots[None]) ** 2).sum(-1)
            np.fill_diagonal(rr, np.inf)
            spacing = float(np.median(np.sqrt(rr.min(1))))
            self.nearest = (near, np.sqrt(d2[np.arange(len(v)), near]) <= 2.0 * spacing)
        near, close = self.nearest
        mask = (hair[near] & close).astype(np.float32)
        if self.mask is not None and np.array_equal(mask, self.mask):
            return  # the same bald patches: the head and the modifier's density stay as they are
        self.mask = mask
        mesh = self.head.data
        a = mesh.attributes.get(DENSITY)
        if a is None or a.domain != "POINT" or a.data_type != "FLOAT":
            if a is not None:
                mesh.attributes.remove(a)
            a = mesh.attributes.new(DENSITY, "FLOAT", "POINT")
        a.data.foreach_set("value", mask)
        mesh.update_tag()
        mod = self.obj.modifiers.get(MODIFIER)
        if mod is not None:
            covered = float((self.surface.area * mask[self.surface.triangles].mean(1)).sum())
            mod[DENSITY_IN] = float(self.groom["strands"]) / covered if covered > 0 else 0.0

    def restore(self):
        """Back to the state the object had when this was made (emptied when it had no curves)."""
        if self.previous is None:
            if len(self.obj.data.curves):
                self.obj.data.remove_curves()
            return
        self._write(*self.previous)
