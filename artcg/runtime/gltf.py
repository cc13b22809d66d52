"""glTF 2.0 of hair cards, written directly (numpy, json, struct): what a hair shader needs, validator-clean.

One mesh per level of detail, sharing one material and one atlas texture: the finest level's node is
the one scene's, and the coarser levels' nodes are its ``MSFT_lod`` levels (the extension's ``ids``,
finest first, with ``MSFT_screencoverage`` in its extras), so a viewer that ignores the extension
(three.js, Blender's importer) shows the finest level alone and an engine that reads it switches. Each primitive
has POSITION, NORMAL, TANGENT (along the strand, w = 1), TEXCOORD_0 (glTF's v = 1 - ours: image rows
from the top) and COLOR_0 (the last two when the cards have them) (RGBA: darker roots, the cap's soft edge in alpha), uint32 triangle
indices. The material is metallic-roughness with the atlas as base colour (alphaMode MASK or BLEND,
double-sided) and ``KHR_materials_anisotropy`` (strength ``material.anisotropy``, rotation 0: along
the tangent). The sampler is linear with trilinear mipmaps, clamped to the edge (an atlas).

:func:`gltf_document` builds the JSON and the binary buffer; :func:`glb_bytes` and :func:`gltf_text`
pack them. Used by :data:`artcg.runtime.writers.FORMATS`' ``.glb`` and ``.gltf``.
"""

from __future__ import annotations

import base64
import io
import json
import struct

import numpy as np

ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
FLOAT, UNSIGNED_INT = 5126, 5125
LINEAR, LINEAR_MIPMAP_LINEAR, CLAMP_TO_EDGE = 9729, 9987, 33071


def _png(material):
    buf = io.BytesIO()
    material.texture.save(buf, format="PNG")
    return buf.getvalue()


def gltf_document(levels, material, names=None):
    """(JSON dict, binary bytes) of cards at one or more levels of detail.

    levels : list of :class:`artcg.geometry.cards.Cards` (LOD0 first); COLOR_0 and TANGENT where they have
        colors and tangents
    material : :class:`artcg.geometry.material.HairMaterial` or None (no material: the glTF default)
    names : list of str, one per level (default "artcg_hair_lod<k>")
    """
    chunks, views, accessors = [], [], []
    offset = 0

    def add(data, target=None):
        nonlocal offset
        data = bytes(data)
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data), **({"target": target} if target else {})})
        pad = (-len(data)) % 4
        chunks.append(data + b"\0" * pad)
        offset += len(data) + pad
        return len(views) - 1

    def accessor(array, kind, target, bounds=False):
        a = np.ascontiguousarray(array)
        acc = {"bufferView": add(a.tobytes(), target), "componentType": UNSIGNED_INT if a.dtype == np.uint32 else FLOAT,
               "count": int(len(a)), "type": kind}
        if bounds:
            acc["min"] = [float(x) for x in a.min(0)] if a.ndim == 2 else [int(a.min())]
            acc["max"] = [float(x) for x in a.max(0)] if a.ndim == 2 else [int(a.max())]
        accessors.append(acc)
        return len(accessors) - 1

    meshes, nodes = [], []
    for k, cards in enumerate(levels):
        name = names[k] if names else f"artcg_hair_lod{k}"
        v = np.asarray(cards.vertices, np.float32)
        if len(v) == 0:  # (no hair at all: an empty node keeps the levels' count)
            nodes.append({"name": name})
            continue
        n = _unit(np.asarray(cards.normals, np.float32))
        uv = np.asarray(cards.uv, np.float32).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        tris = np.asarray(cards.triangles, np.uint32).reshape(-1)
        attributes = {"POSITION": accessor(v, "VEC3", ARRAY_BUFFER, bounds=True),
                      "NORMAL": accessor(n, "VEC3", ARRAY_BUFFER)}
        if cards.tangents is not None:
            t = np.asarray(cards.tangents, np.float32).copy()
            t[:, :3] = _unit(t[:, :3])
            t[:, 3] = np.where(t[:, 3] < 0, -1.0, 1.0)
            attributes["TANGENT"] = accessor(t, "VEC4", ARRAY_BUFFER)
        attributes["TEXCOORD_0"] = accessor(uv, "VEC2", ARRAY_BUFFER)
        if cards.colors is not None:
            attributes["COLOR_0"] = accessor(np.clip(np.asarray(cards.colors, np.float32), 0.0, 1.0), "VEC4",
                                             ARRAY_BUFFER)
        prim = {"attributes": attributes, "indices": accessor(tris, "SCALAR", ELEMENT_ARRAY_BUFFER), "mode": 4}
        prim["material"] = 0
        meshes.append({"name": name, "primitives": [prim]})
        nodes.append({"name": name, "mesh": len(meshes) - 1})
    used = []
    if len(nodes) > 1:
        nodes[0]["extensions"] = {"MSFT_lod": {"ids": list(range(1, len(nodes)))}}
        # the screen share (of the viewport's height) above which each level is drawn, finest first
        nodes[0]["extras"] = {"MSFT_screencoverage": [round(0.5 ** (k + 1), 4) for k in range(len(nodes))]}
        used.append("MSFT_lod")
    doc = {"asset": {"version": "2.0", "generator": "artcg"}, "scene": 0,
           "scenes": [{"name": "artcg_hair", "nodes": [0]}], "nodes": nodes, "meshes": meshes,
           "accessors": accessors}
    if material is None:  # the cards as they are: a plain double-sided material
        doc["materials"] = [{"name": "artcg_hair", "pbrMetallicRoughness": {"metallicFactor": 0.0}, "doubleSided": True}]
    else:
        image_view = add(_png(material))
        mat = {"name": "artcg_hair",
               "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0,
                                        "roughnessFactor": float(material.roughness)},
               "alphaMode": material.alpha_mode, "doubleSided": True}
        if material.alpha_mode == "MASK":
            mat["alphaCutoff"] = float(material.alpha_cutoff)
        if material.anisotropy > 0:
            mat["extensions"] = {"KHR_materials_anisotropy": {"anisotropyStrength": float(material.anisotropy),
                                                              "anisotropyRotation": 0.0}}
            used.append("KHR_materials_anisotropy")
        doc.update(materials=[mat], textures=[{"sampler": 0, "source": 0}],
                   images=[{"bufferView": image_view, "mimeType": "image/png"}],
                   samplers=[{"magFilter": LINEAR, "minFilter": LINEAR_MIPMAP_LINEAR, "wrapS": CLAMP_TO_EDGE,
                              "wrapT": CLAMP_TO_EDGE}])
    if used:
        doc["extensionsUsed"] = used
    doc["bufferViews"] = views
    binary = b"".join(chunks)
    doc["buffers"] = [{"byteLength": len(binary)}]
    return doc, binary


def _unit(v):
    length = np.linalg.norm(v, axis=1, keepdims=True)
    out = v / np.maximum(length, 1e-12)
    bad = (length[:, 0] < 1e-6)
    out[bad] = (0.0, 1.0, 0.0)
    return out.astype(np.float32)


def glb_bytes(levels, material, names=None):
    """The binary glTF (.glb) of :func:`gltf_document`."""
    doc, binary = gltf_document(levels, material, names)
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * ((-len(text)) % 4)
    binary += b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def gltf_text(levels, material, names=None):
    """A self-contained .gltf (JSON, the buffer as a data URI) of :func:`gltf_document`."""
    doc, binary = gltf_document(levels, material, names)
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
    return json.dumps(doc, separators=(",", ":"))
