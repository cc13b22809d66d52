"""Contact sheets of shaded renders, as a user's viewer shows the cards: each style beside its source.

    python benchmarks/contact_sheet.py [RUN_DIR] [--head HEAD] [--meshes DIR] [--out DIR]
                                       [--renderer three|blender|both] [--engine eevee|cycles]
                                       [--samples N] [--size PX]

For each training style of RUN_DIR's decoder (mirrors left out) whose source mesh is in ``--meshes``
(default ../shared/data/makehuman-hair), the GLB that ``artcg generate RUN_DIR --latent <its training
latent> --head HEAD --out x.glb`` writes (run as that command), and the source mesh written as an
opaque GLB in the cards' middle hair colour (the shared meshes come without their textures), are
rendered front (+Z), left (from +X, the face to the left) and back (-Z):

* ``three``: three.js 0.187 in headless Chromium (tests/browser/shaded.html): GLTFLoader with the
  GLB's own material (MeshPhysicalMaterial with the atlas, alpha test, COLOR_0, anisotropy), a
  hemisphere light and a directional key light from the viewer's upper left, the head a skin
  MeshStandardMaterial, MSAA on;
* ``blender``: Blender 5.0 (.venv-blender/bin/python, benchmarks/blender_contact.py) importing the
  same GLBs with its glTF importer, a sun from the viewer's upper left and a grey world; Cycles on the
  CPU at 8 samples by default (the 48 renders of 256 x 256 took 217 s here) or EEVEE (``--engine
  eevee``: it needs no GPU, it runs headless on EGL's software rasteriser, but slowly: 136 s for the
  default cube's first frame, and the first hair frame had not finished after 12 minutes on this
  machine's shared 2 cores).

Each view's camera: 30 degree perspective, framing the square window around source hair + head x1.1
(as the show-through measure) at the window's centre plane; source and cards share it. Writes
DIR/contact_three.png and/or DIR/contact_blender.png (rows: styles; columns: source front, left,
back, then cards front, left, back) and DIR/contact_sheet.json. DIR defaults to runs/contact_sheet/.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.showthrough import SHARED, THREE, _styles, _write_mesh, prerequisites, run_page  # noqa: E402

VIEWS = ("front", "left", "back")  # left: the true view from +X (the face to the left)
SHADED_PAGE = os.path.join(ROOT, "tests", "browser", "shaded.html")
SHADED_DRIVER = os.path.join(ROOT, "tests", "browser", "shaded.mjs")
BLENDER_SCRIPT = os.path.join(ROOT, "benchmarks", "blender_contact.py")
SKIN = [190, 147, 116, 255]  # linear bytes of the page's head colour, sRGB #e0c8b4


def view_frames():
    """[{"name", "ax", "ay", "az"}] of :data:`VIEWS` (artcg.geometry.render.VIEWS' axes)."""
    from artcg.geometry.render import VIEWS as AXES

    return [{"name": v, **{k: a.tolist() for k, a in zip(("ax", "ay", "az"), AXES[v])}} for v in VIEWS]


def windows(points):
    """{view: {"center" (3,) world, "side"}}: the square window around (N, 3) points x1.1 in each view,
    its centre at the points' middle depth."""
    from artcg.geometry.render import VIEWS as AXES
    from artcg.geometry.render import view_window

    out = {}
    for v in VIEWS:
        ax, ay, az = AXES[v]
        u0, v0, side = view_window(points, v, 1.1)
        depth = points @ az
        c = ax * (u0 + side / 2) + ay * (v0 + side / 2) + az * (depth.min() + depth.max()) / 2
        out[v] = {"center": c.tolist(), "side": side}
    return out


def opaque_glb(vertices, faces, path, rgba, roughness=0.65):
    """(V, 3), (F, 3) as a double-sided opaque GLB with one colour (linear bytes, as glTF's baseColorFactor), smooth
    vertex normals."""
    import trimesh
    from trimesh.visual.material import PBRMaterial

    m = trimesh.Trimesh(vertices, faces, process=False)
    m.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(baseColorFactor=list(rgba), metallicFactor=0.0,
                                                                  roughnessFactor=roughness, doubleSided=True))
    _ = m.vertex_normals  # computed now, so the export writes NORMAL
    data = m.export(file_type="glb")
    with open(path + ".part", "wb") as f:
        f.write(data)
    os.replace(path + ".part", path)
    return path


