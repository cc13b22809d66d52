"""Install the add-on's zip as a user does and drive every entry point, in a Python with bpy and onnxruntime only.

    python -I tests/blender_zip_driver.py ZIP DECODER.onnx OUT_DIR

Run by tests/test_blender_zip.py with the Blender Python (.venv-blender) from an
empty working folder, BLENDER_USER_RESOURCES set to a fresh folder (the user
extension repository is inside it) and ``-I`` (no script folder, no PYTHONPATH
on sys.path). Before anything else it blocks imports of artcg, torch, trimesh,
PIL and scipy, so neither a checkout nor a stray install can supply a module
the zip should carry.

Steps, in order, each recorded in OUT_DIR/result.json (the first that fails
stops the run and records its error): install the zip with
``bpy.ops.extensions.package_install_files`` (enabled on install), load a
decoder, a missing decoder's report, the panels' draw, Select latent (the
modal operator through invoke/modal with synthetic events: moves, pass-through,
click), the Curves-only and Cards-only builds, cancel, the experiment (2
targets), disable. OUT_DIR/geometry.npz holds the kept hair. The checks are
the test's; this only fails a step when what follows cannot run.
"""

import importlib.abc
import json
import os
import sys
import traceback
from types import SimpleNamespace

BLOCKED = ("artcg", "torch", "trimesh", "PIL", "scipy")


class Blocker(importlib.abc.MetaPathFinder):
    """Refuses the modules a clean Blender lacks, and records who asked (module, importing file:line)."""

    def __init__(self):
        self.attempts = []

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] not in BLOCKED:
            return None
        frame, where = sys._getframe(1), "?"
        while frame is not None:
            if not frame.f_code.co_filename.startswith("<frozen importlib"):
                where = f"{frame.f_code.co_filename}:{frame.f_lineno}"
                break
            frame = frame.f_back
        self.attempts.append([name, where])
        raise ModuleNotFoundError(f"No module named {name!r} (blocked by blender_zip_driver.py: a clean Blender "
                                  "has no such module)", name=name)


def providers(name):
    """sys.path entries that hold a package or module ``name`` (found without importing it)."""
    return [p for p in sys.path if os.path.isfile(os.path.join(p or ".", name, "__init__.py"))
            or os.path.isfile(os.path.join(p or ".", name + ".py"))]


BLOCK = Blocker()
PRELOADED = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
ON_PATH = {name: providers(name) for name in BLOCKED}
sys.meta_path.insert(0, BLOCK)

import bpy  # noqa: E402
import numpy as np  # noqa: E402


class Failed(Exception):
    pass


def event(kind, x=0.0, y=0.0, value="NOTHING"):
    return SimpleNamespace(type=kind, value=value, mouse_region_x=x, mouse_region_y=y)


class Layout:
    """Records what a panel's draw puts in its layout."""

    def __init__(self, items):
        self.items = items

    def column(self, **_):
        return self

    row = box = column

    def operator(self, idname, **_):
        self.items.append(["operator", idname])

    def prop(self, data, name, **_):
        self.items.append(["prop", name])

    def label(self, text="", icon="NONE", **_):
        self.items.append(["label", text, icon])


