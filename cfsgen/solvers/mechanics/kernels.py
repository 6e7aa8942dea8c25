"""Numba kernels of total-Lagrangian finite-strain elasticity, with numpy twins.

Every kernel is a pure array function following the axis convention of
:mod:`cfsgen.solvers.core.fem` (the numba part, suffix ``_cells``, fills the rows
of one range of cells in outputs its caller allocated); each has a
plain-numpy twin (suffix ``_numpy``) that the tests compare it with.  Signs: the residual is internal minus external
force, r = f_int(u) - f_ext(u), N; tangents are dr/du, N/m.

Element matrices are computed cell by cell, ranges of cells in parallel
(:mod:`cfsgen.solvers.core.cellwise`), and scattered into a fixed CSR pattern in
a separate serial pass (no write races, no locks).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cfsgen.solvers.core import cellwise
from cfsgen.solvers.core.blas import single_threaded_blas
from cfsgen.solvers.core.tensor3 import cofactor, det

__all__ = [
    "element_forces",
    "element_forces_cells",
    "run_element_forces",
    "element_forces_numpy",
    "scatter_matrix",
    "scatter_vector",
    "pressure_forces",
    "pressure_forces_cells",
    "pressure_forces_numpy",
]


@njit(cache=True)
def _gather(u, conn_e):
    ue = np.empty((conn_e.shape[0], 3))
    for a in range(conn_e.shape[0]):
        for i in range(3):
            ue[a, i] = u[3 * conn_e[a] + i]
    return ue


@njit(cache=True)
def _deformation_gradient(ue, dN):
    F = np.eye(3)
    for a in range(ue.shape[0]):
        for i in range(3):
            for J in range(3):
                F[i, J] += ue[a, i] * dN[a, J]
    return F


# Not cached on disk: the material law is a dispatcher argument, and numba's
# cache index pickles the argument types, which fails ("underlying object has
# vanished") when the index holds an overload for a law this process never
# imported (seen with two processes using different laws).  The solver calls
# the per-law specialisations of cfsgen.solvers.mechanics.law_kernels instead, which
# are cached (a new process does not compile them again: BENCHMARKS.md, "Linear solvers").
# Serial over a cell range, run in parallel by cfsgen.solvers.core.cellwise (why
# not prange: that module's docstring).  error_model="numpy" keeps what the
# prange body had: a division by zero gives inf, not an exception.
@njit(nogil=True, error_model="numpy", cache=False)
def element_forces_cells(u, conn, dNdX, w, law, params, want_tangent, first, stop, re, Ke, energy, min_J):
    """Internal forces, tangents and energy of the cells ``first`` to ``stop - 1``, into the given outputs.

    The quadrature loop is kept in one function (longer than our usual 80
    lines) on purpose: it is the mechanics' hot kernel, and each step of it
    has its counterpart in :func:`element_forces_numpy`, the twin the tests
    compare it with.  Arguments and outputs are those of
    :func:`element_forces`; ``re``, ``energy`` (zeroed) and ``min_J`` are
    written in rows ``first:stop``, ``Ke`` (zeroed) too if ``want_tangent``.
    """
    n_qp = w.shape[1]
    n_a = conn.shape[1]  # nodes per cell: 27 (hexahedra) or 10 (tetrahedra)
    for e in range(first, stop):
        ue = _gather(u, conn[e])
        S = np.empty((3, 3))
        P = np.empty((3, 3))
        D = np.empty((3, 3, 3, 3))
        A = np.empty((3, 3, 3, 3))
        X = np.empty((3 * n_qp, 9 * n_a)) if want_tangent else np.empty((1, 1))
        Y = np.empty((n_a, 3 * n_qp)) if want_tangent else np.empty((1, 1))
        jmin = np.inf
        for q in range(n_qp):
            dN = dNdX[e, q]
            F = _deformation_gradient(ue, dN)
            J = det(F)
            jmin = min(jmin, J)
            W = law(F, params, S, D, want_tangent)
            wq = w[e, q]
            energy[e] += W * wq
            for i in range(3):  # P = F S, written out: numba's @ is a BLAS call per point
                for K in range(3):
                    P[i, K] = F[i, 0] * S[0, K] + F[i, 1] * S[1, K] + F[i, 2] * S[2, K]
            for a in range(n_a):
                for i in range(3):
                    s = 0.0
                    for K in range(3):
                        s += P[i, K] * dN[a, K]
                    re[e, 3 * a + i] += wq * s
            if not want_tangent:
                continue
            # A_iJkL = d P_iJ / d F_kL = delta_ik S_JL + F_iI D_IJML F_kM
            FD = np.zeros((3, 3, 3, 3))  # FD[i, J, M, L] = F_iI D_IJML
            for i in range(3):
                for I in range(3):
                    f = F[i, I]
                    for J in range(3):
                        for M in range(3):
                            for L in range(3):
                                FD[i, J, M, L] += f * D[I, J, M, L]
            for i in range(3):
                for J in range(3):
                    for k in range(3):
                        for L in range(3):
                            s = S[J, L] if i == k else 0.0
                            for M in range(3):
                                s += FD[i, J, M, L] * F[k, M]
                            A[i, J, k, L] = s * wq
            # B_q[a, i, k, L] = dN_aJ A_iJkL, then K[a i, b k] = sum over the
            # points q and L of B_q[a, i, k, L] dN_q[b, L]: one matrix product
            # per cell, K^T = Y X with Y[b, (q, L)] = dN_q[b, L] and X[(q, L),
            # (a, i, k)] = B_q[a, i, k, L], gathered here point by point and
            # multiplied after the loop by BLAS, where the sum written out as
            # loops ran at a fraction of the machine's speed (BENCHMARKS.md,
            # "Mechanics near its limit").
            for L in range(3):
                row = 3 * q + L
                for a in range(n_a):
                    d0 = dN[a, 0]
                    d1 = dN[a, 1]
                    d2 = dN[a, 2]
                    Y[a, row] = dN[a, L]
                    for i in range(3):
                        for k in range(3):
                            X[row, 9 * a + 3 * i + k] = d0 * A[i, 0, k, L] + d1 * A[i, 1, k, L] + d2 * A[i, 2, k, L]
        if want_tangent:
            R = Y @ X  # R[b, (a, i, k)] = K[3 a + i, 3 b + k]
            # A has major symmetry (hyperelasticity), so K is symmetric: the
            # upper block triangle is taken and mirrored.
            for a in range(n_a):
                for i in range(3):
                    for b in range(a, n_a):
                        for k in range(3):
                            Ke[e, 3 * a + i, 3 * b + k] = R[b, 9 * a + 3 * i + k]
            for a in range(n_a):
                for b in range(a + 1, n_a):
                    for i in range(3):
                        for k in range(3):
                            Ke[e, 3 * b + k, 3 * a + i] = Ke[e, 3 * a + i, 3 * b + k]
            # diagonal blocks: mirror their lower halves from the upper ones
            for a in range(n_a):
                for i in range(3):
                    for k in range(i + 1, 3):
                        v = 0.5 * (Ke[e, 3 * a + i, 3 * a + k] + Ke[e, 3 * a + k, 3 * a + i])
                        Ke[e, 3 * a + i, 3 * a + k] = v
                        Ke[e, 3 * a + k, 3 * a + i] = v
        min_J[e] = jmin
        if jmin <= 0.0:
            energy[e] = np.inf


def element_forces(u, conn, dNdX, w, law, params, want_tangent):
    """Internal forces, tangents and energy of every cell (the cells in parallel: :mod:`cfsgen.solvers.core.cellwise`).

    Parameters
    ----------
    u : (n_dofs,) displacement, m.
    conn, dNdX, w : reference-field data (see :mod:`cfsgen.solvers.core.fem`).
    law : numba point kernel of the material (see :mod:`cfsgen.solvers.mechanics.materials`).
    params : material parameter vector.
    want_tangent : also compute the cell tangents.

    Returns
    -------
    re : (n_cells, 3 n_a) cell internal forces, N (n_a nodes per cell: 27 or 10).
    Ke : (n_cells, 3 n_a, 3 n_a) cell tangents d re / d u, N/m (zeros if not wanted).
    energy : (n_cells,) stored energy, J (inf where a point inverted).
    min_J : (n_cells,) smallest det F over the cell's quadrature points.
    """
    return run_element_forces(element_forces_cells, (u, conn, dNdX, w, law, params, want_tangent), conn.shape, want_tangent)


def run_element_forces(cells, args, conn_shape, want_tangent):
    """Allocate the outputs of :func:`element_forces` and fill them with the cell kernel
    ``cells(*args, first, stop, re, Ke, energy, min_J)`` (:func:`cfsgen.solvers.core.cellwise.fill`);
    ``conn_shape`` is (n_cells, nodes per cell)."""
    n_cells, n_loc = conn_shape[0], 3 * conn_shape[1]
    Ke = np.zeros((n_cells, n_loc, n_loc)) if want_tangent else np.zeros((1, n_loc, n_loc))
    outputs = (np.zeros((n_cells, n_loc)), Ke, np.zeros(n_cells), np.empty(n_cells))
    if not want_tangent:
        return cellwise.fill(cells, args, n_cells, outputs)
    # The tangent's per-cell matrix product is a BLAS call from inside the cell threads: a threaded
    # BLAS would wake its own pool for every cell, on cores the cell threads already use (measured:
    # the arm's mechanics 10x slower at two threads than at one).  The cells are the parallelism.
    with single_threaded_blas():
        return cellwise.fill(cells, args, n_cells, outputs)


def element_forces_numpy(u, conn, dNdX, w, law_numpy, params, want_tangent=True):
    """Plain-numpy twin of :func:`element_forces` (same arguments and returns)."""
    ue = u.reshape(-1, 3)[conn]  # (e, a, i)
    F = np.eye(3) + np.einsum("eai,eqaJ->eqiJ", ue, dNdX)
    J = np.linalg.det(F)
    W, S, D = law_numpy(F, params)
    P = F @ S
    n_loc = 3 * conn.shape[1]
    re = np.einsum("eqiK,eqaK,eq->eai", P, dNdX, w).reshape(-1, n_loc)
    energy = np.einsum("eq,eq->e", W, w)
    min_J = J.min(axis=1)
    energy[min_J <= 0] = np.inf
    Ke = np.zeros((conn.shape[0], n_loc, n_loc))
    if want_tangent:
        A = np.einsum("ik,eqJL->eqiJkL", np.eye(3), S) + np.einsum("eqiI,eqIJML,eqkM->eqiJkL", F, D, F)
        Ke = np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk", dNdX, A, dNdX, w).reshape(-1, n_loc, n_loc)
    return re, Ke, energy, min_J


@njit(cache=True)
def scatter_matrix(Ke, scatter, data):
    """data[scatter[e, p, q]] += Ke[e, p, q] for all kept entries (scatter >= 0).

    Accumulates into ``data`` (the caller zeroes it), so cell and facet
    matrices can be added into one pattern."""
    n_cells, n, m = scatter.shape
    for e in range(n_cells):
        for p in range(n):
            for q in range(m):
                s = scatter[e, p, q]
                if s >= 0:
                    data[s] += Ke[e, p, q]


@njit(cache=True)
def scatter_vector(re, rows, out):
    """out[rows[e, p]] += re[e, p] for rows >= 0 (out is zeroed first)."""
    out[:] = 0.0
    n_cells, n = rows.shape
    for e in range(n_cells):
        for p in range(n):
            r = rows[e, p]
            if r >= 0:
                out[r] += re[e, p]


@njit(nogil=True, error_model="numpy", cache=True)
def pressure_forces_cells(x, conn, N, dNdX, normal, w, want_tangent, first, stop, g, H, vol):
    """:func:`pressure_forces` of the facets ``first`` to ``stop - 1``, into rows of the given (zeroed) outputs."""
    n_qp = w.shape[1]
    n_a = conn.shape[1]
    for f in range(first, stop):
        xe = _gather(x, conn[f])
        for q in range(n_qp):
            dN = dNdX[f, q]
            F = np.zeros((3, 3))
            xq = np.zeros(3)
            for a in range(n_a):
                for i in range(3):
                    xq[i] += N[f, q, a] * xe[a, i]
                    for J in range(3):
                        F[i, J] += xe[a, i] * dN[a, J]
            nda = cofactor(F) @ normal[f, q]
            wq = w[f, q]
            vol[f] += wq * (xq[0] * nda[0] + xq[1] * nda[1] + xq[2] * nda[2]) / 3.0
            for a in range(n_a):
                for i in range(3):
                    g[f, 3 * a + i] += wq * N[f, q, a] * nda[i]
            if not want_tangent:
                continue
            # d(cof F)_iJ/dF_kL = eps_ikm eps_JLn F_mn, so
            # d(nda)_i/dx_bk = eps_ikm (F t)_m with t = N x grad N_b (reference).
            nr = normal[f, q]
            for b in range(n_a):
                t0 = nr[1] * dN[b, 2] - nr[2] * dN[b, 1]
                t1 = nr[2] * dN[b, 0] - nr[0] * dN[b, 2]
                t2 = nr[0] * dN[b, 1] - nr[1] * dN[b, 0]
                m0 = F[0, 0] * t0 + F[0, 1] * t1 + F[0, 2] * t2
                m1 = F[1, 0] * t0 + F[1, 1] * t1 + F[1, 2] * t2
                m2 = F[2, 0] * t0 + F[2, 1] * t1 + F[2, 2] * t2
                for a in range(n_a):
                    c = wq * N[f, q, a]
                    H[f, 3 * a + 0, 3 * b + 1] += c * m2
                    H[f, 3 * a + 0, 3 * b + 2] -= c * m1
                    H[f, 3 * a + 1, 3 * b + 0] -= c * m2
                    H[f, 3 * a + 1, 3 * b + 2] += c * m0
                    H[f, 3 * a + 2, 3 * b + 0] += c * m1
                    H[f, 3 * a + 2, 3 * b + 1] -= c * m0


def pressure_forces(x, conn, N, dNdX, normal, w, want_tangent):
    """Deformed-area vectors of a facet set: the follower-pressure kernel.

    Parameters
    ----------
    x : (n_dofs,) current node positions X + u, m.
    conn, N, dNdX, normal, w : facet-field data (see :class:`cfsgen.solvers.core.fem.FacetField`).

    Returns, per facet,
    g : (n_facets, 3 n_a), g_{a i} = int N_a (cof F N)_i dA, m^2: the derivative
        of V = 1/3 int x . n da over the deformed facets with respect to the
        nodal positions;
    H : (n_facets, 3 n_a, 3 n_a) d g / d x, m (zeros if not wanted);
    vol : (n_facets,) 1/3 int x . n da, m^3.

    ``normal`` is the outward normal of the solid.  A cavity bounded by these
    facets has volume -sum(vol) and dV/dx = -g; a gauge pressure p in it
    exerts the external nodal forces -p g on the solid.
    """
    n_f, n_loc = w.shape[0], 3 * conn.shape[1]
    H = np.zeros((n_f, n_loc, n_loc)) if want_tangent else np.zeros((1, n_loc, n_loc))
    return cellwise.fill(pressure_forces_cells, (x, conn, N, dNdX, normal, w, want_tangent), n_f,
                         (np.zeros((n_f, n_loc)), H, np.zeros(n_f)))


_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def pressure_forces_numpy(x, conn, N, dNdX, normal, w, want_tangent=True):
    """Plain-numpy twin of :func:`pressure_forces` (same arguments and returns)."""
    xe = x.reshape(-1, 3)[conn]  # (f, a, i)
    F = np.einsum("fai,fqaJ->fqiJ", xe, dNdX)
    cof = np.einsum("ikm,JLN,fqkL,fqmN->fqiJ", _EPS, _EPS, F, F) / 2.0
    nda = np.einsum("fqiJ,fqJ->fqi", cof, normal)
    xq = np.einsum("fqa,fai->fqi", N, xe)
    vol = np.einsum("fqi,fqi,fq->f", xq, nda, w) / 3.0
    n_loc = 3 * conn.shape[1]
    g = np.einsum("fqa,fqi,fq->fai", N, nda, w).reshape(-1, n_loc)
    H = np.zeros((conn.shape[0], n_loc, n_loc))
    if want_tangent:
        dcof = np.einsum("ikm,JLN,fqmN->fqiJkL", _EPS, _EPS, F)
        H = np.einsum("fqa,fqiJkL,fqJ,fqbL,fq->faibk", N, dcof, normal, dNdX, w).reshape(-1, n_loc, n_loc)
    return g, H, vol
