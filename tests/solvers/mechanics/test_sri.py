"""Selective reduced integration (SRI) of split laws: the volumetric point law,
the SRI element forces (tangent, energy, rigid motion, patch test) and the
locking it removes.

SRI integrates the isochoric part of the Ogden law at 3x3x3 Gauss and its
volumetric part bulk/2 (J - 1)^2 at 2x2x2 Gauss (cfsgen/solvers/mechanics/body.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import SVK, Bending, Discretisation, NeoHookean, Ogden
from cfsgen.scenes import OGDEN_ALPHA, OGDEN_MU, actuator, arm
from cfsgen.solvers.mechanics.kernels import element_forces
from cfsgen.solvers.mechanics.loads import rotation
from cfsgen.solvers.mechanics.materials import material_law, volumetric_split
from cfsgen.solvers.mechanics.materials.ogden import ogden
from cfsgen.solvers.mechanics.materials.volumetric import volumetric, volumetric_numpy
from cfsgen.solvers.mechanics import REDUCED_QUADRATURE_ORDER, Mechanics, integration_terms, internal_forces
from cfsgen.solvers.mechanics.mesh import body_mesh
from tests.solvers.mechanics.test_kernels import _distorted_mesh, _random_u
from tests.solvers.mechanics.test_ogden import F_SET, _d_dE

OGDEN = actuator().material  # Dragon Skin 30 fit, nu = 0.49
BULK = OGDEN.bulk
G = OGDEN.shear_modulus
VOL_PARAMS = np.array([BULK])


def _point(law, F, params):
    S = np.empty((3, 3))
    D = np.empty((3, 3, 3, 3))
    W = law(np.ascontiguousarray(F, dtype=float), params, S, D, True)
    return W, S, D


def _scale(F):
    """Size of the volumetric tangent at F: bulk |C^-1|^2 (D ~ bulk C^-1 (x) C^-1), Pa."""
    Ci = np.linalg.inv(F.T @ F)
    return BULK * max(1.0, np.abs(Ci).max()) ** 2


# ------------------------------------------------------------------ point law
def test_volumetric_numba_matches_numpy_twin():
    Fb = np.array(F_SET)
    Wn, Sn, Dn = volumetric_numpy(Fb, VOL_PARAMS)
    assert Wn.shape == (len(F_SET),) and Sn.shape == (len(F_SET), 3, 3) and Dn.shape == (len(F_SET), 3, 3, 3, 3)
    for F, w, s, d in zip(F_SET, Wn, Sn, Dn):
        W, S, D = _point(volumetric, F, VOL_PARAMS)
        # cofactors vs np.linalg.inv of the same closed form: agreement to rounding
        sc = _scale(F)
        assert abs(W - w) <= 1e-12 * (BULK + abs(w))
        np.testing.assert_allclose(S, s, rtol=0, atol=1e-12 * sc)
        np.testing.assert_allclose(D, d, rtol=0, atol=1e-12 * sc)


def test_volumetric_tangent_against_finite_differences_of_S():
    """D = dS/dE by central differences in E (the helper of test_ogden).

    Step h = 1e-6: truncation O(h^2 |d3S/dE3|) ~ 1e-12 scale, rounding
    O(eps |S| / h) ~ 1e-10 scale; 1e-7 of the tangent's size still catches a
    wrong term (those are O(bulk))."""
    for F in F_SET:
        _, _, D = _point(volumetric, F, VOL_PARAMS)
        Dfd = _d_dE(lambda F_: _point(volumetric, F_, VOL_PARAMS)[1], F, 1e-6)
        np.testing.assert_allclose(D, Dfd, rtol=0, atol=1e-7 * _scale(F))


def test_volumetric_stress_against_finite_differences_of_W():
    """S = dW/dE; step h = 1e-5 (truncation ~1e-10, rounding ~1e-11 |W| / h)."""
    for F in F_SET:
        W, S, _ = _point(volumetric, F, VOL_PARAMS)
        Sfd = _d_dE(lambda F_: _point(volumetric, F_, VOL_PARAMS)[0], F, 1e-5)
        np.testing.assert_allclose(S, Sfd, rtol=0, atol=1e-7 * _scale(F) + 1e-8 * abs(W))


def test_volumetric_reference_state_and_inversion():
    """At F = I: no energy, no stress, D = bulk I (x) I (bulk stiffness only, no shear)."""
    I = np.eye(3)
    for W, S, D in (_point(volumetric, I, VOL_PARAMS), [a[0] for a in volumetric_numpy(I[None], VOL_PARAMS)]):
        assert W == 0.0
        np.testing.assert_allclose(S, 0.0, atol=1e-12 * BULK)
        np.testing.assert_allclose(D, BULK * np.einsum("ij,kl->ijkl", I, I), rtol=0, atol=1e-12 * BULK)
    for F in (np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, 0.0]), -np.eye(3)):
        assert _point(volumetric, F, VOL_PARAMS)[0] == np.inf
        assert volumetric_numpy(F, VOL_PARAMS)[0] == np.inf


def test_split_parts_sum_to_the_ogden_law():
    """Isochoric part (Ogden with bulk = 0) + volumetric part = the whole Ogden law."""
    iso, vol = volumetric_split(OGDEN)
    whole = material_law(OGDEN)
    assert iso.kernel is ogden and vol.kernel is volumetric and iso.params[0] == 0.0
    np.testing.assert_array_equal(iso.params[1:], whole.params[1:])
    for F in F_SET:
        Wi, Si, Di = _point(iso.kernel, F, iso.params)
        Wv, Sv, Dv = _point(vol.kernel, F, vol.params)
        W, S, D = _point(whole.kernel, F, whole.params)
        sc = _scale(F) + G
        assert abs(Wi + Wv - W) <= 1e-12 * (G + abs(W))
        np.testing.assert_allclose(Si + Sv, S, rtol=0, atol=1e-11 * sc)
        np.testing.assert_allclose(Di + Dv, D, rtol=0, atol=1e-11 * sc)


def test_only_split_laws_are_split():
    assert volumetric_split(SVK(E=4.15e6, nu=0.49)) is None
    assert volumetric_split(NeoHookean(E=1e6, nu=0.49)) is None


# ------------------------------------------------------------ element level
@pytest.fixture(scope="module")
def terms():
    return integration_terms(_distorted_mesh(), OGDEN, sri=True)


def test_terms_are_full_and_reduced_rules(terms):
    full, red = terms
    assert full.field.w.shape[1] == 27 and red.field.w.shape[1] == 8  # 3x3x3 and 2x2x2 Gauss
    assert REDUCED_QUADRATURE_ORDER == 3
    np.testing.assert_array_equal(full.field.conn, red.field.conn)
    # both rules integrate the (trilinear) cell volumes exactly
    assert red.field.volume == pytest.approx(full.field.volume, rel=1e-13)
    assert full.field.volume == pytest.approx(1e-3, rel=1e-13)
    assert len(integration_terms(_distorted_mesh(), OGDEN, sri=False)) == 1


def test_sri_tangent_matches_finite_difference_of_residual(terms):
    """dr/du of the summed (full + reduced) residual by central differences.

    Same bound as test_kernels: h = 1e-7 m on ~1e-2 m displacements makes
    truncation and rounding both ~1e-8 relative; 1e-6 catches any missing
    term (O(1)).  Its own generator, so the draw does not depend on test order."""
    rng = np.random.default_rng(1)
    fld = terms[0].field
    u = _random_u(fld, rng)
    _, Ke, _, _ = internal_forces(u, terms, True)
    edofs = fld.element_dofs()
    e, h = 3, 1e-7
    K_fd = np.empty((81, 81))
    for j in range(81):
        du = np.zeros_like(u)
        du[edofs[e, j]] = h
        rp = internal_forces(u + du, terms, False)[0][e]
        rm = internal_forces(u - du, terms, False)[0][e]
        K_fd[:, j] = (rp - rm) / (2 * h)
    assert np.abs(K_fd - Ke[e]).max() <= 1e-6 * np.abs(K_fd).max()
    assert np.abs(Ke[e] - Ke[e].T).max() <= 1e-12 * np.abs(Ke[e]).max()


def test_sri_residual_is_gradient_of_energy(terms):
    """Newton's line search follows r . dx as the slope of the energy, so the
    SRI residual must be the gradient of the SRI energy (both quadratures).

    Directional central difference with h = 1e-5 along a direction of size
    ~1e-3 m: truncation and rounding are ~1e-9 of the slope (measured over
    8 seeds); the bound is 1e-7 of the slope plus 10x the rounding estimate
    eps sum|E_e| / h (which covers a draw whose slope happens to be small),
    and still catches a residual of the wrong energy (the fully integrated
    one differs in slope by 1.4 % here, checked below).  Its own generator:
    the session's shared one makes the draw depend on the test order."""
    rng = np.random.default_rng(2)
    fld = terms[0].field
    u = _random_u(fld, rng)
    d = 1e-3 * rng.standard_normal(fld.n_dofs)
    edofs = fld.element_dofs().ravel()
    re, _, _, _ = internal_forces(u, terms, False)
    r = np.bincount(edofs, weights=re.ravel(), minlength=fld.n_dofs)
    h = 1e-5
    Ep = internal_forces(u + h * d, terms, False)[2]
    Em = internal_forces(u - h * d, terms, False)[2]
    slope = (Ep.sum() - Em.sum()) / (2 * h)
    rounding = np.finfo(float).eps * np.abs(Ep).sum() / h
    assert abs(slope - r @ d) <= 1e-7 * abs(r @ d) + 10 * rounding, (slope, r @ d, rounding)
    # and the reduced rule really changes the discrete energy of a non-affine state
    full = integration_terms(_distorted_mesh(), OGDEN, sri=False)
    r_full = np.bincount(edofs, weights=internal_forces(u, full, False)[0].ravel(), minlength=fld.n_dofs)
    assert abs(r_full @ d - r @ d) > 1e-3 * abs(r @ d)


