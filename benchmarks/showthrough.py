"""Scalp show-through and drawn silhouette IoU of generated cards, as ../shared/fidelity.md defines them.

    python benchmarks/showthrough.py [DECODER] [--head HEAD] [--meshes DIR] [--grid 4] [--out DIR]
                                     [--source] [--set table.key=value ...]

DECODER is a ``decoder.onnx`` (default runs/mh/decoder.onnx) trained on the shared MakeHuman styles.
For each style whose source mesh is in ``--meshes`` (default ../shared/data/makehuman-hair) the GLB
``artcg generate DECODER --latent <its training latent> --head HEAD`` writes (made here by the same
:class:`artcg.runtime.generator.Generator` and writer) is loaded by three.js's GLTFLoader in headless
Debian Chromium (tests/browser/showthrough.html) with its own material and default filtering, and:

* five orthographic 512 x 512 views, front (+Z), back (-Z), left (+X), right (-X), top (+Y), each
  window the square around the source hair + head (:func:`artcg.extraction.fidelity.view_windows`,
  x1.1), the same for source and cards;
* H = the head drawn alone (unlit, opaque, double-sided); C = the pixels of H where the source hair
  (opaque, double-sided, unlit), depth-tested over the head, shows;
* the GLB over the head drawn black: the hair unlit white x its alpha as three.js computes it for the
  loaded material (alpha test for MASK; BLEND blended with triangles sorted back to front), coverage
  a = the red channel of an RGBA8 target, one sample per pixel;
* show-through(view) = mean over C of (1 - a); per style the mean over views with a non-empty C;
* drawn silhouette IoU: hair-only masks (no head), the source vs the cards where a > 0.5, per view,
  then the mean.

``--grid N``: the same at an N x N grid over the manifold window (the pixel centres of
``Runtime.window.grid``). A grid latent has no source mesh of its own; its C is taken from the source
of the training style nearest to it in latent space (the scalp a viewer expects that neighbourhood of
the map to hide), and its IoU is against that source too (reported, not a target).

``--source``: also score each source mesh itself, written as an opaque GLB (fidelity.md: 0.001).
Writes DIR/showthrough.json, DIR/showthrough.png (per style the five coverage views: C grey-red
where scalp shows, white where covered) and DIR/showthrough_iou.png (the drawn IoU's masks: source
alone orange, cards alone blue, both grey). DIR defaults to runs/showthrough/.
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
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
VIEWS = ("front", "back", "left", "right", "top")
DRIVER = os.path.join(ROOT, "tests", "browser", "showthrough.mjs")
PAGE = os.path.join(ROOT, "tests", "browser", "showthrough.html")
THREE = os.path.join(ROOT, "web", "node_modules", "three")


def prerequisites():
    """What this measure needs and the machine lacks (empty when it can run)."""
    missing = []
    if shutil.which("node") is None:
        missing.append("node")
    if not os.path.isdir(os.path.join(ROOT, "web", "node_modules", "playwright-core")):
        missing.append("web/node_modules/playwright-core (npm ci --prefix web)")
    if not os.path.isdir(THREE):
        missing.append("web/node_modules/three (npm ci --prefix web)")
    if not os.path.isfile("/usr/bin/chromium"):
        missing.append("/usr/bin/chromium")
    return missing


def _view_axes():
    from artcg.geometry.render import VIEWS as AXES

    return {v: [a.tolist() for a in AXES[v]] for v in VIEWS}


def _write_mesh(site, name, vertices, faces):
    np.asarray(vertices, np.float32).tofile(os.path.join(site, name + ".f32"))
    np.asarray(faces, np.uint32).tofile(os.path.join(site, name + ".u32"))
    return "/" + name


def source_glb(mesh, path):
    """The source surface (quads split, plus triangles) as an opaque, double-sided GLB (the check that
    the measure scores a source mesh itself ~0)."""
    import trimesh
    from trimesh.visual.material import PBRMaterial

    from artcg.extraction.fidelity import source_surface

    surf = source_surface(mesh)
    m = trimesh.Trimesh(surf.vertices, surf.faces, process=False,
                        visual=trimesh.visual.TextureVisuals(material=PBRMaterial(doubleSided=True)))
    with open(path, "wb") as f:
        f.write(m.export(file_type="glb"))


def measure(jobs, head, pictures=False, timeout=3600, size=512):
    """Show-through and drawn IoU of GLB files in headless Chromium.

    Parameters
    ----------
    jobs : list of dict {"name", "glb" (path), "source" (HairMesh or trimesh.Trimesh, mesh units, artcg frame),
        "windows" (optional {view: (u0, v0, side)}; default: source hair + head, x1.1)}
    head : trimesh.Trimesh, the reference head in the same frame
    pictures : bool, also return each view's coverage picture (PIL image)
    size : int, the views' pixels a side (fidelity.md: 512; smaller is the same hair seen from farther
        away, where the texture's coarser mip levels are used)

    Returns
    -------
    list of dict per job: "showthrough" (mean over views with a non-empty C, fraction), "iou" (mean over
    views), "ink" and "source_ink" (mean over views of the hair's, or the opaque source's, mean coverage
    of the window, hair alone), "views" {view: {"C" pixels, "H" pixels, "showthrough", "iou", "ink",
    "source_ink"[, "picture"]}}, "materials" (what three.js loaded)
    """
    from artcg.extraction.fidelity import source_surface, view_windows

    missing = prerequisites()
    if missing:
        raise RuntimeError("the show-through measure needs " + ", ".join(missing) + "; bash .ci/extras installs them")
    axes = _view_axes()
    with tempfile.TemporaryDirectory(prefix="showthrough-") as site:
        shutil.copy(PAGE, os.path.join(site, "index.html"))
        os.symlink(THREE, os.path.join(site, "three"))
        head_url = _write_mesh(site, "head", head.vertices, head.faces)
        sources, entries, reach = {}, [], np.abs(np.asarray(head.vertices)).max()
        for k, job in enumerate(jobs):
            surf = source_surface(job["source"])
            key = id(job["source"])
            if key not in sources:
                sources[key] = _write_mesh(site, f"source{len(sources)}", surf.vertices, surf.faces)
            reach = max(reach, np.abs(np.asarray(surf.vertices)).max())
            glb = f"hair{k}.glb"
            shutil.copy(job["glb"], os.path.join(site, glb))
            windows = job.get("windows") or view_windows(surf, head, VIEWS)
            entries.append({"name": job["name"], "head": head_url, "source": sources[key], "glb": "/" + glb,
                            "pictures": bool(pictures), "windows": {v: list(map(float, windows[v])) for v in VIEWS}})
        # one set of views per job (windows differ per source); the page reads the views from each job
        views = [{"name": v, "ax": axes[v][0], "ay": axes[v][1], "az": axes[v][2]} for v in VIEWS]
        payload = {"radius": float(3.0 * reach), "views": views, "jobs": entries, "size": int(size)}
        with open(os.path.join(site, "jobs.json"), "w") as f:
            json.dump(payload, f)
        out = run_page(site, DRIVER, "showthrough.json", timeout)
    results = []
    for r in out["results"]:
        views = r["views"]
        st = [v["showthrough"] for v in views.values() if v["showthrough"] is not None]
        if pictures:
            from PIL import Image

            for v in views.values():
                for key in ("picture", "iou_picture"):
                    data = base64.b64decode(v.pop(key).split(",", 1)[1])
                    v[key] = Image.open(io.BytesIO(data)).convert("RGB")
        results.append({"name": r["name"], "showthrough": float(np.mean(st)) if st else float("nan"),
                        "iou": float(np.mean([v["iou"] for v in views.values()])),
                        "ink": float(np.mean([v["ink"] for v in views.values()])),
                        "source_ink": float(np.mean([v["source_ink"] for v in views.values()])), "views": views,
                        "materials": r["materials"], "meshes": r["meshes"]})
    return results


def run_page(site, driver, result_name, timeout=3600):
    """Serve the folder ``site`` on 127.0.0.1 (index.html, jobs.json and what they name) and run the node
    ``driver`` (URL, site) on it; the dict it wrote to ``site/result_name``. Raises with the driver's
    stderr and the page's errors when it failed."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(_Quiet, directory=site))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{httpd.server_address[1]}/index.html?jobs=/jobs.json"
        res = subprocess.run(["node", driver, url, site], capture_output=True, text=True, timeout=timeout)
        out_path = os.path.join(site, result_name)
        out = json.load(open(out_path)) if os.path.exists(out_path) else {}
    finally:
        httpd.shutdown()
        httpd.server_close()
    if res.returncode != 0 or out.get("errors"):
        raise RuntimeError(f"page {os.path.basename(driver)} failed: {res.stderr[-2000:]} {out.get('errors')}")
    return out


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def _styles(rt, meshes_dir):
    """(name, source path, training latent) of the decoder's training styles (mirrors left out) with a mesh."""
    out = []
    for name, z in zip(rt.names, rt.training_latent):
        path = os.path.join(meshes_dir, name + ".obj")
        if not name.endswith("_mirror") and os.path.isfile(path):
            out.append((name, path, z))
    return out


