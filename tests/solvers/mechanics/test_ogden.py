"""Ogden law: numba kernel vs numpy twin, derivatives, limits, closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import Ogden
from cfsgen.scenes import OGDEN_ALPHA, OGDEN_BULK, OGDEN_MU, actuator
from cfsgen.solvers.mechanics.materials import material_law
from cfsgen.solvers.mechanics.materials.ogden import ogden, ogden_numpy, pack_params

# Parameter sets: the actuator scene (Dragon Skin 30 fit), a three-term set
# with a negative exponent (mu_p alpha_p > 0 each) and a stiff-exponent term,
# and a one-term neo-Hookean-like set with a larger bulk/shear ratio.
PARAMS = {
    "scene": pack_params(Ogden(mu=OGDEN_MU, alpha=OGDEN_ALPHA, bulk=OGDEN_BULK, eps_r=3.0)),
    "three_term": pack_params(Ogden(mu=(6.3e5, 1.2e3, -1.0e4), alpha=(1.3, 5.0, -2.0), bulk=5e7, eps_r=3.0)),
    "one_term": pack_params(Ogden(mu=(3e4,), alpha=(2.0,), bulk=1.5e7, eps_r=3.0)),
}


def _scales(params):
    n = int(params[1])
    mu, al = params[2 : 2 + n], params[2 + n : 2 + 2 * n]
    return 0.5 * float(np.sum(mu * al)), float(params[0])


def kernel(F, params):
    S = np.empty((3, 3))
    D = np.empty((3, 3, 3, 3))
    W = ogden(np.ascontiguousarray(F, dtype=float), params, S, D, True)
    return W, S, D


def _rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1.0
    return q


def _random_F(rng, scale):
    while True:
        F = np.eye(3) + scale * rng.standard_normal((3, 3))
        if np.linalg.det(F) > 0.2:
            return F


def _coincident_F(rng):
    """Deformation gradients whose C has exactly (or nearly) repeated eigenvalues."""
    out = [np.eye(3)]
    for lam in (0.6, 1.0 + 1e-7, 1.7, 3.0):  # isochoric uniaxial, two equal stretches
        out.append(np.diag([lam, lam**-0.5, lam**-0.5]))
    out.append(1.1 * np.eye(3))  # pure dilatation, all three equal
    for _ in range(3):
        Q, R = _rotation(rng), _rotation(rng)
        a, b = rng.uniform(0.7, 1.5, 2)
        out.append(R @ Q @ np.diag([a, a, b]) @ Q.T)  # rotated, two equal
        out.append(R @ Q @ np.diag([a, a * (1 + 1e-9), b]) @ Q.T)  # nearly equal
        out.append(R @ Q @ np.diag([a, a * (1 + 1e-5), b]) @ Q.T)
    return out


def _test_set():
    rng = np.random.default_rng(1234)
    Fs = [_random_F(rng, s) for s in (1e-6, 1e-3, 0.05, 0.2, 0.35) for _ in range(4)]
    Fs += _coincident_F(rng)
    return Fs


F_SET = _test_set()


def _F_from_C(C):
    """A deformation gradient with right Cauchy-Green tensor C (upper Cholesky factor)."""
    return np.linalg.cholesky(C).T


def _d_dE(fn, F, h):
    """Central differences of fn(F) with respect to the Green strain E = (C - I)/2.

    Perturbs E symmetrically (dE_kl = dE_lk = h/2, so C by 2 dE) and returns
    an array of shape fn(F).shape + (3, 3): the derivative along E_kl last."""
    C = F.T @ F
    out = np.empty(np.shape(fn(F)) + (3, 3))
    for k in range(3):
        for l in range(3):
            dE = np.zeros((3, 3))
            dE[k, l] += 0.5 * h
            dE[l, k] += 0.5 * h
            out[..., k, l] = (fn(_F_from_C(C + 2 * dE)) - fn(_F_from_C(C - 2 * dE))) / (2 * h)
    return out


@pytest.mark.parametrize("name", list(PARAMS))
def test_numba_matches_numpy_twin(name):
    params = PARAMS[name]
    G, K = _scales(params)
    Fb = np.array(F_SET)
    Wn, Sn, Dn = ogden_numpy(Fb, params)
    assert Wn.shape == (len(F_SET),) and Sn.shape == (len(F_SET), 3, 3) and Dn.shape == (len(F_SET), 3, 3, 3, 3)
    for F, w, s, d in zip(F_SET, Wn, Sn, Dn):
        W, S, D = kernel(F, params)
        # two independent exact formulations: agreement to rounding, relative to the moduli
        assert abs(W - w) <= 1e-11 * G + 1e-11 * abs(w)
        np.testing.assert_allclose(S, s, rtol=0, atol=1e-10 * (G + np.abs(s).max()))
        np.testing.assert_allclose(D, d, rtol=0, atol=1e-10 * (K + G))


@pytest.mark.parametrize("name", list(PARAMS))
def test_tangent_symmetries(name):
    params = PARAMS[name]
    G, K = _scales(params)
    for F in F_SET:
        _, S, D = kernel(F, params)
        tol = 1e-12 * (K + G)
        np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-12 * (G + np.abs(S).max()))
        np.testing.assert_allclose(D, D.transpose(1, 0, 2, 3), rtol=0, atol=tol)  # minor ij
        np.testing.assert_allclose(D, D.transpose(0, 1, 3, 2), rtol=0, atol=tol)  # minor kl
        np.testing.assert_allclose(D, D.transpose(2, 3, 0, 1), rtol=0, atol=tol)  # major


@pytest.mark.parametrize("name", list(PARAMS))
def test_tangent_against_finite_differences_of_S(name):
    """D_ijkl = dS_ij/dE_kl by central differences in a symmetric E perturbation.

    S depends on F only through C = I + 2E, so each C +- 2 dE is turned back into
    some F with that C.  With step h = 1e-6 in E (strains are O(0.1..1)) the
    truncation error is O(h^2 |d3S/dE3|) ~ 1e-12 (K + G) and the rounding error
    is O(eps |S| / h) ~ 1e-10 (K + G), so 1e-7 (K + G) is a safe margin that
    still catches any wrong term (those are O(G) or O(K)).
    """
    params = PARAMS[name]
    G, K = _scales(params)
    h = 1e-6
    for F in F_SET:
        _, S, D = kernel(F, params)
        Dfd = _d_dE(lambda G_: kernel(G_, params)[1], F, h)
        np.testing.assert_allclose(D, Dfd, rtol=0, atol=1e-7 * (K + G))


@pytest.mark.parametrize("name", list(PARAMS))
def test_stress_against_finite_differences_of_W(name):
    """S_kl = dW/dE_kl; step h = 1e-5: truncation ~ h^2 |D'| ~ 1e-10 (K + G),
    rounding ~ eps |W| / h ~ 1e-11 |W|, tolerance 1e-7 (K + G) + 1e-8 |W|."""
    params = PARAMS[name]
    G, K = _scales(params)
    h = 1e-5
    for F in F_SET:
        W, S, _ = kernel(F, params)
        Sfd = _d_dE(lambda G_: kernel(G_, params)[0], F, h)
        np.testing.assert_allclose(S, Sfd, rtol=0, atol=1e-7 * (K + G) + 1e-8 * abs(W))


@pytest.mark.parametrize("name", list(PARAMS))
def test_reference_state(name):
    params = PARAMS[name]
    G, K = _scales(params)
    W, S, D = kernel(np.eye(3), params)
    assert abs(W) <= 1e-14 * G
    np.testing.assert_allclose(S, 0.0, rtol=0, atol=1e-13 * G)
    # small-strain limit: isotropic linear tangent with shear G and bulk K
    I = np.eye(3)
    lam = K - 2.0 * G / 3.0
    D_lin = lam * np.einsum("ij,kl->ijkl", I, I) + G * (np.einsum("ik,jl->ijkl", I, I) + np.einsum("il,jk->ijkl", I, I))
    np.testing.assert_allclose(D, D_lin, rtol=0, atol=1e-12 * (K + G))
    Wn, Sn, Dn = ogden_numpy(np.eye(3), params)
    np.testing.assert_allclose(Dn, D_lin, rtol=0, atol=1e-12 * (K + G))


def test_small_strain_limit_of_scene_material():
    G, K = _scales(PARAMS["scene"])
    assert G == pytest.approx(0.5 * sum(m * a for m, a in zip(OGDEN_MU, OGDEN_ALPHA)))
    nu = (3 * K - 2 * G) / (2 * (3 * K + G))
    assert nu == pytest.approx(0.49, abs=1e-12)
    # a small strain: S = D_lin : E to first order
    rng = np.random.default_rng(7)
    E = 1e-7 * rng.standard_normal((3, 3))
    E = 0.5 * (E + E.T)
    _, S, D0 = kernel(_F_from_C(np.eye(3) + 2 * E), PARAMS["scene"])
    np.testing.assert_allclose(S, np.einsum("ijkl,kl->ij", D0, E), rtol=0, atol=1e-6 * K * 1e-7)


@pytest.mark.parametrize("name", list(PARAMS))
def test_objectivity(name):
    params = PARAMS[name]
    G, K = _scales(params)
    rng = np.random.default_rng(99)
    for F in F_SET:
        W, S, D = kernel(F, params)
        R = _rotation(rng)
        W2, S2, D2 = kernel(R @ F, params)
        assert abs(W2 - W) <= 1e-11 * (G + abs(W))
        np.testing.assert_allclose(S2, S, rtol=0, atol=1e-11 * (G + np.abs(S).max()))
        np.testing.assert_allclose(D2, D, rtol=0, atol=1e-11 * (K + G))


@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("lam", [0.5, 0.8, 1.0 + 1e-6, 1.3, 2.0, 4.0])
def test_incompressible_uniaxial_closed_form(name, lam):
    """F = diag(l, l^-1/2, l^-1/2): J = 1 so the penalty is silent and
    sigma_11 - sigma_22 = sum_p mu_p (l^a_p - l^(-a_p/2)), sigma_22 = sigma_33."""
    params = PARAMS[name]
    G, _ = _scales(params)
    n = int(params[1])
    mu, al = params[2 : 2 + n], params[2 + n : 2 + 2 * n]
    F = np.diag([lam, lam**-0.5, lam**-0.5])
    for W, S in (kernel(F, params)[:2], ogden_numpy(F, params)[:2]):
        sigma = F @ S @ F.T / np.linalg.det(F)
        expected = float(np.sum(mu * (lam**al - lam ** (-al / 2))))
        assert sigma[0, 1] == pytest.approx(0.0, abs=1e-12 * G)
        assert sigma[1, 1] - sigma[2, 2] == pytest.approx(0.0, abs=1e-11 * G)
        assert sigma[0, 0] - sigma[1, 1] == pytest.approx(expected, rel=1e-11, abs=1e-12 * G)
        W_expected = float(np.sum(mu / al * (lam**al + 2 * lam ** (-al / 2) - 3)))
        assert W == pytest.approx(W_expected, rel=1e-11, abs=1e-14 * G)


@pytest.mark.parametrize("F", [np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, 0.0]), -np.eye(3)])
def test_inverted_or_degenerate_elements(F):
    params = PARAMS["scene"]
    assert kernel(F, params)[0] == np.inf
    assert ogden_numpy(F, params)[0] == np.inf


def test_tangent_continuous_through_coincident_stretches():
    """No branch switch: nearly coincident stretches give the coincident D."""
    params = PARAMS["three_term"]
    G, K = _scales(params)
    D0 = kernel(np.diag([1.2, 1.2, 0.9]), params)[2]
    for eps in (1e-13, 1e-10, 1e-7):
        D1 = kernel(np.diag([1.2, 1.2 * (1 + eps), 0.9]), params)[2]
        np.testing.assert_allclose(D1, D0, rtol=0, atol=(10 * eps + 1e-13) * (K + G))


def test_material_law_dispatch_for_actuator():
    kern, twin, params = material_law(actuator().material)
    assert kern is ogden and twin is ogden_numpy
    np.testing.assert_array_equal(params, PARAMS["scene"])
    assert params[0] == pytest.approx(OGDEN_BULK)
