"""CI regression on predicted strands: retrain the golden recipe, export, compare with tests/golden.

Regenerate the golden on purpose with ``python tests/make_golden.py``.
"""

import numpy as np
import pytest
import torch

from make_golden import LATENT, MODELS, TOLERANCE, compare, golden_model, load_golden
from artcg.decoder import export
from artcg.runtime import Runtime


@pytest.fixture(scope="module", params=MODELS)
def kind(request):
    return request.param


@pytest.fixture(scope="module")
def retrained(tmp_path_factory, kind):
    return golden_model(tmp_path_factory.mktemp("golden-data"), kind)


@pytest.fixture(scope="module")
def golden(kind):
    return load_golden(kind)


def test_golden_file_matches_its_recipe(golden):
    np.testing.assert_array_equal(golden["latent"], LATENT)
    assert golden["strands"].shape == (len(LATENT), 90, 10, 3)


def test_torch_predictions_match_golden(retrained, golden):
    err, ok = compare(*retrained.predict(golden["latent"]), golden)
    assert ok, f"torch predictions drifted from the golden: {err} > {TOLERANCE}"


def test_onnx_predictions_match_golden(retrained, golden, tmp_path):
    path = tmp_path / "golden.onnx"
    export(retrained, path, "float32", manifold_png=False)
    strands, variance, likelihood = Runtime(path).decode(golden["latent"])
    err, ok = compare(strands, variance, likelihood, golden)
    assert ok, f"ONNX predictions drifted from the golden: {err} > {TOLERANCE}"


def test_comparison_fails_when_the_model_changes(retrained, golden):
    # a 1 % change of one lengthscale is a different model: the regression must notice
    kernel = retrained.posterior.kernel
    raw = kernel.raw_lengthscale.detach().clone()
    try:
        with torch.no_grad():
            kernel.raw_lengthscale.copy_(kernel.positive.inverse(kernel.lengthscale * torch.tensor([1.01, 1.0])))
        err, ok = compare(*retrained.predict(golden["latent"]), golden)
    finally:
        with torch.no_grad():
            kernel.raw_lengthscale.copy_(raw)
    assert not ok, f"a perturbed lengthscale went unnoticed: {err}"
    assert compare(*retrained.predict(golden["latent"]), golden)[1]  # restored
