"""Drive the add-on's hair curves on the head (issue 32) inside a Python with bpy (Blender as a module).

    python tests/blender_head_hair_driver.py DECODER.onnx HEAD.obj OUT_DIR [--moves N]

Run by tests/test_blender_head_hair.py and benchmarks/blender_head_hair.py with the Blender Python
(.venv-blender). Registers the add-on, loads the decoder, imports the head OBJ (Y up, as artcg's frame)
and sets it as the panel's head, then runs a Session (what Select latent runs) over N points of the
manifold image; records the hair Curves object, its modifier's evaluation and the update times. Writes
OUT_DIR/result.json and OUT_DIR/head_hair.npz.
"""

import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [os.path.join(ROOT, "integrations", "blender"), ROOT]

import bpy  # noqa: E402
import numpy as np  # noqa: E402


def evaluated(obj):
    """(curves, points) of the object as the depsgraph evaluates it (its modifiers applied), and the seconds."""
    t = time.perf_counter()
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ev = obj.evaluated_get(dg)
    n = (len(ev.data.curves), len(ev.data.points))
    return n, time.perf_counter() - t


def main():
    decoder, head_path, out_dir = sys.argv[1], sys.argv[2], sys.argv[3]
    moves = int(sys.argv[sys.argv.index("--moves") + 1]) if "--moves" in sys.argv else 12
    out = {"blender": bpy.app.version_string}
    import artcg_hair
    artcg_hair.register()
    scene = bpy.context.scene
    settings = scene.artcg
    out["load"] = sorted(bpy.ops.artcg.load_decoder(filepath=decoder))
    from artcg_hair import core, head_hair

    before = set(bpy.data.objects)
    bpy.ops.wm.obj_import(filepath=head_path, forward_axis="NEGATIVE_Z", up_axis="Y")  # Y up -> Blender's Z up
    head = next(o for o in bpy.data.objects if o not in before)
    out["head_uv_before"] = [layer.name for layer in head.data.uv_layers]
    settings.head, settings.build = head, "CURVES"
    rt = core.load_decoder(settings.decoder_path)
    W, H = core.manifold_image(rt).size
    s = core.Session.from_context(bpy.context).start()
    hh = s.head_hair
    obj = hh.obj
    out["head_uv_after"] = [layer.name for layer in head.data.uv_layers]
    out["head_artcg_uv"] = head.get("artcg_uv")
    ts = np.linspace(0, 1, moves)
    path = np.stack([W * (0.2 + 0.6 * ts), H * (0.5 + 0.25 * np.sin(2 * np.pi * ts))], 1)

    s.move(*path[0])
    first = {"pointer": obj.as_pointer(), "data": obj.data.as_pointer(),
             "modifiers": [(m.name, m.type, m.node_group.name if m.node_group else None) for m in obj.modifiers]}
    (curves0, points0), _ = evaluated(obj)
    positions0, radius0, uv0 = hh.state()
    latent0 = s.last["latent"]
    out["surface"] = obj.data.surface.name if obj.data.surface else None
    out["surface_uv_map"] = obj.data.surface_uv_map
    out["curves"], out["evaluated"] = [len(obj.data.curves), len(obj.data.points)], [curves0, points0]
    out["density"] = float(obj.modifiers[head_hair.MODIFIER][head_hair.DENSITY_IN])
    mod = obj.modifiers[head_hair.MODIFIER]
    out["modifier_surface"] = mod[head_hair.SURFACE].name
    out["attributes"] = {a.name: [a.domain, a.data_type] for a in obj.data.attributes}

    # the rest of the path: each move is the add-on's update; the modifier's evaluation timed apart
    move_s, head_s, eval_s = [], [], []
    for u, v in path[1:]:
        t = time.perf_counter()
        s.move(u, v)
        move_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        hh.update(s.last["strands"], core.to_blender)
        head_s.append(time.perf_counter() - t)
        (c, _), e = evaluated(obj)
        eval_s.append(e)
    out["after"] = {"pointer": obj.as_pointer(), "data": obj.data.as_pointer(),
                    "modifiers": [(m.name, m.type, m.node_group.name if m.node_group else None) for m in obj.modifiers],
                    "objects": sorted(o.name for o in bpy.data.objects), "evaluated": c}
    out["first"] = first
    out["move_ms_median"] = float(np.median(move_s) * 1e3)
    out["head_update_ms_median"] = float(np.median(head_s) * 1e3)
    out["evaluate_ms_median"] = float(np.median(eval_s) * 1e3)
    positions1, radius1, uv1 = hh.state()
    latent1 = s.last["latent"]

    # the head as Blender holds it: world vertices, triangles, their loop UVs (the test computes the UVs itself)
    surf = head_hair.Surface(head, hh.uv_map)
    np.savez(os.path.join(out_dir, "head_hair.npz"), positions0=positions0, radius0=radius0, uv0=uv0,
             latent0=latent0, positions1=positions1, radius1=radius1, uv1=uv1, latent1=latent1,
             head_vertices=surf.vertices, head_triangles=surf.triangles, head_uv=surf.uv,
             density_mask=np.array([d.value for d in head.data.attributes[head_hair.DENSITY].data]))

    # cancel: the hair curves back as they were (the object was new: emptied), object and modifier kept
    out["cancel"] = s.cancel()["state"]
    out["after_cancel"] = [len(obj.data.curves), obj.name in bpy.data.objects, len(obj.modifiers)]
    artcg_hair.unregister()
    with open(os.path.join(out_dir, "result.json"), "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
