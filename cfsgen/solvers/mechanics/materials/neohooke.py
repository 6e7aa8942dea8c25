"""Compressible neo-Hookean law (Simo-Pister / Bonet-Wood form).

W = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2,
S = mu (I - C^-1) + lambda ln J C^-1,
D = lambda C^-1 (x) C^-1 + (mu - lambda ln J) (C^-1_ik C^-1_jl + C^-1_il C^-1_jk).
params = [lambda, mu] in Pa.  Reduces to SVK's tangent at F = I.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def neohooke(F, params, S, D, tangent):
    lam = params[0]
    mu = params[1]
    C = F.T @ F
    J = np.linalg.det(F)
    if J <= 0.0:
        return np.inf
    Ci = np.linalg.inv(C)
    lnJ = np.log(J)
    W = 0.5 * mu * (C[0, 0] + C[1, 1] + C[2, 2] - 3.0) - mu * lnJ + 0.5 * lam * lnJ * lnJ
    m2 = mu - lam * lnJ
    for i in range(3):
        for j in range(3):
            S[i, j] = mu * ((1.0 if i == j else 0.0) - Ci[i, j]) + lam * lnJ * Ci[i, j]
            if not tangent:
                continue
            for k in range(3):
                for l in range(3):
                    D[i, j, k, l] = lam * Ci[i, j] * Ci[k, l] + m2 * (Ci[i, k] * Ci[j, l] + Ci[i, l] * Ci[j, k])
    return W


def neohooke_numpy(F, params):
    lam, mu = params
    C = np.einsum("...ki,...kj->...ij", F, F)
    J = np.linalg.det(F)
    Ci = np.linalg.inv(C)
    lnJ = np.log(J)
    I = np.eye(3)
    W = 0.5 * mu * (np.trace(C, axis1=-2, axis2=-1) - 3) - mu * lnJ + 0.5 * lam * lnJ**2
    S = mu * (I - Ci) + (lam * lnJ)[..., None, None] * Ci
    m2 = (mu - lam * lnJ)[..., None, None, None, None]
    D = lam * np.einsum("...ij,...kl->...ijkl", Ci, Ci) + m2 * (
        np.einsum("...ik,...jl->...ijkl", Ci, Ci) + np.einsum("...il,...jk->...ijkl", Ci, Ci)
    )
    return W, S, D
