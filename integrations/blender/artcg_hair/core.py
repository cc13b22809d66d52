"""What the artcg operators do, as plain functions and a Session (testable without a window).

Frames: artcg works Y up (face toward +Z); Blender is Z up. A point (x, y, z)
of artcg is (x, -z, y) in Blender, in the decoder's mesh units (one unit = one
Blender unit).
"""

import json
import os
import tempfile
import time
from datetime import datetime, timezone

import bpy
import numpy as np

from ._deps import activity
from ._deps import cards as cardlib
from ._deps import config as configlib
from ._deps import experiment as explib
from ._deps import files
from ._deps import generate
from ._deps import generator as genlib
from ._deps import runtime as rtlib
from . import head_hair as headlib

COLLECTION = "artcg"
MATERIAL = "artcg hair"
STRANDS = "artcg strands"
CARDS = "artcg cards"
TARGET = "artcg target"  # the experiment's target hair, beside the head
_DECODERS = {}


def to_blender(p):
    """(..., 3) artcg (Y up) -> Blender (Z up)."""
    p = np.asarray(p, np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def from_blender(p):
    """(..., 3) Blender (Z up) -> artcg (Y up)."""
    p = np.asarray(p, np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def load_decoder(path):
    """The decoder at ``path`` (cached); a clear error when it is missing or not an artcg decoder."""
    path = bpy.path.abspath(path) if path else ""
    if not path:
        raise FileNotFoundError("no decoder chosen: use Load decoder and pick a decoder.onnx from export.py")
    if path not in _DECODERS:
        _DECODERS[path] = rtlib.Runtime(path)
    return _DECODERS[path]


def manifold_image(rt):
    """The decoder's manifold image as a Blender image (loaded once)."""
    png = rt.manifold_image_path()
    if not png or not os.path.isfile(png):
        raise FileNotFoundError(f"{rt.path}: its manifold image {png or '(none named)'} is missing; "
                                "re-run export.py, which writes it beside the decoder")
    return bpy.data.images.load(png, check_existing=True)


def show_image(context, image):
    """Show ``image`` in an Image Editor of the current screen, if there is one (not in background mode)."""
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else []):
        if area.type == "IMAGE_EDITOR":
            area.spaces.active.image = image
            return True
    return False


def image_coords(context, event, image):
    """Mouse position -> image coordinates (u, v): pixels from the image's top-left corner.

    In an Image Editor the region's view maps the mouse to image UV (0..1, from
    the bottom-left); elsewhere (scripts, tests) the event's region coordinates
    are taken as image coordinates directly.
    """
    region = getattr(context, "region", None)
    x, y = event.mouse_region_x, event.mouse_region_y
    if region is not None and getattr(context, "area", None) is not None and context.area.type == "IMAGE_EDITOR":
        s, t = region.view2d.region_to_view(x, y)
        w, h = image.size
        return s * w, (1.0 - t) * h
    return float(x), float(y)


def _collection(scene):
    col = bpy.data.collections.get(COLLECTION)
    if col is None:
        col = bpy.data.collections.new(COLLECTION)
    if col.name not in scene.collection.children:
        scene.collection.children.link(col)
    return col


def hair_objects(scene, create=True):
    """The strands (Curves) and cards (Mesh) objects, created on first use."""
    strands, cards = bpy.data.objects.get(STRANDS), bpy.data.objects.get(CARDS)
    if create:
        col = _collection(scene)
        if strands is None:
            strands = bpy.data.objects.new(STRANDS, bpy.data.hair_curves.new(STRANDS))
            col.objects.link(strands)
        if cards is None:
            cards = bpy.data.objects.new(CARDS, bpy.data.meshes.new(CARDS))
            col.objects.link(cards)
    return strands, cards


def set_strands(obj, strands, radius):
    """Guide strands (S, P, 3) artcg frame into a Curves object; ``radius`` (S, P) its taper."""
    curves = obj.data
    S, P, _ = strands.shape
    if len(curves.curves) != S or len(curves.points) != S * P:
        if len(curves.curves):
            curves.remove_curves()
        curves.add_curves([P] * S)
    curves.position_data.foreach_set("vector", to_blender(strands).astype(np.float32).ravel())
    attr = curves.attributes.get("radius") or curves.attributes.new("radius", "FLOAT", "POINT")
    attr.data.foreach_set("value", np.asarray(radius, np.float32).ravel())
    curves.update_tag()


def get_strands(obj):
    """(S, P, 3) artcg frame and (S, P) radius back from the Curves object."""
    curves = obj.data
    S = len(curves.curves)
    if S == 0:
        return np.zeros((0, 0, 3)), np.zeros((0, 0))
    pos = np.empty(len(curves.points) * 3, np.float32)
    curves.position_data.foreach_get("vector", pos)
    rad = np.empty(len(curves.points), np.float32)
    if curves.attributes.get("radius"):
        curves.attributes["radius"].data.foreach_get("value", rad)
    P = len(curves.points) // S
    return from_blender(pos.reshape(S, P, 3)), rad.reshape(S, P)


# the quads each card mesh was last built with: browsing keeps the card count for long stretches, and
# then only positions and UVs change (rebuilding the topology per mouse move cost about a third of it)
_TOPOLOGY = {}


def set_cards(obj, vertices, quads, uv=None, uv_loops=None, colors=None):
    """Card mesh (artcg frame) into a Mesh object, with a UV map (per vertex ``uv`` or per loop ``uv_loops``)
    and, given ``colors`` (V, 4) RGBA, the vertex colours (darker roots, the base cap's soft edge) as the
    colour attribute ``COLOR_0`` the hair material reads.

    Written through the mesh's attributes (``position``, ``.corner_vert``, the UV map's and the colour
    attribute's ``foreach_set``): their arrays are copied whole, where ``vertices.foreach_set("co")``,
    ``loops.foreach_set("vertex_index")`` and ``uv_layers[0].data.foreach_set("uv")`` go element by
    element (on 16,000 vertices and 8,400 quads, 1.3, 3.0 and 1.4 ms against 0.02 ms each in Blender 5.0)."""
    mesh = obj.data
    V, F = len(vertices), len(quads)
    quads = np.asarray(quads, np.int32)
    if uv_loops is None and F:
        uv_loops = np.asarray(uv, np.float32)[quads.ravel()]
    last = _TOPOLOGY.get(mesh.as_pointer())
    same = (F and last is not None and last.shape == quads.shape and len(mesh.vertices) == V
            and len(mesh.polygons) == F and len(mesh.loops) == 4 * F and len(mesh.uv_layers)
            and np.array_equal(last, quads))
    if not same:
        _TOPOLOGY[mesh.as_pointer()] = quads.copy()
        mesh.clear_geometry()
        mesh.vertices.add(V)
        mesh.loops.add(4 * F)
        corner = mesh.attributes.get(".corner_vert")
        if corner is not None:
            corner.data.foreach_set("value", quads.ravel())
        else:  # (a Blender that names it otherwise: the per-element path)
            mesh.loops.foreach_set("vertex_index", quads.ravel())
        mesh.polygons.add(F)
        mesh.polygons.foreach_set("loop_start", np.arange(F, dtype=np.int32) * 4)
        if F:
            mesh.uv_layers.new(name="UVMap")
    mesh.attributes["position"].data.foreach_set("vector", to_blender(vertices).astype(np.float32).ravel())
    if F:
        mesh.attributes[mesh.uv_layers[0].name].data.foreach_set("vector", np.asarray(uv_loops, np.float32).ravel())
    if colors is not None and V:
        attr = mesh.color_attributes.get(COLOR_ATTRIBUTE)
        if attr is None or attr.domain != "POINT" or attr.data_type != "FLOAT_COLOR":
            if attr is not None:
                mesh.color_attributes.remove(attr)
            attr = mesh.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
        attr.data.foreach_set("color", np.asarray(colors, np.float32).ravel())
    mesh.update()


COLOR_ATTRIBUTE = "COLOR_0"


def get_cards(obj):
    """(vertices (V, 3) artcg frame, quads (F, 4), uv per loop (4F, 2)) of the card mesh."""
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    idx = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", idx)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    if mesh.uv_layers:
        mesh.uv_layers[0].data.foreach_get("uv", uv)
    return from_blender(co.reshape(-1, 3)), idx.reshape(-1, 4), uv.reshape(-1, 2)


def snapshot(scene):
    """The hair objects' current geometry, to restore on cancel (None parts: the object did not exist)."""
    strands, cards = hair_objects(scene, create=False)
    return {"strands": get_strands(strands) if strands else None, "cards": get_cards(cards) if cards else None}


def _remove(obj, datablocks):
    data = obj.data
    bpy.data.objects.remove(obj)
    datablocks.remove(data)


def restore(scene, snap):
    """Put the hair objects back as ``snapshot`` found them (removing ones that did not exist)."""
    strands, cards = hair_objects(scene, create=False)
    if strands is not None:
        if snap["strands"] is None:
            _remove(strands, bpy.data.hair_curves)
        elif len(snap["strands"][0]):
            set_strands(strands, *snap["strands"])
        elif len(strands.data.curves):
            strands.data.remove_curves()
    if cards is not None:
        if snap["cards"] is None:
            _remove(cards, bpy.data.meshes)
        else:
            v, q, uv_loops = snap["cards"]
            set_cards(cards, v, q, uv_loops=uv_loops)


def write_log(folder, record):
    """One selection's activity record (artcg.hosts.activity) as JSON, written atomically; returns its path."""
    folder = bpy.path.abspath(folder) if folder.startswith("//") else folder
    os.makedirs(folder, exist_ok=True)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
    path = os.path.join(folder, f"artcg-selection-{stamp}.json")
    files.atomic_write(path, lambda f: f.write(json.dumps(record).encode()), ".json")
    return path


def decoder_config(rt):
    """The decoder's config completed with artcg's defaults: the add-on has none of its own."""
    return configlib.resolved(rt.meta.get("config"))


def hair_material(rt, cfg):
    """The card material: the hair texture export.py wrote beside the decoder, into a Principled BSDF
    (colour and alpha), alpha clipped (MASK) or blended (BLEND), double-sided, the config's roughness."""
    c = cfg["cards"]
    mat = bpy.data.materials.get(MATERIAL) or bpy.data.materials.new(MATERIAL)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = float(c["roughness"])
    bsdf.inputs["Metallic"].default_value = 0.0
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    if "Anisotropic" in bsdf.inputs and float(c.get("anisotropy", 0.0)) > 0:
        # anisotropic specular along the strands: the UV tangent runs across a card (u), so turned a quarter
        bsdf.inputs["Anisotropic"].default_value = float(c["anisotropy"])
        bsdf.inputs["Anisotropic Rotation"].default_value = 0.25
        tangent = nodes.new("ShaderNodeTangent")
        tangent.direction_type = "UV_MAP"
        links.new(tangent.outputs["Tangent"], bsdf.inputs["Tangent"])
    path = rt.hair_texture_path()
    if path and os.path.isfile(path):
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = bpy.data.images.load(path, check_existing=True)
        # vertex colours (COLOR_0: darker roots, the cap's soft edge in alpha) times the atlas
        vcol = nodes.new("ShaderNodeVertexColor")
        vcol.layer_name = COLOR_ATTRIBUTE
        mix = nodes.new("ShaderNodeVectorMath")
        mix.operation = "MULTIPLY"
        links.new(tex.outputs["Color"], mix.inputs[0])
        links.new(vcol.outputs["Color"], mix.inputs[1])
        links.new(mix.outputs["Vector"], bsdf.inputs["Base Color"])
        times = nodes.new("ShaderNodeMath")
        times.operation = "MULTIPLY"
        links.new(tex.outputs["Alpha"], times.inputs[0])
        links.new(vcol.outputs["Alpha"], times.inputs[1])
        alpha = times.outputs[0]
        if c["alpha_mode"] == "MASK":  # alpha test at the cutoff, as glTF's MASK
            cut = nodes.new("ShaderNodeMath")
            cut.operation = "GREATER_THAN"
            cut.inputs[1].default_value = float(c["alpha_cutoff"])
            links.new(alpha, cut.inputs[0])
            alpha = cut.outputs[0]
        links.new(alpha, bsdf.inputs["Alpha"])
    mat.use_backface_culling = False
    if hasattr(mat, "surface_render_method"):  # Blender 4.2+
        mat.surface_render_method = "DITHERED" if c["alpha_mode"] == "MASK" else "BLENDED"
    else:
        mat.blend_method = "CLIP" if c["alpha_mode"] == "MASK" else "BLEND"
    return mat


class Session:
    """One latent selection: start, follow the cursor, then confirm or cancel.

    Parameters come from the scene's ``artcg`` settings (see ``from_context``).
    """

    def __init__(self, scene, rt, image, threshold=0.0, width=None, tip=None, profile=None, build="BOTH",
                 margin=None, log_dir="", head=None):
        self.scene, self.rt, self.image, self.head = scene, rt, image, head
        self.threshold, self.build, self.log_dir = threshold, build, log_dir
        # the decoder's config, with the panel's card and margin settings over it (None: the config's)
        self.cfg = decoder_config(rt)
        for key, value in (("width", width), ("tip", tip), ("profile", profile)):
            if value is not None:
                self.cfg["cards"][key] = value
        if margin is not None:
            self.cfg["generate"]["margin"] = margin
        self.generator = genlib.Generator(rt, self.cfg)  # the hair every host makes, with the panel's settings
        self.material = hair_material(rt, self.cfg)
        self.last = None
        self.target = None  # an experiment's trial: {"trial", "latent", "pixel", "session"}

    @classmethod
    def from_context(cls, context):
        s = context.scene.artcg
        rt = load_decoder(s.decoder_path)
        return cls(context.scene, rt, manifold_image(rt), s.threshold, s.width, s.tip, s.profile, s.build,
                   s.margin, s.log_dir, head=s.head)

    def start(self):
        self.t0 = time.perf_counter()
        self.started = datetime.now(timezone.utc).isoformat()
        self.path = []
        self.updates = 0
        self.update_seconds = 0.0
        self.previous = snapshot(self.scene)
        # with a head: the guides also as a hair Curves object on it, for Blender's hair tools (head_hair.py)
        self.head_hair = None if self.head is None else headlib.HeadHair(
            _collection(self.scene), self.head, self.cfg["groom"], self.rt.scalp_radius,
            self.cfg["repair"]["min_length"])
        return self

    def rate(self):
        """Decode + rebuild updates per second so far."""
        return self.updates / self.update_seconds if self.update_seconds else 0.0

    def move(self, u, v):
        """Decode the latent point under image coordinates (u, v) and rebuild the hair; returns the likelihood."""
        t = time.perf_counter()
        w, h = self.image.size
        u, v = min(max(u, 0.0), w), min(max(v, 0.0), h)
        latent = self.rt.pixel_to_latent(u, v)
        # every point is shown; the threshold decides only what confirm keeps
        if self.build == "CURVES":
            hair = self.generator.strands(latent, min_likelihood=0.0)
        else:
            hair = self.generator.cards(latent, min_likelihood=0.0)
        repaired, cards, c, r = hair.strands, hair.cards, self.cfg["cards"], self.rt.scalp_radius
        strand_obj, card_obj = hair_objects(self.scene)
        if self.build in ("CURVES", "BOTH"):
            vv = cardlib.arclength_fraction(repaired)
            set_strands(strand_obj, repaired, 0.5 * c["width"] * r * cardlib.taper(vv, c["profile"], c["tip"]))
        if self.build in ("CARDS", "BOTH"):
            set_cards(card_obj, cards.vertices, cards.quads, cards.uv, colors=cards.colors)
            if card_obj.data.materials[:] != [self.material]:
                card_obj.data.materials.clear()
                card_obj.data.materials.append(self.material)
        if self.head_hair is not None:
            self.head_hair.update(repaired, to_blender)
        self.path.append([float(u), float(v)])
        self.last = {"latent": latent, "likelihood": hair.likelihood, "variance": hair.variance,
                     "plausibility": hair.plausibility, "strands": repaired, "repair": hair.repair, "cards": cards}
        self.updates += 1
        self.update_seconds += time.perf_counter() - t
        return self.last["likelihood"]

    def _restore(self):
        restore(self.scene, self.previous)
        if self.head_hair is not None:
            self.head_hair.restore()

    def cancel(self):
        self._restore()
        return {"state": "cancelled"}

    def confirm(self):
        """Keep the current hair and log the selection; below the threshold it is marked and not kept."""
        if self.last is None:
            return self.cancel()
        lik = self.last["likelihood"]
        if lik < self.threshold and self.target is None:  # a trial keeps whatever the participant chose
            self._restore()
            self.scene.artcg.status = f"not kept: likelihood {lik:.3f} below the threshold {self.threshold:.3f}"
            return {"state": "rejected", "likelihood": lik}
        record = activity.record(
            host="blender", model=os.path.basename(os.path.dirname(os.path.abspath(self.rt.path))),
            model_file=os.path.basename(self.rt.path), started=self.started, seconds=time.perf_counter() - self.t0,
            cursor_path=self.path, pixel=self.path[-1] if self.path else self.rt.latent_to_pixel(self.last["latent"]),
            latent=self.last["latent"], likelihood=lik, variance=self.last["variance"],
            strands=self.last["strands"], **({} if self.target is None else {
                "target_latent": self.target["latent"], "target_pixel": self.target["pixel"],
                "session": self.target["session"], "trial": self.target["trial"]}))
        record["host_stats"] = {"updates": self.updates, "updates_per_second": self.rate()}
        log = write_log(self.log_dir or os.path.join(tempfile.gettempdir(), "artcg_logs"), record)
        for obj in hair_objects(self.scene, create=False):
            if obj is not None:
                obj["artcg_latent"] = record["latent"]
                obj["artcg_likelihood"] = lik
        self.scene.artcg.status = f"kept: likelihood {lik:.3f}"
        return {"state": "kept", "likelihood": lik, "log": log}


class Experiment:
    """The latent application experiment in Blender (dissertation section 4.2, as ``artcg serve --experiment``).

    The targets are chosen as the browser's are (:func:`artcg.hosts.experiment.choose_targets`); each is shown
    as hair cards 3 scalp radii to the side of the live hair (the ``TARGET`` object), and each search
    is one :class:`Session` whose confirm logs a trial.
    """

    def __init__(self, scene, rt, n, seed=0):
        self.scene, self.rt = scene, rt
        self.targets = explib.choose_targets(generate.Source(rt.path), n, seed)
        self.session = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S") + f"-blender-s{seed}"
        self.trial = 0

    @property
    def target(self):
        return dict(self.targets[self.trial], session=self.session)

    def show(self, generator, material=None):
        """Build the current target's hair beside the live hair, by the live hair's generator."""
        rt, t = self.rt, self.targets[self.trial]
        cards = generator.cards(t["latent"], min_likelihood=0.0).cards
        obj = bpy.data.objects.get(TARGET)
        if obj is None:
            obj = bpy.data.objects.new(TARGET, bpy.data.meshes.new(TARGET))
            _collection(self.scene).objects.link(obj)
        offset = np.array([3.0 * rt.scalp_radius, 0.0, 0.0])  # to the side, in artcg's frame
        set_cards(obj, cards.vertices + offset, cards.quads, cards.uv, colors=cards.colors)
        if material is not None and obj.data.materials[:] != [material]:
            obj.data.materials.clear()
            obj.data.materials.append(material)
        obj["artcg_target_trial"] = t["trial"]
        return obj

    def advance(self):
        """The next target; False when the last one was done."""
        self.trial += 1
        return self.trial < len(self.targets)

    def finish(self):
        """Remove the target hair."""
        obj = bpy.data.objects.get(TARGET)
        if obj is not None:
            _remove(obj, bpy.data.meshes)

