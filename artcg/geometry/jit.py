"""Where numba is installed (the ``fast`` extra), the geometry's hot loops run compiled.

Each numpy function with a compiled twin asks :func:`compiled` for the module holding it
(``cards_jit``, ``children_jit``, ``cap_jit``, ``scalp_repair_jit``) and falls back to its own numpy code
when that is None: numba is not installed (the Blender add-on's vendored copy), or the environment sets
``ARTCG_NO_JIT`` (to compare the two paths, or to skip numba's first-use compile). The numpy code is
the reference; tests/test_jit.py holds every twin to it. numba caches what it compiles beside the
modules (``__pycache__``), so only the first use on a machine pays the compile (some seconds).
"""

from __future__ import annotations

import importlib
import os

_MODULES = {}


def compiled(name):
    """The compiled module ``artcg.geometry.<name>``, or None (no numba, or ``ARTCG_NO_JIT`` set)."""
    if os.environ.get("ARTCG_NO_JIT"):
        return None
    if name not in _MODULES:
        try:
            _MODULES[name] = importlib.import_module(f".{name}", __package__)
        except ImportError:  # numba is not installed: the numpy path
            _MODULES[name] = None
    return _MODULES[name]