def main():
    zip_path, decoder, out_dir = (os.path.abspath(a) for a in sys.argv[1:4])
    log_dir = os.path.join(out_dir, "logs")
    out = {"blender": bpy.app.version_string, "cwd": os.getcwd(), "sys_path": sys.path, "preloaded": PRELOADED,
           "on_path": ON_PATH, "steps": [], "failed": None, "error": None}
    st = SimpleNamespace(reports=[])

    def state():
        strands, cards = st.core.hair_objects(bpy.context.scene, create=False)
        return (st.core.get_strands(strands) if strands else None, st.core.get_cards(cards) if cards else None)

    def same(a, b):
        for part_a, part_b in zip(a, b):
            if part_a is None or part_b is None:
                if not (part_a is None and part_b is None):
                    return False
            elif not all(np.array_equal(x, y) for x, y in zip(part_a, part_b)):
                return False
        return True

    def invoke():
        got = sorted(st.op_cls.invoke(st.op, st.ctx, event("NONE")))
        if got != ["RUNNING_MODAL"]:
            raise Failed(f"Select latent's invoke returned {got}, reports {st.reports[-3:]}")
        return got

    def modal(kind, x=0.0, y=0.0, value="NOTHING"):
        return sorted(st.op_cls.modal(st.op, st.ctx, event(kind, x, y, value)))

    def install():
        res_dir = os.path.realpath(os.environ["BLENDER_USER_RESOURCES"])
        repo = next((r for r in bpy.context.preferences.extensions.repos if r.module == "user_default"), None)
        if repo is None or not os.path.realpath(repo.directory).startswith(res_dir + os.sep):
            raise Failed(f"the user repository {repo and repo.directory} is not inside BLENDER_USER_RESOURCES "
                         f"{res_dir}: not installing there")
        got = sorted(bpy.ops.extensions.package_install_files(filepath=zip_path, repo=repo.module,
                                                              enable_on_install=True))
        st.pkg = f"bl_ext.{repo.module}.artcg_hair"
        st.addon = sys.modules.get(st.pkg)
        r = {"op": got, "package": st.pkg, "repo_dir": os.path.realpath(repo.directory), "res_dir": res_dir,
             "enabled": st.pkg in bpy.context.preferences.addons,
             "module_file": os.path.realpath(st.addon.__file__) if st.addon else None,
             "registered": hasattr(bpy.types.Scene, "artcg") and hasattr(bpy.types, "ARTCG_OT_select_latent")}
        if got != ["FINISHED"] or st.addon is None or not r["registered"]:
            raise Failed(f"install and enable: {r}")
        return r

    def load_decoder():
        got = sorted(bpy.ops.artcg.load_decoder(filepath=decoder))  # a report of ERROR raises RuntimeError
        s = bpy.context.scene.artcg
        st.core = sys.modules[st.pkg + ".core"]
        deps = sys.modules[st.pkg + "._deps"]
        st.rt = st.core.load_decoder(s.decoder_path)
        st.image = st.core.manifold_image(st.rt)
        return {"op": got, "status": s.status, "image": [st.image.name, *st.image.size],
                "settings_on_load": [s.width, s.tip, s.profile, s.margin],
                "deps": {k: v.__name__ for k, v in vars(deps).items() if type(v) is type(deps)}}

    def missing_decoder():
        try:
            bpy.ops.artcg.load_decoder(filepath=os.path.join(out_dir, "missing.onnx"))
            return {"report": "no error"}
        except RuntimeError as exc:
            return {"report": str(exc)}
        finally:
            bpy.context.scene.artcg.decoder_path = decoder

    def panel():
        items = []
        for cls in (st.addon.ARTCG_PT_panel, st.addon.ARTCG_PT_panel_3d):
            cls.draw(SimpleNamespace(layout=Layout(items)), bpy.context)
        return {"items": items}

    def select():
        s = bpy.context.scene.artcg
        s.log_dir, s.build = log_dir, "BOTH"
        st.op_cls = st.addon.ARTCG_OT_select_latent
        st.op = SimpleNamespace(report=lambda level, msg: st.reports.append([sorted(level), msg]))
        st.op._end = lambda context: None
        st.ctx = SimpleNamespace(scene=bpy.context.scene, area=None, region=None,
                                 window_manager=SimpleNamespace(modal_handler_add=lambda o: None))
        W, H = st.image.size
        ts = np.linspace(0, 1, 12)
        st.path = np.stack([W * (0.15 + 0.7 * ts), H * (0.5 + 0.3 * np.sin(2 * np.pi * ts))], 1)
        r = {"invoke": invoke(), "moves": [modal("MOUSEMOVE", u, v) for u, v in st.path]}
        latent = st.op.session.last["latent"]
        r["pass_through"] = modal("WHEELUPMOUSE")
        r["confirm"] = modal("LEFTMOUSE", value="PRESS")
        if r["confirm"] != ["FINISHED"]:
            raise Failed(f"the click returned {r['confirm']}, reports {st.reports[-3:]}")
        logs = sorted(os.listdir(log_dir)) if os.path.isdir(log_dir) else []
        r["logs"] = logs
        r["log"] = json.load(open(os.path.join(log_dir, logs[-1]))) if logs else None
        strands, radius = st.core.get_strands(bpy.data.objects[st.core.STRANDS])
        verts, quads, uv_loops = st.core.get_cards(bpy.data.objects[st.core.CARDS])
        cards = bpy.data.objects[st.core.CARDS].data
        r["curves"] = [len(bpy.data.objects[st.core.STRANDS].data.curves),
                       len(bpy.data.objects[st.core.STRANDS].data.points)]
        r["mesh"] = [len(cards.vertices), len(cards.polygons), len(cards.uv_layers),
                     [m.name for m in cards.materials]]
        np.savez(os.path.join(out_dir, "geometry.npz"), latent=latent, strands=strands, radius=radius,
                 vertices=verts, quads=quads, uv_loops=uv_loops, path=st.path)
        st.kept = state()
        return r

    def build_modes():
        s, r = bpy.context.scene.artcg, {}
        W, H = st.image.size
        for build in ("CURVES", "CARDS"):
            s.build = build
            before = state()
            session = st.core.Session.from_context(bpy.context).start()
            session.move(0.3 * W, 0.7 * H)
            after = state()
            r[build] = {"strands_changed": not same(after[:1], before[:1]),
                        "cards_changed": not same(after[1:], before[1:]),
                        "cancel": session.cancel()["state"], "restored": same(state(), before)}
        s.build = "BOTH"
        return r

    def cancel():
        r = {}
        for key in ("ESC", "RIGHTMOUSE"):
            invoke()
            for u, v in st.path[::3]:
                modal("MOUSEMOVE", v, u)
            moved = not same(state(), st.kept)
            r[key] = {"moved": moved, "returned": modal(key, value="PRESS"), "restored": same(state(), st.kept)}
        return r

    def experiment():
        s = bpy.context.scene.artcg
        s.experiment, s.experiment_seed = 2, 5
        before = set(os.listdir(log_dir))
        try:
            invoke()
            shown, steps = [], []
            for k in range(2):
                target = bpy.data.objects.get(st.core.TARGET)
                shown.append({"exists": target is not None,
                              "trial": target["artcg_target_trial"] if target else None,
                              "vertices": len(target.data.vertices) if target else 0, "status": s.status})
                for u, v in st.path[k::4]:
                    modal("MOUSEMOVE", u, v)
                steps.append(modal("LEFTMOUSE", value="PRESS"))
        finally:
            s.experiment = 0
        logs = [json.load(open(os.path.join(log_dir, f))) for f in sorted(set(os.listdir(log_dir)) - before)]
        for rec in logs:
            rec["generative_input"] = np.asarray(rec["generative_input"]).shape
        return {"shown": shown, "steps": steps, "target_left": st.core.TARGET in bpy.data.objects,
                "status": s.status, "targets": st.op.experiment.targets, "logs": logs}

    def disable():
        got = sorted(bpy.ops.preferences.addon_disable(module=st.pkg))
        return {"op": got, "enabled": st.pkg in bpy.context.preferences.addons,
                "scene_property": hasattr(bpy.types.Scene, "artcg"),
                "types_left": [n for n in dir(bpy.types) if n.startswith("ARTCG_")]}

    try:
        for fn in (install, load_decoder, missing_decoder, panel, select, build_modes, cancel, experiment, disable):
            try:
                out[fn.__name__] = fn()
                out["steps"].append(fn.__name__)
            except Exception as exc:  # the step's own error: what a user would see, and where it came from
                out["failed"], out["error"] = fn.__name__, f"{type(exc).__name__}: {exc}"
                out["traceback"] = traceback.format_exc()[-4000:]
                break
    finally:
        out["reports"] = st.reports
        out["blocked_attempts"] = BLOCK.attempts
        out["blocked_loaded"] = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
        with open(os.path.join(out_dir, "result.json"), "w") as f:
            json.dump(out, f, default=lambda o: o.tolist() if hasattr(o, "tolist") else list(o))


if __name__ == "__main__":
    main()
