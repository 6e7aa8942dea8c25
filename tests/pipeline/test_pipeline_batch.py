"""Batch runs with the real mechanics solver (arm, level 0, 2 frames, no capacitance: seconds).

Resume after damage, stale shards after a config change, 1 vs 2 workers,
a Dask LocalCluster, and a failing episode that does not stop the others.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import xarray as xr

from cfsgen.datasets.merge import read_merged, without_timings
from cfsgen.datasets.shards import read_shard
from cfsgen.pipeline.batch import BatchConfig, run_batch
from cfsgen.pipeline.manifest import LockedError, Manifest, RunLock
from cfsgen.scenes import builtin_scene
from tests.datasets.test_data_files import assert_described

EPISODES, FRAMES = 4, 2


def arm0():
    """The arm at mechanics level 0 with its other defaults: the scene ``cfs-gen --level 0`` resolves."""
    sc = builtin_scene("arm")
    return sc.model_copy(update={"discretisation": sc.discretisation.model_copy(update={"level": 0})})


def config(out: Path, **kw) -> BatchConfig:
    args = dict(scene=arm0(), family="bending", episodes=EPISODES, out=out, frames=FRAMES, capacitance=False)
    args.update(kw)
    return BatchConfig(**args)


def merged(cfg: BatchConfig) -> xr.Dataset:
    return without_timings(read_merged(cfg.merged_path))


def shard_stats(cfg: BatchConfig) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in sorted(cfg.shard_dir.glob("episode_*.nc"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    cfg = config(tmp_path_factory.mktemp("ref"))
    s = run_batch(cfg, workers=1)
    assert s.ok and s.done == EPISODES and s.frames_computed == EPISODES * FRAMES
    return cfg, merged(cfg)


def test_reference_dataset(reference):
    cfg, ds = reference
    assert dict(ds.sizes) == {"episode": EPISODES, "frame": FRAMES, "component": 3}
    assert ds.episode.values.tolist() == list(range(EPISODES))
    assert set(ds.split_force.values) <= {"train", "val", "test"}
    assert ds.attrs["family"] == "bending" and ds.attrs["seed"] == 0
    # the applied force is the sampled one: F(t) = (vx t, vy t, 0)
    assert float(ds.tip_force.sel(episode=1, frame=2, component="x")) == pytest.approx(2 * float(ds.load_vx.sel(episode=1)))
    m = Manifest.load(cfg.manifest_path)
    assert all(e.state == "done" and e.sha256 for e in m.episodes.values())
    assert m.episodes[2].params["vx"] == float(ds.load_vx.sel(episode=2))


def test_rerun_skips_everything(reference):
    cfg, ds = reference
    before = shard_stats(cfg)
    s = run_batch(cfg)
    assert s.ran == 0 and s.skipped == EPISODES and shard_stats(cfg) == before
    xr.testing.assert_identical(merged(cfg), ds)


def test_two_workers_identical(reference, tmp_path):
    cfg = config(tmp_path)
    assert run_batch(cfg, workers=2).ok
    xr.testing.assert_identical(merged(cfg), reference[1])


_FRESH = r"""
import sys
import numpy as np  # first, and no set-up of cfsgen's: as a user's own script
from pathlib import Path
from cfsgen.pipeline.batch import BatchConfig, run_batch
from cfsgen.scenes import builtin_scene

arm = builtin_scene("arm")
scene = arm.model_copy(update={"discretisation": arm.discretisation.model_copy(update={"level": 0})})
cfg = BatchConfig(scene=scene, family="bending", episodes=int(sys.argv[2]), out=Path(sys.argv[1]), frames=int(sys.argv[3]),
                  capacitance=sys.argv[4] == "1")
