"""``cfs-gen`` as a user runs it: bad input refused before any work, failures reported, kill -9 and resume."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from cfsgen.datasets.merge import read_merged, without_timings
from cfsgen.gen_cli import gen_app
from cfsgen.pipeline.batch import BatchConfig, run_batch
from cfsgen.pipeline.manifest import Manifest
from cfsgen.scenes import builtin_scene
from tests.conftest import subprocess_env

SMALL = ["--level", "0", "--frames", "2", "--no-capacitance", "--quiet"]


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def existing(tmp_path_factory):
    """An output folder holding a finished small dataset."""
    out = tmp_path_factory.mktemp("existing")
    res = CliRunner().invoke(gen_app, ["--episodes", "3", "--out", str(out), *SMALL])
    assert res.exit_code == 0, res.output
    assert (out / "arm" / "bending.nc").is_file()
    return out


def _bad_config(tmp: Path) -> Path:
    p = tmp / "bad.toml"
    p.write_text('base = "arm"\n[material\nE = 1\n')
    return p


def _bad_value_config(tmp: Path) -> Path:
    p = tmp / "negative.toml"
    p.write_text('base = "arm"\n[material]\nE = -1.0\n')
    return p


def _ranges(tmp: Path, text: str) -> Path:
    p = tmp / "ranges.toml"
    p.write_text(text)
    return p


def _inflatable_arm(tmp: Path) -> Path:
    p = tmp / "inflatable.toml"
    p.write_text('base = "arm"\nfamilies = ["bending", "inflation"]\n')
    return p


def _file_as_folder(tmp: Path) -> Path:
    f = tmp / "a_file"
    f.write_text("x")
    return f / "sub"


BAD = [
    (lambda t: ["--episodes", "0"], "--episodes must be a positive number"),
    (lambda t: ["--episodes", "-3"], "--episodes must be a positive number"),
    (lambda t: ["--episodes", "2", "--family", "spiral"], "unknown family 'spiral'"),
    (lambda t: ["--episodes", "2", "--family", "inflation"], "has no family 'inflation'"),
    (lambda t: ["--episodes", "2", "--scene", "octopus"], "unknown scene 'octopus'"),
    (lambda t: ["--episodes", "2", "--level", "9"], "--level"),
    (lambda t: ["--episodes", "2", "--es-level", "default"], "--es-level: default is not a valid level"),
    (lambda t: ["--episodes", "2", "--workers", "0"], "--workers"),
    (lambda t: ["--episodes", "2", "--config", str(_bad_config(t))], "not valid TOML"),
    (lambda t: ["--episodes", "2", "--config", str(_bad_value_config(t))], "material.svk.E"),
    (lambda t: ["--episodes", "2", "--config", str(t / "missing.toml")], "missing.toml does not exist"),
    (lambda t: ["--episodes", "2", "--family", "inflation", "--config", str(_inflatable_arm(t))],
     "families: 'inflation' needs geometry.chamber"),
    (lambda t: ["--episodes", "2", "--scene", "actuator", "--family", "inflation",
                "--ranges", str(_ranges(t, "[inflation]\ninflow_speed = [-1.0, 1.0]\n"))], "inflow_speed: lower bound"),
    (lambda t: ["--episodes", "2", "--ranges", str(_ranges(t, "[bending]\nvx = [-inf, inf]\n"))],
     "bending.vx.0: Input should be a finite number"),
    (lambda t: ["--episodes", "2", "--out", str(_file_as_folder(t))], "cannot write"),
    (lambda t: ["--episodes", "2", "--out", "/proc/cfsgen-out"], "cannot write"),
    (lambda t: ["--episodes", "2", "--scheduler", "tcp://127.0.0.1:9"], "cannot reach a Dask scheduler"),
]


@pytest.mark.parametrize("args, message", BAD, ids=[b[1][:28] for b in BAD])
def test_bad_input_refused_before_any_work(existing, tmp_path, args, message):
    before = tree_digest(existing)
    argv = args(tmp_path)
    if "--out" not in argv:
        argv += ["--out", str(existing)]
    res = CliRunner().invoke(gen_app, argv + ["--level", "0"] * ("--level" not in argv))
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert tree_digest(existing) == before


def test_failures_reported_with_nonzero_exit(tmp_path):
    ranges = tmp_path / "absurd.toml"
    ranges.write_text("[bending]\nvx = [1e7, 1e7]\n")  # cannot converge
    args = ["--episodes", "2", "--out", str(tmp_path), "--ranges", str(ranges), *SMALL]
    t0 = time.perf_counter()
    res = CliRunner().invoke(gen_app, args)
    assert time.perf_counter() - t0 < 60
    assert res.exit_code == 1
    assert "2 failed" in res.output and "episode 0 failed: frame 1 did not converge" in res.output
    assert "--retry-failed" in res.output
    m = Manifest.load(tmp_path / "arm" / "bending" / "manifest.json")
    assert [e.state for e in m.episodes.values()] == ["failed", "failed"]
    res = CliRunner().invoke(gen_app, args + ["--retry-failed"])
    assert res.exit_code == 1 and "0 already done, 2 failed" in res.output
    assert Manifest.load(m.path).episodes[0].attempts == 2


def test_sigkill_mid_run_then_resume_equals_uninterrupted(tmp_path):
    n, frames = 6, 4
    arm = builtin_scene("arm")  # at level 0 with its other defaults: what cfs-gen --level 0 resolves
    ref = BatchConfig(scene=arm.model_copy(update={"discretisation": arm.discretisation.model_copy(update={"level": 0})}),
                      family="bending", episodes=n, out=tmp_path / "ref", frames=frames, capacitance=False)
    assert run_batch(ref).ok
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "cfsgen.gen_cli", "--episodes", str(n), "--out", str(out), "--level", "0",
           "--frames", str(frames), "--no-capacitance", "--quiet"]
    env = subprocess_env()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    shards = out / "arm" / "bending" / "shards"
    deadline = time.monotonic() + 240
    try:
        while len(list(shards.glob("episode_*.nc"))) < 2:
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, "no shard appeared in time"
            time.sleep(0.02)
        assert proc.poll() is None, "finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "arm" / "bending.nc").exists()
    done_before = len(list(shards.glob("episode_*.nc")))
    assert 2 <= done_before < n
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"{n - done_before} computed, {done_before} already done" in res.stdout
    xr.testing.assert_identical(without_timings(read_merged(out / "arm" / "bending.nc")),
                                without_timings(read_merged(ref.merged_path)))