def test_sri_rigid_motion_gives_zero_force(terms):
    """u = (R - I) X + c: J = 1 and no strain at every point of both rules."""
    fld = terms[0].field
    R = rotation((0.3, -0.5, 0.8), 1.1)
    u = (fld.X @ (R - np.eye(3)).T + np.array([0.3, -0.2, 0.5])).ravel()
    re, Ke, energy, min_J = internal_forces(u, terms, True)
    scale = np.abs(Ke).max() * 0.1  # tangent x body size: the force of a unit strain
    assert np.abs(re).max() <= 1e-12 * scale
    assert np.abs(energy).max() <= 1e-12 * scale * 0.1
    np.testing.assert_allclose(min_J, 1.0, atol=1e-12)


def test_sri_patch_test_homogeneous_large_strain(terms):
    """Irons' patch test at finite strain on the distorted mesh, with SRI.

    Uniform F gives uniform P at every point of both rules; the interior nodal
    forces vanish iff each rule integrates grad N_a dV = cof(dx/dxi) grad_xi N_a
    dxi exactly.  On trilinear cells column k of the cofactor has degree 2 in
    xi_k and 1 in the others, dN/dxi_k degree 1 in xi_k and 2 in the others: degree
    3 per direction, exact for 2x2x2 Gauss too.  So: round-off, as with the full rule.
    J = 1.2 here, so the volumetric part carries most of the stress."""
    fld = terms[0].field
    H = np.array([[0.25, 0.1, 0.0], [-0.05, -0.1, 0.08], [0.02, 0.0, 0.3]])
    F = np.eye(3) + H
    u = (fld.X @ H.T).ravel()
    re, _, _, _ = internal_forces(u, terms, False)
    f = np.bincount(fld.element_dofs().ravel(), weights=re.ravel(), minlength=fld.n_dofs).reshape(-1, 3)
    X = fld.X
    interior = np.all((X > 1e-9) & (X < 0.1 - 1e-9), axis=1)
    P = F @ _point(ogden, F, material_law(OGDEN).params)[1]
    face_force = P @ np.array([1.0, 0.0, 0.0]) * 0.01  # face x = 0.1, area 0.01 m^2
    on_face = np.abs(X[:, 0] - 0.1) < 1e-9
    scale = np.abs(face_force).max()
    assert np.abs(f[interior]).max() <= 1e-10 * scale
    np.testing.assert_allclose(f[on_face].sum(axis=0), face_force, rtol=1e-10, atol=1e-12 * scale)


