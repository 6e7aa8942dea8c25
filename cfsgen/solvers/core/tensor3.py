"""Small 3 x 3 tensor helpers shared by the numba kernels."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cofactor", "det", "eigh_sym3"]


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


@njit(cache=True, inline="always")
def det(F):
    """det F by the rule of Sarrus (inlined into the calling kernel).

    For the kernels' 3 x 3 matrices instead of ``np.linalg.det``, which numba
    implements with LAPACK's LU (a copy to Fortran order, a finiteness check
    and a library call per quadrature point), slower to compile and to run
    (BENCHMARKS.md, "The two-thread loss found", paragraph "Mechanics kernel").
    """
    return (F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
            - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
            + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]))


#: Jacobi sweeps :func:`eigh_sym3` allows; convergence is quadratic once the
#: off-diagonal entries are small, and 3 x 3 matrices need 4-6 sweeps.
_JACOBI_SWEEPS = 32


@njit(cache=True)
def eigh_sym3(A):
    """Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 3 x 3 matrix: ``(c, N)``.

    Cyclic-by-row Jacobi rotations (Golub and Van Loan, Matrix Computations,
    4th ed., sec. 8.5; the entries updated as in Rutishauser's form), for the point
    kernels instead of ``np.linalg.eigh``, which numba runs as a LAPACK
    call per quadrature point: a copy to Fortran order, a workspace and the
    call cost more than the Ogden law around it (BENCHMARKS.md, "Mechanics
    near its limit", the Ogden kernel).  Only the upper triangle of ``A`` is
    read.  An off-diagonal entry is set to zero once it no longer changes
    either diagonal entry it couples at a hundredth of its size (the
    criterion of Numerical Recipes' ``jacobi``), so the eigenvalues are
    exact to rounding relative to the matrix, and Jacobi's eigenvectors are
    orthonormal to rounding also for repeated eigenvalues.
    """
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(i, 3):
            M[i, j] = A[i, j]
            M[j, i] = A[i, j]
    V = np.eye(3)
    for _ in range(_JACOBI_SWEEPS):
        if M[0, 1] == 0.0 and M[0, 2] == 0.0 and M[1, 2] == 0.0:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = M[p, q]
            if apq == 0.0:
                continue
            g = 100.0 * abs(apq)
            if abs(M[p, p]) + g == abs(M[p, p]) and abs(M[q, q]) + g == abs(M[q, q]):
                M[p, q] = 0.0
                M[q, p] = 0.0
                continue
            theta = (M[q, q] - M[p, p]) / (2.0 * apq)
            t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
            if theta < 0.0:
                t = -t
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            tau = s / (1.0 + c)
            M[p, p] -= t * apq
            M[q, q] += t * apq
            M[p, q] = 0.0
            M[q, p] = 0.0
            r = 3 - p - q  # the third index
            g_ = M[r, p]
            h_ = M[r, q]
            M[r, p] = g_ - s * (h_ + g_ * tau)
            M[p, r] = M[r, p]
            M[r, q] = h_ + s * (g_ - h_ * tau)
            M[q, r] = M[r, q]
            for k in range(3):
                g_ = V[k, p]
                h_ = V[k, q]
                V[k, p] = g_ - s * (h_ + g_ * tau)
                V[k, q] = h_ + s * (g_ - h_ * tau)
    # ascending order, columns of V with them (three compare-and-swaps)
    c = np.array([M[0, 0], M[1, 1], M[2, 2]])
    for a, b in ((0, 1), (1, 2), (0, 1)):
        if c[b] < c[a]:
            c[a], c[b] = c[b], c[a]
            for k in range(3):
                V[k, a], V[k, b] = V[k, b], V[k, a]
    return c, V
