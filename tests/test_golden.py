"""CI regression on predicted strands, machine-independent by construction (see tests/make_golden.py).

The frozen model: the golden model files loaded as they are, decoded by torch and by ONNX at fixed
latents. The fit: the recipe retrained and compared on its objective and reconstruction. Both are
shown to survive another machine's rounding (1e-12 relative perturbations of the data and the
start, 5 seeds) and to fail on a 1 % lengthscale change, a wrong kernel and a changed noise floor.

Regenerate the goldens on purpose with ``python tests/make_golden.py``.
"""

import json
import os
import shutil

import numpy as np
import pytest
import torch

from make_golden import (FROZEN, LATENT, MODELS, PERTURBATION, TOLERANCE, compare, compare_fit, golden_model, load_golden,
                         recipe_config)
from artcg.model.export import export
from artcg.model.hair_model import load_model
from artcg.runtime.decoder import Runtime

SEEDS = (1, 2, 3, 4, 5)
# the fit retrained under each seed's perturbation: the first seed in the default run, the rest heavy (slow)
FIT_SEEDS = [SEEDS[0], *(pytest.param(s, marks=pytest.mark.slow) for s in SEEDS[1:])]


@pytest.fixture(scope="module", params=MODELS)
def kind(request):
    return request.param


@pytest.fixture(scope="module")
def golden(kind):
    return load_golden(kind)


@pytest.fixture(scope="module")
def frozen(kind):
    return load_model(FROZEN[kind])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("golden-data")


@pytest.fixture(scope="module")
def retrained(cache, kind):
    return golden_model(cache, kind)


def test_golden_files_match_their_recipe(golden, frozen, kind):
    np.testing.assert_array_equal(golden["latent"], LATENT)
    assert golden["strands"].shape == (len(LATENT), 90, 10, 3)
    assert json.loads(str(golden["recipe"]))["model"] == kind
    assert frozen.gplvm.kind == kind and len(frozen.names) == golden["reconstruction"].shape[0]


# --- the frozen model: no optimiser between the files and the strands


def test_frozen_torch_predictions_match_golden(frozen, golden):
    err, ok = compare(*frozen.predict(golden["latent"]), golden)
    assert ok, f"torch predictions of the golden model drifted: {err} > {TOLERANCE}"


def test_frozen_onnx_predictions_match_golden(frozen, golden, tmp_path):
    path = tmp_path / "golden.onnx"
    export(frozen, path, "float32", manifold_png=False)
    strands, variance, likelihood = Runtime(path).decode(golden["latent"])
    err, ok = compare(strands, variance, likelihood, golden)
    assert ok, f"ONNX predictions of the golden model drifted: {err} > {TOLERANCE}"


def _edited_model(kind, tmp_path, meta=None, arrays=None):
    """The golden model files with model.json keys and model.npz arrays changed on purpose."""
    folder = tmp_path / f"{kind}-changed"
    shutil.copytree(FROZEN[kind], folder)
    if meta:
        j = json.loads((folder / "model.json").read_text())
        j.update(meta)
        (folder / "model.json").write_text(json.dumps(j))
    if arrays:
        with np.load(folder / "model.npz") as z:
            a = {k: z[k] for k in z.files}
        for k, f in arrays.items():
            a[k] = f(a[k])
        np.savez(folder / "model.npz", **a)
    return load_model(folder)


def _lengthscale_up_1pct(meta):
    def edit(raw):  # lengthscale = lengthscale_min + softplus(raw), the kernels' positivity transform
        raw = raw.copy()
        ls = meta["lengthscale_min"] + np.logaddexp(0.0, raw[0])
        raw[0] = np.log(np.expm1(1.01 * ls - meta["lengthscale_min"]))
        return raw
    return edit


