"""Do distant cards keep their coverage? The cards' drawn coverage near (512 x 512) and far (128, 64).

    python benchmarks/mip_coverage.py [DECODER] [--head HEAD] [--meshes DIR] [--sizes 512 128 64]
                                      [--out DIR] [--set table.key=value ...]

The GLB of each training style at its latent (as benchmarks/showthrough.py makes it) is drawn by
three.js 0.187 in headless Chromium exactly as the show-through measure draws it (the GLB's material,
default filtering with mipmaps, alpha test at the cutoff, one sample per pixel), in the same five
windows, at each of ``--sizes`` pixels a side: a smaller window is the same hair seen from farther
away, so the GPU samples coarser mip levels of the atlas (three.js builds them with
``gl.generateMipmap``, a box filter). Per size:

* ``ink``: the hair's mean coverage over the window (hair alone), i.e. the share of the window it
  hides; ``ink / ink at the first size`` is what the far view keeps (1 = no fade; the opaque source
  mesh, drawn the same way, is the control: rasterising an opaque mesh smaller keeps its area);
* ``showthrough``: fidelity.md's show-through at that size.

Whole heads mix islands (the main layer's clumps hide what the top layer's sparse and flyaway
islands lose), so each island is also drawn alone (:func:`island_cards`): one card, 1 x 2, facing the
camera over a cube head, textured with that island of the atlas as written (``baked``, the MASK
material's, :func:`artcg.geometry.material.keep_coverage`) and unbaked (``raw``, strands 1 and gaps 0),
at each size; ``vs base`` = its ink / (the island's level-0 coverage x the card's share of the window),
1 when the card shows exactly the share of texels that pass the alpha test at full resolution.

Also the atlas's own mip chain (:func:`artcg.geometry.material.mip_coverage`): per island and box-filtered
level the share of texels at or above the cutoff. Writes DIR/mip_coverage.json (default
runs/mip_coverage/).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.showthrough import SHARED, measure, setup, source_glb  # noqa: E402


def quad(corners, uv=None):
    """Two triangles of 4 corners (4, 3), counter-clockwise, with optional uv (4, 2): a piece for :func:`plain_glb`."""
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]]), uv


def plain_glb(path, pieces, material):
    """A GLB of :func:`quad` pieces with one trimesh PBR material (a texture when the pieces have uv)."""
    import trimesh

    v, f, uv, n = [], [], [], 0
    for corners, faces, tex in pieces:
        v.append(corners)
        f.append(faces + n)
        uv.append(tex if tex is not None else np.zeros((4, 2)))
        n += 4
    mesh = trimesh.Trimesh(np.concatenate(v), np.concatenate(f), process=False,
                           visual=trimesh.visual.TextureVisuals(uv=np.concatenate(uv), material=material))
    with open(path, "wb") as fh:
        fh.write(mesh.export(file_type="glb"))
    return str(path)


CARD_HALF = (0.55, 1.1)  # the island card's half width and half height, over a head cube of half-size 1


def island_cards(material, sizes, islands=("clump", "clump2", "sparse", "flyaway")):
    """{"raw" | "baked": {island: {size: {"ink", "vs_base"}}}}: each island alone on one card in front of a
    cube head (see the module's docstring), drawn by the show-through page at each size."""
    import dataclasses

    import trimesh
    from trimesh.visual.material import PBRMaterial

    from artcg.geometry.material import ISLANDS, hair_texture, mip_coverage

    w, h = CARD_HALF
    head = trimesh.creation.box(extents=[2.0] * 3)
    source = trimesh.creation.box(extents=[2.2] * 3)
    window = 1.1 * 2.2  # the show-through window: source + head x 1.1
    cutoff = material.alpha_cutoff
    atlases = {"raw": hair_texture(material.color, material.tip_color),
               "baked": dataclasses.replace(material, alpha_mode="MASK").texture}
    base = mip_coverage(atlases["raw"], cutoff, levels=1)
    jobs = []
    with tempfile.TemporaryDirectory() as tmp:
        for tag, atlas in atlases.items():
            mat = PBRMaterial(doubleSided=True, baseColorTexture=atlas, alphaMode="MASK", alphaCutoff=cutoff)
            for name in islands:
                u0, v0, u1, v1 = ISLANDS[name]
                uv = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])
                card = quad([[-w, -h, 1.1], [w, -h, 1.1], [w, h, 1.1], [-w, h, 1.1]], uv=uv)
                jobs.append({"name": f"{tag} {name}", "source": source,
                             "glb": plain_glb(os.path.join(tmp, f"{tag}_{name}.glb"), [card], mat)})
        drawn = {size: {r["name"]: r["views"]["front"]["ink"] for r in measure(jobs, head, size=size)}
                 for size in sizes}
    share = (2 * w) * (2 * h) / window ** 2
    return {tag: {name: {size: {"ink": drawn[size][f"{tag} {name}"],
                                "vs_base": drawn[size][f"{tag} {name}"] / (base[name][0] * share)}
                         for size in sizes} for name in islands} for tag in atlases}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("decoder", nargs="?", default=os.path.join(ROOT, "runs", "mh", "decoder.onnx"))
    p.add_argument("--head", default=os.path.join(SHARED, "makehuman-head.obj"))
    p.add_argument("--meshes", default=os.path.join(SHARED, "makehuman-hair"))
    p.add_argument("--sizes", type=int, nargs="+", default=[512, 128, 64])
    p.add_argument("--out", default=os.path.join(ROOT, "runs", "mip_coverage"))
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    args = p.parse_args(argv)

    from artcg.geometry.material import hair_material, mip_coverage
    from artcg.geometry.mesh import load_mesh

    rt, cfg, head, gen, styles = setup(args)
    material = hair_material(cfg["cards"])
    report = {"decoder": os.path.abspath(args.decoder), "sizes": args.sizes,
              "atlas": mip_coverage(material.texture, material.alpha_cutoff), "styles": {}}
    with tempfile.TemporaryDirectory() as tmp:
        jobs = []
        for name, path, z in styles:
            mesh = load_mesh(path, cfg["mesh"]["up"])
            glb = os.path.join(tmp, f"{name}.glb")
            gen.write(gen.cards(z, min_likelihood=0.0), glb)
            src = os.path.join(tmp, f"{name}_source.glb")
            source_glb(mesh, src)
            jobs += [{"name": name, "glb": glb, "source": mesh}, {"name": name + " source", "glb": src, "source": mesh}]
        per_size = {size: {r["name"]: r for r in measure(jobs, head, size=size)} for size in args.sizes}
    near = args.sizes[0]
    print(f"{'style':<12} " + " ".join(f"{'ink@' + str(s):>9} {'kept':>6} {'show@' + str(s):>9}" for s in args.sizes)
          + "   source kept at " + ", ".join(map(str, args.sizes[1:])))
    for name, _, _ in styles:
        row, entry = [], {}
        for s in args.sizes:
            r, src = per_size[s][name], per_size[s][name + " source"]
            kept = r["ink"] / per_size[near][name]["ink"]
            entry[s] = {"ink": r["ink"], "kept": kept, "showthrough": r["showthrough"], "source_ink": src["ink"],
                        "source_kept": src["ink"] / per_size[near][name + " source"]["ink"]}
            row.append(f"{r['ink']:>9.4f} {kept:>6.3f} {r['showthrough']:>9.2%}")
        report["styles"][name] = entry
        print(f"{name:<12} " + " ".join(row) + "   "
              + ", ".join(f"{entry[s]['source_kept']:.3f}" for s in args.sizes[1:]))
    summary = {}
    for s in args.sizes:
        kept = [report["styles"][n][s]["kept"] for n, _, _ in styles]
        show = [report["styles"][n][s]["showthrough"] for n, _, _ in styles]
        summary[s] = {"kept_mean": float(np.mean(kept)), "kept_worst": float(np.min(kept)),
                      "showthrough_mean": float(np.mean(show)), "showthrough_worst": float(np.max(show))}
        print(f"size {s}: ink kept mean {summary[s]['kept_mean']:.3f} worst {summary[s]['kept_worst']:.3f}; "
              f"show-through mean {summary[s]['showthrough_mean']:.2%} worst {summary[s]['showthrough_worst']:.2%}")
    report["summary"] = summary
    report["island_cards"] = island_cards(material, args.sizes + [32])
    print("one card per island, ink / (level-0 coverage x card area) at sizes " + ", ".join(map(str, args.sizes + [32])))
    for tag, islands in report["island_cards"].items():
        for island, per in islands.items():
            print(f"  {tag:<6} {island:<8} " + " ".join(f"{v['vs_base']:.2f}" for v in per.values()))
    print("atlas coverage per mip level (texels >= cutoff):")
    for island, cov in report["atlas"].items():
        print(f"  {island:<8} " + " ".join(f"{c:.3f}" for c in cov))
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "mip_coverage.json")
    with open(path + ".part", "w") as f:
        json.dump(report, f, indent=1)
    os.replace(path + ".part", path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
