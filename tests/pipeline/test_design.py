"""The layout study: layouts as data, the report's statistics, and (slow) the study end to end."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import Discretisation
from cfsgen.config.layout import Layout, apply_layout
from cfsgen.pipeline.design import StudySettings, confidence_interval, layout_study
from cfsgen.scenes import builtin_scene
from tests.conftest import REPO, needs_checkout


def test_the_papers_layout_is_the_arm():
    arm = builtin_scene("arm")
    got = apply_layout(arm, Layout(name="paper", layers=4, per_layer=4, width_mm=30, height_mm=105))
    assert got.layers == arm.layers
    for a, b in zip(got.electrodes, arm.electrodes):
        assert a.face == b.face
        np.testing.assert_allclose(a.s, b.s, rtol=0, atol=1e-15)
        np.testing.assert_allclose(a.z, b.z, rtol=0, atol=1e-15)


def test_two_per_face_and_fewer_layers():
    arm = builtin_scene("arm")
    sc = apply_layout(arm, Layout(name="l2e8", layers=2, per_layer=8, width_mm=20, height_mm=150))
    assert len(sc.electrodes) == 16 and len(sc.readout_pairs()) == 2 * 28
    on_px = [e for e in sc.electrodes[:8] if e.face == "+x"]
    np.testing.assert_allclose([np.mean(e.s) for e in on_px], [-0.025, 0.025], atol=1e-15)  # centred on halves of the face
    np.testing.assert_allclose(np.mean(sc.electrodes[0].z), -0.25, atol=1e-15)  # layer 1: the slice nearest the clamp


@pytest.mark.parametrize("kw, field", [(dict(layers=4, per_layer=4, width_mm=30, height_mm=250), "height_mm"),
                                       (dict(layers=2, per_layer=8, width_mm=50, height_mm=100), "width_mm")])
def test_a_layout_that_does_not_fit_is_refused_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        apply_layout(builtin_scene("arm"), Layout(name="x", **kw))


def test_confidence_interval_is_students():
    m, h = confidence_interval([1.0, 2.0, 3.0])
    # two degrees of freedom have a closed-form quantile: t_p = (2p - 1) sqrt(2 / (4 p (1 - p))); s = 1, n = 3
    p = 0.975
    t = (2 * p - 1) * np.sqrt(2 / (4 * p * (1 - p)))
    assert m == 2.0 and h == pytest.approx(t / np.sqrt(3), rel=1e-12)


def test_settings_are_checked_before_any_work():
    with pytest.raises(ValueError, match="seeds"):
        StudySettings(seeds=1)
    for bad in (float("nan"), -1.0, (0.0, 0.0), (), ("x",)):
        with pytest.raises(ValueError, match="noise_fF"):
            StudySettings(noise_fF=bad)
    assert StudySettings(noise_fF=1).noise_fF == (1.0,) and StudySettings(noise_fF=[0, 1]).noise_fF == (0.0, 1.0)
    with pytest.raises(ValueError, match="rest_anchor"):
        StudySettings(rest_anchor="bogus")


@pytest.mark.slow
def test_a_small_study_end_to_end(tmp_path):
    """Two layouts, 4 + 4 episodes of 3 frames, two noise levels, 2 seeds of 2 epochs: the mechanics once,
    a ranking per noise level; a rerun simulates and trains nothing again."""
    base = builtin_scene("arm").model_copy(update={"discretisation": Discretisation(level=0, electrostatics_level="surface")})
    layouts = [Layout(name="paper", layers=4, per_layer=4, width_mm=30, height_mm=105),
               Layout(name="two-layers", layers=2, per_layer=4, width_mm=30, height_mm=105)]
    st = StudySettings(episodes=4, frames=3, seeds=2, epochs=2, noise_fF=(0.0, 1.0))
    rows = layout_study(base, layouts, st, tmp_path)
    assert [(r["noise_fF"], r["rank"]) for r in rows] == [(0.0, 1), (0.0, 2), (1.0, 1), (1.0, 2)]
    assert {r["layout"] for r in rows} == {"paper", "two-layers"}
    lines = (tmp_path / "layout_study.md").read_text().splitlines()
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == ["0", "0", "1", "1"]  # a row per layout and noise level
    for name in ("layout_study.csv", "layout_study.md", "layout_study.json", "layout_study.png"):
        assert (tmp_path / name).is_file()
    shards = sorted((tmp_path / "mechanics").rglob("episode_*.nc"))
    assert len(shards) == 8  # the mechanics ran once per episode, for both layouts
    models = sorted((tmp_path / "layouts").rglob("model.pt"))
    assert len(models) == 2 * 2 * 2 * 2  # layouts x noise levels x seeds x tasks
    stamps = [m.stat().st_mtime_ns for m in models]
    again = layout_study(base, layouts, st, tmp_path)  # resumes: no batch reruns, no training again
    assert [r["force_mae_mean"] for r in again] == [r["force_mae_mean"] for r in rows]
    assert [m.stat().st_mtime_ns for m in models] == stamps
    # other data (one more episode per family) trains again, never reads back the old runs
    more = StudySettings(episodes=5, frames=3, seeds=2, epochs=2, noise_fF=(0.0,))
    layout_study(base, layouts[:1], more, tmp_path)
    retrained = sorted((tmp_path / "layouts" / "paper" / "runs" / "noise0fF").rglob("model.pt"))
    assert len(retrained) == 4 and all(m.stat().st_mtime_ns not in stamps for m in retrained)


@pytest.mark.parametrize("text, args, says", [
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 1\nwidth_mm = 30\nheight_mm = 105\n", [], "per_layer"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 300\n", [], "height_mm"),
    ("layers = 4\n", [], "no [[layout]] tables"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 105\n", ["--es-level", "h20"], "--es-level"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 105\n", ["--seeds", "1"], "seeds"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 105\n", ["--noise-fF", "0,x"], "--noise-fF"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 105\n", ["--noise-fF", "1,1"], "--noise-fF: levels must differ"),
    ("[[layout]]\nname = 'a'\nlayers = 4\nper_layer = 4\nwidth_mm = 30\nheight_mm = 105\n", ["--rest-anchor", "x"], "--rest-anchor"),
])
def test_cfs_design_refuses_bad_input_before_any_work(tmp_path, text, args, says):
    from typer.testing import CliRunner

    from cfsgen.design_cli import design_app

    f = tmp_path / "layouts.toml"
    f.write_text(text)
    res = CliRunner().invoke(design_app, [str(f), "--out", str(tmp_path / "study"), *args])
    assert res.exit_code == 2, res.output
    assert "cfs-design: error:" in res.output and says in res.output
    assert not (tmp_path / "study").exists()


@needs_checkout
def test_the_shipped_layouts_all_fit_the_arm():
    from cfsgen.design_cli import read_layouts

    lays = read_layouts(REPO / "configs" / "layouts-arm.toml")
    assert len(lays) >= 6 and {ly.layers for ly in lays} >= {2, 3, 4} and {ly.per_layer for ly in lays} >= {3, 4}
    more = read_layouts(REPO / "configs" / "layouts-arm-6-per-layer.toml")
    assert [ly.per_layer for ly in more] == [6] and not {ly.name for ly in more} & {ly.name for ly in lays}
    lays += more
    for ly in lays:
        sc = apply_layout(builtin_scene("arm"), ly)
        assert len(sc.readout_pairs()) == ly.readouts
