"""Import a GLB written by `artcg generate` into Blender (bpy as a module) and report its material.

    python tests/blender_glb.py HAIR.glb OUT.json   (run with the Blender Python, see tests/test_blender.py)
"""

import json
import sys

import bpy


def main():
    glb, out = sys.argv[1], sys.argv[2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = {"import": sorted(bpy.ops.import_scene.gltf(filepath=glb))}
    meshes = sorted((o for o in bpy.context.scene.objects if o.type == "MESH"), key=lambda o: o.name)
    result["meshes"] = len(meshes)
    result["names"] = [o.name for o in meshes]
    result["faces_per_mesh"] = [len(o.data.polygons) for o in meshes]
    mat = meshes[0].active_material
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    images = [n for n in tree.nodes if n.type == "TEX_IMAGE"]

    def upstream(socket):
        """Node types feeding a socket, followed back through any math/mix nodes."""
        seen, todo = [], [link.from_node for link in socket.links]
        while todo:
            node = todo.pop()
            seen.append(node.type)
            todo += [link.from_node for s in node.inputs for link in s.links]
        return seen

    result.update(
        material=mat.name,
        images=[list(n.image.size) for n in images if n.image],
        base_color_from=upstream(bsdf.inputs["Base Color"]),
        alpha_from=upstream(bsdf.inputs["Alpha"]),
        render_method=getattr(mat, "surface_render_method", None),
        blend_method=getattr(mat, "blend_method", None),
        backface_culling=mat.use_backface_culling,
        roughness=bsdf.inputs["Roughness"].default_value,
        uv_layers=len(meshes[0].data.uv_layers),
        faces=len(meshes[0].data.polygons),
        color_attributes=[a.name for a in meshes[0].data.color_attributes],
        anisotropic=bsdf.inputs["Anisotropic"].default_value if "Anisotropic" in bsdf.inputs else None,
        anisotropic_from=upstream(bsdf.inputs["Anisotropic"]) if "Anisotropic" in bsdf.inputs else [],
        tangent_from=upstream(bsdf.inputs["Tangent"]) if "Tangent" in bsdf.inputs else [],
    )
    with open(out, "w") as f:
        json.dump(result, f)


main()
