"""Drive the artcg Blender add-on inside a Python that has bpy (Blender as a module).

    python tests/blender_driver.py DECODER.onnx OUT_DIR [--moves N]

Run by tests/test_blender.py and benchmarks/blender.py with the Blender Python
(.venv-blender). Registers the add-on, loads the decoder, drives the latent
selection through the operator's invoke/modal with synthetic events (and the
Session functions they call), confirms, cancels, checks the threshold, then
unregisters. Writes OUT_DIR/result.json and OUT_DIR/geometry.npz.
"""

import json
import os
import sys
import time
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [os.path.join(ROOT, "integrations", "blender"), ROOT]

import bpy  # noqa: E402
import numpy as np  # noqa: E402


def state(core):
    strands, cards = core.hair_objects(bpy.context.scene, create=False)
    return (core.get_strands(strands) if strands else None, core.get_cards(cards) if cards else None)


def same(a, b):
    """Two ``state`` results hold identical arrays."""
    for part_a, part_b in zip(a, b):
        if part_a is None or part_b is None:
            if not (part_a is None and part_b is None):
                return False
            continue
        if not all(np.array_equal(x, y) for x, y in zip(part_a, part_b)):
            return False
    return True


def event(kind, x=0.0, y=0.0, value="NOTHING"):
    return SimpleNamespace(type=kind, value=value, mouse_region_x=x, mouse_region_y=y)


