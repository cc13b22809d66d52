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


def test_card_layers_merge_key_by_key_and_are_checked(tmp_path):
    """[cards.layers.NAME] tables: a file or --set that changes one key keeps the other layers and keys; a new
    layer starts from the main layer's values; wrong values name the layer and key."""
    from artcg.config import ConfigError, layer_template, load_config, overrides, parse_setting, with_overrides

    path = tmp_path / "layers.toml"
    path.write_text("[cards.layers.under]\nwidth = 3.0\n\n[cards.layers.extra]\ndensity = 2.0\nislands = ['sparse']\n")
    cfg = load_config(path)
    layers = cfg["cards"]["layers"]
    assert list(layers) == ["under", "main", "top", "extra"]
    assert layers["under"]["width"] == 3.0 and layers["under"]["length"] == load_config()["cards"]["layers"]["under"]["length"]
    assert layers["extra"] == {**layer_template(), "density": 2.0, "islands": ["sparse"]}
    assert parse_setting("cards.layers.top.density=3") == ("cards", "layers", {"top": {"density": 3.0}})
    import argparse
    args = argparse.Namespace(config_set=["cards.layers.top.density=3", "cards.layers.top.width=1",
                                          "cards.layers.main.clump=0.5"], config_tables=None)
    changed = with_overrides(load_config(), overrides(args))["cards"]["layers"]
    assert changed["top"]["density"] == 3.0 and changed["top"]["width"] == 1.0 and changed["main"]["clump"] == 0.5
    assert changed["under"] == load_config()["cards"]["layers"]["under"]
    for bad, match in (({"under": {"islands": ["cap"]}}, "cards.layers.under.islands"),
                       ({"under": {"length": 0.0}}, r"cards.layers.under.length must be a number in \(0, 1\]"),
                       ({"main": {"colour": 1}}, "unknown key cards.layers.main.colour"),
                       ({"main": {"density": 1e9}}, r"cards.layers.main.density"),
                       ({"bad name": {}}, "a layer name")):
        with pytest.raises(ConfigError, match=match):
            load_config(overrides={"cards": {"layers": bad}})
    with pytest.raises(ConfigError, match=r"cards.lods\[1\]"):
        load_config(overrides={"cards": {"lods": [{"density": 1.0, "width": 1.0, "segments": 0, "cap": 1}, {"density": 1.0}]}})
    with pytest.raises(ConfigError, match="write a layer's key as"):
        parse_setting("cards.layers.top.colour=3")
