"""The mechanics solver against closed forms, its convergence order, and its invariants.

Arm constants: E = 4.15 MPa, nu = 0.022, a = 0.1 m square section, L = 1 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import SVK, Bending, Box, Discretisation, Geometry, Scene, TwistBend, TwistElongate
from cfsgen.solvers.mechanics.loads import LoadState, rotation
from cfsgen.solvers.mechanics import Mechanics
from cfsgen.solvers.mechanics.materials import material_law

from tests.conftest import arm_at

E, NU, A_SIDE, L = 4.15e6, 0.022, 0.1, 1.0
G = E / (2 * (1 + NU))


def _static(mech: Mechanics, load: LoadState):
    cons = mech.constraints(load.constraint_kind)
    res, _ = mech.solve_load(load, np.zeros(cons.n_red), cons)
    assert res.converged, res.reason
    return mech._record(1, res.x, load, cons, None, True), res


def test_timoshenko_tip_deflection():
    """Small tip load: F L^3 / (3 E I) + F L / (kappa G A), kappa = 5/6, within 0.1 %.

    0.01 N deflects the tip by ~0.1 mm (1e-4 L), deep in the linear regime.
    The shear term F L / (kappa G A) is 0.61 % of the deflection of this 10:1
    bar, so the bound must be well below that to see it.  Measured deviation
    from Timoshenko (level 0 / 1 / 2 / 3 / 4): -0.129 / -0.035 / -0.013 /
    -0.0060 / -0.0046 %.  So at level 1 (the test's mesh) the discretisation
    error is ~-0.031 % and the model error (clamp restraining the Poisson
    contraction, Cowper's kappa 0.8348 vs 5/6, i.e. 1e-5) is ~-0.004 %.  The
    bound 0.1 % is 3x the measured -0.035 %, and 6x below the shear term: an
    Euler-Bernoulli answer (here -0.61 %) fails it.
    """
    mech = Mechanics(arm_at(1))
    F = 0.01
    rec, _ = _static(mech, LoadState(dead_force=np.array([F, 0.0, 0.0])))
    I = A_SIDE**4 / 12
    bending = F * L**3 / (3 * E * I)
    shear = F * L / (5 / 6 * G * A_SIDE**2)
    expected = bending + shear
    d = rec.tip_displacement[0]
    assert d == pytest.approx(expected, rel=1e-3)
    # the shear flexibility is there: closer to Timoshenko than to Euler-Bernoulli
    assert abs(d - expected) < 0.25 * abs(d - bending)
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


def test_default_level_holds_the_plate_moment_target():
    """The arm's default mesh reads both parts of a plate moment within 0.5 %.

    Small rotations of the rigid plate (translation held), one static solve each:
    * twist about z: torque against the 4 x 4 x 40 value, which is Saint-Venant's
      +0.40 % (test_saint_venant_torque; the extrapolated truth is about +0.25 %).
      Two quadratic cells across read +1.94 % (level 1: 1.5 % off, the error
      behind issue 20), the default's 3 x 3 x 15 +0.71 % (0.31 % off);
    * rotation about x: the end moment of a bar clamped at both ends,
      (4 + Phi) / (1 + Phi) E I phi / L with Timoshenko's Phi = 12 E I / (kappa G A L^2)
      (kappa = 5/6).  Measured: +0.10 % at level 1, +0.04 % at the default
      (a graded mesh with 160 mm cells between refined ends read +0.29 %).
    The bound is the 0.5 % target; the bench (cfs-bench mechanics) checks it over
    whole episodes.

    The twist's reference is Saint-Venant's torque with the square's constant from
    its series, beta = (1 - 192 / pi^5 sum_odd tanh(n pi / 2) / n^5) / 3 = 0.140577,
    times the stiffening by the two held ends' warping restraint, which has no
    closed form: +0.28 %, extrapolated from the measured excesses over
    Saint-Venant of 3 x 3 x 30, 4 x 4 x 40 and 6 x 6 x 60 quadratic cells (+0.662,
    +0.420, +0.312 % against beta at theta = 1e-3; observed order 3.4).  What
    needs no measurement: the restraint and a displacement-based discretisation
    both stiffen, so the torque is above Saint-Venant's.  Measured at the
    default: +0.728 % over Saint-Venant, +0.45 % over the reference (the 0.5 %
    target, nothing added).
    """
    from cfsgen.scenes import arm

    mech = Mechanics(arm())
    th = 1e-4
    rec, _ = _static(mech, LoadState(plate_rotation=rotation((0, 0, 1), th), plate_force=np.zeros(3)))
    n = np.arange(1, 200, 2)
    beta = (1 - 192 / np.pi**5 * np.sum(np.tanh(n * np.pi / 2) / n**5)) / 3
    saint_venant = beta * G * A_SIDE**4 * th / L
    END_RESTRAINT = 0.0028
    assert abs(rec.plate_moment[2]) > saint_venant
    assert abs(rec.plate_moment[2]) == pytest.approx((1 + END_RESTRAINT) * saint_venant, rel=5e-3)
    rec, _ = _static(mech, LoadState(plate_rotation=rotation((1, 0, 0), th), plate_translation=np.zeros(3)))
    I = A_SIDE**4 / 12
    phi_s = 12 * E * I / (5 / 6 * G * A_SIDE**2 * L**2)
    end_moment = (4 + phi_s) / (1 + phi_s) * E * I * th / L
    assert abs(rec.plate_moment[0]) == pytest.approx(end_moment, rel=5e-3)


def test_svk_uniaxial_force_stretch_to_30_percent():
    """Prescribed stretch of the rigid plate up to lambda = 1.3 against the closed form.

    Uniaxial stress in SVK: S11 = E E11 with E11 = (lambda^2 - 1) / 2 and the
    lateral strains free (E22 = E33 = -nu E11); the plate force is
    P11 A0 = A0 lambda E (lambda^2 - 1) / 2, independent of nu.  The clamp and
    plate restrain the lateral contraction near the ends (nu = 0.022, so
    weakly).  Measured over the 10 frames: +4.1e-5 .. +5.5e-5 at level 0,
    +4.0e-5 .. +5.4e-5 at level 1, so the discretisation error is ~2e-6 (a
    homogeneous stretch is reproduced exactly away from the ends) and the rest
    is the end restraint: it acts over about one section width at each end
    (2a of the bar's 10a) and stiffens there by O(nu^2) ~ 5e-4, ~1e-4 overall.
    Bound 5e-4: 5x that estimate, 9x the measured value; and the restraint
    can only stiffen (positive error).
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
    assert np.max(np.abs(errors)) < 5e-4, errors
    assert np.min(errors) > 0.0, errors


def _block_scene(cells: int, material=None, sri: bool = False) -> Scene:
    """A 0.1 x 0.1 x 0.2 m block clamped at z = 0, no electrodes (SVK unless ``material`` is given)."""
    return Scene(
        name="block",
        geometry=Geometry(body=Box(lo=(0.0, 0.0, -0.2), hi=(0.1, 0.1, 0.0)), clamp="z+", tip="z-"),
        material=material if material is not None else SVK(E=1e6, nu=0.3),
        electrodes=(),
        layers=(),
        families=("bending",),
        discretisation=Discretisation(cells_xy=cells, cells_z=2 * cells, selective_reduced_integration=sri),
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


def _manufactured_error(cells: int, material=None, sri: bool = False) -> float:
    """L2 error of the finite-strain solve whose exact solution is u*.

    The load is the weak form of u* itself, f_a = int P(F*) : grad N_a dV
    (body force and surface tractions of u* together), integrated with a
    high-order rule, so u_h is the Galerkin approximation of u* (with
    ``sri``, up to the quadrature error of the reduced volumetric rule).
    """
    from cfsgen.solvers.core.fem import reference_field

    sc = _block_scene(cells, material, sri)
    mech = Mechanics(sc)
    assert mech.selective_reduced_integration == sri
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


def test_convergence_order_ogden_with_selective_reduced_integration():
    """The actuator's path (Ogden law, volumetric part on the reduced 2 x 2 x 2
    rule) converges at the same L2 rate 3 on the manufactured solution.

    A 2-point Gauss rule is exact to degree 3 = 2k - 1 for Q2 (k = 2), which
    keeps the quadrature's consistency error from lowering the L2 rate; a
    consistency error would cap it at 2 or below, so every rate must exceed
    2.5.  Measured 3.51 and 3.38: on 1, 2, 4 cells this law is still
    pre-asymptotic from above (fully integrated it gives 3.21, 3.43), so the
    finest pair is bounded by 4 (faster than h^4 would mean the error had
    reached the solver's tolerance) rather than within 0.3 of 3.  The actuator's own bulk modulus (nu = 0.49) is not used here: with
    it, the dead load of this u* (|grad u| up to 0.13, J != 1) has other
    equilibria close by and Newton lands on them (measured at nu = 0.4: errors
    that grow under refinement), so the block takes the Ogden fit's shear
    modulus with the bulk modulus of nu = 0.3; locking at nu = 0.49 is
    test_sri.py's cantilever test."""
    from cfsgen.config import Ogden
    from cfsgen.scenes import OGDEN_ALPHA, OGDEN_MU, OGDEN_SHEAR

    nu = 0.3
    law = Ogden(mu=OGDEN_MU, alpha=OGDEN_ALPHA, bulk=2 * OGDEN_SHEAR * (1 + nu) / (3 * (1 - 2 * nu)), density=1000.0)
    errs = np.array([_manufactured_error(n, law, sri=True) for n in (1, 2, 4)])
    rates = np.log2(errs[:-1] / errs[1:])
    assert np.all(rates > 2.5), rates
    assert np.all(rates < 4.0), rates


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
    """The paper's three arm episodes converge through every frame at level 0, without inversion, sub-steps
    or a fallback to plain Newton, and with few factorisations."""
    recs = list(Mechanics(arm_at(0)).episode(family))
    assert len(recs) == 41
    assert all(r.converged for r in recs)
    assert min(r.min_J for r in recs) > 0.5
    assert max(r.substeps for r in recs[1:]) == 1
    # Steps are cheap corrections on a kept factorisation (newton.quasi_newton); its budget is 25 steps,
    # beyond which plain Newton redoes the frame: measured at most 15 (bending), 12, 12.
    assert max(r.iterations for r in recs[1:]) < 25
    # Factorisations per frame: measured at most 3 (bending), 4 (twist_bend), 1 (twist_elongate), 0.18-0.63
    # per frame on average; plain Newton needed one per step, up to 8.  Twice the measured worst.
    assert max(r.tangents for r in recs[1:]) <= 8
    assert sum(r.tangents for r in recs[1:]) / 40 < 1.0


def _svk_beam_tip(force, E=E, nu=NU, a=A_SIDE, L=L, kappa=5 / 6) -> np.ndarray:
    """Tip displacement (m, (3,)) of the square SVK bar along -z, clamped at z = 0,
    under a dead tip force ``force`` (N, (2,), across the bar), from a beam model.

    A geometrically exact planar (Reissner) beam whose section is made of SVK
    fibres in uniaxial stress, nominal stress P = E lam (lam^2 - 1) / 2 with the
    fibre stretch lam = l0 - k y (so N = E A / 2 (l0^3 - l0 + l0 k^2 a^2 / 4) and
    M = E I / 2 ((3 l0^2 - 1) k + 3 k^3 a^2 / 20)), and a linear shear strain
    V / (kappa G A); the root moment is shot until the tip's moment vanishes.
    What it leaves out is the 3-D section: the lateral strains and their
    restraint at the clamp, the shear's nonlinearity, the load spread over the
    tip face."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    G_, A, I = E / (2 * (1 + nu)), a * a, a**4 / 12
    F = float(np.hypot(*force))
    direction = np.asarray(force, dtype=float) / F
    state = np.array([1.0, 0.0])  # (l0, k) of the last section: Newton's start for the next

    def section(N, M):
        l0, k = state
        for _ in range(50):
            rN = E * A / 2 * (l0**3 - l0 + l0 * k * k * a * a / 4) - N
            rM = E * I / 2 * ((3 * l0 * l0 - 1) * k + 0.15 * k**3 * a * a) - M
            J = np.array([[E * A / 2 * (3 * l0 * l0 - 1 + k * k * a * a / 4), E * A / 4 * l0 * k * a * a],
                          [3 * E * I * l0 * k, E * I / 2 * (3 * l0 * l0 - 1 + 0.45 * k * k * a * a)]])
            dl, dk = np.linalg.solve(J, [-rN, -rM])
            l0, k = l0 + dl, k + dk
            if abs(dl) < 1e-15 and abs(dk) * a < 1e-15:
                break
        state[:] = l0, k
        return l0, k

    def rhs(s, y, M0):  # y = (section angle from -z towards the force, sideways, along -z)
        th, _, eta = y
        l0, k = section(F * np.sin(th), M0 - F * eta)
        gamma = F * np.cos(th) / (kappa * G_ * A)
        return [k, l0 * np.sin(th) + gamma * np.cos(th), l0 * np.cos(th) - gamma * np.sin(th)]

    def end(M0):
        state[:] = 1.0, M0 / (E * I)
        y = solve_ivp(rhs, (0, L), [0.0, 0.0, 0.0], args=(M0,), rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
        return y, M0 - F * y[2]

    M0 = brentq(lambda m: end(m)[1], 0.2 * F * L, F * L, xtol=1e-13 * F * L)
    (_, xi, eta), _ = end(M0)
    return np.array([xi * direction[0], xi * direction[1], L - eta])


def test_bending_tip_matches_large_deformation_facts():
    """The measured facts of docs/design.md: at frame 40 the tip moves ~0.7 m sideways and ~0.4 m up.

    Linear elasticity would give 1.5 m of deflection; the solver must be
    geometrically nonlinear to land near these values.  Against a derivation,
    the SVK beam of _svk_beam_tip (frame 40: (-108.2, -697.5, 372.5) mm): the
    converged 3-D solution (level 4, BENCHMARKS "Mechanics": (-108.5, -699.3,
    374.6) mm) differs from it by 0.35 %, the model's own gap (the beam leaves
    out the 3-D section); level 1 by 0.05 / 0.15 / 0.21 / 0.25 % at frames 10 /
    20 / 30 / 40.  Bound 0.6 %, 1.7x the converged gap: a beam with a linear
    constitutive law (the same kinematics) is 0.85 % off the converged
    solution, the inextensible linear elastica 1.4 % (mostly in the rise of the tip).
    """
    recs = list(Mechanics(arm_at(1)).episode(Bending()))
    d = recs[-1].tip_displacement
    assert 0.65 < np.hypot(d[0], d[1]) < 0.75
    assert 0.33 < d[2] < 0.42
    for frame in (10, 20, 30, 40):
        beam = _svk_beam_tip(frame * np.array([-0.613, -3.953]))
        got = recs[frame].tip_displacement
        assert np.linalg.norm(got - beam) < 6e-3 * np.linalg.norm(beam), (frame, got, beam)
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


def test_plate_and_clamp_moments_balance():
    """Moment balance of the whole bar (twist + stretch): the clamp's moment about
    the origin plus the plate's (recorded about the plate centroid, moved to the
    origin) vanish.  Newton leaves free-node forces of <= 1e-9 of the load; bound
    1e-6 of |M_plate| + L |F_plate| (measured 8e-12 .. 1.2e-10 over the three
    frames).  The plate moment taken about the origin instead of the plate
    centroid (its lever dropped) misses by 2.7e-3 .. 3.2e-3 of that scale."""
    mech = Mechanics(arm_at(0))
    recs = list(mech.episode(TwistElongate(frames=3)))
    for r in recs[1:]:
        re, _, _, _ = mech.internal_forces(r.u, False)
        f = np.zeros(mech.n_dofs)
        np.add.at(f, mech._edofs.ravel(), re.ravel())
        x = mech.field.X + r.u.reshape(-1, 3)
        cn, tn = mech.clamp_nodes, mech.tip_nodes
        M_clamp = np.cross(x[cn], f.reshape(-1, 3)[cn]).sum(axis=0)
        xc = mech.tip_weights @ x[tn]
        M_plate = r.plate_moment + np.cross(xc, r.plate_force)
        scale = np.linalg.norm(r.plate_moment) + L * np.linalg.norm(r.plate_force)
        assert np.linalg.norm(M_clamp + M_plate) <= 1e-6 * scale, (M_clamp, M_plate)
        assert np.linalg.norm(r.plate_moment) > 1e-3 * scale  # the twist does load the plate


# ----------------------------------------------- assembled tangent and Newton
@pytest.fixture(scope="module")
def actuator_mech():
    from cfsgen.scenes import actuator

    return Mechanics(actuator().model_copy(update={"discretisation": Discretisation(level=0)}))


def _fd_tangent_error(evaluate, q, d, h):
    """|A^-1 (FD of r along d) - d| / |d| with the evaluator's own tangent solve A^-1."""
    e = evaluate(q, True)
    dr = (evaluate(q + h * d, False).r - evaluate(q - h * d, False).r) / (2 * h)
    x = e.solve(dr)
    return x, np.linalg.norm(x - d) / np.linalg.norm(d)


def test_assembled_tangent_with_gas_law_and_follower_pressure(actuator_mech):
    """The Newton tangent of Mechanics.evaluator (constraint reduction, K, the
    follower load stiffness p H on the chamber cells and the gas-law rank-one
    term gamma g g^T through Sherman-Morrison) against central differences of
    the assembled residual, at a deformed state: one Newton step from rest
    toward frame 10 of the default inflation (|u| up to 2.9 mm, p ~ 3 kPa).

    The direction d has max |d| = max |q|; step h = 1e-5 (0.03 um).  The FD
    truncation error is O(h^2) and measured: 5.4e-3 / 5.4e-5 / 5.4e-7 at
    h = 1e-2 / 1e-3 / 1e-4 (pure h^2, no rounding floor yet), so ~5e-9 at
    1e-5; measured 7.4e-9 (gas law) and 7.5e-9 (fixed pressure).  Bound 1e-6.
    What each term contributes (the miss when it is left out, asserted > 1e-3
    below): measured 4.2e-2 for the gas-law rank-one term, 5.1e-2 for the
    follower stiffness p H, i.e. 4e4x the bound."""
    from cfsgen.config import Inflation
    from cfsgen.solvers.mechanics.loads import load_program

    mech = actuator_mech
    gas = load_program(Inflation())(10.0)
    cons = mech.constraints(gas.constraint_kind)
    ev, diag = mech.evaluator(gas, cons)
    e0 = ev(np.zeros(cons.n_red), True)
    q = -e0.solve(e0.r)
    ev(q, False)
    p = diag["pressure"]
    assert p > 1000.0 and diag["min_J"] > 0.5
    rng = np.random.default_rng(5)
    d = rng.standard_normal(cons.n_red)
    d *= np.abs(q).max() / np.abs(d).max()
    h = 1e-5
    err_gas = _fd_tangent_error(ev, q, d, h)[1]
    assert err_gas < 1e-6, err_gas
    # the same state under the same pressure, held fixed: its own tangent
    ev_p, _ = mech.evaluator(LoadState(pressure=p), cons)
    err_p = _fd_tangent_error(ev_p, q, d, h)[1]
    assert err_p < 1e-6, err_p
    # non-vacuity: dropping the gas-law term (fixed-p residual, gas tangent) or the
    # follower term (no-pressure residual, fixed-p tangent) misses d by >> the bound
    def fd(f):
        return (f(q + h * d, False).r - f(q - h * d, False).r) / (2 * h)

    ev_0, _ = mech.evaluator(LoadState(), cons)
    miss_gas = np.linalg.norm(ev(q, True).solve(fd(ev_p)) - d) / np.linalg.norm(d)
    miss_follower = np.linalg.norm(ev_p(q, True).solve(fd(ev_0)) - d) / np.linalg.norm(d)
    assert miss_gas > 1e-3 and miss_follower > 1e-3, (miss_gas, miss_follower)


def test_assembled_tangent_with_rigid_plate():
    """Same check for the rigid-plate constraint (plate_free: the tip nodes follow
    c + (R - I)(X - Xc), c three extra unknowns loaded by the plate force), at
    one Newton step from rest under a 0.5 rad twist about a tilted axis and
    200 N of plate force (|u| up to 53 mm).  h = 1e-5: measured error 6.1e-6 /
    6.1e-8 at h = 1e-4 / 1e-5 (h^2), plate unknowns 9.7e-8; bound 1e-6 overall
    and on the three plate unknowns alone (a wrong plate row or column, e.g.
    a missing sum over the tip nodes, is an O(1) error there)."""
    mech = Mechanics(arm_at(0))
    load = LoadState(plate_rotation=rotation((0.2, 0.1, 1.0), 0.5), plate_force=np.array([0.0, 0.0, -200.0]))
    cons = mech.constraints(load.constraint_kind)
    assert cons.kind == "plate_free"
    ev, _ = mech.evaluator(load, cons)
    e0 = ev(np.zeros(cons.n_red), True)
    q = -e0.solve(e0.r)
    rng = np.random.default_rng(0)
    d = rng.standard_normal(cons.n_red) * np.abs(q).max()
    x, err = _fd_tangent_error(ev, q, d, 1e-5)
    pr = cons.plate_red
    assert err < 1e-6, err
    assert np.linalg.norm(x[pr] - d[pr]) / np.linalg.norm(d[pr]) < 1e-6


def test_newton_converges_quadratically_near_the_solution(actuator_mech):
    """Plain Newton steps (no line search) on frame 1 of the default inflation
    (gas law: the tangent includes the rank-one term), from (1 + 0.1) q*.

    Error e_k = |q_k - q*| / |q*|, q* converged to round-off.  Measured:
    1e-1, 1.0e-3, 3.0e-6, 2.2e-12, i.e. e_{k+1} / e_k^2 = 0.10, 2.9, 0.24.
    Asserted: e_{k+1} <= 10 e_k^2 wherever e_{k+1} is above the round-off floor
    (~1e-13, bound 1e-10), and the floor reached in 3 steps.  A tangent wrong by
    a relative delta converges linearly at ~delta: at e_k = 3e-6 that fails for
    any delta > 3e-5.  Residual ratios |r_{k+1}| / |r_k| shrink too (measured
    9e-2, 1.5e-4, then the floor)."""
    from cfsgen.config import Inflation
    from cfsgen.solvers.mechanics.loads import load_program

    mech = actuator_mech
    gas = load_program(Inflation())(1.0)
    cons = mech.constraints(gas.constraint_kind)
    ev, _ = mech.evaluator(gas, cons)
    q = np.zeros(cons.n_red)
    for _ in range(6):
        e = ev(q, True)
        q = q - e.solve(e.r)
    qs = q
    assert np.linalg.norm(ev(qs, False).r) < 1e-10 * np.linalg.norm(ev(np.zeros_like(qs), False).r)
    q = 1.1 * qs
    errs, res = [], []
    for _ in range(4):
        e = ev(q, True)
        errs.append(np.linalg.norm(q - qs) / np.linalg.norm(qs))
        res.append(np.linalg.norm(e.r))
        q = q - e.solve(e.r)
    errs = np.array(errs)
    for a, b in zip(errs[:-1], errs[1:]):
        if b > 1e-10:
            assert b <= 10 * a**2, errs
    assert errs[3] < 1e-10, errs
    assert res[2] / res[1] < 1e-2 * res[1] / res[0], res


@pytest.mark.parametrize("material", ["svk", "neo_hookean", "ogden"])
def test_stiffness_at_rest_positive_definite(material):
    """K at rest (the assembled Newton matrix of the clamp constraint, as factorised)
    is symmetric positive definite: Cholesky succeeds and its smallest eigenvalue
    is > 1e-12 of the largest.  Eigenvalues are exact to ~eps lambda_max (2e-16),
    so 1e-12 is far above round-off; measured lambda_min / lambda_max on this
    1 x 1 x 3 mesh: 1.4e-6 SVK, 1.1e-6 neo-Hookean, 1.1e-7 Ogden (nu = 0.49,
    so lambda_max is large).  The unconstrained K has exactly six zero
    eigenvalues (rigid motions; measured |lambda| <= 6e-17 lambda_max, bound
    1e-13) and the seventh is positive (measured 3e-6 .. 4e-5): what the
    constraint removes, so the test can fail (and would on a rigid mode left
    in the reduced system)."""
    import scipy.linalg as sla

    from cfsgen.config import NeoHookean
    from cfsgen.scenes import actuator
    from cfsgen.solvers.core.linear import splu_factorize

    mat = {"svk": SVK(E=E, nu=NU), "neo_hookean": NeoHookean(E=1e6, nu=0.3), "ogden": actuator().material}[material]
    sc = arm_at(0, cells_xy=1, cells_z=3).model_copy(update={"material": mat})
    captured = []

    def factorize(A):
        captured.append(A)
        return splu_factorize(A)

    mech = Mechanics(sc, factorize=factorize)
    cons = mech.constraints("clamp")
    ev, _ = mech.evaluator(LoadState(), cons)
    ev(np.zeros(cons.n_red), True)
    A = captured[-1].toarray()
    np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-12 * np.abs(A).max())
    sla.cholesky(A)  # raises unless positive definite
    lam = np.linalg.eigvalsh(A)
    assert lam[0] > 1e-12 * lam[-1], lam[0] / lam[-1]
    re, Ke, _, _ = mech.internal_forces(np.zeros(mech.n_dofs), True)
    K = np.zeros((mech.n_dofs, mech.n_dofs))
    ed = mech._edofs
    for e_ in range(ed.shape[0]):
        K[np.ix_(ed[e_], ed[e_])] += Ke[e_]
    mu = np.linalg.eigvalsh(K)
    assert np.abs(mu[:6]).max() <= 1e-13 * mu[-1], mu[:7] / mu[-1]
    assert mu[6] > 1e-12 * mu[-1], mu[:7] / mu[-1]


def test_probes_in_chunks_give_the_same_displacements(monkeypatch):
    """Point evaluation in chunks (bounded memory of skfem's element finder) is the same matrix."""
    from cfsgen.scenes import arm
    from cfsgen.solvers.mechanics import Mechanics, probes as probes_module

    mech = Mechanics(arm().model_copy(update={"discretisation": arm().discretisation.model_copy(update={"level": 0})}))
    rng = np.random.default_rng(3)
    lo, hi = np.array(mech.scene.geometry.body.lo), np.array(mech.scene.geometry.body.hi)
    X = (lo[:, None] + (hi - lo)[:, None] * rng.random((3, 500))) * 0.999
    u = rng.standard_normal(3 * mech.probes.basis.N)  # (x, y, z) per node of the scalar Q2 basis
    whole = mech.probes.at(u, X)
    monkeypatch.setattr(probes_module, "FINDER_PAIRS", 7 * mech.probes.basis.mesh.t.shape[1])  # chunks of 7 points
    mech.probes._cache.clear()
    np.testing.assert_array_equal(mech.probes.at(u, X), whole)
