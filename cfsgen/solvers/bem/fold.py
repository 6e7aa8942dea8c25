"""The collocation matrix of every symmetry class, for rectangular or flat quadrilateral panels.

One kernel for both panel kinds of the boundary element solver: the
axis-aligned rectangles of the rest state (:mod:`.rectangle`) and the flat
quadrilaterals of a deformed body (:mod:`.polygon`).  A panel is one row of
a (n, 12) array: ``lo (3), hi (3), normal axis, 0 ...`` for a rectangle
(:func:`rectangle_rows`), its four corners for a quadrilateral
(:func:`quad_rows`).
"""

from __future__ import annotations

import numba
import numpy as np

from cfsgen.solvers.bem.polygon import quad_pair
from cfsgen.solvers.bem.rectangle import FAR, panel_pair

__all__ = ["RECTANGLE", "QUAD", "rectangle_rows", "quad_rows", "folded_system"]

RECTANGLE = 0
QUAD = 1


def rectangle_rows(lo: np.ndarray, hi: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(n, 12) rows of axis-aligned rectangles ``lo..hi`` with normal ``axis``."""
    rows = np.zeros((len(axis), 12))
    rows[:, 0:3], rows[:, 3:6], rows[:, 6] = lo, hi, axis
    return rows


def quad_rows(quads: np.ndarray) -> np.ndarray:
    """(n, 12) rows of flat quadrilaterals ``quads`` (n, 4, 3)."""
    return np.ascontiguousarray(quads, dtype=float).reshape(len(quads), 12)


@numba.njit(cache=True, inline="always")
def _panel(x, nv, row, kind, far):
    if kind == RECTANGLE:
        return panel_pair(x, nv, row[0:3], row[3:6], int(row[6]), far)
    return quad_pair(x, nv, row.reshape((4, 3)), far)


@numba.njit(cache=True, parallel=True)
def folded_system(targets, normals, panels, kind, perm, chi, row_kind, coef, e_rows, far=FAR):
    """The collocation matrix of every symmetry class, assembled on the fundamental panels.

    ``panels``: (n, 12) rows of every panel (:func:`rectangle_rows` with
    ``kind = RECTANGLE``, :func:`quad_rows` with ``kind = QUAD``).  The
    panels form orbits under a group of reflections: ``perm[g, j]`` is the
    index (into ``panels``) of the image under element ``g`` of fundamental
    panel ``j``; ``targets``, ``normals``, ``row_kind``, ``coef`` belong to
    the fundamental panels.  For a charge that transforms as ``s(g j) =
    chi[c, g] s(j)`` the rows of class ``c`` are

        A[c, i, j] = sum over g of chi[c, g] * (I[i, g j] / (4 pi)       if row_kind[i] == 0
                                                delta + coef[i] Dn[i, g j] / (4 pi)   if 1)

    (``I``, ``Dn``: the panel's potential integral and normal-field integral
    at target ``i``, :func:`.rectangle.panel_pair` or
    :func:`.polygon.quad_pair`; the delta only for ``g j == i``).
    ``E[c, r, j]`` is the same fold of ``Dn`` for the targets ``e_rows``
    (indices into the fundamental panels).  With the trivial group (``perm``
    one row, the identity; ``chi = [[1]]``) this is the plain collocation
    matrix.
    """
    n = targets.shape[0]
    n_g = perm.shape[0]
    n_c = chi.shape[0]
    A = np.zeros((n_c, n, n))
    E = np.zeros((n_c, e_rows.shape[0], n))
    slot = np.full(n, -1)
    for r in range(e_rows.shape[0]):
        slot[e_rows[r]] = r
    f = 1.0 / (4.0 * np.pi)
    for i in numba.prange(n):
        for j in range(n):
            for g in range(n_g):
                val, dn = _panel(targets[i], normals[i], panels[perm[g, j]], kind, far)
                a = val * f if row_kind[i] == 0 else coef[i] * dn * f
                for c in range(n_c):
                    A[c, i, j] += chi[c, g] * a
                if slot[i] >= 0:
                    for c in range(n_c):
                        E[c, slot[i], j] += chi[c, g] * dn
        if row_kind[i] == 1:
            for c in range(n_c):
                A[c, i, i] += 1.0
    return A, E