def test_mechanics_switch():
    """SRI is on by default for the Ogden actuator, off on request, and never
    used for SVK (the arm) or neo-Hookean, whatever the flag says."""
    sc = actuator()
    on = Mechanics(sc)
    off = Mechanics(sc, sc.discretisation.model_copy(update={"selective_reduced_integration": False}))
    assert on.selective_reduced_integration and not off.selective_reduced_integration
    assert on.field_reduced.w.shape == (on.field.n_cells, 8)
    u = _random_u(on.field, np.random.default_rng(3), scale=0.0) * 1e-2  # affine, J != 1
    # an affine state is reproduced exactly by both rules: same forces
    r_on, r_off = on.internal_forces(u, False)[0], off.internal_forces(u, False)[0]
    np.testing.assert_allclose(r_on, r_off, rtol=0, atol=1e-9 * np.abs(r_off).max())
    re, _, _, _ = element_forces(u, off.field.conn, off.field.dNdX, off.field.w, off.law, off.params, False)
    # off: the fully integrated path, to rounding (the specialised kernel is a
    # separate compilation of the generic one: test_law_kernels.py says why not bit for bit)
    np.testing.assert_allclose(r_off, re, rtol=0, atol=8 * np.finfo(float).eps * np.abs(re).max())
    assert not Mechanics(arm()).selective_reduced_integration
    nh = arm().model_copy(update={"material": NeoHookean(E=1e6, nu=0.49)})
    assert len(integration_terms(body_mesh(nh).mesh, nh.material)) == 1


