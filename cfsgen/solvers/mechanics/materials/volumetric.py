"""Pure volumetric energy U(J) = bulk / 2 (J - 1)^2: the penalty part of a split law.

Laws written as W = W_iso(isochoric stretches) + U(J) (the Ogden law here)
can integrate the two parts with different quadrature rules (selective
reduced integration, see :mod:`cfsgen.solvers.mechanics`).  This module is
the U(J) part on its own, in the point-kernel convention of
:mod:`cfsgen.solvers.mechanics.materials`; params = [bulk] (Pa).

With p = U'(J) = bulk (J - 1), dJ/dC = J/2 C^-1 and
dC^-1_ij/dC_kl = -1/2 (C^-1_ik C^-1_jl + C^-1_il C^-1_jk):

    S = 2 dU/dC = p J C^-1,
    D = 2 dS/dC = J (p + J U''(J)) C^-1 (x) C^-1 - p J (C^-1_ik C^-1_jl + C^-1_il C^-1_jk)
      = bulk J (2 J - 1) C^-1 (x) C^-1 - bulk J (J - 1) (C^-1_ik C^-1_jl + C^-1_il C^-1_jk).

At F = I this is D = bulk I (x) I: pure bulk stiffness, no shear.  It is the
volumetric block of the Ogden kernel (cfsgen/solvers/mechanics/materials/ogden.py),
written in tensor form instead of principal stretches.

The numba kernel builds C^-1 = cof(F)^T cof(F) / J^2 from cofactors (no
inverse, no eigen-decomposition); the numpy twin uses ``np.linalg.inv`` and
``np.linalg.det``, so the two share only the closed form above.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cfsgen.solvers.core.tensor3 import cofactor

__all__ = ["volumetric", "volumetric_numpy"]


@njit(cache=True)
def volumetric(F, params, S, D, tangent):
    bulk = params[0]
    cof = cofactor(F)  # cof F = J F^-T
    J = F[0, 0] * cof[0, 0] + F[0, 1] * cof[0, 1] + F[0, 2] * cof[0, 2]
    if not (J > 0.0):
        return np.inf
    Ci = np.empty((3, 3))  # C^-1 = F^-1 F^-T = cof^T cof / J^2
    for i in range(3):
        for j in range(3):
            Ci[i, j] = (cof[0, i] * cof[0, j] + cof[1, i] * cof[1, j] + cof[2, i] * cof[2, j]) / (J * J)
    a = bulk * J * (2.0 * J - 1.0)
    b = bulk * J * (J - 1.0)  # p J
    for i in range(3):
        for j in range(3):
            S[i, j] = b * Ci[i, j]
            if not tangent:
                continue
            for k in range(3):
                for l in range(3):
                    D[i, j, k, l] = a * Ci[i, j] * Ci[k, l] - b * (Ci[i, k] * Ci[j, l] + Ci[i, l] * Ci[j, k])
    return 0.5 * bulk * (J - 1.0) * (J - 1.0)


def volumetric_numpy(F, params):
    """Vectorised numpy twin: F (..., 3, 3) -> (W, S, D); W = inf where det F <= 0."""
    F = np.asarray(F, dtype=float)
    bulk = float(np.asarray(params, dtype=float)[0])
    J = np.linalg.det(F)
    bad = ~(J > 0.0)
    # keep inverted points finite (their W is inf, which is all the caller reads)
    Fs = np.where(bad[..., None, None], np.eye(3), F)
    Js = np.where(bad, 1.0, J)
    Ci = np.linalg.inv(np.einsum("...ki,...kj->...ij", Fs, Fs))
    p = bulk * (Js - 1.0)  # U'(J)
    pJ = (p * Js)[..., None, None]
    S = pJ * Ci
    CC = np.einsum("...ij,...kl->...ijkl", Ci, Ci)
    sym = np.einsum("...ik,...jl->...ijkl", Ci, Ci) + np.einsum("...il,...jk->...ijkl", Ci, Ci)
    D = (Js * (p + Js * bulk))[..., None, None, None, None] * CC - pJ[..., None, None] * sym
    W = np.where(bad, np.inf, 0.5 * bulk * (Js - 1.0) ** 2)
    return W, S, D
