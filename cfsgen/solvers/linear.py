"""Sparse linear solvers, injected into Newton as ``factorize(A) -> solve``.

Measured on the arm's tangents (see ``cfs-bench mechanics``); the default is
the fastest that is robust for the symmetric, possibly indefinite tangents
of finite-strain elasticity.
"""

from __future__ import annotations

import logging
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["splu_factorize", "PardisoFactorizer", "default_factorizer", "FACTORIZERS"]

log = logging.getLogger(__name__)

Solve = Callable[[np.ndarray], np.ndarray]


def splu_factorize(A: sp.csr_matrix) -> Solve:
    """SuperLU with the symmetric-structure ordering (tangents have symmetric patterns)."""
    lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve


class PardisoFactorizer:
    """MKL Pardiso, symbolic analysis kept per pattern.

    Real non-symmetric (mtype 11) by default, safe for follower-pressure
    tangents.  With ``symmetric=True`` the caller declares its matrices
    symmetric (the physics makes them so: hyperelastic laws under dead or
    prescribed loads); the first matrix of each pattern is checked, and
    only its upper triangle is factorised, as symmetric indefinite (mtype
    -2, Bunch-Kaufman, tangents near a limit point need not be definite).
    A declaration the check refutes falls back to mtype 11 with a warning.

    Newton's tangents share one sparsity pattern for a whole episode, so the
    ordering and symbolic factorisation are done once
    (:class:`cfsgen.solvers.pardiso.Pardiso`) and every tangent is only
    factorised numerically: 2 ms instead of 38 ms on the arm's level-1
    tangent.  A ``solve`` returned for an earlier tangent stays valid after later ones:
    it re-factorises its own matrix if the factors were replaced.
    Not thread-safe: use one per thread or process.
    """

    def __init__(self, symmetric: bool = False) -> None:
        self.symmetric = symmetric
        self._pardiso = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None  # (indptr, indices) of the last A
        self._upper: np.ndarray | None = None  # A.data[_upper] is the upper triangle (symmetric mode)
        self._current: object | None = None  # token of the matrix now factorised

    def _solver_for(self, A: sp.csr_matrix):
        from cfsgen.solvers.pardiso import NONSYMMETRIC, SYMMETRIC_INDEFINITE, Pardiso

        pat = self._pattern
        if self._pardiso is None or not (pat[0].shape == A.indptr.shape and np.array_equal(pat[0], A.indptr)
                                         and np.array_equal(pat[1], A.indices)):
            self._pattern = (A.indptr.copy(), A.indices.copy())
            self._upper = None
            if self.symmetric and _is_symmetric(A):
                rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
                self._upper = A.indices >= rows
                U = sp.csr_matrix((A.data[self._upper], A.indices[self._upper], np.r_[0, np.cumsum(
                    np.bincount(rows[self._upper], minlength=A.shape[0]))]), shape=A.shape)
                self._pardiso = Pardiso(U.indptr, U.indices, mtype=SYMMETRIC_INDEFINITE)
            else:
                if self.symmetric:
                    log.warning("tangent declared symmetric is not (checked on the first matrix of its pattern): "
                                "factorising it as non-symmetric")
                self._pardiso = Pardiso(A.indptr, A.indices, mtype=NONSYMMETRIC)
        return self._pardiso

    def __call__(self, A: sp.csr_matrix) -> Solve:
        A = sp.csr_matrix(A)
        A.sort_indices()
        if not np.diff(A.indptr).all():
            raise np.linalg.LinAlgError("tangent has an empty row")
        pardiso = self._solver_for(A)
        data = np.array(A.data if self._upper is None else A.data[self._upper], dtype=float)
        token = object()
        pardiso.factorize(data)
        self._current = token

        def solve(b: np.ndarray) -> np.ndarray:
            if self._current is not token:  # a later tangent (of any pattern) was factorised since
                pardiso.factorize(data)
                self._current = token
            return pardiso.solve(np.asarray(b, dtype=float))

        return solve


def _is_symmetric(A: sp.csr_matrix, rtol: float = 1e-12) -> bool:
    """Whether ``A`` equals its transpose to ``rtol`` of its largest entry (values and pattern)."""
    scale = abs(A).max() if A.nnz else 0.0
    return bool(abs(A - A.T).max() <= rtol * scale) if A.nnz else True


def _has_pardiso() -> bool:
    try:
        import pypardiso  # noqa: F401
    except Exception:  # ImportError, or MKL failing to load
        return False
    return True


# name -> zero-argument constructor of a factorizer
FACTORIZERS: dict[str, Callable[[], Callable[[sp.csr_matrix], Solve]]] = {
    "splu": lambda: splu_factorize,
    "pardiso": PardisoFactorizer,
}

# Pardiso factorises the arm's level-1 tangent (2,928 unknowns) numerically in
# 2 ms once analysed, against 24 ms for SuperLU (measured); SuperLU is the fallback.
def default_factorizer(symmetric: bool = False) -> Callable[[sp.csr_matrix], Solve]:
    """A new instance of the default factorizer (Pardiso if available, else SuperLU).

    ``symmetric``: the caller's matrices are symmetric (checked on the first
    matrix of each pattern): Pardiso then factorises their upper triangle as
    symmetric indefinite (Bunch-Kaufman), which took 2.9 instead of 4.8 ms
    per factorisation and solve on the arm's level-1 tangent (1,428
    unknowns; measured on a loaded machine).
    """
    return PardisoFactorizer(symmetric=symmetric) if _has_pardiso() else splu_factorize
