"""Plaits (issue 28, item 7): a cap gathered at the nape or the crown into three interwoven tubes.

Extraction keeps the hair after the cap: completeness and silhouette IoU (artcg.extraction.fidelity, the measures
of benchmarks/fidelity.py) against the source mesh, plain and re-triangulated. The measure's ceiling is
the truth itself: its flow lines drawn as reference ribbons score only 0.77-0.91 IoU on these meshes
(the 0.25 r ribbons lie flat on the head, a plait is round), so IoU is held to 0.84 here.
"""

import numpy as np
import pytest
import trimesh

import artcg
from artcg.extraction.fidelity import completeness, reference_ribbons, silhouette_iou, source_surface, view_windows
from artcg.geometry.mesh import load_mesh
from artcg.extraction.synth import PLAIT_KINDS, write_set


@pytest.fixture(scope="module")
def plait_sets(tmp_path_factory):
    base = tmp_path_factory.mktemp("plaits")
    for variant, kw in (("plain", {}), ("tri", {"triangulate": True})):
        write_set(base / variant, 4, seed=0, kinds=PLAIT_KINDS, **kw)
    return base


@pytest.mark.parametrize("variant", ["plain", pytest.param("tri", marks=pytest.mark.slow)])
def test_plaits_are_extracted_whole(plait_sets, variant):
    folder = plait_sets / variant
    ds = artcg.extract([folder], head=folder / "head.obj")
    # every plait gives hair: a cap tied at the crown roots its lines at the tie, off the head, and
    # was lost whole ("no strand is rooted") before its lines grew back from the scalp
    assert len(ds) == 4
    head = trimesh.load(folder / "head.obj", process=False)
    r = ds.scalp_radius
    for i, name in enumerate(ds.names):
        mesh = source_surface(load_mesh(folder / f"{name}.obj"))
        strands = ds.strands[i][ds.real[i]]
        comp = completeness(mesh, strands, r)
        iou = silhouette_iou(mesh, reference_ribbons(strands, ds.scalp_center, r), view_windows(mesh, head))
        assert comp <= 0.10 and iou["mean"] >= 0.84, (name, comp, iou)
        assert ds.reports[i]["tubes"] == 3, name