sys.exit(0 if run_batch(cfg, workers=1).ok else 1)
"""


@pytest.mark.parametrize("capacitance", [False, True], ids=["mechanics", "coupled"])
def test_library_call_in_a_fresh_interpreter_equals_worker_processes(tmp_path, capacitance):
    """run_batch(workers=1) from a fresh interpreter that imported numpy first and set nothing up computes its
    episodes in that process; its data equal, bit for bit, those of worker processes (workers=2)."""
    import subprocess
    import sys

    from tests.conftest import subprocess_env

    episodes, frames = (4, FRAMES) if not capacitance else (2, 1)
    env = subprocess_env()
    for var in ("MKL_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS", "CFSGEN_THREADS"):
        env.pop(var, None)  # the caller's libraries load with every core, as on a user's machine
    r = subprocess.run([sys.executable, "-c", _FRESH, str(tmp_path / "caller"), str(episodes), str(frames),
                        "1" if capacitance else "0"], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    caller = config(tmp_path / "caller", episodes=episodes, frames=frames, capacitance=capacitance)
    workers = config(tmp_path / "workers", episodes=episodes, frames=frames, capacitance=capacitance)
    assert run_batch(workers, workers=2).ok
    xr.testing.assert_identical(merged(caller), merged(workers))


def test_dask_local_cluster_identical(reference, tmp_path):
    """cfs-gen --scheduler on a real scheduler and worker process (loopback) gives the local run's data."""
    distributed = pytest.importorskip("distributed")
    from typer.testing import CliRunner

    from cfsgen.gen_cli import gen_app

    cfg = config(tmp_path)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        res = CliRunner().invoke(gen_app, ["--episodes", str(EPISODES), "--out", str(tmp_path), "--level", "0",
                                           "--frames", str(FRAMES), "--no-capacitance", "--quiet",
                                           "--scheduler", cluster.scheduler_address])
    assert res.exit_code == 0, res.output
    assert f"{EPISODES} computed" in res.output
    xr.testing.assert_identical(merged(cfg), reference[1])


def test_capacitances_merged_with_one_shared_rest(tmp_path):
    """With the electrostatics on: readouts per frame, one capacitance_rest, same data on 1 and 2 workers."""
    one, two = config(tmp_path / "one", episodes=2, frames=1, capacitance=True), config(tmp_path / "two", episodes=2,
                                                                                          frames=1, capacitance=True)
    assert run_batch(one, workers=1).ok and run_batch(two, workers=2).ok
    ds = merged(one)
    assert ds.capacitance.dims == ("episode", "frame", "readout") and ds.sizes["readout"] == 24
    assert ds.capacitance_rest.dims == ("readout",)
    xr.testing.assert_allclose(ds.calibrated, (ds.capacitance - ds.capacitance_rest) / ds.capacitance_rest)
    assert "electrostatics_time" not in ds  # a timing: dropped for comparisons
    xr.testing.assert_identical(ds, merged(two))
    # every variable of every file is described (units, long_name), and the merged file keeps the shards' attributes
    whole = read_merged(one.merged_path)
    assert_described(whole, "merged file")
    for p in sorted(one.shard_dir.glob("episode_*.nc")):
        shard = read_shard(p)
        assert_described(shard, p.name)
        for name in [*shard.data_vars, *shard.coords]:
            assert whole[name].attrs == shard[name].attrs, name


