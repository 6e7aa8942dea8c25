"""docs/tutorial.md: its gmsh script builds a body cfsgen accepts, and its commands run on it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import REPO, needs_checkout

try:  # the gmsh wheel needs a few X and GL libraries even without a display: without them, OSError
    import gmsh  # noqa: F401
except (ImportError, OSError) as err:
    pytest.skip(f"gmsh does not import here ({err})", allow_module_level=True)

SCRIPT = REPO / "docs" / "tutorial_trunk.py"


def _build(tmp_path, cell_mm: float):
    # a fresh interpreter: gmsh keeps one global model per process
    res = subprocess.run([sys.executable, str(SCRIPT), "--out", str(tmp_path / "trunk.msh"), "--cell-mm", str(cell_mm)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return tmp_path / "trunk.toml"


@needs_checkout
def test_the_tutorial_script_builds_a_tapered_trunk_that_cfsgen_reads(tmp_path):
    from cfsgen.resolve import resolve_scene
    from cfsgen.solvers.bem.surface.patches import mechanics_patches
    from cfsgen.solvers.mechanics import Mechanics

    scene = resolve_scene(None, _build(tmp_path, 140.0)).scene  # every check of docs/meshes.md passed
    assert scene.name == "trunk" and len(scene.layers) == 4 and all(len(layer) == 4 for layer in scene.layers)
    mech = Mechanics(scene)
    X = np.asarray(mech.field.X)
    at_tip, at_clamp = X[np.isclose(X[:, 2], -1.0)], X[np.isclose(X[:, 2], 0.0)]
    assert np.abs(at_clamp[:, :2]).max() == pytest.approx(0.060, abs=1e-9)  # 120 mm square at the clamp
    assert np.abs(at_tip[:, :2]).max() == pytest.approx(0.040, abs=1e-9)  # 80 mm at the tip: tapered
    patches = mechanics_patches(scene, mech)
    area = {}
    for k, rects in enumerate(patches.electrodes):
        for e, *_ in rects:
            P = patches.nodes[k]
            area[e] = area.get(e, 0.0) + np.linalg.norm(np.cross(P[2] - P[0], P[6] - P[0]))
    # 16 electrodes of 30 mm x 105 mm on faces sloped by 1 in 50: each its own face group
    assert sorted(area) == list(range(16))
    assert np.allclose(list(area.values()), 0.030 * 0.105 * np.sqrt(1 + 0.02 ** 2), rtol=1e-9)


@pytest.mark.slow
@needs_checkout
def test_the_tutorial_commands_simulate_generate_and_train(tmp_path):
    """The tutorial's commands, small: one episode, a three-episode dataset, a short training."""
    import xarray as xr
    from typer.testing import CliRunner

    from cfsgen.cli import sim_app
    from cfsgen.gen_cli import gen_app
    from cfsgen.train.cli import train_app

    config = _build(tmp_path, 140.0)
    runner = CliRunner()
    nc = tmp_path / "trunk-bending.nc"
    res = runner.invoke(sim_app, ["trunk", "bending", "--config", str(config), "--frames", "3", "--out", str(nc), "-q"])
    assert res.exit_code == 0, res.output
    with xr.open_dataset(nc) as ds:
        c = ds["calibrated"].values
    assert c.shape == (3, 24) and np.all(np.isfinite(c)) and np.abs(c[-1]).max() > 1e-3  # the bent trunk's readouts moved
    from cfsgen.plots.cli import plot_app

    res = runner.invoke(plot_app, [str(nc), "--out", str(tmp_path / "plots")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "plots" / "trunk-bending-deformed.png").is_file()  # electrodes from the file's face groups
    data = tmp_path / "data"
    res = runner.invoke(gen_app, ["--config", str(config), "--episodes", "3", "--frames", "3", "--out", str(data), "--quiet"])
    assert res.exit_code == 0, res.output
    merged = data / "trunk" / "bending.nc"
    assert merged.is_file()
    res = runner.invoke(train_app, ["force", str(merged), "--epochs", "2", "--out", str(tmp_path / "runs"), "-q",
                                    "--no-figures"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "runs" / "metrics.json").is_file()
