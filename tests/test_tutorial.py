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
TETS = REPO / "docs" / "tutorial_arm_tets.py"


def _run_script(script, mesh, cell_mm: float):
    """Run a tutorial script writing ``mesh``; returns the scene config it writes beside it."""
    # a fresh interpreter: gmsh keeps one global model per process
    res = subprocess.run([sys.executable, str(script), "--out", str(mesh), "--cell-mm", str(cell_mm)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return mesh.with_suffix(".toml")


def _build(tmp_path, cell_mm: float):
    return _run_script(SCRIPT, tmp_path / "trunk.msh", cell_mm)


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


def _build_tets(tmp_path, cell_mm: float = 40.0):
    return _run_script(TETS, tmp_path / "arm_tets.msh", cell_mm)


@needs_checkout
def test_the_tetrahedra_script_builds_the_arm_that_cfsgen_reads(tmp_path):
    """gmsh's own unstructured 10-node tetrahedra of the box arm, its electrodes fused into the side faces:
    every check of docs/meshes.md passes, and the 16 electrodes are 30 mm x 105 mm, unions of triangles."""
    from cfsgen.resolve import resolve_scene
    from cfsgen.solvers.bem.surface.patches import mechanics_patches
    from cfsgen.solvers.mechanics import Mechanics

    scene = resolve_scene(None, _build_tets(tmp_path)).scene
    mech = Mechanics(scene)
    assert type(mech.body.mesh).__name__ == "MeshTet1" and mech.field.n_local == 10
    patches = mechanics_patches(scene, mech)
    area = np.zeros(16)
    for k, rects in enumerate(patches.electrodes):
        for e, *_ in rects:
            a, b, c = patches.nodes[k][[0, 2, 6]]  # a triangle's vertices A, B, C (its patch is collapsed onto C)
            area[e] += 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    assert np.allclose(area, 0.030 * 0.105, rtol=1e-9)
    from cfsgen.plots.vtk import write_vtk_series

    files = write_vtk_series(scene, [(0, np.zeros(mech.n_dofs))], tmp_path / "vtk")  # ParaView files of a tetrahedral body
    import meshio

    assert meshio.read(str(files[0])).cells_dict["tetra"].shape == (mech.field.n_cells, 4)


@pytest.mark.slow
@needs_checkout
def test_gmsh_tetrahedra_give_the_builtin_arms_tip_and_readouts(tmp_path):
    """The paper's bending at frames 20 and 40 (two load steps), level 'surface': gmsh's tetrahedra at
    40 mm (1,741 cells, 9,948 dofs) against the built-in arm.  Measured: tip 0.0097 % and 0.0153 % of
    |tip| (the built-in arm's own distance from level 4: 0.016 %, 0.023 %); rest readouts 2.0 % apart
    (both levels' own rest errors are 0.5-0.9 %, BENCHMARKS.md "Any soft body: tetrahedra"); c 0.48 % of
    the largest |c|, 0.25 % at 'surface-x2' (the built-in arm's mechanics mesh alone: 0.25 %).
    Bounds: 1.5x the measured."""
    from cfsgen.config import Bending
    from cfsgen.resolve import resolve_scene
    from cfsgen.scenes import arm
    from cfsgen.solvers.bem.surface import SurfaceSolver
    from cfsgen.solvers.bem.surface_levels import surface_settings
    from cfsgen.solvers.mechanics import Mechanics

    load = Bending(vx=20 * -0.613, vy=20 * -3.953, frames=2)

    def run(scene):
        mech = Mechanics(scene)
        frames = list(mech.episode(load))[1:]
        solver = SurfaceSolver(scene, mech, surface_settings("surface"))
        C = np.array([solver.solve(None).C] + [solver.solve(f.u).C for f in frames])
        return np.array([f.tip_displacement for f in frames]), C

    (tip_a, A), (tip_b, B) = run(arm()), run(resolve_scene(None, _build_tets(tmp_path)).scene)
    assert np.max(np.linalg.norm(tip_b - tip_a, axis=1) / np.linalg.norm(tip_a, axis=1)) < 2.3e-4
    assert np.max(np.abs(B[0] / A[0] - 1)) < 0.03
    cA, cB = A[1:] / A[0] - 1, B[1:] / B[0] - 1
    assert np.abs(cA).max() > 0.09
    assert np.max(np.abs(cB - cA)) < 0.0072 * np.abs(cA).max()