def test_damaged_and_missing_shards_are_redone(reference, tmp_path):
    cfg = config(tmp_path)
    run_batch(cfg)
    shards = sorted(cfg.shard_dir.glob("episode_*.nc"))
    raw = shards[1].read_bytes()
    shards[1].write_bytes(raw[: len(raw) // 2])  # truncated
    shards[2].write_bytes(b"garbage" * 100)  # corrupt
    shards[3].unlink()  # missing although the manifest says done
    (cfg.shard_dir / ".episode_000000.nc.x.tmp").write_bytes(b"left by a kill")
    (cfg.folder / ".manifest.json.x.tmp").write_bytes(b"{")
    (cfg.merged_path.parent / ".bending.nc.x.tmp").write_bytes(b"")
    keep = shards[0].stat().st_mtime_ns
    s = run_batch(cfg)
    assert s.ok and s.ran == 3 and s.skipped == 1
    assert shards[0].stat().st_mtime_ns == keep and not list(cfg.out.rglob(".*.tmp"))
    xr.testing.assert_identical(merged(cfg), reference[1])


def test_shard_checksum_mismatch_is_redone(reference, tmp_path):
    cfg = config(tmp_path, episodes=2)
    run_batch(cfg)
    # a valid shard with the right key but other bytes than recorded: not the one we wrote
    a, b = sorted(cfg.shard_dir.glob("episode_*.nc"))
    m = Manifest.load(cfg.manifest_path)
    m.update(1, sha256="0" * 64)
    m.save()
    s = run_batch(cfg)
    assert s.ran == 1 and s.skipped == 1


def test_changed_config_makes_shards_stale(reference, tmp_path):
    cfg = config(tmp_path, episodes=2)
    run_batch(cfg)
    stiffer = cfg.scene.model_copy(update={"material": cfg.scene.material.model_copy(update={"E": 5e6})})
    s = run_batch(config(tmp_path, episodes=2, scene=stiffer))
    assert s.ran == 2 and s.skipped == 0
    ds = merged(config(tmp_path, episodes=2, scene=stiffer))
    ref = reference[1].sel(episode=[0, 1])
    assert (abs(ds.tip_displacement).max() < abs(ref.tip_displacement).max()).item()
    s = run_batch(config(tmp_path, episodes=2, scene=stiffer, seed=1))  # another seed: other loads
    assert s.ran == 2
    s = run_batch(config(tmp_path, episodes=2, scene=stiffer, seed=1, frames=3))  # other frame count
    assert s.ran == 2


def test_more_episodes_keep_the_first(reference, tmp_path):
    small = config(tmp_path, episodes=2)
    run_batch(small)
    first = shard_stats(small)
    s = run_batch(config(tmp_path))
    assert s.ran == EPISODES - 2 and s.skipped == 2
    assert {k: v for k, v in shard_stats(small).items() if k in first} == first
    xr.testing.assert_identical(merged(config(tmp_path)), reference[1])
    s = run_batch(small)  # fewer again: the merged file holds 0-1, later shards stay on disk
    assert s.ran == 0 and merged(small).episode.values.tolist() == [0, 1]
    assert len(shard_stats(small)) == EPISODES


def test_failing_episode_is_recorded_and_the_rest_finish(reference, tmp_path):
    # 1e7 N per frame on the tip cannot converge (an element inverts even after 7 step halvings)
    cfg = config(tmp_path, load_overrides={2: {"vx": 1e7}})
    s = run_batch(cfg, workers=1)
    assert not s.ok and list(s.failed) == [2] and "did not converge" in s.failed[2]
    assert s.done == EPISODES - 1
    m = Manifest.load(cfg.manifest_path)
    assert m.episodes[2].state == "failed" and "did not converge" in m.episodes[2].reason
    assert m.episodes[2].params["vx"] == 1e7
    ds = merged(cfg)
    assert ds.episode.values.tolist() == [0, 1, 3]
    assert ds.attrs["episodes_missing"] == "[2]"
    xr.testing.assert_equal(ds.drop_vars("split_force"), reference[1].sel(episode=[0, 1, 3]).drop_vars("split_force"))
    s = run_batch(cfg)  # not retried by default
    assert s.ran == 0 and list(s.failed) == [2]
    s = run_batch(cfg, retry_failed=True)
    assert s.ran == 1 and list(s.failed) == [2] and Manifest.load(cfg.manifest_path).episodes[2].attempts == 2
    s = run_batch(config(tmp_path))  # the absurd load removed: a new key, so it runs
    assert s.ok and s.ran == 1


def test_one_run_per_folder(tmp_path):
    cfg = config(tmp_path, episodes=1)
    cfg.folder.mkdir(parents=True)
    with RunLock(cfg.folder):
        with pytest.raises(LockedError):
            run_batch(cfg)
    assert not cfg.merged_path.exists()


def test_bad_batch_config():
    for kw, match in ((dict(episodes=0), "positive"), (dict(family="inflation"), "no family"), (dict(seed=-1), "non-negative")):
        with pytest.raises(ValueError, match=match):
            config(Path(os.devnull), **kw)


def test_batch_config_checks_its_ranges_against_the_family():
    """Ranges whose draws would be invalid loads are refused when the batch is made, not mid-run."""
    from cfsgen.config import ConfigError
    from cfsgen.pipeline.sampling import BendingRanges, SamplingRanges

    bad = SamplingRanges.model_construct(bending=BendingRanges.model_construct(vx=(float("nan"), 1.0)))
    with pytest.raises(ConfigError, match="bending: at the lower bounds the load is invalid .*vx"):
        config(Path(os.devnull), ranges=bad)


def _throughput(*args: str):
    """``cfs-bench throughput ARGS`` in this process."""
    from typer.testing import CliRunner

    from cfsgen.cli import bench_app

    return CliRunner().invoke(bench_app, ["throughput", *args])


def test_throughput_benchmark_smoke(reference, tmp_path):
    out = tmp_path / "t.json"
    args = ["--level", "0", "--frames", "1", "--no-capacitance", "--workers", "1", "--families", "bending,twist_bend",
            "--episodes-per-worker", "1", "--out", str(out)]
    res = _throughput(*args)
    assert res.exit_code == 0, res.output
    rec = json.loads(out.read_text())
    assert len(rec["rows"]) == 2 and rec["rows"][0]["frames_computed"] == 1
    assert rec["projections"][0]["total_s"] > 0
    assert rec["command"] == "cfs-bench throughput " + " ".join(args)
    assert "projected paper datasets" in res.stdout


def test_throughput_from_a_recorded_run(reference, tmp_path):
    """``--from-run`` reports the run's own frames and a wall time bounded by its episodes' times."""
    cfg, _ = reference
    m = Manifest.load(cfg.manifest_path)
    walls = [e.wall_s for e in m.episodes.values()]
    res = _throughput("--from-run", str(cfg.manifest_path.parent), "--out", str(tmp_path / "r.json"))
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "r.json").read_text())
    (run,) = rec["runs"]
    assert run["episodes"] == EPISODES and run["frames"] == EPISODES * FRAMES and run["failed"] == 0
    # one worker ran them in turn: the span covers the longest episode and (manifest
    # timestamps have 1 s resolution) the summed times to within a second per episode
    assert max(walls) - 1 <= run["wall_s"] <= sum(walls) + EPISODES + 1
    assert run["fps"] == pytest.approx(run["frames"] / run["wall_s"])
    assert run["seconds_per_frame_per_worker"] == pytest.approx(sum(walls) / (EPISODES * FRAMES))
    # where the time went: the solvers' recorded times plus the rest make up the episodes' wall time
    t = run["time_split"]
    assert t["frames"] == run["frames"] and t["mechanics"] > 0 and t["other"] >= 0
    assert t["mechanics"] + t["electrostatics"] + t["other"] == pytest.approx(1e3 * run["seconds_per_frame_per_worker"])
    res = _throughput("--from-run", str(tmp_path), "--out", str(tmp_path / "x.json"))
    assert res.exit_code == 2 and f"cfs-bench: error: --from-run: {tmp_path} holds no manifest.json" in res.stderr
    assert not (tmp_path / "x.json").exists()


