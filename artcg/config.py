"""Configs: plain TOML files over built-in defaults (see configs/default.toml)."""

from __future__ import annotations

import copy
import math
import json
import os
import re
import tomllib

from .files import InputError

DEFAULTS = {
    "mesh": {"up": "y"},
    "scalp": {"center": None, "radius": None, "fit_top_fraction": 0.55},
    "roots": {"polar_range": [8.0, 115.0], "polar_count": 18,
              "azimuth_range": [-180.0, 180.0], "azimuth_count": 19},
    "strands": {"points": 10, "sampling": "arclength", "curvature_weight": 4.0},
    "repair": {"root_vicinity": 0.35, "attach_vicinity": 0.12, "min_length": 0.08},
    "selection": {"operator": "nearest", "vicinity": 0.3, "pass_over": True, "over_height": 2.0,
                  "interpolate": True},
    "augment": {"mirror": False},
    # the GP-LVM (train.py); command-line options override these
    "train": {"model": "gplvm", "inducing": 10, "x_variance": 0.1, "kernel": "rbf", "latent_dim": 2, "ard": True, "mean": "data", "scalp_lift": 0.05,
              "prior": False, "noise": "pca", "noise_floor": 1e-6, "noise_max": 1e-3, "lengthscale_min": 1.5,
              "representation": "root_frame", "init": "mds", "adam_iters": 100, "adam_lr": 0.05,
              "lbfgs_iters": 500, "restarts": "auto", "seed": 0, "manifold_size": 512, "manifold_margin": 0.15},
    # hair cards from predicted strands (artcg generate / preview)
    "cards": {"width": 0.15, "tip": 0.5, "profile": "linear", "segments": 0, "crossed": False,
              "v_scale": "card", "color": "#3b2619", "tip_color": "#8c6a48", "alpha_mode": "MASK",
              "alpha_cutoff": 0.4, "roughness": 0.65, "cap": True, "cap_offset": 0.01, "root_shade": 0.55,
              "anisotropy": 0.6, "tuck": 0.03, "root_width": 0.6, "tip_reach": 0.05,
              # layers of cards (artcg/geometry/layers.py), drawn in this order; width is a factor on cards.width
              "layers": {
                  "under": {"guides": False, "density": 25.0, "width": 2.0, "length": 0.5, "islands": ["clump2"],
                            "clump": 0.0, "shade": 0.75, "segments": 4, "seed": 1},
                  "main": {"guides": True, "density": 25.0, "width": 1.8, "length": 1.0,
                           "islands": ["clump", "clump2"], "clump": 0.25, "shade": 1.0, "segments": 0, "seed": 2},
                  "top": {"guides": False, "density": 6.0, "width": 0.4, "length": 1.0, "islands": ["sparse", "flyaway"],
                          "clump": 0.0, "shade": 1.0, "segments": 0, "seed": 3},
              },
              # levels of detail: factors on every layer's density and width, the segments of every card, and
              # the base cap's grid divided by cap (1, 2 or 4)
              "lods": [{"density": 1.0, "width": 1.0, "segments": 0, "cap": 1},
                       {"density": 0.5, "width": 1.3, "segments": 5, "cap": 2},
                       {"density": 0.0, "width": 1.8, "segments": 3, "cap": 4}]},
    # generation: scalp repair margin (scalp radii) and the likelihood below which latents are refused
    "generate": {"margin": 0.02, "smooth": 3, "refine": 4, "min_likelihood": 0.0, "min_plausibility": 0.0},
    # strand grooms: child strands, widths (scalp radii), curve basis, units (artcg/geometry/groom.py)
    "groom": {"strands": 20000, "width": 0.002, "tip": 0.25, "basis": "catmull_rom", "seed": 0, "clump": 0.0,
              "meters_per_unit": 1.0, "head": True},
}

# the tables that define extraction (mesh -> generative input): two datasets are comparable,
# and a new mesh can be projected into a model, only if these agree
EXTRACTION_TABLES = ("mesh", "roots", "strands", "repair", "selection")


