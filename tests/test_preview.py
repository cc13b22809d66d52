"""artcg preview: readable thumbnails and labels that never overlap; separate likelihood peaks."""

import itertools
import os

import numpy as np
import pytest

from artcg.hosts import cli
from artcg.hosts.preview import likelihood_peaks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _overlap(a, b):
    return not (a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1])


@pytest.fixture(scope="module")
def makehuman_run(makehuman, makehuman_dataset, tmp_path_factory):
    """The shared MakeHuman styles trained with the defaults (as README's MakeHuman command)."""
    from artcg.config import load_config
    from artcg.model.hair_model import save_model
    from artcg.model.training import train_model

    _, head = makehuman
    cfg = load_config()
    ds = makehuman_dataset
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    run = tmp_path_factory.mktemp("mh")
    save_model(model, run)
    return run, head


def test_preview_of_the_makehuman_model_is_readable(makehuman_run, tmp_path, capsys):
    from artcg.runtime.source import Source
    from artcg.runtime.generator import Generator
    from artcg.hosts.preview import preview_points, preview_sheet
    from artcg.geometry.scalp import load_head

    run, head_path = makehuman_run
    out = tmp_path / "preview.png"
    assert cli.main(["preview", str(run), "--out", str(out), "--head", head_path, "--at", "grid"]) == 0
    assert out.stat().st_size > 0
    # the layout of what the command drew, recomputed with its functions and defaults
    source = Source(run)
    head = load_head(head_path)
    latent, uv = preview_points(source, 4, "grid")
    gen = Generator(source, head=head)
    hairs = [gen.cards(z, min_likelihood=0.0) for z in latent]
    lik = np.array([h.likelihood for h in hairs])
    cards = [h.cards for h in hairs]
    sheet, layout = preview_sheet(source, source.manifold_image(), uv, lik, cards, head, 192, 4)
    os.makedirs(os.path.join(ROOT, "tests", "artifacts"), exist_ok=True)
    sheet.save(os.path.join(ROOT, "tests", "artifacts", "preview_makehuman.png"))
    labels = layout["labels"]
    assert len(labels) == len(source.names) + 16
    width, height = source.manifold_image().size
    for a, b in itertools.combinations(labels, 2):
        assert not _overlap(a, b), (a, b)
    assert all(0 <= x0 and 0 <= y0 and x1 <= width and y1 <= height for x0, y0, x1, y1 in labels)
    # every thumbnail shows the head at a readable size: at least a quarter of the view's height
    heads = [v["head_px"] for t in layout["thumbs"] for v in t]
    assert len(heads) == 32 and min(heads) >= 0.25 * 192, min(heads)


def test_peaks_are_separate_and_as_many_as_exist():
    y, x = np.mgrid[0:128, 0:128]
    bumps = [(30, 30, 1.0), (30, 90, 0.9), (95, 60, 0.8)]
    lik = sum(h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 60.0) for cy, cx, h in bumps)
    lik[10:20, 100:120] = lik.max()  # a plateau counts once
    rows, cols = likelihood_peaks(lik, 9, 10)
    assert len(rows) == 4  # three bumps and the plateau, not 9
    found = set(zip(rows.tolist(), cols.tolist()))
    assert {(30, 30), (30, 90), (95, 60)} <= found
    rows, cols = likelihood_peaks(lik, 2, 10)
    assert len(rows) == 2
