"""Sparse SPD solvers with a fixed sparsity pattern (symbolic work done once).

The condensed electrostatic matrix has the same pattern in every frame (the
reference mesh never changes), so the fill-reducing ordering and symbolic
factorisation are computed once and each frame only refactorises numerically.

* :class:`PardisoCholesky`: MKL Pardiso (through ``pypardiso``'s library
  loader) as a real SPD solver (``mtype = 2``): phase 11 once, phase 22 per
  frame, phase 33 with all right-hand sides at once.
* :class:`SuperLU`: scipy's ``splu`` with the column ordering kept, the
  portable fall-back.

Both take the upper triangle of the matrix as CSR (``indptr``, ``indices``)
once and new ``data`` per factorisation.
"""

from __future__ import annotations

import ctypes
import logging

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)

__all__ = ["PardisoCholesky", "SuperLU", "make_solver", "SOLVERS"]


class PardisoCholesky:
    """MKL Pardiso, real symmetric positive definite, pattern fixed at construction.

    Parameters
    ----------
    indptr, indices : CSR structure of the upper triangle (sorted columns,
        diagonal present), 0-based.
    """

    name = "pardiso"

    def __init__(self, indptr: np.ndarray, indices: np.ndarray):
        import pypardiso  # optional: MKL is a large dependency

        loader = pypardiso.PyPardisoSolver()
        self._lib = loader._mkl_pardiso
        self._mkl = loader.libmkl
        self.n = len(indptr) - 1
        self.ia = np.ascontiguousarray(indptr, dtype=np.int32)
        self.ja = np.ascontiguousarray(indices, dtype=np.int32)
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = np.zeros(64, dtype=np.int32)
        self.iparm[0] = 1  # user-supplied iparm
        self.iparm[1] = 3  # nested dissection (parallel METIS)
        self.iparm[9] = 8  # pivot perturbation 1e-8 (SPD: never used)
        self.iparm[34] = 1  # zero-based indexing
        self.iparm[17] = -1  # report factor non-zeros
        self._data = np.zeros(len(self.ja))
        self._factored = False
        self._analyse()

    def _threads(self) -> int:
        return int(self._mkl.MKL_Get_Max_Threads())

    def _analyse(self) -> None:
        """Phase 11 (ordering, symbolic factorisation) for the current MKL thread count.

        Pardiso's symbolic data belong to the thread count they were made with:
        factorising after the count changed (a solver built in the main process,
        then used inside a single-threaded batch episode) crashed the process,
        so :meth:`factorize` redoes this phase when the count differs.
        """
        self._analysed_threads = self._threads()
        self._call(11, self._data, np.zeros((self.n, 1), order="F"))

    def _call(self, phase: int, data: np.ndarray, b: np.ndarray) -> np.ndarray:
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        ip = ctypes.POINTER(ctypes.c_int32)
        dp = ctypes.POINTER(ctypes.c_double)
        i32 = ctypes.c_int32
        self._lib(
            self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ctypes.byref(i32(1)), ctypes.byref(i32(1)), ctypes.byref(i32(2)),
            ctypes.byref(i32(phase)), ctypes.byref(i32(self.n)),
            data.ctypes.data_as(dp), self.ia.ctypes.data_as(ip), self.ja.ctypes.data_as(ip),
            np.zeros(1, dtype=np.int32).ctypes.data_as(ip),
            ctypes.byref(i32(b.shape[1])), self.iparm.ctypes.data_as(ip), ctypes.byref(i32(0)),
            b.ctypes.data_as(dp), x.ctypes.data_as(dp), ctypes.byref(err),
        )
        if err.value != 0:
            raise np.linalg.LinAlgError(f"Pardiso phase {phase} failed with error {err.value}")
        return x

    @property
    def factor_nnz(self) -> int:
        """Non-zeros of the Cholesky factor (after phase 11)."""
        return int(self.iparm[17])

    def factorize(self, data: np.ndarray) -> None:
        """Numerical Cholesky factorisation of the matrix with these CSR values."""
        self._data = np.ascontiguousarray(data, dtype=float)
        if self._threads() != self._analysed_threads:
            self._call(-1, self._data, np.zeros((self.n, 1), order="F"))  # release, then analyse afresh
            self._analyse()
        self._call(22, self._data, np.zeros((self.n, 1), order="F"))
        self._factored = True

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve for all columns of ``b`` (n, k) at once."""
        if not self._factored:
            raise RuntimeError("factorize first")
        b2 = np.asfortranarray(b.reshape(self.n, -1), dtype=float)
        return self._call(33, self._data, b2).reshape(b.shape)

    def __del__(self) -> None:  # release MKL's memory
        try:
            if self._lib is not None:
                self._call(-1, self._data, np.zeros((self.n, 1), order="F"))
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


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