ALPHA_MODES = ("MASK", "BLEND")  # glTF's alphaMode values the cards use
_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_color(value, name="cards.color"):
    """(3,) floats in [0, 1] from "#rrggbb" or [r, g, b] in [0, 1]; ValueError saying which key is wrong."""
    if isinstance(value, str):
        m = _HEX.match(value.strip())
        if m:
            return tuple(int(m.group(1)[i:i + 2], 16) / 255.0 for i in (0, 2, 4))
    elif (isinstance(value, (list, tuple)) and len(value) == 3
          and all(isinstance(c, (int, float)) and not isinstance(c, bool) and 0 <= c <= 1 for c in value)):
        return tuple(float(c) for c in value)
    raise ValueError(f"{name} must be a colour \"#rrggbb\" or [r, g, b] in [0, 1], got {value!r}")


class ConfigError(InputError):
    """A config file or value is wrong; the message names the file and key."""


def _real(v, lo=0.0, hi=math.inf, finite=True):
    """v is a real number (not a bool) in [lo, hi]; NaN never is, inf only when ``finite`` is False."""
    return (isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi
            and (math.isfinite(v) or not finite))


def _int(v, lo, hi):
    """v is an integer (not a bool) in [lo, hi]."""
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


# bounds on work: a config can ask for a lot, but not for more than one machine can do
MAX_GRID_SIDE, MAX_POINTS, MAX_VALUES, MAX_ITERS = 1000, 1000, 2_000_000, 1_000_000


def _check(cfg, source):
    """Raise ConfigError naming ``source`` and the key when a value of the resolved ``cfg`` is wrong."""
    def fail(msg):
        raise ConfigError(f"{source}: {msg}")

    for check in (_check_extraction, _check_train, _check_cards, _check_generate_and_scalp, _check_groom):
        check(cfg, fail)


def _check_extraction(cfg, fail):
    """The tables that decide the generative input: roots, strands, selection, mesh, repair."""
    r = cfg["roots"]
    for k in ("polar_count", "azimuth_count"):
        if not _int(r[k], 1, MAX_GRID_SIDE):
            fail(f"roots.{k} must be an integer in [1, {MAX_GRID_SIDE}], got {r[k]!r}")
    for k in ("polar_range", "azimuth_range"):
        if not (isinstance(r[k], list) and len(r[k]) == 2 and all(_real(x, -math.inf) for x in r[k])):
            fail(f"roots.{k} must be two finite numbers [from, to] in degrees, got {r[k]!r}")
    if not 0 <= r["polar_range"][0] <= r["polar_range"][1] <= 180:
        fail(f"roots.polar_range must satisfy 0 <= from <= to <= 180, got {r['polar_range']}")
    if not -360 <= r["azimuth_range"][0] <= r["azimuth_range"][1] <= r["azimuth_range"][0] + 360:
        fail(f"roots.azimuth_range must satisfy from <= to <= from + 360 (degrees), got {r['azimuth_range']}")
    s = cfg["strands"]
    if not _int(s["points"], 2, MAX_POINTS):
        fail(f"strands.points must be an integer in [2, {MAX_POINTS}], got {s['points']!r}")
    values = r["polar_count"] * r["azimuth_count"] * s["points"] * 3
    if values > MAX_VALUES:
        fail(f"roots.polar_count x roots.azimuth_count x strands.points x 3 = {values:,} values per hairstyle, "
             f"more than the {MAX_VALUES:,} a GP-LVM on this machine class can hold; use fewer roots or points")
    if s["sampling"] not in ("arclength", "curvature"):
        fail(f"strands.sampling must be 'arclength' or 'curvature', got {s['sampling']!r}")
    if cfg["selection"]["operator"] not in ("nearest", "average", "unique"):
        fail(f"selection.operator must be 'nearest', 'average' or 'unique', got {cfg['selection']['operator']!r}")
    for key in ("pass_over", "interpolate"):
        if not isinstance(cfg["selection"][key], bool):
            fail(f"selection.{key} must be true or false, got {cfg['selection'][key]!r}")
    if cfg["mesh"]["up"] not in ("y", "z"):
        fail(f"mesh.up must be 'y' or 'z', got {cfg['mesh']['up']!r}")
    for table, key in (("repair", "root_vicinity"), ("repair", "attach_vicinity"), ("repair", "min_length"),
                       ("selection", "vicinity"), ("selection", "over_height"), ("strands", "curvature_weight")):
        v = cfg[table][key]
        if not _real(v):
            fail(f"{table}.{key} must be a finite non-negative number, got {v!r}")


