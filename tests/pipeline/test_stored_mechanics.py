"""Stored mechanics: the readouts of a layout computed from an episode's stored surface equal a full run's."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from cfsgen.config import Bending, Discretisation, Electrode
from cfsgen.pipeline.episode import run_episode
from cfsgen.pipeline.stored import StoredMechanicsError, mechanics_digest, readouts_from_stored
from cfsgen.scenes import builtin_scene

LOAD = Bending(vx=-0.613, vy=-3.953, frames=1)


def arm(level: str = "surface", width_mm: float = 30.0):
    sc = builtin_scene("arm").model_copy(update={"discretisation": Discretisation(level=0, electrostatics_level=level)})
    if width_mm != 30.0:
        half = 0.5e-3 * width_mm
        sc = sc.model_copy(update={"electrodes": tuple(Electrode(face=e.face, s=(-half, half), z=e.z) for e in sc.electrodes)})
    return sc


@pytest.fixture(scope="module")
def stored():
    return run_episode(arm(), LOAD, store_surface=True)


def test_same_layout_from_the_stored_surface_equals_the_full_run(stored):
    again = readouts_from_stored(stored, arm(), LOAD)
    for v in ("capacitance", "capacitance_rest", "calibrated"):
        assert np.array_equal(again[v].values, stored[v].values), v  # bit for bit: the solver reads the boundary only
    xr.testing.assert_identical(again.tip_displacement, stored.tip_displacement)
    assert "mechanics_from" in again.attrs and again.attrs["electrostatics_solver"] == "surface"


def test_another_layout_from_the_stored_surface_equals_its_own_full_run(stored):
    narrow = arm(width_mm=20.0)
    assert mechanics_digest(narrow, LOAD) == stored.attrs["mechanics_digest"]  # the layout is not the mechanics'
    full = run_episode(narrow, LOAD)
    relayout = readouts_from_stored(stored, narrow, LOAD)
    for v in ("capacitance", "capacitance_rest", "calibrated"):
        assert np.array_equal(relayout[v].values, full[v].values), v
    # the narrower electrodes read less: the readouts really are the new layout's
    assert np.all(relayout.capacitance_rest.values < stored.capacitance_rest.values)


def test_a_different_body_or_load_is_refused(stored):
    with pytest.raises(StoredMechanicsError, match="not this scene's and load's"):
        readouts_from_stored(stored, arm(), Bending(vx=1.0, vy=0.0, frames=1))
    stiffer = arm().model_copy(update={"material": arm().material.model_copy(update={"E": 5e6})})
    with pytest.raises(StoredMechanicsError, match="only the electrodes and layers may differ"):
        readouts_from_stored(stored, stiffer, LOAD)
    with pytest.raises(StoredMechanicsError, match="surface levels only"):
        readouts_from_stored(stored, arm(level="h20-sparse-coarsened"), LOAD)


def test_a_batch_from_stored_mechanics_resumes_and_follows_its_source(tmp_path):
    from cfsgen.datasets.merge import read_merged
    from cfsgen.datasets.shards import read_shard
    from cfsgen.pipeline.batch import BatchConfig, run_batch

    common = dict(family="bending", episodes=1, frames=1)
    src = BatchConfig(scene=arm(), out=tmp_path / "src", store_surface=True, **common)
    assert run_batch(src).ok
    assert "surface_node" not in read_merged(src.merged_path).dims  # the stored mechanics stays in the shards
    narrow = BatchConfig(scene=arm(width_mm=20.0), out=tmp_path / "narrow", mechanics_from=tmp_path / "src", **common)
    s = run_batch(narrow)
    assert s.ok and s.done == 1
    full = BatchConfig(scene=arm(width_mm=20.0), out=tmp_path / "full", **common)
    assert run_batch(full).ok
    a, b = read_merged(narrow.merged_path), read_merged(full.merged_path)
    for v in ("capacitance", "calibrated", "tip_displacement"):
        assert np.array_equal(a[v].values, b[v].values), v
    shard = read_shard(next(narrow.shard_dir.glob("episode_*.nc")))
    assert json.loads(shard.attrs["mechanics_from"])["mechanics_digest"] == shard.attrs["mechanics_digest"]
    assert run_batch(narrow).skipped == 1  # resumable like any batch
    with pytest.raises(ValueError, match="mechanics_from: .*air-grid level"):
        BatchConfig(scene=arm(level="h20-sparse-coarsened"), out=tmp_path / "x", mechanics_from=tmp_path / "src", **common)


def test_cfs_gen_refuses_stored_mechanics_without_a_source_or_with_an_air_grid_level(tmp_path):
    from typer.testing import CliRunner

    from cfsgen.gen_cli import gen_app

    args = ["--episodes", "1", "--out", str(tmp_path / "out"), "--level", "0", "--frames", "1", "--quiet"]
    res = CliRunner().invoke(gen_app, [*args, "--es-level", "surface", "--mechanics-from", str(tmp_path / "none")])
    assert res.exit_code == 2 and "cfs-gen: error: --mechanics-from" in res.output and "manifest.json" in res.output
    src = tmp_path / "src" / "arm" / "bending"
    src.mkdir(parents=True)
    (src / "manifest.json").write_text("{}")
    res = CliRunner().invoke(gen_app, [*args, "--es-level", "h20-sparse-coarsened", "--mechanics-from", str(tmp_path / "src")])
    assert res.exit_code == 2 and "air-grid level" in res.output
    assert not any((tmp_path / "out").rglob("*.nc"))
