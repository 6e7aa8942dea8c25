"""Atomic file writes: a finished file or none, never a half-written one.

:func:`atomic_path` (and :func:`atomic_paths` for files that belong
together) is the one way the package publishes a file: shards, merged and
split datasets, the batch manifest, training runs, figures, JSON results
and caches all go through it.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

__all__ = [
    "TMP_SUFFIX",
    "atomic_path",
    "atomic_paths",
    "atomic_write_text",
    "set_default_mode",
    "fsync_dir",
    "write_json",
    "json_safe",
    "save_png",
    "probe_writable",
    "cached_array",
    "cache_dir",
]


def cache_dir() -> Path:
    """Directory of the on-disk cache (``$CFSGEN_CACHE`` or ``~/.cache/cfsgen``)."""
    return Path(os.environ.get("CFSGEN_CACHE", Path.home() / ".cache" / "cfsgen"))


#: Every temporary file of a writer ends in this (cleaners glob ``.<target name>.*.tmp``).
TMP_SUFFIX = ".tmp"


def set_default_mode(path: str | Path) -> None:
    """Give a file made by ``mkstemp`` (mode 0600) the permissions of a normal new file."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def fsync_dir(folder: str | Path) -> None:
    """Flush a folder's entries (a rename into it) to disk, where the file system allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some file systems do not open directories
        return
    try:
        os.fsync(fd)
    except OSError:  # ... or do not sync them
        pass
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


@contextmanager
def atomic_paths(
    targets: Sequence[str | Path], suffix: str = "", check: Callable[[Path], object] | None = None
) -> Iterator[list[Path]]:
    """Yield temporary paths beside ``targets``; publish them all on success.

    The caller writes each temporary file.  When the block ends without
    error, every file is flushed to disk (``fsync``), given the usual mode,
    and passed to ``check`` (a read-back: it opens the file and raises if it
    is not what should be published); only when all passed are they renamed
    onto their targets, and the targets' folders are flushed so the renames
    survive a power loss.  The temporary files live in the targets' folders,
    so each rename is atomic on POSIX file systems: a reader sees the old
    file or the new one, never a part.  On any error the temporaries are
    removed and the targets are left as they were; a kill leaves at most a
    temporary ``.<target name>.*.tmp`` beside its target.

    Several targets are renamed one after the other: a crash between two
    renames leaves some new files beside old ones (a limit of plain renames).
    """
    targets = [Path(t) for t in targets]
    temporaries: list[Path] = []
    try:
        for target in targets:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix + TMP_SUFFIX, dir=target.parent)
            os.close(fd)
            temporaries.append(Path(tmp))
        yield temporaries
        for tmp in temporaries:
            _fsync_file(tmp)
            set_default_mode(tmp)  # mkstemp makes 0600; a finished file gets the usual mode
            if check is not None:
                check(tmp)
        for tmp, target in zip(temporaries, targets):
            os.replace(tmp, target)
    finally:
        for tmp in temporaries:
            tmp.unlink(missing_ok=True)
    for folder in dict.fromkeys(t.parent for t in targets):
        fsync_dir(folder)


@contextmanager
def atomic_path(target: str | Path, suffix: str = "", check: Callable[[Path], object] | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The one atomic writer of the package (:func:`atomic_paths` for one file):
    the file is flushed to disk, read back by ``check`` if given, renamed, and
    its folder flushed; on error ``target`` is left as it was.
    """
    with atomic_paths([target], suffix, check) as (tmp,):
        yield tmp


def atomic_write_text(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text)


def probe_writable(folder: str | Path) -> None:
    """Make ``folder`` if needed and create and remove a file in it: OSError if it cannot be written.

    For checking an output location before any work starts.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd, probe = tempfile.mkstemp(dir=folder, prefix=".cfsgen-write-test.")
    os.close(fd)
    os.unlink(probe)


def save_png(fig, target: str | Path, dpi: int = 120) -> Path:
    """Write a matplotlib figure as PNG atomically (a finished file or none), then close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(target) as tmp:  # its name ends in .tmp: the format must be given
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return Path(target)


def json_safe(obj):
    """``obj`` as strict JSON takes it: numpy scalars as Python numbers, NaN and infinities as None."""
    import numpy as np

    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    return obj


def write_json(obj, target: str | Path, indent: int = 2, strict: bool = False) -> None:
    """``obj`` as JSON in ``target``, atomically.

    By default numpy scalars are written as floats and NaN / infinities as Python's ``NaN`` /
    ``Infinity`` (benchmark results, read back by Python).  ``strict``: standard JSON through
    :func:`json_safe` (NaN as null) with a final newline, for files other tools read too (training
    runs, the noise study).
    """
    if strict:
        atomic_write_text(target, json.dumps(json_safe(obj), indent=indent, allow_nan=False) + "\n")
    else:
        atomic_write_text(target, json.dumps(obj, indent=indent, default=float))


def cached_array(path: str | Path, compute, use_cache: bool = True):
    """The array ``C`` stored in the HDF5 file ``path``, or ``compute()``'s, then stored.

    ``compute()`` returns ``(C, datasets, attrs)``: the array (F), further
    datasets and file attributes to store beside it.  The file is written
    atomically; an unreadable one is recomputed (with a warning).  Without a
    file, the value shipped with the package under the file's name is used
    (:mod:`cfsgen.anchors`: the built-in scenes' rest readouts).

    Processes that miss the same entry at once compute it once: the first holds an
    exclusive ``flock`` on ``PATH.lock`` while it computes, the others wait for it and
    read its file.  (A new layout's rest anchor is a dense solve of up to 15 GB: two
    workers computing it side by side were killed for memory.)
    """
    import logging

    import h5py
    import numpy as np

    path = Path(path)

    def stored():
        """The file's array, or None (no file yet, or one that does not read: recomputed)."""
        if not path.exists():
            return None
        try:
            with h5py.File(path, "r") as f:
                return np.asarray(f["C"])
        except (OSError, KeyError):
            logging.getLogger(__name__).warning("unreadable cache %s; recomputing", path)
            return None

    if use_cache and (C := stored()) is not None:
        return C
    if use_cache:
        from cfsgen.anchors import shipped

        C = shipped(path.name)
        if C is not None:
            return C
    if not use_cache:
        return compute()[0]
    path.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(path.with_name(path.name + ".lock")):
        if (C := stored()) is not None:  # computed by another process while this one waited
            return C
        C, datasets, attrs = compute()
        with atomic_path(path, suffix=".h5") as tmp, h5py.File(tmp, "w") as f:
            f["C"] = C
            f["C"].attrs["units"] = "F"
            for k, v in datasets.items():
                f[k] = v
            f.attrs.update(attrs)
    return C


@contextmanager
def _exclusive(lock: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the file ``lock`` (blocking; the kernel drops it if the holder dies).

    Where the lock cannot be had (a file system without ``flock``, such as NFS mounted
    ``nolock``, or another user's lock file) it is skipped with a warning: at worst two
    processes compute the same entry, as they did before the lock.
    """
    import errno
    import fcntl
    import logging

    log = logging.getLogger(__name__)
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_CREAT, 0o666)  # flock needs no write access
    except OSError as err:
        log.warning("cannot open the cache lock %s (%s); computing without it", lock, err)
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for another process computing %s", lock.with_suffix(""))
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as err:
            if err.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
            log.warning("no flock on %s (%s); computing without it", lock, err)
        yield
    finally:
        os.close(fd)  # closing drops the lock