def _check_train(cfg, fail):
    t = cfg["train"]
    r = t["restarts"]
    if r != "auto" and not _int(r, 0, 100):
        fail(f"train.restarts must be an integer in [0, 100] or \"auto\", got {t['restarts']!r}")
    for key, lo, hi in (("latent_dim", 1, 64), ("adam_iters", 0, MAX_ITERS), ("lbfgs_iters", 0, MAX_ITERS),
                        ("seed", 0, 2**63 - 1), ("manifold_size", 8, 4096)):
        if not _int(t[key], lo, hi):
            fail(f"train.{key} must be an integer in [{lo}, {hi}], got {t[key]!r}")
    if t["noise"] != "pca" and not _real(t["noise"]):
        fail(f"train.noise must be a finite non-negative number or \"pca\", got {t['noise']!r}")
    for key in ("noise_floor", "adam_lr", "scalp_lift", "manifold_margin"):
        if not _real(t[key]):
            fail(f"train.{key} must be a finite non-negative number, got {t[key]!r}")
    if t["noise"] != "pca" and not t["noise"] > t["noise_floor"]:
        fail(f"train.noise ({t['noise']}) must exceed train.noise_floor ({t['noise_floor']})")
    if not _real(t["noise_max"], finite=False) or not t["noise_max"] > t["noise_floor"]:
        fail(f"train.noise_max must be a number above train.noise_floor ({t['noise_floor']}), got {t['noise_max']!r}")
    if not _real(t["lengthscale_min"]):
        fail(f"train.lengthscale_min must be a finite non-negative number, got {t['lengthscale_min']!r}")
    if t["representation"] not in ("world", "root_frame"):
        fail(f"train.representation must be 'world' or 'root_frame', got {t['representation']!r}")
    if t["init"] not in ("pca", "mds"):
        fail(f"train.init must be 'pca' or 'mds', got {t['init']!r}")
    if t["model"] not in ("gplvm", "bayesian"):
        fail(f"train.model must be 'gplvm' or 'bayesian', got {t['model']!r}")
    if not _int(t["inducing"], 1, 10000):
        fail(f"train.inducing must be an integer in [1, 10000], got {t['inducing']!r}")
    if not _real(t["x_variance"]) or not t["x_variance"] > 0:
        fail(f"train.x_variance must be a positive number, got {t['x_variance']!r}")
    if t["mean"] not in ("data", "scalp"):
        fail(f"train.mean must be 'data' or 'scalp', got {t['mean']!r}")
    for key in ("ard", "prior"):
        if not isinstance(t[key], bool):
            fail(f"train.{key} must be true or false, got {t[key]!r}")
    if not isinstance(t["kernel"], str) or not t["kernel"]:
        fail(f"train.kernel must be a kernel name such as 'rbf' or 'rbf+linear', got {t['kernel']!r}")


