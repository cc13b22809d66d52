import os

import pytest

from artcg.config import ConfigError, load_config
from artcg.geometry.scalp import root_directions

CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


@pytest.mark.parametrize("name, values", [("default", 10260), ("small", 2700), ("large", 38850)])
def test_shipped_configs_give_the_dissertation_sizes(name, values):
    cfg = load_config(os.path.join(CONFIGS, name + ".toml"))
    r = cfg["roots"]
    s = len(root_directions(r["polar_range"], r["polar_count"], r["azimuth_range"], r["azimuth_count"]))
    assert s * cfg["strands"]["points"] * 3 == values


def test_default_toml_equals_builtin_defaults():
    assert load_config(os.path.join(CONFIGS, "default.toml")) == load_config()


@pytest.mark.parametrize("text, message", [
    ("[roots]\npolar_cuont = 3\n", "unknown key roots.polar_cuont"),
    ("[rootz]\n", "unknown table"),
    ("[selection]\noperator = 'best'\n", "selection.operator"),
    ("[strands]\npoints = 1\n", "strands.points"),
    ("[scalp]\ncenter = [0, 0, 0]\n", "go together"),
    ("not = [toml", "not valid TOML"),
    ("[train]\nnoise = 'auto'\n", "train.noise must be a finite non-negative number or \"pca\""),
    ("[train]\nnoise = 1e-7\n", "must exceed train.noise_floor"),
    ("[train]\nrestarts = 'many'\n", "train.restarts must be an integer in [0, 100] or \"auto\""),
])
def test_bad_config(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_missing_config(tmp_path):
    with pytest.raises(ConfigError, match="no such config"):
        load_config(tmp_path / "nope.toml")
