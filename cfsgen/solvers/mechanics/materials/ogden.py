"""Nearly incompressible Ogden law with a quadratic volumetric penalty.

    W = sum_p mu_p / alpha_p (lb1^a_p + lb2^a_p + lb3^a_p - 3) + bulk / 2 (J - 1)^2,

with the isochoric principal stretches lb_i = J^(-1/3) lambda_i.  The initial
shear modulus is G = sum_p mu_p alpha_p / 2 and the initial bulk modulus is
``bulk`` (the isochoric part has no volumetric stiffness at F = I).

params layout: [bulk, n_terms, mu_1..mu_n, alpha_1..alpha_n]  (Pa, -, Pa, -).

Formulation (both implementations)
----------------------------------
W is written as a symmetric function of the eigenvalues c_a = lambda_a^2 of
C = F^T F with eigenvectors N_a, M_a = N_a (x) N_a.  Then

    S = sum_a S_a M_a,                                S_a = 2 dW/dc_a,
    D = 2 dS/dC = sum_ab 2 dS_a/dc_b M_a (x) M_b
        + sum_{a != b} G_ab (N_a(x)N_b(x)N_a(x)N_b + N_a(x)N_b(x)N_b(x)N_a),
    G_ab = (S_a - S_b) / (c_a - c_b)

(Holzapfel, Nonlinear Solid Mechanics, 2000, sec. 6.10,
written in c_a instead of lambda_a).  The spin coefficient G_ab is the usual
weak point: for coincident eigenvalues it is 0/0 (L'Hopital limit
dS_a/dc_a - dS_b/dc_a) and for nearly coincident ones the plain quotient loses
all digits.  Here it is never formed as a difference quotient: for the Ogden
energy S_a is a combination of c_a^m and 1/c_a, and

    (1/c_a - 1/c_b) / (c_a - c_b) = -1 / (c_a c_b),
    (c_a^m - c_b^m) / (c_a - c_b) = c_b^(m-1) expm1(m t) / expm1(t),  t = ln(c_a/c_b),

the latter with its exact limit m c_b^(m-1) at t = 0.  Both are smooth in
(c_a, c_b), so D is exact to rounding for distinct, nearly coincident and
exactly coincident stretches alike (F = I, uniaxial states), and it does not
depend on which eigenvectors the eigensolver returns inside a repeated eigenspace.

The numba kernel differentiates W in the c_a directly, with C's eigenpairs
from Jacobi rotations (:func:`cfsgen.solvers.core.tensor3.eigh_sym3`); the
numpy twin goes through the principal Kirchhoff stresses tau_a =
dW/d(ln lambda_a) of the isochoric stretches (Simo-Taylor style), a sinh
form of the power divided difference and LAPACK's eigensolver, so the two
share no formula and no eigensolver.  The kernel computes the tangent D
only when asked: a residual needs the eigenpairs and S alone, a quarter of
a point's work with D.

Material constants
------------------
This module carries no material data; the actuator scene's constants are
OGDEN_MU, OGDEN_ALPHA, OGDEN_BULK in cfsgen/scenes/__init__.py, where their
source is cited.  They are our choice (the paper gives no Ogden constants):
our fit to published tensile data of Dragon Skin 30 (Marechal et al., Soft
Robotics 8(3):284-297, 2021), bulk modulus for nu = 0.49.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cfsgen.config import Ogden
from cfsgen.solvers.core.tensor3 import eigh_sym3

__all__ = ["pack_params", "ogden", "ogden_numpy"]


def pack_params(material: Ogden) -> np.ndarray:
    n = len(material.mu)
    return np.array([material.bulk, float(n), *material.mu, *material.alpha])


@njit(cache=True)
def _pow_divdiff(x, y, m):
    """(x^m - y^m) / (x - y) for x, y > 0, exact to rounding also as x -> y."""
    t = math.log(x / y)
    if t == 0.0:
        return m * y ** (m - 1.0)
    return y ** (m - 1.0) * (math.expm1(m * t) / math.expm1(t))


@njit(cache=True)
def ogden(F, params, S, D, tangent):
    bulk = params[0]
    n = int(params[1])
    J = (
        F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
        - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
        + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0])
    )
    if not (J > 0.0):
        return np.inf
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += F[k, i] * F[k, j]
            C[i, j] = s
    c, N = eigh_sym3(C)
    if not (c[0] > 0.0):
        return np.inf

    # principal S_a (the residual needs no more) ...
    Sp = np.zeros(3)
    W = 0.5 * bulk * (J - 1.0) * (J - 1.0)
    pv = bulk * (J * J - J)  # volumetric part: S_a = bulk (J^2 - J) / c_a
    for a in range(3):
        Sp[a] += pv / c[a]
    Jms = np.empty(n)  # per term: J^(-alpha/3), the c_a^(alpha/2) and their sum, kept for the tangent
    chs = np.empty((n, 3))
    ss = np.empty(n)
    for p in range(n):
        mu = params[2 + p]
        al = params[2 + n + p]
        h = 0.5 * al
        Jm = J ** (-al / 3.0)
        for a in range(3):
            chs[p, a] = c[a] ** h
        s = chs[p, 0] + chs[p, 1] + chs[p, 2]
        Jms[p], ss[p] = Jm, s
        W += mu / al * (Jm * s - 3.0)
        for a in range(3):  # S_a = mu Jm (c_a^(h-1) - s / (3 c_a))
            Sp[a] += mu * Jm * (chs[p, a] / c[a] - s / (3.0 * c[a]))
    for i in range(3):
        for j in range(3):
            S[i, j] = Sp[0] * N[i, 0] * N[j, 0] + Sp[1] * N[i, 1] * N[j, 1] + Sp[2] * N[i, 2] * N[j, 2]
    if not tangent:
        return W

    # ... and for the tangent dS_a/dc_b (stored as 2 dS_a/dc_b) and the spin coefficients G_ab
    H = np.zeros((3, 3))
    G = np.zeros((3, 3))
    dpv = bulk * (2.0 * J - 1.0) * J  # J d(pv)/dJ
    for a in range(3):
        for b in range(3):
            H[a, b] += dpv / (c[a] * c[b])  # 2 * (dpv/dJ * J/(2 c_b)) / c_a
        H[a, a] -= 2.0 * pv / (c[a] * c[a])
        for b in range(3):
            if b != a:
                G[a, b] -= pv / (c[a] * c[b])
    for p in range(n):
        mu = params[2 + p]
        al = params[2 + n + p]
        h = 0.5 * al
        Jm, ch, s = Jms[p], chs[p], ss[p]
        for a in range(3):
            q = ch[a] / c[a] - s / (3.0 * c[a])
            for b in range(3):
                # 2 dS_a/dc_b, with dJm/dc_b = -(al/6) Jm / c_b, ds/dc_b = h c_b^(h-1)
                v = -(al / 6.0) * q / c[b] - (h / 3.0) * ch[b] / (c[b] * c[a])
                if a == b:
                    v += (h - 1.0) * ch[a] / (c[a] * c[a]) + s / (3.0 * c[a] * c[a])
                H[a, b] += 2.0 * mu * Jm * v
            for b in range(3):
                if b != a:
                    G[a, b] += mu * Jm * (_pow_divdiff(c[a], c[b], h - 1.0) + s / (3.0 * c[a] * c[b]))

    # D has the minor and major symmetries (H and G are symmetric in a, b): its 21
    # independent entries are computed, for i <= j, k <= l and (i, j) <= (k, l), and copied
    for ij in range(6):
        i, j = _VOIGT[ij]
        for kl in range(ij, 6):
            k, l = _VOIGT[kl]
            v = 0.0
            for a in range(3):
                na = N[i, a] * N[j, a]
                for b in range(3):
                    v += H[a, b] * na * N[k, b] * N[l, b]
                    if b != a:
                        v += G[a, b] * N[i, a] * N[j, b] * (N[k, a] * N[l, b] + N[k, b] * N[l, a])
            D[i, j, k, l] = v
            D[j, i, k, l] = v
            D[i, j, l, k] = v
            D[j, i, l, k] = v
            D[k, l, i, j] = v
            D[l, k, i, j] = v
            D[k, l, j, i] = v
            D[l, k, j, i] = v
    return W


#: Index pairs (i, j), i <= j, of a symmetric 3 x 3 tensor, in Voigt order.
_VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def _sinh_divdiff(x, y, m):
    """(x^m - y^m) / (x - y), numpy, via sinh: with t = ln(x/y),
    (e^(m t) - 1) / (e^t - 1) = e^((m - 1) t / 2) sinh(m t / 2) / sinh(t / 2)."""
    t = np.log(x / y)
    small = t == 0.0
    ts = np.where(small, 1.0, t)
    ratio = np.exp(0.5 * (m - 1.0) * ts) * np.sinh(0.5 * m * ts) / np.sinh(0.5 * ts)
    return y ** (m - 1.0) * np.where(small, m, ratio)


def ogden_numpy(F, params):
    """Vectorised numpy twin: F (..., 3, 3) -> (W, S, D); W = inf where det F <= 0."""
    params = np.asarray(params, dtype=float)
    F = np.asarray(F, dtype=float)
    bulk = params[0]
    n = int(params[1])
    mus = params[2 : 2 + n]
    alphas = params[2 + n : 2 + 2 * n]
    J = np.linalg.det(F)
    bad = ~(J > 0.0)
    Js = np.where(bad, 1.0, J)
    C = np.einsum("...ki,...kj->...ij", F, F)
    c, N = np.linalg.eigh(C)
    c = np.where(bad[..., None], 1.0, c)
    lam_b = np.sqrt(c) * Js[..., None] ** (-1.0 / 3.0)  # isochoric stretches

    # principal Kirchhoff stresses tau_a = dW/d(ln lambda_a) and their derivatives
    tau = np.zeros(c.shape)
    dtau = np.zeros(c.shape + (3,))  # d tau_a / d ln lambda_b
    dd_tau = np.zeros(c.shape + (3,))  # (tau_a - tau_b) / (c_a - c_b), a != b
    W = 0.5 * bulk * (Js - 1.0) ** 2
    eye = np.eye(3)
    for mu, al in zip(mus, alphas):
        lb = lam_b**al
        sb = lb.sum(axis=-1)
        W = W + mu / al * (sb - 3.0)
        tau = tau + mu * (lb - sb[..., None] / 3.0)
        dtau = dtau + mu * al * (
            lb[..., :, None] * (eye - 1.0 / 3.0) - lb[..., None, :] / 3.0 + sb[..., None, None] / 9.0
        )
        Jm = Js ** (-al / 3.0)
        dd_tau = dd_tau + mu * Jm[..., None, None] * _sinh_divdiff(c[..., :, None], c[..., None, :], 0.5 * al)
    tau_v = bulk * Js * (Js - 1.0)
    tau = tau + tau_v[..., None]
    dtau = dtau + (bulk * Js * (2.0 * Js - 1.0))[..., None, None]

    cc = c[..., :, None] * c[..., None, :]
    S_p = tau / c
    Hm = (dtau - 2.0 * tau[..., :, None] * eye) / cc  # 2 dS_a/dc_b
    # (S_a - S_b)/(c_a - c_b) = [c_b (tau_a - tau_b)/(c_a - c_b) - tau_b] / (c_a c_b)
    Gm = (c[..., None, :] * dd_tau - tau[..., None, :]) / cc

    S = np.einsum("...a,...ia,...ja->...ij", S_p, N, N)
    D = np.einsum("...ab,...ia,...ja,...kb,...lb->...ijkl", Hm, N, N, N, N)
    off = 1.0 - eye
    Goff = Gm * off
    D = D + np.einsum("...ab,...ia,...jb,...ka,...lb->...ijkl", Goff, N, N, N, N)
    D = D + np.einsum("...ab,...ia,...jb,...kb,...la->...ijkl", Goff, N, N, N, N)

    W = np.where(bad, np.inf, W)
    return W, S, D
