"""Shaded renders of GLBs in Blender, as a user who imports them sees them (run by benchmarks/contact_sheet.py).

    .venv-blender/bin/python benchmarks/blender_contact.py JOBS.json OUT_DIR

JOBS.json: {"size", "engine" ("eevee" or "cycles"), "samples", "head" (a GLB of the head, artcg frame),
"views" [{"name", "ax", "ay", "az"}] (screen x, screen y, towards the viewer, artcg frame), "jobs"
[{"name", "glb", "windows" {view: {"center" (3,), "side"}}}]}. Every GLB goes through Blender 5.0's glTF
importer (its material, vertex colours and alpha as the importer builds them); the head keeps its own
GLB material. Lit by a sun from the viewer's upper left and a grey world (the ambient). Writes
OUT_DIR/<job index>_<view>.png and OUT_DIR/blender_contact.json (timings). Blender's own Python only:
no artcg import.
"""

import json
import math
import os
import sys
import time

import bpy
from mathutils import Vector

FOV = 30.0  # degrees, as tests/browser/shaded.html


def blender(v):
    """artcg / glTF frame (Y up) -> Blender's (Z up), as the glTF importer turns it."""
    return Vector((v[0], -v[2], v[1]))


def imported(path):
    """Import a GLB; the new objects."""
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=path)
    return [o for o in bpy.data.objects if o not in before]


def main():
    jobs_path, out = sys.argv[1], sys.argv[2]
    spec = json.load(open(jobs_path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    size = int(spec["size"])
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.image_settings.file_format = "PNG"
    scene.view_settings.view_transform = "Standard"  # as the browser: no filmic curve
    if spec["engine"] == "cycles":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = int(spec["samples"])
        scene.cycles.use_denoising = False
        # alpha-tested cards stack deep: too few transparent bounces draws them black
        scene.cycles.transparent_max_bounces = 64
        scene.cycles.max_bounces = 4
    else:
        scene.render.engine = "BLENDER_EEVEE"
        scene.eevee.taa_render_samples = int(spec["samples"])
    world = bpy.data.worlds.new("grey")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.25, 0.25, 0.25, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world
    sun = bpy.data.objects.new("key", bpy.data.lights.new("key", "SUN"))
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.angle = math.radians(FOV)
    scene.collection.objects.link(cam)
    scene.camera = cam
    imported(spec["head"])
    timings = []
    for k, job in enumerate(spec["jobs"]):
        hair = imported(job["glb"])
        for o in hair:  # a GLB's extra LOD scenes import as further objects: show LOD0 only, as a viewer
            o.hide_render = o.type == "MESH" and "lod" in o.name and not o.name.endswith("lod0")
        for view in spec["views"]:
            ax, ay, az = (blender(view[a]) for a in ("ax", "ay", "az"))
            w = job["windows"][view["name"]]
            c = blender(w["center"])
            d = w["side"] / 2 / math.tan(math.radians(FOV / 2))
            cam.location = c + az * d
            cam.rotation_euler = (c - cam.location).to_track_quat("-Z", "Y").to_euler()
            cam.data.clip_start, cam.data.clip_end = 0.05 * d, 4 * d
            light = az + 0.8 * ay - 0.6 * ax
            sun.rotation_euler = (-light).to_track_quat("-Z", "Y").to_euler()
            scene.render.filepath = os.path.join(out, f"{k}_{view['name']}.png")
            t = time.perf_counter()
            bpy.ops.render.render(write_still=True)
            timings.append(time.perf_counter() - t)
        for o in hair:
            bpy.data.objects.remove(o, do_unlink=True)
    with open(os.path.join(out, "blender_contact.json"), "w") as f:
        json.dump({"engine": spec["engine"], "seconds": timings, "blender": bpy.app.version_string}, f)


main()