def test_split_files_describe_every_variable(reference, tmp_path):
    """cfs-split's files of real (mechanics-only) data: units and long_name on every variable, as in the merged file."""
    from cfsgen.datasets.merge import store_splits, write_merged

    cfg, _ = reference
    whole = read_merged(cfg.merged_path)
    assert_described(whole, "merged file")
    other = whole.drop_vars("split_force")
    other.attrs["family"] = "twist_bend"  # the same episodes standing in for the second family
    twist = write_merged(other, tmp_path / "twist_bend.nc")
    for path in store_splits(cfg.merged_path, twist, tmp_path / "splits"):
        ds = read_merged(path)
        assert ds.attrs["cfsgen_kind"] == "split"
        assert_described(ds, path.name)
        for name in whole.data_vars:
            if not str(name).startswith("split_"):
                assert ds[name].attrs == whole[name].attrs, name


def test_throughput_from_a_run_with_a_damaged_shard(reference, tmp_path):
    """A shard that is not an episode any more: exit 2, a message naming it, no table and no JSON written."""
    import shutil

    cfg, _ = reference
    run = tmp_path / "run"
    shutil.copytree(cfg.folder, run)
    bad = sorted((run / "shards").glob("episode_*.nc"))[1]
    bad.write_bytes(os.urandom(3000))
    res = _throughput("--from-run", str(run), "--out", str(tmp_path / "r.json"))
    assert res.exit_code == 2, res.output
    err = res.stderr
    assert err.startswith("cfs-bench: error: ") and f"{bad} is not a readable NetCDF file" in err and "Traceback" not in err
    assert not (tmp_path / "r.json").exists()
