"""artcg hair: browse a learned hairstyle space in Blender and build guide strands and hair cards.

Load a decoder.onnx (from artcg's export.py): its manifold image opens in the
Image Editor. Select latent runs a modal operator: move the mouse over the
image and the hair follows (decode with onnxruntime, scalp repair, cards);
left click keeps it and writes the activity log, Esc or right click restores
what was there before. Needs numpy and onnxruntime only.
"""

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

bl_info = {  # legacy add-on installs (Blender < 4.2); extensions read blender_manifest.toml
    "name": "artcg hair", "blender": (4, 2, 0), "category": "Object", "version": (0, 1, 0),
    "description": "Browse a learned hairstyle space with the mouse and build hair cards",
}


def _core():
    from . import core  # imported late: a missing onnxruntime becomes a report, not a failed register
    return core


class ArtcgSettings(bpy.types.PropertyGroup):
    decoder_path: StringProperty(name="Decoder", subtype="FILE_PATH", description="decoder.onnx from export.py")
    threshold: FloatProperty(name="Likelihood threshold", min=0.0, max=1.0, default=0.0,
                             description="A selection below this normalised likelihood is marked and not kept")
    width: FloatProperty(name="Card width", min=0.0, default=0.15, description="Card width at the root, scalp radii")
    tip: FloatProperty(name="Taper", min=0.0, max=1.0, default=0.25, description="Tip width / root width")
    profile: EnumProperty(name="Profile", items=[("linear", "Linear", ""), ("quadratic", "Quadratic", ""),
                                                 ("constant", "Constant", "")], default="linear")
    build: EnumProperty(name="Build", items=[("CURVES", "Curves", "Guide strands as a Curves object"),
                                             ("CARDS", "Cards", "Hair-card mesh"), ("BOTH", "Both", "")],
                        default="BOTH")
    head: PointerProperty(name="Head", type=bpy.types.Object, poll=lambda self, obj: obj.type == "MESH",
                          description="The reference head mesh (as the hair's frame puts it): the guides are also "
                                      "built as a hair Curves object on it, with Interpolate Hair Curves")
    margin: FloatProperty(name="Scalp margin", min=0.0, default=0.02, description="Scalp repair margin, radii")
    log_dir: StringProperty(name="Log folder", subtype="DIR_PATH", default="//artcg_logs",
                            description="One JSON activity log per kept selection")
    experiment: IntProperty(name="Experiment targets", min=0, max=50, default=0,
                            description="Select latent runs the latent application experiment: this many target "
                                        "hairstyles to find, one after another (0: a plain selection)")
    experiment_seed: IntProperty(name="Experiment seed", min=0, default=0, description="The choice of targets")
    status: StringProperty(name="Status", default="")


class ARTCG_OT_load_decoder(bpy.types.Operator, ImportHelper):
    """Load an artcg decoder.onnx and show its manifold image"""
    bl_idname = "artcg.load_decoder"
    bl_label = "Load decoder"
    filename_ext = ".onnx"
    filter_glob: StringProperty(default="*.onnx", options={"HIDDEN"})

    def execute(self, context):
        settings = context.scene.artcg
        try:
            core = _core()
            rt = core.load_decoder(self.filepath)
            image = core.manifold_image(rt)
        except (ImportError, FileNotFoundError, ValueError) as exc:
            self.report({"ERROR"}, f"artcg: {exc}")
            return {"CANCELLED"}
        settings.decoder_path = self.filepath
        # the panel starts from the decoder's config (cards and scalp margin), not defaults of its own
        cfg = core.decoder_config(rt)
        settings.width, settings.tip = cfg["cards"]["width"], cfg["cards"]["tip"]
        settings.profile, settings.margin = cfg["cards"]["profile"], cfg["generate"]["margin"]
        core.show_image(context, image)
        settings.status = f"loaded {rt.meta['kernel']} model, {rt.latent_dim}-D, {len(rt.names)} styles"
        self.report({"INFO"}, settings.status)
        return {"FINISHED"}


def _show_target(op, context):
    """An experiment's current target: shown beside the hair, and the trial the operator's session logs."""
    e = op.experiment
    op.session.target = e.target
    e.show(op.session.generator, op.session.material)
    context.scene.artcg.status = (f"experiment: target {e.trial + 1} of {len(e.targets)} (beside the hair): "
                                  "find it on the manifold and click")


