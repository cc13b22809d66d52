"""Atomic file writes: every output goes to a temporary name in its folder, then is renamed.

A crash or a full disk never leaves a half-written file under the real name. Outputs are checked
before the work that makes them (:func:`check_output`), so a read-only folder costs nothing.
"""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np


class InputError(ValueError):
    """A file or option given to artcg is wrong; the message names it and says what to do.

    Every loader (meshes, configs, datasets, model files, decoder metadata) raises this type, or a
    subclass, for anything it can anticipate; the command lines print it as one line and exit 1.
    """


def check_output(path, extensions=None, what="output"):
    """Raise :class:`InputError` now when ``path`` cannot be written as a file.

    Checks that ``path`` is not a folder, ends in one of ``extensions`` (lower case, with the dot) when
    given, and that its folder, or the nearest folder above it that exists, takes a new file: a file is
    created there under a temporary name and removed, since permission bits alone do not say (root,
    ACLs, read-only mounts). Returns ``path``.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError(f"{path}: is a folder; give a file name for the {what}")
    if extensions and not path.lower().endswith(tuple(extensions)):
        raise InputError(f"{path}: the {what} must end in {' or '.join(extensions)}")
    folder = os.path.dirname(os.path.abspath(path))
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise InputError(f"{path}: {existing} is a file, so no folder can be made for the {what}")
    try:  # probe the nearest folder that exists: a check makes no folders of its own
        fd, probe = tempfile.mkstemp(prefix=".tmp-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{path}: cannot write the {what} into {existing} ({exc.strerror}); "
                         "choose another output") from None
    return path


def read_npz(path, what, remedy):
    """All arrays of an .npz file, read without pickle: ``{name: array}``.

    Raises :class:`InputError` naming ``path`` for a missing file, a folder, bytes that are not a zip
    archive (numpy would take them for a pickle), truncated members and object arrays; ``what`` is the
    kind of file ("dataset .npz"), ``remedy`` what to do ("make one with data_tools/extract.py").
    """
    import zipfile

    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError(f"{path}: is a folder, not a {what}")
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such {what}; {remedy}")
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not a {what} (not a zip archive); {remedy}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # truncated or corrupt members (BadZipFile, EOFError, zlib), object arrays
        raise InputError(f"{path}: not a readable {what} ({type(exc).__name__}: {str(exc)[:200]}); {remedy}") from None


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
