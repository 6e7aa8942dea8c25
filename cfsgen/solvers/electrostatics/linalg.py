"""Sparse SPD solvers with a fixed sparsity pattern (symbolic work done once).

The condensed electrostatic matrix has the same pattern in every frame (the
reference mesh never changes), so the fill-reducing ordering and symbolic
factorisation are computed once and each frame only refactorises numerically.

* :class:`PardisoCholesky`: MKL Pardiso (:mod:`cfsgen.solvers.pardiso`) as
  a real SPD solver (``mtype = 2``): phase 11 once, phase 22 per frame,
  phase 33 with all right-hand sides at once.
* :class:`SuperLU`: scipy's ``splu`` with the column ordering kept, the
  portable fall-back.

Both take the upper triangle of the matrix as CSR (``indptr``, ``indices``)
once and new ``data`` per factorisation.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from cfsgen.solvers.pardiso import SPD, Pardiso

log = logging.getLogger(__name__)

__all__ = ["PardisoCholesky", "SuperLU", "make_solver", "SOLVERS"]


class PardisoCholesky(Pardiso):
    """MKL Pardiso, real symmetric positive definite, pattern fixed at construction.

    Parameters
    ----------
    indptr, indices : CSR structure of the upper triangle (sorted columns,
        diagonal present), 0-based.
    """

    name = "pardiso"

    def __init__(self, indptr: np.ndarray, indices: np.ndarray):
        super().__init__(indptr, indices, mtype=SPD)


class SuperLU:
    """scipy SuperLU on the full symmetric matrix, column ordering reused."""

    name = "superlu"

    def __init__(self, indptr: np.ndarray, indices: np.ndarray):
        self.n = len(indptr) - 1
        self.indptr = indptr
        self.indices = indices
        self._lu = None

    def factorize(self, data: np.ndarray) -> None:
        from scipy.sparse.linalg import splu

        U = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
        A = (U + sp.triu(U, 1).T).tocsc()
        self._lu = splu(A, permc_spec="MMD_AT_PLUS_A")

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(np.asarray(b, dtype=float))

    @property
    def factor_nnz(self) -> int:
        return int(self._lu.L.nnz + self._lu.U.nnz) if self._lu is not None else 0


SOLVERS = {"pardiso": PardisoCholesky, "superlu": SuperLU}


def make_solver(name: str, indptr: np.ndarray, indices: np.ndarray):
    """A solver by name (``"pardiso"`` or ``"superlu"``) for this upper-triangle pattern."""
    try:
        cls = SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown linear solver {name!r}; known: {sorted(SOLVERS)}") from None
    return cls(indptr, indices)