def _check_cards(cfg, fail):
    c = cfg["cards"]
    if not _real(c["width"], hi=10.0):
        fail(f"cards.width must be a number in [0, 10] (scalp radii), got {c['width']!r}")
    if not _real(c["tip"], hi=1.0):
        fail(f"cards.tip must be a number in [0, 1] (a fraction of the root width), got {c['tip']!r}")
    if c["profile"] not in ("linear", "quadratic", "constant"):
        fail(f"cards.profile must be 'linear', 'quadratic' or 'constant', got {c['profile']!r}")
    if not isinstance(c["segments"], int) or isinstance(c["segments"], bool) or not 0 <= c["segments"] <= 256:
        fail(f"cards.segments must be 0 (one quad per strand segment) or an integer up to 256, got {c['segments']!r}")
    if c["v_scale"] not in ("card", "longest"):
        fail(f"cards.v_scale must be 'card' (v 0..1 on every card) or 'longest' (constant texel density), "
             f"got {c['v_scale']!r}")
    for key in ("color", "tip_color"):
        try:
            parse_color(c[key], f"cards.{key}")
        except ValueError as exc:
            fail(str(exc))
    if c["alpha_mode"] not in ALPHA_MODES:
        fail(f"cards.alpha_mode must be 'MASK' (alpha test) or 'BLEND', got {c['alpha_mode']!r}")
    if not isinstance(c["cap"], bool):
        fail(f"cards.cap must be true (a base cap under the cards) or false, got {c['cap']!r}")
    for key, lo, hi in (("alpha_cutoff", 0.0, 1.0), ("roughness", 0.0, 1.0), ("cap_offset", 0.0, 0.2),
                        ("root_shade", 0.0, 1.0), ("anisotropy", 0.0, 1.0), ("tuck", 0.0, 0.2), ("tip_reach", 0.0, 0.5),
                        ("root_width", 0.0, 1.0)):
        v = c[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not lo <= v <= hi:  # NaN fails too
            fail(f"cards.{key} must be a number in [{lo:g}, {hi:g}], got {v!r}")
    _check_layers(c, fail)


CARD_ISLANDS = ("clump", "clump2", "sparse", "flyaway")  # the atlas islands a card may use (geometry.material.ISLANDS)
MAX_LAYERS, MAX_LODS, MAX_CARD_CHILDREN = 8, 4, 200_000
_LAYER_NAME = re.compile(r"^[A-Za-z0-9_]{1,32}$")


def layer_template():
    """The keys and default values a new ``[cards.layers.NAME]`` table starts from (the main layer's)."""
    return copy.deepcopy(DEFAULTS["cards"]["layers"]["main"])


def _merged(table, key, old, value):
    """``value`` set over ``old`` for ``table.key``: the cards' layer tables merge key by key (a config
    that sets ``[cards.layers.under] width`` keeps the other layers and the under layer's other keys; a
    new layer name starts from :func:`layer_template`); every other key is replaced."""
    if table == "cards" and key == "layers" and isinstance(old, dict) and isinstance(value, dict):
        out = {name: dict(layer) for name, layer in old.items()}
        for name, layer in value.items():
            out[name] = {**out.get(name, layer_template()), **layer} if isinstance(layer, dict) else layer
        return out
    return copy.deepcopy(value)


def _check_layers(c, fail):
    layers, template = c["layers"], layer_template()
    if not isinstance(layers, dict) or not 1 <= len(layers) <= MAX_LAYERS:
        fail(f"cards.layers must be 1 to {MAX_LAYERS} tables [cards.layers.NAME], got {layers!r}")
    children = 0.0
    for name, layer in layers.items():
        where = f"cards.layers.{name}"
        if not _LAYER_NAME.match(str(name)):
            fail(f"{where}: a layer name is letters, digits and _ (at most 32)")
        if not isinstance(layer, dict):
            fail(f"{where} must be a table of {', '.join(template)}, got {layer!r}")
        unknown = sorted(set(layer) - set(template))
        if unknown:
            fail(f"unknown key {where}.{unknown[0]}; known: {', '.join(template)}")
        if not isinstance(layer["guides"], bool):
            fail(f"{where}.guides must be true (a card on every guide strand) or false, got {layer['guides']!r}")
        for key, lo, hi in (("density", 0.0, 2000.0), ("width", 0.0, 20.0), ("clump", 0.0, 1.0), ("shade", 0.0, 1.0)):
            if not _real(layer[key], lo, hi):
                fail(f"{where}.{key} must be a number in [{lo:g}, {hi:g}], got {layer[key]!r}")
        if not _real(layer["length"], 0.0, 1.0) or not layer["length"] > 0:
            fail(f"{where}.length must be a number in (0, 1] (a share of the guide strand), got {layer['length']!r}")
        if not _int(layer["segments"], 0, 256):
            fail(f"{where}.segments must be 0 (the cards' segments) or an integer up to 256, got {layer['segments']!r}")
        if not _int(layer["seed"], 0, 2**63 - 1):
            fail(f"{where}.seed must be a non-negative integer, got {layer['seed']!r}")
        isl = layer["islands"]
        if not (isinstance(isl, list) and isl and all(x in CARD_ISLANDS for x in isl)):
            fail(f"{where}.islands must be a non-empty list of atlas islands ({', '.join(CARD_ISLANDS)}), got {isl!r}")
        children += 4 * math.pi * layer["density"]
    lods = c["lods"]
    if not isinstance(lods, list) or not 1 <= len(lods) <= MAX_LODS:
        fail(f"cards.lods must be a list of 1 to {MAX_LODS} levels {{density, width, segments, cap}}, got {lods!r}")
    for k, level in enumerate(lods):
        if not isinstance(level, dict) or set(level) != {"density", "width", "segments", "cap"}:
            fail(f"cards.lods[{k}] must be a table {{density = .., width = .., segments = .., cap = ..}}, got {level!r}")
        if level["cap"] not in (1, 2, 4) or isinstance(level["cap"], bool):
            fail(f"cards.lods[{k}].cap must be 1, 2 or 4 (the base cap's grid divided by it), got {level['cap']!r}")
        if not _real(level["density"], 0.0, 10.0) or not _real(level["width"], 0.0, 10.0):
            fail(f"cards.lods[{k}]: density and width are factors in [0, 10], got {level!r}")
        if not _int(level["segments"], 0, 256):
            fail(f"cards.lods[{k}].segments must be 0 (each layer's) or an integer up to 256, got {level['segments']!r}")
        children_k = children * level["density"]
        if children_k > MAX_CARD_CHILDREN:
            fail(f"cards.layers' densities ask for {children_k:,.0f} child cards at level {k}, more than "
                 f"{MAX_CARD_CHILDREN:,}")


def _check_generate_and_scalp(cfg, fail):
    g = cfg["generate"]
    if not isinstance(g["smooth"], int) or isinstance(g["smooth"], bool) or not 0 <= g["smooth"] <= 100:
        fail(f"generate.smooth must be an integer in [0, 100], got {g['smooth']!r}")
    if not isinstance(g["refine"], int) or isinstance(g["refine"], bool) or not 1 <= g["refine"] <= 16:
        fail(f"generate.refine must be an integer in [1, 16] (pieces each strand segment is split in for the scalp "
             f"repair), got {g['refine']!r}")
    if not _real(g["margin"], hi=1.0):
        fail(f"generate.margin must be a number in [0, 1] (scalp radii above the head), got {g['margin']!r}")
    for key in ("min_likelihood", "min_plausibility"):
        if not _real(g[key], hi=1.0):
            fail(f"generate.{key} must be in [0, 1], got {g[key]!r}")
    sc = cfg["scalp"]
    if (sc["center"] is None) != (sc["radius"] is None):
        fail("scalp.center and scalp.radius go together: give both, or neither to fit the sphere to --head")
    if sc["center"] is not None and (not isinstance(sc["center"], list) or len(sc["center"]) != 3
                                     or not all(_real(v, -math.inf) for v in sc["center"])
                                     or not _real(sc["radius"]) or not sc["radius"] > 0):
        fail(f"scalp.center must be 3 finite numbers and scalp.radius a finite positive number, "
             f"got {sc['center']}, {sc['radius']}")
    if not _real(sc["fit_top_fraction"]) or not 0 < sc["fit_top_fraction"] <= 1:
        fail(f"scalp.fit_top_fraction must be in (0, 1] (the top share of the head the sphere is fitted to), "
             f"got {sc['fit_top_fraction']!r}")


MAX_CHILD_STRANDS = 2_000_000


def _check_groom(cfg, fail):
    g = cfg["groom"]
    if not _int(g["strands"], 0, MAX_CHILD_STRANDS):
        fail(f"groom.strands must be an integer in [0, {MAX_CHILD_STRANDS:,}] (child strands), got {g['strands']!r}")
    if not _int(g["seed"], 0, 2**63 - 1):
        fail(f"groom.seed must be a non-negative integer, got {g['seed']!r}")
    if not _real(g["width"], hi=1.0) or not g["width"] > 0:
        fail(f"groom.width must be a number in (0, 1] (strand diameter, scalp radii), got {g['width']!r}")
    for key in ("tip", "clump"):
        if not _real(g[key], hi=1.0):
            fail(f"groom.{key} must be a number in [0, 1], got {g[key]!r}")
    if g["basis"] not in ("catmull_rom", "linear"):
        fail(f"groom.basis must be 'catmull_rom' (cubic through the points) or 'linear', got {g['basis']!r}")
    if not _real(g["meters_per_unit"]) or not g["meters_per_unit"] > 0:
        fail(f"groom.meters_per_unit must be a positive number (metres in one mesh unit), "
             f"got {g['meters_per_unit']!r}")
    if not isinstance(g["head"], bool):
        fail(f"groom.head must be true or false, got {g['head']!r}")


def resolved(config):
    """A model's stored config completed with today's defaults (older runs lack newer tables and keys)."""
    cfg = copy.deepcopy(DEFAULTS)
    if not isinstance(config, (dict, type(None))):
        raise ConfigError(f"a stored config must be a JSON object of tables, got {type(config).__name__}")
    for table, values in (config or {}).items():
        if table in cfg and isinstance(values, dict):
            for key, value in values.items():
                cfg[table][key] = _merged(table, key, cfg[table].get(key), value)
    return cfg


def checked(cfg, source="command-line options"):
    """``cfg`` (a resolved config, e.g. a model's with command-line overrides) after the same checks as
    :func:`load_config`; raises ConfigError naming the key."""
    _check(cfg, source)
    return cfg


def load_config(path=None, overrides=None, overrides_source="command-line options"):
    """Read a TOML config over the defaults and validate it.

    Parameters
    ----------
    path : str, optional
        A TOML file; its tables and keys must be ones that DEFAULTS has.
    overrides : dict, optional
        ``{table: {key: value}}`` applied last (command-line options).
    overrides_source : str
        What errors in ``overrides`` are attributed to.

    Returns
    -------
    dict, the resolved config (every key present).

    Raises
    ------
    ConfigError
        Naming the file (or ``overrides_source``) and the key.
    """
    cfg = copy.deepcopy(DEFAULTS)
    layers = []
    if path is not None:
        source = os.fspath(path)
        try:
            with open(path, "rb") as f:
                layers.append((tomllib.load(f), source))
        except FileNotFoundError:
            raise ConfigError(f"{source}: no such config file") from None
        except IsADirectoryError:
            raise ConfigError(f"{source}: is a folder; --config takes a TOML file such as configs/default.toml") from None
        except OSError as exc:
            raise ConfigError(f"{source}: cannot read the config file ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{source}: not a text file; a config is TOML text (see configs/default.toml)") from None
        except (tomllib.TOMLDecodeError, RecursionError) as exc:
            raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    if overrides:
        layers.append((overrides, overrides_source))
    for layer, source in layers:
        for table, values in layer.items():
            if table not in cfg:
                raise ConfigError(f"{source}: unknown table [{table}]; known: {', '.join(cfg)}")
            if not isinstance(values, dict):
                raise ConfigError(f"{source}: {table} must be a table ([{table}] followed by its keys), "
                                  f"got {values!r}")
            for key, value in values.items():
                if key not in cfg[table]:
                    raise ConfigError(f"{source}: unknown key {table}.{key}; known: {', '.join(cfg[table])}")
                cfg[table][key] = _merged(table, key, cfg[table][key], value)
        _check(cfg, source)  # after each layer, so an error names the layer that made it
    if not layers:
        _check(cfg, "built-in defaults")
    return cfg


# Command-line spellings of config keys: one table, from which train.py, export.py and every artcg verb
# take their everyday flags (each program names the ones it offers). Any key is also ``--set table.key=value``.
ALIASES = {
    "--kernel": ("train", "kernel", "rbf, exponential, linear, matern32, matern52, bias, white or a sum (rbf+linear)"),
    "--model": ("train", "model", "gplvm (MAP / maximum likelihood X) or bayesian (variational q(X), inducing inputs)"),
    "--inducing": ("train", "inducing", "inducing inputs of the Bayesian GP-LVM"),
    "--latent-dim": ("train", "latent_dim", "latent dimension q"),
    "--seed": ("train", "seed", "the training's random seed"),
    "--adam-iters": ("train", "adam_iters", "Adam steps of the restarts"),
    "--lbfgs-iters": ("train", "lbfgs_iters", "L-BFGS iterations"),
    "--restarts": ("train", "restarts", "extra optimiser starts; the best optimum is kept"),
    "--mean": ("train", "mean", "prior mean of the strands: data or scalp"),
    "--prior": ("train", "prior", "N(0, I) prior on X (MAP)"),
    "--mirror": ("augment", "mirror", "add left-right mirrored copies (mesh folders)"),
    "--width": ("cards", "width", "card width at the root, scalp radii"),
    "--tip": ("cards", "tip", "tip width as a fraction of the root width"),
    "--profile": ("cards", "profile", "taper root -> tip: linear, quadratic or constant"),
    "--segments": ("cards", "segments", "quads along each card (level of detail, 1-256; 0: one per segment)"),
    "--crossed": ("cards", "crossed", "add a second ribbon at 90 degrees"),
    "--margin": ("generate", "margin", "scalp repair margin, scalp radii"),
    "--min-likelihood": ("generate", "min_likelihood", "refuse latents below this normalised likelihood"),
    "--min-plausibility": ("generate", "min_plausibility",
                           "refuse latents where a smaller share of strands stayed within the training bounds"),
}
# what a trained model's users may change: how hair is drawn and generated (and which way meshes point);
# the other tables are fixed by its training
HOST_TABLES = ("cards", "generate", "mesh", "groom")
CARD_ALIASES = ("--width", "--tip", "--profile", "--segments", "--crossed", "--margin")  # every verb that draws hair


def add_config_options(ap, aliases=(), tables=None):
    """Give an argparse parser ``--set table.key=value`` (repeatable) and the named :data:`ALIASES`.

    ``tables``: the tables ``--set`` may change (default: all). Read the result with :func:`overrides`.
    """
    from argparse import SUPPRESS

    what = "any config key" if tables is None else "a key of " + ", ".join(f"[{t}]" for t in tables)
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", dest="config_set",
                    help=f"override {what} (a TOML value; repeatable), e.g. --set cards.width=0.1")
    for flag in aliases:
        table, key, text = ALIASES[flag]
        default = DEFAULTS[table][key]
        dest = f"config__{table}__{key}"
        if isinstance(default, bool):
            ap.add_argument(flag, dest=dest, action="store_true", default=SUPPRESS, help=f"{text} ({table}.{key})")
        else:
            ap.add_argument(flag, dest=dest, type=_typed(table, key), default=SUPPRESS, metavar=key.upper(),
                            help=f"{text} ({table}.{key}, default {default!r})")
    ap.set_defaults(config_tables=tables)


