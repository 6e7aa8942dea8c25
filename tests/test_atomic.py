"""The one atomic writer (cfsgen.io.atomic_path / atomic_paths): a finished file or none.

A crash before the rename (an error in the writer, a failed read-back, a
killed process) must leave the target absent or exactly as it was; the
temporary file and the folder are flushed to disk before and after the
rename.  The package's writers are checked to go through it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cfsgen import io


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(io.TMP_SUFFIX))


def test_a_finished_write_replaces_the_target_with_the_usual_mode(tmp_path):
    target = tmp_path / "out" / "a.txt"  # the folder is made
    io.atomic_write_text(target, "old")
    io.atomic_write_text(target, "new")
    assert target.read_text() == "new"
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    assert _temporaries(target.parent) == []


@pytest.mark.parametrize("existing", [False, True])
def test_an_error_before_the_rename_leaves_the_target_as_it_was(tmp_path, existing):
    target = tmp_path / "a.txt"
    if existing:
        target.write_text("old")
    with pytest.raises(RuntimeError, match="writer failed"):
        with io.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert (target.read_text() == "old") if existing else not target.exists()
    assert _temporaries(tmp_path) == []


@pytest.mark.parametrize("existing", [False, True])
def test_a_failed_read_back_publishes_nothing(tmp_path, existing):
    target = tmp_path / "a.txt"
    if existing:
        target.write_text("old")
    seen = []

    def check(tmp: Path) -> None:
        seen.append(tmp.read_text())  # the check sees the finished temporary file
        raise ValueError("does not read back")

    with pytest.raises(ValueError, match="does not read back"):
        with io.atomic_path(target, check=check) as tmp:
            tmp.write_text("new")
    assert seen == ["new"]
    assert (target.read_text() == "old") if existing else not target.exists()
    assert _temporaries(tmp_path) == []


def test_a_killed_writer_leaves_the_old_file_and_only_a_temporary(tmp_path):
    """A real crash (os._exit right before the rename): no cleanup runs, the target is untouched."""
    old, new = tmp_path / "old.txt", tmp_path / "new.txt"
    old.write_text("old")
    script = (
        "import os, sys\n"
        "from cfsgen.io import atomic_path\n"
        "with atomic_path(sys.argv[1], check=lambda tmp: os._exit(3)) as tmp:\n"
        "    tmp.write_text('new')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(io.__file__).parents[1])}
    for target in (old, new):
        rc = subprocess.run([sys.executable, "-c", script, str(target)], env=env).returncode
        assert rc == 3
    assert old.read_text() == "old" and not new.exists()
    left = _temporaries(tmp_path)  # what remove_temporaries / the batch's cleanup glob for
    assert len(left) == 2 and all(n.startswith((".old.txt.", ".new.txt.")) for n in left)


def test_the_file_and_its_folder_are_flushed(tmp_path, monkeypatch):
    synced: list[tuple[str, bool]] = []
    real = os.fsync

    def spy(fd: int) -> None:
        path = os.readlink(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else ""
        synced.append((path, os.path.isdir(path)))
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    target = tmp_path / "a.txt"
    with io.atomic_path(target) as tmp:
        tmp.write_text("new")
    if not os.path.exists("/proc/self/fd"):
        assert len(synced) == 2
        return
    assert [s[1] for s in synced] == [False, True]  # the file before the rename, then its folder
    assert Path(synced[0][0]).name == tmp.name and Path(synced[1][0]) == tmp_path


def test_files_that_belong_together_are_published_together(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    b.write_text("old b")

    def check(tmp: Path) -> None:
        if tmp.read_text() == "bad":
            raise ValueError("bad file")

    with pytest.raises(ValueError, match="bad file"):
        with io.atomic_paths([a, b], check=check) as (ta, tb):
            ta.write_text("new a")
            tb.write_text("bad")
    assert (a.read_text(), b.read_text()) == ("old a", "old b")  # the good one was not published either
    with io.atomic_paths([a, b], check=check) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert _temporaries(tmp_path) == []


def test_a_shard_that_does_not_read_back_is_not_published(tmp_path, monkeypatch):
    """write_shard's read-back goes through the writer's check: a failure leaves the earlier shard."""
    import numpy as np
    import xarray as xr

    from cfsgen.datasets import shards

    ds = xr.Dataset({"tip_force": (("frame",), np.array([0.1, 0.2]))}, coords={"frame": [1, 2]},
                    attrs={"family": "bending", "scene": "arm", "config_hash": "abc"})
    path = tmp_path / shards.shard_name(0)
    digest = shards.write_shard(ds, path, episode=0, key="k1")
    assert digest == shards.file_sha256(path) and shards.read_shard(path, expect_key="k1")["tip_force"].size == 2

    def damaged(tmp, expect_key=None):
        raise shards.ShardError(f"{Path(tmp).name} is damaged")

    monkeypatch.setattr(shards, "read_shard", damaged)
    with pytest.raises(shards.ShardError, match="is damaged"):
        shards.write_shard(ds, path, episode=0, key="k2")
    monkeypatch.undo()
    assert shards.file_sha256(path) == digest  # the earlier shard, byte for byte
    assert _temporaries(tmp_path) == []


_CACHE_WORKER = """
import pathlib, sys, time
import numpy as np
from cfsgen.io import cached_array

path, log, me, other = sys.argv[1:5]
pathlib.Path(me).touch()  # this process is about to miss the cache

def compute():
    with open(log, "a") as f:
        f.write("computed\\n")
    t0 = time.time()  # hold on until the other process has missed the cache too
    while not pathlib.Path(other).exists() and time.time() - t0 < 60:
        time.sleep(0.05)
    time.sleep(0.5)  # and is waiting for the lock (without it: computing)
    return np.arange(3.0), {}, {}

print(cached_array(path, compute).tolist())
"""


def test_processes_that_miss_one_cache_entry_at_once_compute_it_once(tmp_path):
    """Two processes asking for the same uncached entry together: one computes, the other waits and reads."""
    path, log = tmp_path / "cache" / "crest-x.h5", tmp_path / "calls.txt"
    from tests.conftest import subprocess_env

    started = [tmp_path / "a.started", tmp_path / "b.started"]
    procs = [subprocess.Popen([sys.executable, "-c", _CACHE_WORKER, str(path), str(log), str(started[k]),
                               str(started[1 - k])], stdout=subprocess.PIPE, text=True, env=subprocess_env())
             for k in range(2)]
    outs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert outs == ["[0.0, 1.0, 2.0]"] * 2
    assert log.read_text().splitlines() == ["computed"]
    assert not _temporaries(path.parent)
