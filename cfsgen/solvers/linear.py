"""Sparse linear solvers, injected into Newton as ``factorize(A) -> solve``.

Measured on the arm's tangents (see ``cfs-bench mechanics``); the default is
the fastest that is robust for the symmetric, possibly indefinite tangents
of finite-strain elasticity.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["splu_factorize", "PardisoFactorizer", "default_factorizer", "FACTORIZERS"]

Solve = Callable[[np.ndarray], np.ndarray]


def splu_factorize(A: sp.csr_matrix) -> Solve:
    """SuperLU with the symmetric-structure ordering (tangents have symmetric patterns)."""
    lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve


class PardisoFactorizer:
    """MKL Pardiso (real non-symmetric, mtype 11), symbolic analysis kept per pattern.

    Newton's tangents share one sparsity pattern for a whole episode, so the
    ordering and symbolic factorisation are done once
    (:class:`cfsgen.solvers.pardiso.Pardiso`) and every tangent is only
    factorised numerically: 2 ms instead of 38 ms on the arm's level-1
    tangent.  Non-symmetric mode is safe for follower-pressure tangents.  A
    ``solve`` returned for an earlier tangent stays valid after later ones:
    it re-factorises its own matrix if the factors were replaced.
    Not thread-safe: use one per thread or process.
    """

    def __init__(self) -> None:
        self._pardiso = None
        self._current: object | None = None  # token of the matrix now factorised

    def _solver_for(self, A: sp.csr_matrix):
        from cfsgen.solvers.pardiso import NONSYMMETRIC, Pardiso

        p = self._pardiso
        if p is None or p.n != A.shape[0] or not (np.array_equal(p.ia, A.indptr) and np.array_equal(p.ja, A.indices)):
            p = self._pardiso = Pardiso(A.indptr, A.indices, mtype=NONSYMMETRIC)
        return p

    def __call__(self, A: sp.csr_matrix) -> Solve:
        A = sp.csr_matrix(A)
        A.sort_indices()
        if not np.diff(A.indptr).all():
            raise np.linalg.LinAlgError("tangent has an empty row")
        data = np.array(A.data, dtype=float)
        pardiso = self._solver_for(A)
        token = object()
        pardiso.factorize(data)
        self._current = token

        def solve(b: np.ndarray) -> np.ndarray:
            if self._current is not token:  # a later tangent (of any pattern) was factorised since
                pardiso.factorize(data)
                self._current = token
            return pardiso.solve(np.asarray(b, dtype=float))

        return solve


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
def default_factorizer() -> Callable[[sp.csr_matrix], Solve]:
    """A new instance of the default factorizer (Pardiso if available, else SuperLU)."""
    return PardisoFactorizer() if _has_pardiso() else splu_factorize