class ARTCG_OT_select_latent(bpy.types.Operator):
    """Move over the manifold image to generate hair; click to keep, Esc or right click to cancel"""
    bl_idname = "artcg.select_latent"
    bl_label = "Select latent"
    bl_options = {"REGISTER", "UNDO"}

    def invoke(self, context, event):
        settings = context.scene.artcg
        try:
            self.session = _core().Session.from_context(context).start()
            self.experiment = None
            if settings.experiment:  # the targets, and the first one shown beside the hair
                self.experiment = _core().Experiment(context.scene, self.session.rt, settings.experiment,
                                                     settings.experiment_seed)
                _show_target(self, context)
        except (ImportError, FileNotFoundError, ValueError) as exc:
            self.report({"ERROR"}, f"artcg: {exc}")
            return {"CANCELLED"}
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        s = self.session
        if event.type == "MOUSEMOVE":
            u, v = _core().image_coords(context, event, s.image)
            lik = s.move(u, v)
            mark = "  BELOW THRESHOLD" if lik < s.threshold and self.experiment is None else ""
            held = s.last["plausibility"] < 1.0  # NaN (an older decoder) says nothing
            mark += f"  {1.0 - s.last['plausibility']:.0%} OF STRANDS HELD TO THE TRAINING BOUNDS" if held else ""
            e = self.experiment
            trial = f"target {e.trial + 1} of {len(e.targets)}  |  " if e is not None else ""
            if context.area:
                context.area.header_text_set(f"artcg: {trial}likelihood {lik:.3f}{mark}  |  "
                                             f"{s.rate():.1f} updates/s  |  click: keep, Esc / right click: cancel")
            return {"RUNNING_MODAL"}
        if event.type == "LEFTMOUSE" and event.value == "PRESS" and self.experiment is not None:
            result = s.confirm()  # a trial: logged whatever its likelihood
            if self.experiment.advance():
                self.session = _core().Session.from_context(context).start()
                _show_target(self, context)
                return {"RUNNING_MODAL"}
            self.experiment.finish()
            self._end(context)
            context.scene.artcg.status = (f"experiment done: {len(self.experiment.targets)} targets, "
                                          f"last log {result['log']}")
            self.report({"INFO"}, f"artcg: {context.scene.artcg.status}")
            return {"FINISHED"}
        if event.type == "LEFTMOUSE" and event.value == "PRESS":
            result = s.confirm()
            self._end(context)
            if result["state"] == "kept":
                self.report({"INFO"}, f"artcg: kept (likelihood {result['likelihood']:.3f}), log {result['log']}")
                return {"FINISHED"}
            self.report({"WARNING"}, f"artcg: {context.scene.artcg.status}")
            return {"CANCELLED"}
        if event.type in {"RIGHTMOUSE", "ESC"}:
            s.cancel()
            if self.experiment is not None:  # the trials already chosen stay logged
                self.experiment.finish()
            self._end(context)
            return {"CANCELLED"}
        return {"PASS_THROUGH"}  # zoom and pan the image meanwhile

    def _end(self, context):
        if context.area:
            context.area.header_text_set(None)


class ARTCG_PT_panel(bpy.types.Panel):
    bl_label = "artcg hair"
    bl_space_type = "IMAGE_EDITOR"
    bl_region_type = "UI"
    bl_category = "artcg"

    def draw(self, context):
        s = context.scene.artcg
        col = self.layout.column()
        col.operator(ARTCG_OT_load_decoder.bl_idname, icon="FILE_FOLDER")
        col.prop(s, "decoder_path")
        try:
            rt = _core().load_decoder(s.decoder_path) if s.decoder_path else None
        except Exception as exc:  # draw must never raise: show what is wrong
            col.label(text=f"{exc}", icon="ERROR")
            rt = None
        if rt is not None:
            box = col.box()
            box.label(text=f"kernel {rt.meta['kernel']}, latent {rt.latent_dim}-D")
            box.label(text=f"{len(rt.names)} training styles, {rt.shape[0]} roots x {rt.shape[1]} points")
            box.label(text=f"scalp radius {rt.scalp_radius:.4g}, artcg {rt.meta['artcg_version']}")
        for prop in ("threshold", "width", "tip", "profile", "build", "head", "margin", "log_dir", "experiment",
                     "experiment_seed"):
            col.prop(s, prop)
        col.operator(ARTCG_OT_select_latent.bl_idname, icon="MOUSE_MOVE")
        if s.status:
            col.label(text=s.status)


class ARTCG_PT_panel_3d(ARTCG_PT_panel):
    bl_space_type = "VIEW_3D"
    bl_idname = "ARTCG_PT_panel_3d"


CLASSES = (ArtcgSettings, ARTCG_OT_load_decoder, ARTCG_OT_select_latent, ARTCG_PT_panel, ARTCG_PT_panel_3d)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.artcg = PointerProperty(type=ArtcgSettings)


def unregister():
    del bpy.types.Scene.artcg
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    try:
        from . import core
        core._DECODERS.clear()
    except ImportError:
        pass
