"""The round arm: curved (isoparametric) 27-node hexahedra on an O-grid, against closed forms.

Also: box bodies keep the trilinear map of their corners, bit for bit.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from skfem import Basis, ElementHex2, MeshHex, MeshHex2

from cfsgen.config import Bending, ConfigError, Discretisation, merge_tables, validate_scene
from cfsgen.scenes import arm, round_arm
from cfsgen.solvers.core.fem import facet_field, reference_field
from cfsgen.solvers.mechanics import Mechanics
from cfsgen.solvers.mechanics.loads import LoadState
from cfsgen.solvers.mechanics.roundmesh import round_body_mesh
from tests.conftest import subprocess_env

E, NU, L = 4.15e6, 0.022, 1.0
R = 0.1 / np.sqrt(np.pi)  # the square arm's section area, 0.01 m^2
G = E / (2 * (1 + NU))


def round_at(level: int = 0, **disc):
    return round_arm().model_copy(update={"discretisation": Discretisation(level=level, **disc)})


@pytest.fixture(scope="module")
def coarse():
    return round_body_mesh(round_at(0))


# ------------------------------------------------------------------ box bodies: the trilinear path
def test_box_arm_keeps_the_trilinear_map_bit_for_bit():
    """The built-in arm's mesh is a MeshHex, its reference field is skfem's trilinear-mapped Q2
    field bit for bit, and three frames of the paper's bending example at the default level give
    the tips computed before curved cells existed (hex of the float64s, this machine; commit
    d921c43)."""
    mech = Mechanics(arm())
    assert type(mech.body.mesh) is MeshHex
    basis = Basis(mech.body.mesh, ElementHex2(), intorder=5)
    grads = np.stack([basis.basis[a][0].grad for a in range(27)], axis=0).transpose(2, 3, 0, 1)
    assert np.array_equal(mech.field.dNdX, grads) and np.array_equal(mech.field.w, basis.dx)
    assert np.array_equal(mech.field.X, basis.doflocs.T)
    pinned = {
        1: ("-0x1.84f5a3a9d52f2p-8", "-0x1.3987f37c3a282p-5", "0x1.d81cd7ca609adp-11"),
        2: ("-0x1.8338de9c908fcp-7", "-0x1.3821531152ea3p-4", "0x1.d49ac4466319dp-9"),
        3: ("-0x1.204ac8f3dbe33p-6", "-0x1.d0c4edac3d4e1p-4", "0x1.04624b6ac051ap-7"),
    }
    for rec in mech.episode(Bending(frames=3)):
        if rec.frame:
            assert tuple(float(x).hex() for x in rec.tip_displacement) == pinned[rec.frame], rec.frame


# ------------------------------------------------------------------ the O-grid
def test_round_mesh_is_curved_with_its_nodes_on_the_circle(coarse):
    """Mantle nodes (mid-nodes included) lie on the circle; the quadratic geometry's section area and
    mantle are within its interpolation error of the circle's (30 deg arcs at level 0: measured
    -1.6e-4 of the area, -4e-5 of the perimeter), and shrink ~h^4 at 15 deg arcs (measured -9.8e-6)."""
    m = coarse.mesh
    assert isinstance(m, MeshHex2)
    X = m.doflocs
    r = np.hypot(X[0], X[1])
    assert r.max() == pytest.approx(R, rel=1e-15)
    outer = np.unique(m.dofs.get_facet_dofs(coarse.boundaries["outer"]).all())
    ends = np.isclose(X[2, outer], 0.0) | np.isclose(X[2, outer], -L)
    assert np.all(np.abs(r[outer[~ends]] - R) < 1e-15 * R)  # every node of the mantle, mid-nodes too
    assert np.unique(np.round(X[2, outer[~ends]], 9)).size == 2 * (m.nelements // 21) - 1  # its z lines (21 cells a section)
    fld = reference_field(m)
    assert (fld.w > 0).all()
    area = fld.volume / L
    assert -2e-4 < area / (np.pi * R**2) - 1 < -1e-4
    fine = reference_field(round_body_mesh(round_at(0, cells_xy=6, cells_z=4)).mesh).volume / L / (np.pi * R**2) - 1
    assert 1 / 20 < fine / (area / (np.pi * R**2) - 1) < 1 / 12  # fourth order: 1/16
    tip = facet_field(m, coarse.boundaries["tip"])
    assert tip.area == pytest.approx(area, rel=1e-13)
    assert np.allclose(tip.normal, [0, 0, -1], atol=1e-11)  # flat: to the rounding of the curved map (5e-13 measured)


def test_round_mesh_electrodes_are_exact_unions_of_mantle_facets(coarse):
    """16 electrodes, each 30 mm (arc) x 105 mm on the mantle at its azimuth and layer, disjoint;
    their area is the patch's within the arc's interpolation error (measured -8.2e-5)."""
    names = [f"electrode_{n}" for n in range(1, 17)]
    assert [k for k in coarse.boundaries if k.startswith("electrode_")] == names
    sc = round_at(0)
    facets = np.concatenate([coarse.boundaries[k] for k in names])
    assert np.unique(facets).size == facets.size
    m = coarse.mesh
    area = dict(zip(facets, facet_field(m, facets).w.sum(axis=1)))
    for n, e in enumerate(sc.geometry.cylinder.electrodes, start=1):
        f = coarse.boundaries[f"electrode_{n}"]
        assert sum(area[k] for k in f) == pytest.approx(0.030 * 0.105, rel=2e-4)
        c = m.p[:, m.facets[:, f]]  # corners (3, 4, nf)
        assert np.allclose(np.hypot(c[0], c[1]), R, rtol=1e-13)
        assert np.isclose(c[2].min(), e.z[0]) and np.isclose(c[2].max(), e.z[1])
        ang = np.arctan2(c[1], c[0]) - np.deg2rad(e.angle_deg)
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        half = 0.015 / R
        assert np.isclose(ang.min(), -half) and np.isclose(ang.max(), half)
    assert coarse.boundaries["clamp"].size == coarse.boundaries["tip"].size


def test_round_arm_config():
    sc = round_arm()
    assert sc.geometry.cylinder.radius == pytest.approx(0.1 / np.sqrt(np.pi))
    assert len(sc.readout_pairs()) == 24 and sc.families == arm().families and sc.material == arm().material
    data = sc.model_dump(mode="python")
    bad = merge_tables(data, {"geometry": {"body": {"lo": [-0.05, -0.05, -1.0], "hi": [0.05, 0.05, 0.0]}}})
    with pytest.raises(ConfigError, match="bounding box"):
        validate_scene(bad)
    els = list(data["geometry"]["cylinder"]["electrodes"])
    els[1] = {**els[1], "angle_deg": 10.0}  # 30 mm arcs 10 deg = 9.8 mm apart
    with pytest.raises(ConfigError, match="overlaps"):
        validate_scene(merge_tables(data, {"geometry": {"cylinder": {"electrodes": els}}}))


# ------------------------------------------------------------------ against Timoshenko
def test_round_arm_timoshenko_tip_deflection():
    """Small tip load on the round arm: the Timoshenko cantilever of a circular section within 0.5 %.

    Timoshenko beam, clamped at z = 0, tip force F (transverse) at z = L: the moment is
    M(s) = F (L - s) and the shear force V = F along the beam.  Bending curvature M / (E I)
    integrated twice gives F L^3 / (3 E I); the shear strain V / (kappa G A), constant,
    integrated once gives F L / (kappa G A):

        delta = F L^3 / (3 E I) + F L / (kappa G A),

    with A = pi R^2 = 0.01 m^2, I = pi R^4 / 4 = A^2 / (4 pi), G = E / (2 (1 + nu)) and Cowper's
    shear coefficient of a circular section, kappa = 6 (1 + nu) / (7 + 6 nu) (0.8598 at nu =
    0.022).  The shear term is 0.57 % of the bending term here, so a bound well below that
    sees it.  0.01 N deflects the tip by 0.1 mm (1e-4 L): the linear regime (the tip's axial
    shortening is 6e-5 of its deflection).  Measured deviation from delta (mechanics level 0 /
    1 / 2 / 3): +0.022 / +0.027 / +0.027 / -0.0006 %; at levels 0-2 (3 cells per quarter
    circle) it is mostly the quadratic circle's section, 1.6e-4 short in area, 3.1e-4 in I.
    The bound, 0.5 %, is the scene's tip target (docs/scenes.md) and 20x the measured
    deviation; an Euler-Bernoulli answer (+0.59 % off it) fails it.
    """
    mech = Mechanics(round_at(0))
    F = 0.01
    A, I = np.pi * R**2, np.pi * R**4 / 4
    kappa = 6 * (1 + NU) / (7 + 6 * NU)
    bending = F * L**3 / (3 * E * I)
    expected = bending + F * L / (kappa * G * A)
    for direction in ((1.0, 0.0, 0.0), (np.sqrt(0.5), np.sqrt(0.5), 0.0)):  # a side and between two
        load = LoadState(dead_force=F * np.array(direction))
        cons = mech.constraints(load.constraint_kind)
        res, _ = mech.solve_load(load, np.zeros(cons.n_red), cons)
        assert res.converged, res.reason
        u = mech._record(1, res.x, load, cons, None, False).tip_displacement
        d = u @ np.array(direction)
        assert d == pytest.approx(expected, rel=5e-3)
        assert abs(d - expected) < 0.1 * abs(d - bending)  # the shear flexibility is there
        assert abs(d / expected - 1) < 1e-3  # measured +0.022 %
        assert np.linalg.norm(u[:2] - d * np.array(direction[:2])) < 1e-9 * d  # round: no sideways part


@pytest.mark.slow
def test_round_arm_tip_converges_on_the_paper_bending_load():
    """The paper's bending load (frame 40: F = 40 (-0.613, -3.953, 0) N, a 0.72 m tip deflection)
    on refined meshes: along the body at a fixed section (3 cells per quarter, 1 radial; axial
    targets 10, 20, 40 give 16, 25, 44 cells through the electrodes' edges), and the section from
    3 to 6 cells per quarter (2 radial) at 44 cells along.  The tip's changes shrink at an
    observed order from the actual cell counts, printed (measured: changes 0.171, 0.0222 mm,
    order 4.7; the section's refinement moves the tip by 1.1e-4 of it), and the section's
    refinement is far within the tip target (0.5 %)."""
    from scipy.optimize import brentq

    load = Bending(vx=-0.613 * 10, vy=-3.953 * 10, frames=4)  # the same final load in 4 frames

    def tip(**disc):
        mech = Mechanics(round_at(0, **disc))
        *_, last = mech.episode(load, keep_u=False)
        assert last.converged
        return last.tip_displacement, mech.body.mesh.nelements

    runs = [tip(cells_xy=3, cells_z=n) for n in (10, 20, 40)]
    n = [cells // 21 for _, cells in runs]  # 21 cells a section at (3, 1)
    assert n == [16, 25, 44]
    d1, d2 = np.linalg.norm(runs[1][0] - runs[0][0]), np.linalg.norm(runs[2][0] - runs[1][0])
    ratio = d1 / d2
    order = brentq(lambda p: (n[0] ** -p - n[1] ** -p) / (n[1] ** -p - n[2] ** -p) - ratio, 0.5, 12)
    section, _ = tip(cells_xy=6, cells_z=40)
    d_sec = np.linalg.norm(section - runs[2][0]) / np.linalg.norm(section)
    print(f"along the body ({n} cells): changes {d1 * 1e3:.4g}, {d2 * 1e3:.4g} mm, observed order {order:.2f}; "
          f"section 3 -> 6 cells per quarter: {d_sec:.2e} of the tip")
    assert d2 < d1 / 4 and order > 2
    assert d_sec < 1e-3  # measured 1.1e-4; the tip target is 5e-3


def test_cfs_sim_runs_the_round_arm_and_refuses_the_air_grid(tmp_path):
    """cfs-sim runs the round arm with --mechanics-only, and refuses an air-grid level for its readouts (the
    grid is built round a box) with exit status 2 before any work, naming the field."""
    run = [sys.executable, "-m", "cfsgen.sim_main", "round_arm", "bending", "--frames", "1", "--level", "0", "-q",
           "--threads", "1"]
    out = tmp_path / "r.nc"
    bad = subprocess.run(run + ["--out", str(out), "--es-level", "h20-sparse-coarsened"], capture_output=True, text=True,
                         env=subprocess_env(), cwd=tmp_path)
    assert bad.returncode == 2 and "discretisation.electrostatics_level" in bad.stderr and not out.exists()
    ok = subprocess.run(run + ["--out", str(out), "--mechanics-only"], capture_output=True, text=True, env=subprocess_env(),
                        cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert out.exists() and "9603 dofs" in ok.stdout


def test_round_arm_readouts_on_its_curved_electrodes():
    """The round arm's readouts by the surface boundary elements on its curved patches: 24 per frame with
    the body's symmetries at rest (a layer's four adjacent pairs alike and its two opposite pairs alike: a
    quarter turn maps the section and electrodes onto themselves; layers 1 and 4, 2 and 3 alike: the mirror
    at mid-length; the mesh shares both, so to rounding, bound 1e-9), and under the paper's bending towards
    -y the pairs with electrode 2 (+y, stretched) rise and those with electrode 4 (-y, compressed) fall in
    every layer, as on the box arm (tests/pipeline/test_coupled.py)."""
    from cfsgen.pipeline.episode import run_episode

    sc = round_arm()
    disc = sc.discretisation.model_copy(update={"level": 0, "rest_anchor": "none"})
    ds = run_episode(sc.model_copy(update={"discretisation": disc}), Bending(vx=0.0, vy=-3.0, frames=3))
    assert ds.attrs["electrostatics_solver"] == "surface" and ds.capacitance.shape == (3, 24)
    rest = ds.capacitance_rest.values.reshape(4, 6)  # pairs (1,2) (1,3) (1,4) (2,3) (2,4) (3,4) per layer
    assert np.all(rest > 0)
    np.testing.assert_allclose(rest[:, [2, 3, 5]], rest[:, [0, 0, 0]], rtol=1e-9)  # adjacent pairs
    np.testing.assert_allclose(rest[:, 4], rest[:, 1], rtol=1e-9)  # opposite pairs
    np.testing.assert_allclose(rest[::-1], rest, rtol=1e-9)  # the mirror at mid-length
    c = ds.calibrated.values[-1].reshape(4, 6)
    assert np.all(c[:, [0, 3]] > 0) and np.all(c[:, [2, 5]] < 0), c