def generate(run, z, head, path):
    """The GLB ``artcg generate`` writes at latent z (run as the command a user types)."""
    exe = shutil.which("artcg") or os.path.join(os.path.dirname(sys.executable), "artcg")
    cmd = [exe, "generate", str(run), "--latent", *map(repr, map(float, z)), "--head", head, "--out", path]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {res.stderr[-1500:]}")
    return path


def render_three(jobs, head, size):
    """{job name: {view: PIL image}} from tests/browser/shaded.html."""
    from PIL import Image

    missing = prerequisites()
    if missing:
        raise RuntimeError("the three.js renders need " + ", ".join(missing) + "; bash .ci/extras installs them")
    with tempfile.TemporaryDirectory(prefix="contact-") as site:
        shutil.copy(SHADED_PAGE, os.path.join(site, "index.html"))
        os.symlink(THREE, os.path.join(site, "three"))
        head_url = _write_mesh(site, "head", head.vertices, head.faces)
        entries = []
        for k, job in enumerate(jobs):
            shutil.copy(job["glb"], os.path.join(site, f"{k}.glb"))
            entries.append({"name": job["name"], "glb": f"/{k}.glb", "head": head_url, "windows": job["windows"]})
        with open(os.path.join(site, "jobs.json"), "w") as f:
            json.dump({"size": int(size), "views": view_frames(), "jobs": entries}, f)
        out = run_page(site, SHADED_DRIVER, "shaded.json")
    if not out.get("results"):
        raise RuntimeError(f"the shaded page returned nothing: {out.get('console')}")
    pictures = {}
    for r in out["results"]:
        pictures[r["name"]] = {v: Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
                               for v, url in r["views"].items()}
    return pictures


def blender_python():
    exe = os.environ.get("ARTCG_BLENDER_PYTHON") or os.path.join(ROOT, ".venv-blender", "bin", "python")
    return exe if os.path.isfile(exe) else None


def render_blender(jobs, head_glb, size, engine, samples, work):
    """{job name: {view: PIL image}} from Blender 5.0 (benchmarks/blender_contact.py), and its timings."""
    from PIL import Image

    exe = blender_python()
    if exe is None:
        raise RuntimeError("no Blender Python (.venv-blender/bin/python or ARTCG_BLENDER_PYTHON): bash .ci/extras")
    spec = {"size": int(size), "engine": engine, "samples": int(samples), "head": head_glb, "views": view_frames(),
            "jobs": [{"name": j["name"], "glb": j["glb"], "windows": j["windows"]} for j in jobs]}
    path = os.path.join(work, "blender_jobs.json")
    with open(path, "w") as f:
        json.dump(spec, f)
    res = subprocess.run([exe, BLENDER_SCRIPT, path, work], capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"Blender failed: {res.stderr[-2000:]}")
    pictures = {j["name"]: {v: Image.open(os.path.join(work, f"{k}_{v}.png")).convert("RGB") for v in VIEWS}
                for k, j in enumerate(jobs)}
    return pictures, json.load(open(os.path.join(work, "blender_contact.json")))


