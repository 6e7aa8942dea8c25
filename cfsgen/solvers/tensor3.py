"""Small 3 x 3 tensor helpers shared by the numba kernels."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cofactor"]


@njit(cache=True)
def cofactor(F):
    """cof F = J F^-T, from cross products of the columns of F (no inverse)."""
    cof = np.empty((3, 3))
    for J in range(3):
        J1 = (J + 1) % 3
        J2 = (J + 2) % 3
        cof[0, J] = F[1, J1] * F[2, J2] - F[2, J1] * F[1, J2]
        cof[1, J] = F[2, J1] * F[0, J2] - F[0, J1] * F[2, J2]
        cof[2, J] = F[0, J1] * F[1, J2] - F[1, J1] * F[0, J2]
    return cof
