"""The deformed-body benchmark scores its FEM rows by the calibrated target (synthetic results, no solves)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cfsgen.bench import deformed


def _stored(n_bem: int = 2) -> dict:
    ref = [[0.010, 0.0010], [0.020, 0.0020]]  # (frames, readouts); 10 pF and 1 pF rest values
    bem = [{"h": 0.02, "smallest": 5e-4, "growth": 2.0, "panels": 100 * (k + 1), "s_per_solve": 1.0,
            "C_rest_pF": [10.0, 1.0], "c": (np.array(ref) + (1e-5 if k < n_bem - 1 else 0.0)).tolist(),
            "change_vs_finest_of_largest": 0.0, "change_vs_finest_per_readout_median": 0.0} for k in range(n_bem)]
    fem = [{"level": "h20-test", "dofs": 10, "ms_per_frame": 1.0, "err_of_largest": 0.0, "readouts_within_2pc": 0,
            "err_per_readout_median": 0.0, "err_per_readout_max": 0.0, "err_anchored": 0.0,
            "c": (np.array(ref) + np.array([[0.0, 0.0], [3e-4, 5e-5]])).tolist()}]
    return {"description": "arm, test", "frames": [10, 20], "mechanics_level": 2, "state_kind": "tip (mm)",
            "state": {"10": [1.0], "20": [2.0]}, "largest_c_per_readout": [0.02, 0.002], "bem": bem, "fem": fem}


def test_fem_rows_are_scored_against_the_finest_bem_set():
    """Readout 0: 3e-4 of 10 pF = 3 fF against 2 % of 0.2 pF = 4 fF (on target); readout 1: 5e-5 of 1 pF
    = 0.05 fF against max(2 % of 2 fF, 0.1 fF) = 0.1 fF (floored, on target); of the largest c: 1.5 %."""
    res = deformed.score(_stored())
    t = res["fem"][0]["calibrated_target"]
    assert t["within"] == 2 and t["floored"] == 1
    np.testing.assert_allclose(t["ratio"], [0.75, 0.5])
    assert t["of_largest"] == pytest.approx(0.015) and not t["of_largest_ok"]
    u = res["bem_uncertainty"]  # the coarser BEM set is 1e-5 off: 0.1 fF and 0.01 fF
    np.testing.assert_allclose(u["ratio"], [0.025, 0.1])
    text = deformed.format_table(res)
    assert "| h20-test | 2/2 | 1 | 0.75 | 1.50 % | no |" in text
    assert "BEM's own uncertainty (its two finest panel sets): worst readout 0.10 x tolerance" in text


def test_one_bem_set_has_no_uncertainty_estimate_and_rescore_reads_a_stored_file(tmp_path):
    from typer.testing import CliRunner

    from cfsgen.cli import bench_app

    p = tmp_path / "stored.json"
    p.write_text(json.dumps(_stored(n_bem=1)))
    res = CliRunner().invoke(bench_app, ["deformed", "--rescore", str(p)])
    assert res.exit_code == 0, res.output
    assert "BEM's own uncertainty: not estimated" in res.stdout and "| h20-test | 2/2 |" in res.stdout
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    res = CliRunner().invoke(bench_app, ["deformed", "--rescore", str(bad)])
    assert res.exit_code == 2, res.output
    assert f"cfs-bench: error: --rescore {bad}: not a stored cfs-bench deformed result" in res.stderr


def test_bad_panels_exit_2_naming_the_option():
    from typer.testing import CliRunner

    from cfsgen.cli import bench_app

    res = CliRunner().invoke(bench_app, ["deformed", "--panels", "0.02:x:2"])
    assert res.exit_code == 2, res.output
    assert "cfs-bench: error: --panels '0.02:x:2': expected H:SMALLEST:GROWTH in m" in res.stderr


@pytest.mark.parametrize("args, says", [(["--levels", "0,-2"], "--levels"), (["--levels", "0,surface-x8"], "--levels"), (["--mech-levels", "0,-1"], "--mech-levels"), (["--frames", "0,10"], "--frames"),
                                        (["--scene", "finger"], "--scene"), (["--flat", "0.002:x:2"], "--flat"),
                                        (["--flat", "0.002:0.004:2"], "--flat"), (["--flat-axes", "0,7"], "--flat-axes"),
                                        (["--h-edge", "-1"], "--h-edge"), (["--extrapolate", "1", "--levels", "0"], "--extrapolate"),
                                        (["--classwise-from", "3", "--levels", "0,1"], "--classwise-from")])
def test_surface_bench_refuses_bad_input_before_any_work(tmp_path, args, says):
    from typer.testing import CliRunner

    from cfsgen.cli import bench_app

    res = CliRunner().invoke(bench_app, ["surface", *args, "--json", str(tmp_path / "s.json")])
    assert res.exit_code == 2, res.output
    assert "cfs-bench: error:" in res.output and says in res.output
    assert list(tmp_path.iterdir()) == []


def test_surface_extrapolation_recovers_a_sequence_of_known_order():
    """``cfs-bench surface --extrapolate p``: levels whose c is c_inf + A 2^(-k p) give back c_inf (to
    rounding), and each level's distance from it in % of the largest |c| and of the per-readout target."""
    from cfsgen.bench.surface import _extrapolation

    c_inf = np.array([[0.10, -0.25], [0.05, -0.12]])  # frames x readouts
    A = np.array([[3e-3, -2e-3], [1e-3, 4e-3]])
    p = 1.3
    out = {"frames": [10, 20], "levels": [
        {"level": k, "rest_pF": [0.5, 0.7], "frames": {t: {"c": (c_inf[i] + A[i] * 2.0 ** (-k * p)).tolist()}
                                                       for i, t in enumerate((10, 20))}} for k in (0, 1, 2)]}
    _extrapolation(out, p)
    got = np.array([out["extrapolated"]["c"][t] for t in (10, 20)])
    np.testing.assert_allclose(got, c_inf, rtol=0, atol=1e-15)
    err = [row["c_vs_extrapolated_of_largest"] for row in out["levels"]]
    np.testing.assert_allclose(err, [np.abs(A).max() * 2.0 ** (-k * p) / 0.25 for k in (0, 1, 2)], rtol=1e-12)
    # per-readout target: 2 % of the readout's own largest |c| (the 0.1 fF floor is far below here)
    per = 0.02 * np.abs(c_inf).max(axis=0)
    assert out["levels"][0]["c_vs_extrapolated_of_per_readout"] == pytest.approx((np.abs(A) / per).max(), rel=1e-12)