def sheet(styles, pictures, size, title):
    """Rows of styles: the source's three views, then the cards'; a PIL image."""
    from PIL import Image, ImageDraw

    label, top = 110, 36
    img = Image.new("RGB", (label + 6 * size + 8, top + size * len(styles)), (30, 30, 30))
    draw = ImageDraw.Draw(img)
    draw.text((4, 4), title, fill=(255, 255, 255))
    for j, head in enumerate([f"source {v}" for v in VIEWS] + [f"cards {v}" for v in VIEWS]):
        draw.text((label + j * size + (8 if j >= 3 else 0) + 4, 20), head, fill=(220, 220, 220))
    for i, name in enumerate(styles):
        y = top + i * size
        draw.text((4, y + 4), name, fill=(255, 255, 255))
        for j, v in enumerate(VIEWS):
            img.paste(pictures[name + " source"][v].resize((size, size)), (label + j * size, y))
            img.paste(pictures[name][v].resize((size, size)), (label + (3 + j) * size + 8, y))
    return img


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", nargs="?", default=os.path.join(ROOT, "runs", "mh"),
                   help="a run directory with decoder.onnx (the mirrored MakeHuman model)")
    p.add_argument("--head", default=os.path.join(SHARED, "makehuman-head.obj"))
    p.add_argument("--meshes", default=os.path.join(SHARED, "makehuman-hair"))
    p.add_argument("--out", default=os.path.join(ROOT, "runs", "contact_sheet"))
    p.add_argument("--renderer", choices=("three", "blender", "both"), default="both")
    p.add_argument("--engine", choices=("eevee", "cycles"), default="cycles")
    p.add_argument("--samples", type=int, default=8, help="EEVEE's or Cycles' render samples")
    p.add_argument("--size", type=int, default=256, help="pixels a side per view")
    args = p.parse_args(argv)

    from artcg.config import parse_color, resolved
    from artcg.extraction.fidelity import source_surface
    from artcg.geometry.mesh import load_mesh
    from artcg.geometry.scalp import reference_head
    from artcg.runtime.decoder import Runtime

    rt = Runtime(os.path.join(args.run, "decoder.onnx"))
    cfg = resolved(rt.meta["config"])
    head = reference_head(args.head, cfg)
    styles = _styles(rt, args.meshes)
    if not styles:
        sys.exit(f"no source mesh in {args.meshes} for the decoder's training styles {rt.names}")
    # the source in the middle of the cards' root-to-tip colours (sRGB bytes)
    mid = 0.5 * (np.asarray(parse_color(cfg["cards"]["color"], "cards.color"))
                 + np.asarray(parse_color(cfg["cards"]["tip_color"], "cards.tip_color")))
    linear = np.where(mid <= 0.04045, mid / 12.92, ((mid + 0.055) / 1.055) ** 2.4)  # glTF's factor is linear
    hair_rgba = [int(round(255 * x)) for x in linear] + [255]
    os.makedirs(args.out, exist_ok=True)
    report = {"run": os.path.abspath(args.run), "styles": [s[0] for s in styles]}
    with tempfile.TemporaryDirectory(prefix="contact-") as work:
        jobs = []
        for name, path, z in styles:
            surf = source_surface(load_mesh(path, cfg["mesh"]["up"]))
            win = windows(np.concatenate([np.asarray(surf.vertices), np.asarray(head.vertices)]))
            jobs.append({"name": name, "glb": generate(args.run, z, args.head, os.path.join(work, name + ".glb")),
                         "windows": win})
            jobs.append({"name": name + " source", "windows": win,
                         "glb": opaque_glb(surf.vertices, surf.faces, os.path.join(work, name + "_source.glb"),
                                           hair_rgba)})
        names = [s[0] for s in styles]
        if args.renderer in ("three", "both"):
            t = time.perf_counter()
            pics = render_three(jobs, head, args.size)
            report["three_seconds"] = time.perf_counter() - t
            path = os.path.join(args.out, "contact_three.png")
            sheet(names, pics, args.size, "three.js 0.187 GLTFLoader, hemisphere + directional light").save(path)
            print(f"wrote {path}")
        if args.renderer in ("blender", "both"):
            head_glb = opaque_glb(head.vertices, head.faces, os.path.join(work, "head.glb"), SKIN, roughness=0.8)
            t = time.perf_counter()
            pics, timing = render_blender(jobs, head_glb, args.size, args.engine, args.samples, work)
            report["blender"] = {**timing, "total_seconds": time.perf_counter() - t}
            path = os.path.join(args.out, "contact_blender.png")
            sheet(names, pics, args.size, f"Blender {timing['blender']} {args.engine.upper()} "
                  f"({args.samples} samples), glTF importer, sun + world").save(path)
            print(f"wrote {path}")
    with open(os.path.join(args.out, "contact_sheet.json"), "w") as f:
        json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