def contact(results, size=128, key="picture"):
    """Per result one row of its five coverage pictures (``key`` "iou_picture": the drawn IoU's masks,
    source alone orange, cards alone blue, both grey), labelled: a PIL image."""
    from PIL import Image, ImageDraw

    sheet = Image.new("RGB", (size * len(VIEWS) + 190, size * len(results)), (20, 20, 20))
    draw = ImageDraw.Draw(sheet)
    for i, r in enumerate(results):
        for j, v in enumerate(VIEWS):
            sheet.paste(r["views"][v][key].resize((size, size)), (190 + j * size, i * size))
        draw.text((4, i * size + 4), r["name"], fill=(255, 255, 255))
        draw.text((4, i * size + 20), f"show-through {r['showthrough']:.1%}", fill=(255, 180, 180))
        draw.text((4, i * size + 36), f"drawn IoU {r['iou']:.3f}", fill=(180, 220, 255))
    return sheet


def host_config(rt, settings):
    """The decoder's resolved config with ``--set TABLE.KEY=VALUE`` host settings (cards, generate, mesh) over it."""
    from artcg.config import add_setting, parse_setting, resolved, with_overrides

    changes = {}
    for item in settings:
        table, key, value = parse_setting(item, ("cards", "generate", "mesh"))
        add_setting(changes, table, key, value)
    return with_overrides(resolved(rt.meta["config"]), changes)