def test_tetrahedra_are_integrated_in_full(caplog):
    """10-node tetrahedra take one term, the whole law at the full rule, with or without SRI
    (cfsgen/solvers/mechanics/body.py says why), and say so for a split law; a rule with negative
    weights is refused, naming the field."""
    from cfsgen.config import ConfigError
    from tests.solvers.mechanics.test_kernels import _distorted_tets

    with caplog.at_level("WARNING"):
        terms = integration_terms(_distorted_tets(), OGDEN, sri=True)
    assert len(terms) == 1 and terms[0].field.n_local == 10 and terms[0].field.w.shape[1] == 14
    assert terms[0].field.volume == pytest.approx(1e-3, rel=1e-13)
    assert "tetrahedra are integrated in full" in caplog.text
    for order in (3, 4, 8, 9):
        with pytest.raises(ConfigError, match=f"discretisation.quadrature_order: {order} on tetrahedra"):
            integration_terms(_distorted_tets(), OGDEN, quadrature_order=order)


# ------------------------------------------------------------------ locking
def _ogden_cantilever_tip(nu: float, level: int, sri: bool, force: float = 0.2) -> float:
    """Tip deflection (m) of the arm's 100 x 100 x 1000 mm cantilever made of the
    actuator's Ogden rubber (G = 169 kPa) with the bulk modulus for Poisson
    ratio ``nu``, under a dead tip force ``force`` (N) across the bar, one step."""
    bulk = 2 * G * (1 + nu) / (3 * (1 - 2 * nu))
    sc = arm().model_copy(update={
        "material": Ogden(mu=OGDEN_MU, alpha=OGDEN_ALPHA, bulk=bulk, density=1000.0),
        "discretisation": Discretisation(level=level, selective_reduced_integration=sri),
    })
    rec = list(Mechanics(sc).episode(Bending(vx=force, vy=0.0, frames=1), keep_u=False))[-1]
    assert rec.converged, rec.reason
    return float(rec.tip_displacement[0])


def test_sri_removes_volumetric_locking_of_a_cantilever():
    """nu = 0.49 cantilever on the default arm mesh (1 x 1 x 10 quadratic cells).

    Locking is the extra error that near-incompressibility adds on a given mesh,
    so the bound is relative to the error the same mesh makes without it: SRI's
    error at nu = 0.49 must be at most twice the error of the plain (fully
    integrated) element at nu = 0.3, where nothing locks.  Full integration
    must be at least four times worse than SRI.  Measured (F = 0.2 N, tip
    15.7 mm, so geometric nonlinearity is mild): full 5.76 %, SRI 0.76 %,
    lock-free 0.63 %, i.e. ratios 1.2 (bound 2) and 7.6 (bound 4).

    Reference: 3 x 3 x 30 cells with SRI, within 0.07 % of 4 x 4 x 40 cells
    with SRI (measured), a tenth of the errors compared; likewise nu = 0.3 on
    3 x 3 x 30, fully integrated (0.7 % from 1 x 1 x 10 to 4 x 4 x 40 measured).
    """
    ref = _ogden_cantilever_tip(0.49, 2, True)
    err_full = abs(_ogden_cantilever_tip(0.49, 0, False) / ref - 1.0)
    err_sri = abs(_ogden_cantilever_tip(0.49, 0, True) / ref - 1.0)
    err_free = abs(_ogden_cantilever_tip(0.3, 0, False) / _ogden_cantilever_tip(0.3, 2, False) - 1.0)
    msg = f"nu=0.49 level 0: full {100 * err_full:.2f} %, SRI {100 * err_sri:.2f} %; nu=0.3 level 0 full {100 * err_free:.2f} %"
    assert err_sri <= 2.0 * err_free, msg
    assert err_full >= 4.0 * err_sri, msg