@pytest.mark.parametrize("change", ["lengthscale +1 %", "matern52 kernel", "noise ceiling halved"])
def test_frozen_comparison_fails_when_the_model_changes(kind, golden, tmp_path, change):
    # Both golden models end with their noise at its ceiling (train.noise_max), so the ceiling is the
    # noise bound that decides their noise; a changed floor changes neither model (it is tested on the
    # fit below, where it moves the GP-LVM's optimum).
    with open(os.path.join(FROZEN[kind], "model.json")) as f:
        meta = json.load(f)
    edits = {"lengthscale +1 %": {"arrays": {"kernel.raw_lengthscale": _lengthscale_up_1pct(meta)}},
             "matern52 kernel": {"meta": {"kernel": "matern52"}},
             "noise ceiling halved": {"meta": {"noise_max": meta["noise_max"] / 2}}}[change]
    model = _edited_model(kind, tmp_path, **edits)
    err, ok = compare(*model.predict(golden["latent"]), golden)
    assert not ok, f"{change} went unnoticed by the frozen golden: {err}"


@pytest.mark.parametrize("seed", SEEDS)
def test_frozen_golden_passes_under_another_machines_rounding(kind, golden, tmp_path, seed):
    rng = np.random.default_rng(seed)
    def perturb(a):
        return a * (1.0 + PERTURBATION * rng.standard_normal(a.shape)) if a.dtype.kind == "f" else a
    with np.load(os.path.join(FROZEN[kind], "model.npz")) as z:
        names = z.files
    model = _edited_model(kind, tmp_path, arrays={k: perturb for k in names})
    err, ok = compare(*model.predict(golden["latent"]), golden)
    assert ok, f"a 1e-12 perturbation (seed {seed}) of the model's arrays failed the frozen golden: {err}"


# --- the fit: what training finds, compared on what it means


def test_retrained_fit_matches_golden(retrained, golden, kind):
    err, ok = compare_fit(retrained, golden, kind)
    assert ok, f"the retrained {kind} fit drifted from the golden: {err}"


@pytest.mark.parametrize("seed", FIT_SEEDS)
def test_goldens_pass_under_another_machines_rounding(cache, golden, kind, seed):
    model = golden_model(cache, kind, perturb=seed)
    err, ok = compare_fit(model, golden, kind)
    assert ok, f"a 1e-12 perturbation (seed {seed}) of the data and the start failed the {kind} fit golden: {err}"


def test_fit_comparison_fails_on_a_wrong_kernel(cache, golden, kind):
    err, ok = compare_fit(golden_model(cache, kind, kernel="matern52"), golden, kind)
    assert not ok, f"a matern52 fit passed the rbf golden: {err}"


def test_fit_comparison_fails_when_a_lengthscale_changes(retrained, golden, kind):
    # a 1 % change of one lengthscale of the fitted model is a different model
    kernel = retrained.posterior.kernel
    raw = kernel.raw_lengthscale.detach().clone()
    try:
        with torch.no_grad():
            kernel.raw_lengthscale.copy_(kernel.positive.inverse(kernel.lengthscale * torch.tensor([1.01, 1.0])))
        err, ok = compare_fit(retrained, golden, kind)
    finally:
        with torch.no_grad():
            kernel.raw_lengthscale.copy_(raw)
    assert not ok, f"a perturbed lengthscale went unnoticed: {err}"
    assert compare_fit(retrained, golden, kind)[1]  # restored


def test_gplvm_fit_comparison_fails_on_a_changed_noise_floor(cache):
    # a 10x floor moves the GP-LVM's fit by ~1e-3 r at the fixed latents (its isolated optimum shows it);
    # the Bayesian fit's noise ends at its ceiling, and the change is within its rounding spread there, so
    # only the frozen golden above catches it for that model
    golden = load_golden("gplvm")
    floor = recipe_config("gplvm")["train"]["noise_floor"]
    err, ok = compare_fit(golden_model(cache, "gplvm", noise_floor=floor * 10), golden, "gplvm")
    assert not ok, f"a 10x noise floor passed the GP-LVM fit golden: {err}"
