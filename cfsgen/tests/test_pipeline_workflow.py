"""workflow.py: the paper as a doit task graph; dry run lists what is out of date, a run does only that."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr

pytest.importorskip("doit")

REPO = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("workflow", REPO / "workflow.py")
workflow = importlib.util.module_from_spec(spec)
sys.modules["workflow"] = workflow
spec.loader.exec_module(workflow)


def small(tmp: Path, **extra):
    sets = {"out": str(tmp / "data"), "runs": str(tmp / "runs"), "capacitance": "false", "frames": "3", **extra}
    return workflow.load_config("ci", [f"{k}={v}" for k, v in sets.items()])


def stale(cfg) -> dict[str, bool]:
    return {name: s for name, s, _ in workflow.out_of_date(cfg)}


def test_config_presets_and_validation(tmp_path):
    paper = workflow.load_config("paper")
    assert paper.bending_episodes == 300 and paper.twist_bend_episodes == 298 and paper.frames is None
    ci = workflow.load_config("ci")
    assert ci.level == 0 and ci.frames >= 15  # the classifier reads frames 15..40
    with pytest.raises(SystemExit, match="bending_episodes"):
        workflow.load_config("ci", ["bending_episodes=0"])
    with pytest.raises(SystemExit, match="neither a preset"):
        workflow.load_config(str(tmp_path / "nope.toml"))
    with pytest.raises(SystemExit, match="below lower bound"):
        workflow.load_config("ci", ["ranges={bending = {vx = [2.0, 1.0]}}"])
    p = tmp_path / "wf.toml"
    p.write_text("bending_episodes = 5\nlevel = 0\n")
    assert workflow.load_config(str(p)).bending_episodes == 5


def test_dry_run_then_run_then_up_to_date(tmp_path):
    cfg = small(tmp_path)
    before = stale(cfg)
    assert set(before) == {"generate:bending", "generate:twist_bend", "merge:bending", "merge:twist_bend", "split", "report"}
    assert all(before.values())  # no train rules: no capacitances in this configuration
    assert not (tmp_path / "data").exists()  # a dry run writes nothing

    assert workflow.main(["--config", "ci", *sum((["--set", f"{k}={v}"] for k, v in {
        "out": tmp_path / "data", "runs": tmp_path / "runs", "capacitance": "false", "frames": 3}.items()), [])]) == 0
    assert not any(stale(cfg).values())
    b = xr.load_dataset(tmp_path / "data" / "arm" / "splits" / "bending.nc")
    t = xr.load_dataset(tmp_path / "data" / "arm" / "splits" / "twist_bend.nc")
    assert b.sizes["episode"] == 3 and "split_force" in b and "split_classify" in t
    assert "training skipped" in (tmp_path / "runs" / "report.md").read_text()

    # a lost shard: its generate rule and everything after it are out of date, the rest is not
    (tmp_path / "data" / "arm" / "twist_bend" / "shards" / "episode_000001.nc").unlink()
    now = stale(cfg)
    assert now["generate:twist_bend"] and now["merge:twist_bend"] and now["split"] and now["report"]
    assert not now["generate:bending"] and not now["merge:bending"]
    # a changed configuration (another seed) makes both generate rules out of date
    assert all(v for k, v in stale(small(tmp_path, seed=1)).items() if k.startswith("generate"))


def test_reasons_name_the_failed_check():
    """A dry run says which up-to-date check failed, not a guess covering both."""
    from collections import defaultdict
    from types import SimpleNamespace

    from doit.tools import config_changed

    st = SimpleNamespace(reasons=defaultdict(
        list, uptodate_false=[(workflow._all_shards_current, [], {}), (config_changed({}), [], {})],
        missing_file_dep=["a.nc"]))
    assert workflow._reason(st) == ["not every episode has a current shard",
                                    "configuration changed (or not recorded yet)", "input does not exist: a.nc"]


def test_cli_dry_run(tmp_path):
    res = subprocess.run([sys.executable, str(REPO / "workflow.py"), "--config", "ci", "--set", f"out={tmp_path}/d",
                          "--set", f"runs={tmp_path}/r", "--dry-run"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "out of date  generate:bending" in res.stdout and "tasks out of date" in res.stdout
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_ci_preset_end_to_end(tmp_path):
    """The whole CI preset with capacitances and training (minutes)."""
    args = ["--config", "ci", "--set", f"out={tmp_path}/data", "--set", f"runs={tmp_path}/runs"]
    assert workflow.main(args) == 0
    cfg = workflow.load_config("ci", [f"out={tmp_path}/data", f"runs={tmp_path}/runs"])
    assert not any(stale(cfg).values())
    report = (tmp_path / "runs" / "report.md").read_text()
    assert ("force estimation, test" in report) == cfg.trains()