def overrides(args):
    """``{table: {key: value}}`` from the ``--set`` and alias options of :func:`add_config_options`,
    each value checked against the config's type (ConfigError listing the valid keys otherwise)."""
    out = {}
    for name, value in vars(args).items():
        if name.startswith("config__"):
            _, table, key = name.split("__")
            out.setdefault(table, {})[key] = value
    tables = getattr(args, "config_tables", None)
    for item in getattr(args, "config_set", None) or []:
        table, key, value = parse_setting(item, tables)
        add_setting(out, table, key, value)
    return out


def add_setting(changes, table, key, value):
    """Put one :func:`parse_setting` result into ``changes`` ({table: {key: value}}), in place: layer keys
    (``cards.layers.NAME.KEY``) gather into one ``layers`` table, so several of them add up."""
    t = changes.setdefault(table, {})
    if table == "cards" and key == "layers" and isinstance(t.get("layers"), dict):
        for name, layer in value.items():
            t["layers"].setdefault(name, {}).update(layer)
    else:
        t[key] = value
    return changes


def parse_setting(item, tables=None):
    """``"table.key=value"`` -> (table, key, value), the value read as TOML (a bare word is a string)
    and checked against the key's type in :data:`DEFAULTS`."""
    name, eq, text = item.partition("=")
    table, dot, key = name.strip().partition(".")
    if not eq or not dot:
        raise ConfigError(f"--set {item!r}: write it as table.key=value, e.g. --set cards.width=0.1")
    allowed = tables or tuple(DEFAULTS)
    if table not in allowed:
        fixed = "" if table not in DEFAULTS else f" ([{table}] is fixed by the model's training; retrain to change it)"
        raise ConfigError(f"--set {item!r}: unknown table [{table}]{fixed}; valid tables: {', '.join(allowed)}")
    layer = None
    if table == "cards" and key.startswith("layers."):  # cards.layers.NAME.KEY=value: one key of one layer
        _, _, rest = key.partition(".")
        layer, _, key = rest.partition(".")
        if not layer or key not in layer_template():
            raise ConfigError(f"--set {item!r}: write a layer's key as cards.layers.NAME.KEY=value, KEY one of "
                              f"{', '.join(layer_template())}")
    elif key not in DEFAULTS[table]:
        raise ConfigError(f"--set {item!r}: unknown key {table}.{key}; valid keys of [{table}]: "
                          f"{', '.join(DEFAULTS[table])}")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()  # a bare word: rbf, MASK, #3b2619
    if layer is not None:
        default = layer_template()[key]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        return table, "layers", {layer: {key: value}}
    return table, key, _as_type(table, key, value, f"--set {item!r}")


