"""Atomic file writes: every output goes to a temporary name in its folder, then is renamed.

A crash or a full disk never leaves a half-written file under the real name. Outputs are checked
before the work that makes them (:func:`check_output`), so a read-only folder costs nothing.
Run directories are written the same way (``train.py``: ``.NAME.tmp-*``, then a swap through
``.NAME.old-*``); :func:`recover_run`, called by every command that opens a run directory, undoes what a
killed ``train.py`` left, leaving alone the folders of a training still running (:func:`run_folder`).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import sys
import tempfile
import time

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
    def to(tmp):
        with open(tmp, "wb") as f:
            write(f)
    atomic_path(path, to, suffix)


def atomic_path(path, write, suffix=""):
    """Call ``write(tmp)`` with a temporary file name beside ``path``, then rename it to ``path``: for
    libraries that write by name (USD, Alembic). ``suffix`` ends the temporary name (their format)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        write(tmp)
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


# --- run directories: what a killed train.py leaves, and how every command recovers it ------------------

RUN_FILES = ("model.npz", "model.json", "metrics.json", "manifold.png", "loss.png")  # what train.py writes
TMP_TAG, OLD_TAG = "tmp", "old"  # .NAME.tmp-*: a run being written; .NAME.old-*/run: the previous run, moved aside
FRESH_SECONDS = 10.0  # an empty, unlocked folder this young may be one train.py made a moment ago: not touched
BUSY, FREE, UNKNOWN = "busy", "free", "unknown"


def _stale_prefix(run, tag):
    return f".{os.path.basename(run)}.{tag}-"


def lock_folder(folder):
    """A file descriptor holding an exclusive lock on ``folder`` (flock), or None where there are no such locks.

    The lock lives as long as the descriptor: close it (:func:`unlock_folder`) or let the process end, a
    SIGKILL included, and it is gone; so a locked folder is one a live process is writing. It follows the
    folder through renames.
    """
    try:
        import fcntl
    except ImportError:  # no flock (Windows): recovery then leaves temporary runs alone
        return None
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def unlock_folder(fd):
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass


def run_folder(run, tag):
    """(path, lock) of a new ``.NAME.<tag>-*`` folder beside the run directory ``run``, locked (:func:`lock_folder`)
    so that :func:`recover_run` in other processes leaves it alone while this one lives; ``tag`` is
    :data:`TMP_TAG` (the run being written) or :data:`OLD_TAG` (the previous run, during the swap)."""
    path = tempfile.mkdtemp(prefix=_stale_prefix(run, tag), dir=os.path.dirname(os.path.abspath(run)))
    return path, lock_folder(path)


def _probe(folder):
    """(state, fd): BUSY while a live process holds the folder's lock; FREE with the lock now held by us (fd);
    UNKNOWN where the file system has no locks."""
    try:
        import fcntl
    except ImportError:
        return UNKNOWN, None
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return UNKNOWN, None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        return (BUSY if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES) else UNKNOWN), None
    return FREE, fd


def _fresh_and_empty(folder):
    try:
        return not os.listdir(folder) and time.time() - os.stat(folder).st_mtime < FRESH_SECONDS
    except OSError:
        return True


def _remove(folder, what, said):
    shutil.rmtree(folder, ignore_errors=True)
    if os.path.exists(folder):
        said.append(f"could not remove {folder} ({what}); remove it by hand")
    else:
        said.append(f"removed {folder} ({what})")


def _return_user_files(tmp, run):
    """Move the user's files (``train.py --force`` carries them into the new run just before its swap) from a
    stale temporary run back into ``run``; returns their names. Files train.py writes stay to be removed."""
    if not os.path.isdir(run):
        return []
    names = [e for e in os.listdir(tmp) if not e.startswith(".")]
    if not names:
        return []

    moved = []
    for e in sorted(names):
        if e in RUN_FILES or os.path.lexists(os.path.join(run, e)):
            continue
        try:
            os.replace(os.path.join(tmp, e), os.path.join(run, e))
            moved.append(e)
        except OSError:
            pass
    return moved


def _recover_one(run):
    parent, name = os.path.split(run)
    if not name or not os.path.isdir(parent):
        return []
    try:
        entries = os.listdir(parent)
    except OSError:
        return []
    said = []

    def stale(tag):
        prefix = _stale_prefix(run, tag)
        found = [os.path.join(parent, e) for e in entries if e.startswith(prefix)]
        found = [f for f in found if os.path.isdir(f) and not os.path.islink(f)]
        return sorted(found, key=lambda f: os.stat(f).st_mtime, reverse=True)  # the newest first

    for old in stale(OLD_TAG):
        state, fd = _probe(old)
        if state == BUSY:  # a train.py swapping right now: its new run appears in a moment
            continue
        try:
            stash = os.path.join(old, "run")
            if not os.path.lexists(run) and os.path.isdir(stash):
                try:
                    os.replace(stash, run)
                except OSError as exc:
                    said.append(f"could not restore {run} from {stash} ({exc.strerror}); move it back by hand")
                    continue
                said.append(f"restored {run} from {stash}, where an interrupted train.py had moved it")
                shutil.rmtree(old, ignore_errors=True)  # empty now
            elif os.path.isdir(stash):  # the run is in place: this is the run it replaced, which train.py deletes
                _remove(old, "the previous run, replaced by an interrupted train.py", said)
            elif not (state == UNKNOWN or _fresh_and_empty(old)):
                _remove(old, "left empty by an interrupted train.py", said)
        finally:
            unlock_folder(fd)
    for tmp in stale(TMP_TAG):
        state, fd = _probe(tmp)
        try:
            if state == BUSY or (state == FREE and _fresh_and_empty(tmp)):
                continue  # a train.py still writing (or one that made the folder a moment ago)
            if state == UNKNOWN:
                said.append(f"left {tmp}: cannot tell whether a train.py is still writing it (no file locks "
                            "here); remove it if none is")
                continue
            kept = _return_user_files(tmp, run)
            if kept:
                said.append(f"moved {', '.join(kept)} back into {run} from {tmp}")
            _remove(tmp, "a run an interrupted train.py left half-written", said)
        finally:
            unlock_folder(fd)
    return said


def recover_run(path, stream=None):
    """Undo what a killed ``train.py`` left beside the run directory ``path``; returns what was done ("" if nothing).

    ``path`` is a run directory, or a file in one (``RUN/decoder.onnx``). When the run directory is missing
    and ``.NAME.old-*/run`` holds it (train.py killed between its two renames), it is moved back; the rest
    of ``.NAME.old-*`` and half-written ``.NAME.tmp-*`` folders are removed, but never a folder a live
    train.py holds locked (:func:`run_folder`). What was done is said in one line on ``stream``
    (default stderr). Never raises for the file system: a command then reports the run as it finds it.
    """
    if path is None:
        return ""
    path = os.path.abspath(os.fspath(path))
    targets = [path]
    if path.lower().endswith(".onnx") or (not os.path.isdir(path) and os.path.isfile(path)):
        targets.append(os.path.dirname(path))
    said = []
    for run in targets:
        try:
            said += _recover_one(run)
        except OSError as exc:  # a folder vanished or turned unreadable meanwhile
            said.append(f"could not check {run} for what an interrupted train.py left ({exc.strerror or exc})")
    message = "; ".join(said)
    if message:
        print(message, file=stream or sys.stderr, flush=True)
    return message