def main():
    decoder, out_dir = sys.argv[1], sys.argv[2]
    moves = int(sys.argv[sys.argv.index("--moves") + 1]) if "--moves" in sys.argv else 40
    log_dir = os.path.join(out_dir, "logs")
    out = {"blender": bpy.app.version_string, "torch_loaded": None}

    import artcg_hair
    artcg_hair.register()
    out["registered"] = "ARTCG_OT_select_latent" in dir(bpy.types) and hasattr(bpy.types.Scene, "artcg")
    scene = bpy.context.scene
    settings = scene.artcg

    # a missing model: a clear report, no traceback
    try:
        bpy.ops.artcg.load_decoder(filepath=os.path.join(out_dir, "missing.onnx"))
        out["missing_model"] = "no error"
    except RuntimeError as exc:
        out["missing_model"] = str(exc)
    out["load"] = sorted(bpy.ops.artcg.load_decoder(filepath=decoder))
    from artcg_hair import core
    rt = core.load_decoder(settings.decoder_path)
    image = core.manifold_image(rt)
    W, H = image.size
    out["image"] = [image.name, W, H]
    settings.log_dir = log_dir
    out["settings_on_load"] = [settings.width, settings.tip, settings.profile, settings.margin]
    settings.width, settings.tip = 0.12, 0.3

    # the operator itself, through invoke and modal with synthetic events (no window in background mode)
    op_cls = artcg_hair.ARTCG_OT_select_latent
    reports = []
    op = SimpleNamespace(report=lambda level, msg: reports.append((sorted(level), msg)))
    op._end = lambda context: None
    ctx = SimpleNamespace(scene=scene, area=None, region=None,
                          window_manager=SimpleNamespace(modal_handler_add=lambda o: None))
    out["invoke"] = sorted(op_cls.invoke(op, ctx, event("NONE")))
    ts = np.linspace(0, 1, moves)
    path = np.stack([W * (0.15 + 0.7 * ts), H * (0.5 + 0.3 * np.sin(2 * np.pi * ts))], 1)
    times = []
    for u, v in path:
        t0 = time.perf_counter()
        op_cls.modal(op, ctx, event("MOUSEMOVE", u, v))
        times.append(time.perf_counter() - t0)
    out["update_ms_median"] = float(np.median(times) * 1e3)
    out["updates_per_second"] = 1.0 / float(np.median(times))
    strands, radius = core.get_strands(bpy.data.objects[core.STRANDS])
    verts, quads, uv_loops = core.get_cards(bpy.data.objects[core.CARDS])
    last_latent = op.session.last["latent"]
    out["pass_through"] = sorted(op_cls.modal(op, ctx, event("WHEELUPMOUSE")))
    out["confirm"] = sorted(op_cls.modal(op, ctx, event("LEFTMOUSE", value="PRESS")))
    out["reports"] = reports
    logs = sorted(os.listdir(log_dir)) if os.path.isdir(log_dir) else []
    out["logs"] = logs
    out["log"] = json.load(open(os.path.join(log_dir, logs[-1]))) if logs else None
    card_obj = bpy.data.objects[core.CARDS]
    mat = card_obj.data.materials[0] if card_obj.data.materials else None
    if mat is not None:
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")

        def upstream(socket):
            seen, todo = [], [link.from_node for link in socket.links]
            while todo:
                node = todo.pop()
                seen.append(node.type if node.type != "TEX_IMAGE" else f"TEX_IMAGE:{node.image.name}")
                todo += [link.from_node for sk in node.inputs for link in sk.links]
            return seen
        out["material"] = {"name": mat.name, "base_color_from": upstream(bsdf.inputs["Base Color"]),
                           "alpha_from": upstream(bsdf.inputs["Alpha"]),
                           "render_method": getattr(mat, "surface_render_method", None),
                           "backface_culling": mat.use_backface_culling,
                           "roughness": bsdf.inputs["Roughness"].default_value,
                           "anisotropic": bsdf.inputs["Anisotropic"].default_value,
                           "tangent_from": upstream(bsdf.inputs["Tangent"]),
                           "color_attributes": [a.name for a in card_obj.data.color_attributes]}
    np.savez(os.path.join(out_dir, "geometry.npz"), latent=last_latent, strands=strands, radius=radius,
             vertices=verts, quads=quads, uv_loops=uv_loops, path=path)

    # cancel restores the kept hair
    kept = state(core)
    out["esc"] = []
    for key in ("ESC", "RIGHTMOUSE"):
        out[key] = sorted(op_cls.invoke(op, ctx, event("NONE")))
        for u, v in path[::7]:
            op_cls.modal(op, ctx, event("MOUSEMOVE", v, u))
        moved = not same(state(core), kept)
        out["esc"].append([key, moved, sorted(op_cls.modal(op, ctx, event(key, value="PRESS"))), same(state(core), kept)])

    # below the threshold: marked, not kept, no log
    settings.threshold = 0.999
    op_cls.invoke(op, ctx, event("NONE"))
    op_cls.modal(op, ctx, event("MOUSEMOVE", 0, 0))  # a corner of the window: far from the data
    out["low_likelihood"] = op.session.last["likelihood"]
    out["threshold_confirm"] = sorted(op_cls.modal(op, ctx, event("LEFTMOUSE", value="PRESS")))
    out["threshold_restored"] = same(state(core), kept)
    out["threshold_status"] = settings.status
    out["logs_after"] = len(os.listdir(log_dir))

    # a session with the cards only, then the panel draws without error
    settings.threshold, settings.build = 0.0, "CARDS"
    s = core.Session.from_context(bpy.context).start()
    s.move(W / 2, H / 2)
    out["cards_only_cancel"] = s.cancel()["state"]

    # the experiment: 2 targets shown beside the hair in turn, one search and click each, logged as trials
    settings.build, settings.experiment, settings.experiment_seed = "BOTH", 2, 5
    before = set(os.listdir(log_dir))
    out["experiment_invoke"] = sorted(op_cls.invoke(op, ctx, event("NONE")))
    shown, steps = [], []
    for k in range(2):
        target = bpy.data.objects.get(core.TARGET)
        shown.append({"exists": target is not None, "trial": target["artcg_target_trial"] if target else None,
                      "vertices": len(target.data.vertices) if target else 0, "status": settings.status})
        for u, v in path[k::9]:
            op_cls.modal(op, ctx, event("MOUSEMOVE", u, v))
        steps.append(sorted(op_cls.modal(op, ctx, event("LEFTMOUSE", value="PRESS"))))
    out["experiment"] = {"shown": shown, "steps": steps, "target_left": core.TARGET in bpy.data.objects,
                         "status": settings.status, "targets": op.experiment.targets,
                         "logs": [json.load(open(os.path.join(log_dir, f)))
                                  for f in sorted(set(os.listdir(log_dir)) - before)]}
    for rec in out["experiment"]["logs"]:
        rec["generative_input"] = None
    settings.experiment = 0
    out["torch_loaded"] = "torch" in sys.modules

    artcg_hair.unregister()
    out["unregistered"] = not hasattr(bpy.types.Scene, "artcg") and not any(
        name.startswith("ARTCG_") for name in dir(bpy.types))
    with open(os.path.join(out_dir, "result.json"), "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
