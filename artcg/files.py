"""Atomic file writes: every output goes to a temporary name in its folder, then is renamed.

A crash or a full disk never leaves a half-written file under the real name.
"""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np


def atomic_write(path, write, suffix=""):
    """Call ``write(f)`` on a binary file object, then rename the file to ``path``.

    ``suffix`` keeps the temporary name's extension (some writers look at it).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_savez(path, **arrays):
    """``np.savez`` atomically (no pickled objects are written)."""
    atomic_write(path, lambda f: np.savez(f, **arrays), ".npz")


def write_json(path, obj):
    """Indented, key-sorted JSON, atomically."""
    text = json.dumps(obj, indent=2, sort_keys=True) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()), ".json")


def save_png(img, path):
    """A PIL image as PNG, atomically."""
    atomic_write(path, lambda f: img.save(f, format="PNG"), ".png")
