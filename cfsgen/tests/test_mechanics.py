"""The mechanics solver against closed forms, its convergence order, and its invariants.

Arm constants: E = 4.15 MPa, nu = 0.022, a = 0.1 m square section, L = 1 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import SVK, Bending, Box, Discretisation, Geometry, Scene, TwistBend, TwistElongate
from cfsgen.solvers.loads import LoadState, rotation
from cfsgen.solvers.mechanics import Mechanics
from cfsgen.solvers.materials import material_law

from .conftest import arm_at

E, NU, A_SIDE, L = 4.15e6, 0.022, 0.1, 1.0
G = E / (2 * (1 + NU))


def _static(mech: Mechanics, load: LoadState):
    cons = mech.constraints(load.constraint_kind)
    res, _ = mech.solve_load(load, np.zeros(cons.n_red), cons)
    assert res.converged, res.reason
    return mech._record(1, res.x, load, cons, None, True), res


def test_timoshenko_tip_deflection():
    """Small tip load: F L^3 / (3 E I) + F L / (kappa G A), kappa = 5/6, within 1 %.

    0.01 N deflects the tip by ~0.1 mm (1e-4 L), deep in the linear regime.
    The remaining differences to beam theory are the clamp restraining the
    section's Poisson contraction and kappa's value for a square (Cowper's
    10 (1 + nu) / (12 + 11 nu) = 0.8348 vs 5/6): both ~1e-4 here, as the
    level-1 mesh shows (measured: -0.013 %); 1 % leaves room for neither
    to be mistaken for discretisation error.
    """
    mech = Mechanics(arm_at(1))
    F = 0.01
    rec, _ = _static(mech, LoadState(dead_force=np.array([F, 0.0, 0.0])))
    I = A_SIDE**4 / 12
    expected = F * L**3 / (3 * E * I) + F * L / (5 / 6 * G * A_SIDE**2)
    assert rec.tip_displacement[0] == pytest.approx(expected, rel=0.01)
    assert abs(rec.tip_displacement[1]) < 1e-9 * expected


def test_saint_venant_torque():
    """Small twist of the rigid tip plate: torque 0.1406 G a^4 theta / L within 2 %.

    Both ends are held (clamp, rigid plate), which restrains the warping of
    the square section and stiffens a finite bar.  Measured excess over
    Saint-Venant: +0.65 % on 3 x 3 x 30 quadratic cells, +0.40 % on
    4 x 4 x 40, +0.30 % on 6 x 6 x 60; extrapolated, the clamped ends stiffen
    this 10:1 bar by about +0.25 %.  The test uses 4 x 4 x 40; 2 % covers
    that, the remaining discretisation error and the 4-digit constant.
    """
    mech = Mechanics(arm_at(3))
    th = 1e-3
    rec, _ = _static(mech, LoadState(plate_rotation=rotation((0, 0, 1), th), plate_force=np.zeros(3)))
    torque = rec.plate_moment[2]
    expected = 0.1406 * G * A_SIDE**4 * th / L
    # the plate turns the body by +theta about +z, so the body pushes back: moment on body = + torque
    assert abs(torque) == pytest.approx(expected, rel=0.02)
    assert 0.0 < abs(torque) / expected - 1 < 0.01  # warping restraint stiffens, slightly
    # a free plate under pure twist carries no net force
    assert np.abs(rec.plate_force).max() < 1e-8 * abs(torque) / A_SIDE


def test_svk_uniaxial_force_stretch_to_30_percent():
    """Prescribed stretch of the rigid plate up to lambda = 1.3 against the closed form.

    Uniaxial stress in SVK: S11 = E E11 with E11 = (lambda^2 - 1) / 2 and the
    lateral strains free (E22 = E33 = -nu E11); the plate force is
    P11 A0 = A0 lambda E (lambda^2 - 1) / 2, independent of nu.  The clamp and
    plate restrain the lateral contraction near the ends (nu = 0.022, so
    weakly): measured 5e-5 relative, well inside the 0.5 % required.
    """
    mech = Mechanics(arm_at(0))
    errors = []
    for rec in mech.episode(TwistElongate(theta_deg=0.0, d=0.03, frames=10)):
        if rec.frame == 0:
            continue
        lam = 1 + 0.03 * rec.frame
        closed = A_SIDE**2 * lam * E * (lam**2 - 1) / 2
        errors.append(-rec.plate_force[2] / closed - 1)
    assert len(errors) == 10
    assert np.max(np.abs(errors)) < 0.005


def _block_scene(cells: int) -> Scene:
    """A 0.1 x 0.1 x 0.2 m SVK block clamped at z = 0, no electrodes."""
    return Scene(
        name="block",
        geometry=Geometry(body=Box(lo=(0.0, 0.0, -0.2), hi=(0.1, 0.1, 0.0)), clamp="z+", tip="z-"),
        material=SVK(E=1e6, nu=0.3),
        electrodes=(),
        layers=(),
        families=("bending",),
        discretisation=Discretisation(cells_xy=cells, cells_z=2 * cells),
    )


def _manufactured(X):
    """u*(X), m, and its gradient: finite strain (|grad u| up to ~0.13), zero on z = 0.

    At twice this amplitude the dead-loaded block has other equilibria close
    by (dead loads at finite strain need not have unique solutions) and
    Newton lands on them on coarse meshes; this amplitude keeps u* isolated."""
    x, y, z = X
    c, ell = 0.001, 0.1
    s = (z / ell) ** 2
    u = c * np.stack([s * np.cos(np.pi * y / ell), s * np.sin(np.pi * x / ell), s * x * y / ell**2])
    ds = 2 * z / ell**2
    grad = np.zeros((3, 3) + x.shape)
    grad[0, 1] = -c * s * np.pi / ell * np.sin(np.pi * y / ell)
    grad[0, 2] = c * ds * np.cos(np.pi * y / ell)
    grad[1, 0] = c * s * np.pi / ell * np.cos(np.pi * x / ell)
    grad[1, 2] = c * ds * np.sin(np.pi * x / ell)
    grad[2, 0] = c * s * y / ell**2
    grad[2, 1] = c * s * x / ell**2
    grad[2, 2] = c * ds * x * y / ell**2
    return u, grad


def _manufactured_error(cells: int) -> float:
    """L2 error of the finite-strain solve whose exact solution is u*.

    The load is the weak form of u* itself, f_a = int P(F*) : grad N_a dV
    (body force and surface tractions of u* together), integrated with a
    high-order rule, so u_h is the Galerkin approximation of u*.
    """
    from cfsgen.solvers.fem import reference_field

    sc = _block_scene(cells)
    mech = Mechanics(sc)
    fine = reference_field(mech.body.mesh, intorder=9)
    Xq = fine.basis.global_coordinates().value  # (3, nel, nqp)
    _, grad = _manufactured(Xq)
    F = np.eye(3)[:, :, None, None] + grad
    F = np.moveaxis(F, (0, 1), (-2, -1))  # (nel, nqp, 3, 3)
    _, law_np, params = material_law(sc.material)
    _, S, _ = law_np(F, params)
    P = F @ S
    fe = np.einsum("eqiK,eqaK,eq->eai", P, fine.dNdX, fine.w).reshape(-1, 81)
    f = np.zeros(mech.n_dofs)
    np.add.at(f, fine.element_dofs().ravel(), fe.ravel())
    # Dead loads at finite strain admit several equilibria; continue along the
    # load from rest (10 increments) to stay on the branch of u*.
    cons = mech.constraints("clamp")
    q = np.zeros(cons.n_red)
    for lam in np.linspace(0.1, 1.0, 10):
        res, _ = mech.solve_load(LoadState(nodal_force=lam * f), q, cons)
        assert res.converged, res.reason
        q = res.x
    uh = mech.displacement(q, LoadState(), cons).reshape(-1, 3)
    vals = np.stack([fine.basis.basis[a][0].value for a in range(27)])  # (27, nel, nqp)
    uq = np.einsum("aeq,eai->ieq", vals, uh[fine.conn])
    ue, _ = _manufactured(Xq)
    return float(np.sqrt(np.einsum("ieq,eq->", (uq - ue) ** 2, fine.w)))


def test_convergence_order_manufactured_solution():
    """L2 displacement error of Q2 decreases as h^3: observed rate on 1, 2, 4 cells across.

    Expected asymptotic rate 3 for quadratic elements.  The coarsest mesh
    is pre-asymptotic, so the test requires the finest-pair rate within
    0.3 of 3 and every rate above 2.5 (a consistency error in the residual,
    such as a wrong quadrature weight, would cap it at 2 or below).
    """
    errs = np.array([_manufactured_error(n) for n in (1, 2, 4)])
    rates = np.log2(errs[:-1] / errs[1:])
    assert np.all(rates > 2.5), rates
    assert abs(rates[-1] - 3.0) < 0.3, rates


def test_scaling_E_and_load_leaves_displacement_unchanged():
    """u depends on the load only through F/E: multiply both by 1000 (exact up to round-off)."""
    sc = arm_at(0)
    stiff = sc.model_copy(update={"material": sc.material.model_copy(update={"E": 1000 * sc.material.E})})
    a = [r.u for r in Mechanics(sc).episode(Bending(frames=3))]
    b = [r.u for r in Mechanics(stiff).episode(Bending(vx=-613.0, vy=-3953.0, frames=3))]
    for ua, ub in zip(a, b):
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-8 * np.abs(a[-1]).max())


@pytest.mark.parametrize("family", [Bending(), TwistBend(), TwistElongate()], ids=lambda f: f.family)
def test_paper_examples_solve_all_40_frames(family):
    """The paper's three arm episodes converge through every frame at level 0, without inversion."""
    recs = list(Mechanics(arm_at(0)).episode(family))
    assert len(recs) == 41
    assert all(r.converged for r in recs)
    assert min(r.min_J for r in recs) > 0.5
    assert max(r.iterations for r in recs[1:]) <= 8


