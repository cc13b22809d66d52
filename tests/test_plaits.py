"""Plaits (issue 28, item 7): a cap gathered at the nape or the crown into three interwoven tubes.

Extraction keeps the hair after the cap: completeness and silhouette IoU (artcg.extraction.fidelity, the
measures of benchmarks/fidelity.py) against the source mesh, per style, plain and re-triangulated; each
tube gives its centre line and the lines along its inner and outer sides, so the reference ribbons (which
lie tangent to the sphere round the head) cover the plait's depth in the side views as well. With the
centre line alone the side views of a plait stayed open (per-style IoU 0.867-0.916 on these sets).

The ceiling is not the truth's lines: drawn as reference ribbons (one line per cap sector, each tube's
centre line) they score 0.78-0.92 IoU on these meshes, below the extraction, whose streamlines fill the cap
between its sectors.
"""

import numpy as np
import pytest
import trimesh

import artcg
from artcg.extraction.fidelity import completeness, reference_ribbons, silhouette_iou, source_surface, view_windows
from artcg.extraction.synth import PLAIT_KINDS, load_truth, truth_parts, write_set
from artcg.geometry.mesh import load_mesh


@pytest.fixture(scope="module")
def plait_sets(tmp_path_factory):
    base = tmp_path_factory.mktemp("plaits")
    for variant, kw in (("plain", {}), ("tri", {"triangulate": True})):
        for kind in PLAIT_KINDS:
            write_set(base / variant / kind, 4, seed=0, kinds=(kind,), **kw)
    return base


@pytest.mark.parametrize("kind", PLAIT_KINDS)
@pytest.mark.parametrize("variant", ["plain", pytest.param("tri", marks=pytest.mark.slow)])
def test_plaits_are_extracted_whole(plait_sets, variant, kind):
    _assert_extracted_whole(plait_sets / variant / kind)


def test_plait_strands_from_under_the_cap(tmp_path):
    """A nape plait whose strands start under the cap's last rows, more than repair.root_vicinity off the
    head, where no cap line ends (seed 2: synth01's first strand starts 0.48-0.61 r off the head, the
    nearest cap line's end 0.46 r from it): repair leaves its lines floating, and they were lost whole (no
    extracted strand within 0.15 r of its middle or its tip; IoU 0.8956, completeness 0.049 r). A line
    passing over a tube's start now goes on into it (selection.continue_lines): IoU 0.915, 0.036 r."""
    write_set(tmp_path, 4, seed=2, kinds=("plait_nape",))
    _assert_extracted_whole(tmp_path)


def _assert_extracted_whole(folder):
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
        assert comp <= 0.10 and iou["mean"] >= 0.90, (name, comp, iou)
        assert ds.reports[i]["tubes"] == 3, name
        # each of the three tubes is followed to its tip (worst on these sets 0.19 r)
        truth = load_truth(folder / f"{name}.truth.npz")
        tips = [t[-1] for t, part in zip(truth, truth_parts(folder / f"{name}.truth.npz")) if part == "tube"]
        assert len(tips) == 3
        reach = np.linalg.norm(strands[:, -1][None] - np.array(tips)[:, None], axis=2).min(axis=1) / r
        assert (reach <= 0.25).all(), (name, reach)
