"""Output formats: one table (suffix -> writer -> what it carries) behind every host that writes hair.

``artcg generate --out`` takes any suffix of :data:`FORMATS` (``artcg generate --help`` prints the
table), ``artcg serve`` and the Blender add-on name the same ones. Every writer writes to a
temporary name and renames, so no half-written file is left.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..files import atomic_savez, atomic_write
from ..geometry.groom import write_abc, write_usd
from .gltf import glb_bytes, gltf_text


@dataclass(frozen=True)
class Format:
    """One output format: its suffix, the product it holds (``cards``, ``strands`` or ``groom``), what it
    carries, which hosts it is meant for, and its writer: ``write(cards, path, material)`` for cards,
    ``write(hair, path)`` for strands (:class:`artcg.runtime.generator.Hair`), ``write(groom, path)`` for
    strand grooms (:class:`artcg.geometry.groom.Groom`)."""

    suffix: str
    product: str
    carries: str
    hosts: str
    write: Callable
    levels: bool = False  # a cards format that holds levels of detail: write(levels (list of Cards, finest first), ...)


def _write_obj(cards, path, material):
    """Quads, UVs and normals kept; with a material also ``<stem>.mtl`` and the texture
    ``<stem>_hair.png`` beside it (written first, so the OBJ never names a file not there yet)."""
    stem = os.path.splitext(os.path.basename(path))[0]
    head = b"# artcg hair cards\n"
    if material is not None:
        folder = os.path.dirname(os.path.abspath(path))
        png, mtl = f"{stem}_hair.png", f"{stem}.mtl"
        atomic_write(os.path.join(folder, png), lambda f: material.texture.save(f, format="PNG"), ".png")
        atomic_write(os.path.join(folder, mtl), lambda f: f.write(_mtl(material, png).encode()), ".mtl")
        head += f"mtllib {mtl}\nusemtl artcg_hair\n".encode()

    def write(f):
        f.write(head)
        f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in cards.vertices).encode())
        f.write("".join(f"vt {u:.6f} {v:.6f}\n" for u, v in cards.uv).encode())
        f.write("".join(f"vn {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in cards.normals).encode())
        f.write("".join("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in q) + "\n"
                        for q in cards.quads).encode())
    atomic_write(path, write, ".obj")


def _mtl(material, png):
    """A Wavefront material: diffuse colour and map with the texture's alpha as dissolve (``map_d``)."""
    r, g, b = (0.5 * (x + y) for x, y in zip(material.color, material.tip_color))
    return (f"# artcg hair material ({material.alpha_mode} alpha, cutoff {material.alpha_cutoff:g}; "
            "double-sided: turn off back-face culling)\n"
            f"newmtl artcg_hair\nKa 0 0 0\nKd {r:.4f} {g:.4f} {b:.4f}\nKs 0.04 0.04 0.04\n"
            f"Ns {max(1.0, (1.0 - material.roughness) * 200):.1f}\nd 1\nillum 2\n"
            f"map_Kd {png}\nmap_d {png}\n")


def _levels(cards):
    return list(cards) if isinstance(cards, (list, tuple)) else [cards]


def _write_gltf(cards, path, material):
    """One self-contained file (buffers and texture as data URIs): one atomic write, nothing beside it.
    ``cards``: one :class:`artcg.geometry.cards.Cards` or a list, one per level of detail, finest first (MSFT_lod)."""
    _write_bytes(path, gltf_text(_levels(cards), material))


def _write_glb(cards, path, material):
    _write_bytes(path, glb_bytes(_levels(cards), material))


def _write_ply(cards, path, material):
    _write_bytes(path, cards.to_trimesh(material).export(file_type="ply", vertex_normal=True))


def _write_bytes(path, data):
    atomic_write(path, lambda f: f.write(data if isinstance(data, bytes) else data.encode()),
                 os.path.splitext(path)[1])


def _write_usd(groom, path):
    """USD BasisCurves (:func:`artcg.geometry.groom.write_usd`); usd-core is imported there, not at load."""
    write_usd(groom, path)


def _write_abc(groom, path):
    """An Alembic groom for Unreal (:func:`artcg.geometry.groom.write_abc`); alembic3d is imported there."""
    write_abc(groom, path)


def _write_strands(hair, path):
    atomic_savez(path, strands=np.asarray(hair.strands, np.float32), latent=np.asarray(hair.latent, np.float64),
                 likelihood=np.float64(hair.likelihood))


FORMATS = {f.suffix: f for f in (
    Format(".glb", "cards", "triangulated cards (layers) and base cap, UVs, normals, tangents, vertex colours, the PBR "
           "hair material (KHR_materials_anisotropy) with its atlas embedded; the coarser levels of detail as MSFT_lod",
           "game engines, three.js, Blender's glTF importer", _write_glb, True),
    Format(".gltf", "cards", "as .glb, as one JSON file with its buffers and texture embedded",
           "the same, where a text file is wanted", _write_gltf, True),
    Format(".obj", "cards", "quads kept, UVs, normals; <stem>.mtl and <stem>_hair.png beside it",
           "DCC tools: Maya, 3ds Max, Blender", _write_obj),
    Format(".ply", "cards", "triangles with UVs (s, t) and vertex normals, no material",
           "mesh tools such as MeshLab", _write_ply),
    Format(".npz", "strands", "the repaired strands (S, P, 3) float32, the latent point and its likelihood",
           "numpy; training data and regression checks", _write_strands),
    Format(".usda", "groom", "UsdGeom.BasisCurves (catmull-rom or linear): guides and child strands, widths per "
           "vertex, root UV and root-to-tip primvars, extent; the head mesh; Y up, metersPerUnit",
           "Houdini, Maya/XGen, Omniverse, Blender's USD importer (text)", _write_usd),
    Format(".usdc", "groom", "as .usda, binary (crate)", "the same, smaller and faster", _write_usd),
    Format(".usd", "groom", "as .usdc", "the same", _write_usd),
    Format(".abc", "groom", "Alembic curves with widths and Unreal's groom_version, groom_width, groom_root_uv, "
           "groom_guide, groom_group_id; mesh units, Y up", "Unreal Engine's groom importer, Blender's Alembic "
           "importer", _write_abc),
)}


def format_of(path, products=("cards", "strands", "groom")):
    """The :class:`Format` a path's suffix names; ValueError naming the path and the choices otherwise."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    fmt = FORMATS.get(ext)
    if fmt is None or fmt.product not in products:
        choices = ", ".join(s for s, f in FORMATS.items() if f.product in products)
        raise ValueError(f"{path}: unknown output format {ext or '(no suffix)'!r}; use one of {choices}")
    return fmt


def write_cards(cards, path, material=None):
    """Write :class:`artcg.geometry.cards.Cards` in the card format the suffix names, with the hair material
    (:class:`artcg.geometry.material.HairMaterial`) when given."""
    format_of(path, ("cards",)).write(cards, os.fspath(path), material)


def formats_table():
    """The table as text, one format per line (for ``--help``)."""
    return "\n".join(f"  {f.suffix:<6} {f.product:<8} {f.carries}; for {f.hosts}" for f in FORMATS.values())