def test_bending_tip_matches_large_deformation_facts():
    """DESIGN.md's measured facts: at frame 40 the tip moves ~0.7 m sideways and ~0.4 m up.

    Linear elasticity would give 1.5 m of deflection; the solver must be
    geometrically nonlinear to land near these values.
    """
    recs = list(Mechanics(arm_at(1)).episode(Bending()))
    d = recs[-1].tip_displacement
    assert 0.65 < np.hypot(d[0], d[1]) < 0.75
    assert 0.33 < d[2] < 0.42
    # and within the 0.5 % tip target of the converged solution (level 4,
    # BENCHMARKS "Mechanics": (-108.5, -699.3, 374.6) mm at frame 40; level 1
    # was measured 0.105 % off it over frames 10-40)
    ref = np.array([-0.1085, -0.6993, 0.3746])
    assert np.linalg.norm(d - ref) < 5e-3 * np.linalg.norm(ref), d
    # the tip swings in the direction of the force
    assert np.dot(d[:2], [-0.613, -3.953]) > 0


def test_plate_reactions_balance_clamp():
    """Equilibrium: the clamp's reaction balances the plate's, for a prescribed twist + stretch."""
    recs = list(Mechanics(arm_at(0)).episode(TwistElongate(frames=5)))
    for r in recs[1:]:
        np.testing.assert_allclose(r.clamp_force, -r.plate_force, atol=1e-6 * np.abs(r.plate_force).max())


def test_failure_is_reported_not_returned():
    """An absurd load cannot converge: the frame says so (with sub-steps tried) and the episode stops."""
    mech = Mechanics(arm_at(0))
    recs = list(mech.episode(Bending(vx=1e9, vy=0.0, frames=3), max_depth=2))
    assert recs[-1].converged is False
    assert recs[-1].reason
    assert len(recs) == 2  # rest state, then the failed frame 1


def test_substepping_rescues_a_large_step():
    """A frame whose full load step defeats Newton is cut into sub-steps and converges.

    160 N in one step needs ~19 Newton iterations from rest; allowing 6 per
    step forces the solver to halve the step until each piece converges."""
    mech = Mechanics(arm_at(0))
    recs = list(mech.episode(Bending(vx=0.0, vy=-160.0, frames=1), max_iter=6))
    assert recs[-1].converged
    assert recs[-1].substeps > 1
    # same equilibrium as the paper-rate episode reaching the same force in 40 frames
    ref = list(Mechanics(arm_at(0)).episode(Bending(vx=0.0, vy=-4.0, frames=40)))[-1]
    np.testing.assert_allclose(recs[-1].tip_displacement, ref.tip_displacement, atol=1e-7)