def setup(args):
    """(Runtime, config, head, Generator, styles) for ``args.decoder``, ``args.set``, ``args.head`` and
    ``args.meshes``: the generator a host makes of that decoder, over the reference head."""
    from artcg.geometry.scalp import reference_head
    from artcg.runtime.decoder import Runtime
    from artcg.runtime.generator import Generator

    rt = Runtime(args.decoder)
    cfg = host_config(rt, args.set)
    head = reference_head(args.head, cfg)
    return rt, cfg, head, Generator(rt, cfg, head), _styles(rt, args.meshes)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("decoder", nargs="?", default=os.path.join(ROOT, "runs", "mh", "decoder.onnx"))
    p.add_argument("--head", default=os.path.join(SHARED, "makehuman-head.obj"))
    p.add_argument("--meshes", default=os.path.join(SHARED, "makehuman-hair"))
    p.add_argument("--grid", type=int, default=0, help="also an N x N grid of latents over the manifold window")
    p.add_argument("--source", action="store_true", help="also score each source mesh as an opaque GLB")
    p.add_argument("--out", default=os.path.join(ROOT, "runs", "showthrough"))
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="a config override for the cards (as artcg generate --set)")
    args = p.parse_args(argv)

    from artcg.geometry.mesh import load_mesh

    rt, cfg, head, gen, styles = setup(args)
    if not styles:
        sys.exit(f"no source mesh in {args.meshes} for the decoder's training styles {rt.names}")
    os.makedirs(args.out, exist_ok=True)
    meshes = {name: load_mesh(path, cfg["mesh"]["up"]) for name, path, _ in styles}
    with tempfile.TemporaryDirectory() as tmp:
        jobs = []
        for name, _, z in styles:
            glb = os.path.join(tmp, f"{name}.glb")
            gen.write(gen.cards(z, min_likelihood=0.0), glb)
            jobs.append({"name": name, "glb": glb, "source": meshes[name]})
            if args.source:
                src = os.path.join(tmp, f"{name}_source.glb")
                source_glb(meshes[name], src)
                jobs.append({"name": name + " (source)", "glb": src, "source": meshes[name]})
        grid = []
        if args.grid:
            latents = rt.window.grid(args.grid)
            train = np.array([z for _, _, z in styles])
            for k, z in enumerate(latents):
                near = styles[int(np.argmin(((train - z) ** 2).sum(1)))][0]
                glb = os.path.join(tmp, f"grid{k}.glb")
                gen.write(gen.cards(z, min_likelihood=0.0), glb)
                grid.append({"name": f"grid {k} {np.round(z, 2).tolist()} ~{near}", "glb": glb,
                             "source": meshes[near]})
        results = measure(jobs + grid, head, pictures=True)
    styled, gridded = results[:len(jobs)], results[len(jobs):]
    print(f"{'style':<22} {'show-through':>12} {'drawn IoU':>10}   per view (front back left right top)")
    for r in results:
        per = " ".join(f"{r['views'][v]['showthrough']:.3f}" if r["views"][v]["showthrough"] is not None else "  -  "
                       for v in VIEWS)
        print(f"{r['name']:<22} {r['showthrough']:>12.2%} {r['iou']:>10.3f}   {per}")
    cards = [r for r in styled if not r["name"].endswith("(source)")]
    summary = {"styles_mean": float(np.mean([r["showthrough"] for r in cards])),
               "styles_worst": float(np.max([r["showthrough"] for r in cards])),
               "iou_mean": float(np.mean([r["iou"] for r in cards])),
               "iou_worst": float(np.min([r["iou"] for r in cards]))}
    if gridded:
        summary.update(grid_mean=float(np.mean([r["showthrough"] for r in gridded])),
                       grid_worst=float(np.max([r["showthrough"] for r in gridded])))
    print("showthrough: " + " ".join(f"{k}={v:.4f}" for k, v in summary.items()))
    contact(results).save(os.path.join(args.out, "showthrough.png"))
    contact(results, key="iou_picture").save(os.path.join(args.out, "showthrough_iou.png"))
    for r in results:
        for v in r["views"].values():
            v.pop("picture", None)
            v.pop("iou_picture", None)
    with open(os.path.join(args.out, "showthrough.json"), "w") as f:
        json.dump({"decoder": os.path.abspath(args.decoder), "summary": summary, "results": results}, f, indent=1)
    print(f"wrote {args.out}/showthrough.json and showthrough.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