def _typed(table, key):
    """An argparse type for a config key: the text read as TOML, checked against the key's type and
    its range (over the defaults), so a flag asking for unbounded work stops before any."""
    def parse(text):
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        try:
            value = _as_type(table, key, value, f"{table}.{key}")
            trial = copy.deepcopy(DEFAULTS)
            trial[table][key] = value
            _check(trial, "value")
        except ConfigError as exc:  # argparse names the flag; the message names the key and its range
            from argparse import ArgumentTypeError
            raise ArgumentTypeError(str(exc).removeprefix("value: ")) from None
        return value
    return parse


def _as_type(table, key, value, source):
    """``value`` as the type of DEFAULTS[table][key] (an int where a float is due is a float); ranges
    are checked later, with the rest of the config (:func:`checked`)."""
    default = DEFAULTS[table][key]
    if default is None or isinstance(value, type(default)) and not (isinstance(value, bool) != isinstance(default, bool)):
        return value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, str) and table == "train" and key in ("restarts", "noise") and isinstance(value, (int, float)):
        return value  # "auto" / "pca" or a number
    kind = {bool: "true or false", int: "an integer", float: "a number", str: "a string", list: "a list"}[type(default)]
    raise ConfigError(f"{source}: {table}.{key} must be {kind} (like its default {default!r}), got {value!r}")


def with_overrides(cfg, changes, source="command-line options"):
    """A copy of the resolved ``cfg`` with ``changes`` ({table: {key: value}}) applied, checked."""
    out = {t: dict(v) for t, v in cfg.items()}
    for table, values in changes.items():
        for key, value in values.items():
            out[table][key] = _merged(table, key, out[table].get(key), value)
    return checked(out, source)


def config_json(cfg):
    """The resolved config as canonical JSON (stored in datasets and models)."""
    return json.dumps(cfg, sort_keys=True)


def generative_part(cfg):
    """The part of a config that fixes the generative input's layout and meaning (its extraction)."""
    return {k: cfg[k] for k in EXTRACTION_TABLES}
