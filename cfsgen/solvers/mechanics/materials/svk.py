"""St Venant-Kirchhoff: Hooke's law between Green-Lagrange strain and 2nd Piola-Kirchhoff stress.

W = lambda/2 tr(E)^2 + mu tr(E^2),  S = lambda tr(E) I + 2 mu E,
D = lambda I (x) I + 2 mu I_sym.  params = [lambda, mu] in Pa.
This is the paper's Eq. 3 with geometric nonlinearity (docs/scenes.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def svk(F, params, S, D, tangent):
    lam = params[0]
    mu = params[1]
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            c = 0.0
            for k in range(3):
                c += F[k, i] * F[k, j]
            E[i, j] = 0.5 * (c - (1.0 if i == j else 0.0))
    tr = E[0, 0] + E[1, 1] + E[2, 2]
    W = 0.5 * lam * tr * tr
    for i in range(3):
        for j in range(3):
            W += mu * E[i, j] * E[i, j]
            S[i, j] = 2.0 * mu * E[i, j] + (lam * tr if i == j else 0.0)
            if not tangent:
                continue
            for k in range(3):
                for l in range(3):
                    D[i, j, k, l] = (lam if (i == j and k == l) else 0.0) + mu * (
                        (1.0 if (i == k and j == l) else 0.0) + (1.0 if (i == l and j == k) else 0.0)
                    )
    return W


def svk_numpy(F, params):
    lam, mu = params
    I = np.eye(3)
    E = 0.5 * (np.einsum("...ki,...kj->...ij", F, F) - I)
    tr = np.trace(E, axis1=-2, axis2=-1)
    W = 0.5 * lam * tr**2 + mu * np.einsum("...ij,...ij->...", E, E)
    S = lam * tr[..., None, None] * I + 2 * mu * E
    D0 = lam * np.einsum("ij,kl->ijkl", I, I) + mu * (np.einsum("ik,jl->ijkl", I, I) + np.einsum("il,jk->ijkl", I, I))
    D = np.broadcast_to(D0, F.shape[:-2] + (3, 3, 3, 3)).copy()
    return W, S, D
