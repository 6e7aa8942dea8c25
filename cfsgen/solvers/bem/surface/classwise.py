"""A frame's surface solve one mirror class at a time, for panel sets beyond a dense double matrix.

:meth:`.solve.SurfaceSystem.solve` keeps every group element's block of the
collocation system in double precision and factorises each class by LU: at
n_f unknowns per class that is 8 |G| n_f^2 bytes and n_f^3 / 1.5 flops per
class.  The converged references need more: the actuator's with 0.25 mm
electrode edges has 100,447 panels at its fourth set, 50k per class of its x
plane, whose double matrix alone (20 GB) does not fit beside anything here.
:func:`solve_classwise` gives the same readouts with

* **one class at a time**: the class's matrix ``sum_g chi[c, g] A_g`` is
  summed in row blocks as each element's rows are assembled
  (:func:`class_system`), so only that one matrix is ever held;
* **single precision storage** (``dtype``): the entries are rounded to
  6e-8 of themselves, which moves the readouts by about 1e-8 of themselves
  (BENCHMARKS.md, "The actuator's reference at 100k panels"); the
  products with it are taken in double precision, block by block;
* **GMRES** (scipy's) on each class, preconditioned by the LU factorisations
  of its diagonal blocks over whole patches of about ``block`` panels
  (:func:`block_jacobi`): the panels near each other, whose entries are
  the largest, are inverted exactly, the rest is left to the iteration.

A frame that keeps no mirror plane is one class of the trivial group (the
full system).  Not used in episodes, whose panel counts factorise in a
fraction of a second and whose later frames correct a kept factorisation
instead (:class:`.solve.KeptFactor`).
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from cfsgen.solvers.bem.surface.kernels import assemble_rows, product_rows
from cfsgen.solvers.bem.surface.mirror import group
from cfsgen.solvers.bem.surface.solve import EPS0
from cfsgen.solvers.core import cellwise

__all__ = ["block_jacobi", "class_system", "solve_classwise"]

ROWS_PER_BLOCK = 1024  # rows assembled in double precision at a time (n_f * 8 kB each)


def class_system(half, G, g: dict, c: int, dtype=np.float32, rows: int = ROWS_PER_BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """Class ``c``'s collocation matrix (n_f, n_f) and its electrode panels' rows of D, in ``dtype``.

    ``half``: the system of the fundamental panels (:class:`.solve.SurfaceSystem`), ``G`` the group
    (:class:`.mirror.Mirrors`), ``g`` the fundamental panels' geometry.  Each element's rows are
    assembled in blocks of ``rows`` (double precision) and added with the class's character, as
    :meth:`.solve.SurfaceSystem.solve` adds the whole blocks.
    """
    args = list(half.assembly_args(g, system=True))
    nf = len(half)
    d_row = args[27]
    M = np.zeros((nf, nf), dtype)
    D = np.zeros((int(np.count_nonzero(d_row >= 0)), nf), dtype)
    for k in range(G.order):
        args[0] = np.ascontiguousarray(G.apply(k, g["centre"]))
        args[1] = np.ascontiguousarray(G.apply(k, g["normal"], vector=True))
        args[28] = k == 0  # self_on: only the identity's points lie on their own panels
        chi = float(G.chi[c, k])
        for r0 in range(0, nf, rows):
            r1 = min(nf, r0 + rows)
            kept = d_row[r0:r1] >= 0
            local = -np.ones(nf, np.int64)  # this block's kept rows of D, numbered from 0
            local[r0:r1][kept] = np.arange(int(kept.sum()))
            args[27], args[29] = local, r0
            A_blk = np.empty((r1 - r0, nf))
            D_blk = np.empty((int(kept.sum()), nf))
            cellwise.run(lambda a, b, blk=tuple(args), r0=r0, A_blk=A_blk, D_blk=D_blk:
                         assemble_rows(*blk, r0 + a, r0 + b, A_blk, D_blk), r1 - r0)
            M[r0:r1] += (chi * A_blk).astype(dtype)
            D[d_row[r0:r1][kept]] += (chi * D_blk).astype(dtype)
    return M, D


def _product(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``M @ X`` (X (m,) or (m, k)) in double precision (:func:`.kernels.product_rows`, rows on threads)."""
    X2 = np.ascontiguousarray(np.asarray(X, float).reshape(M.shape[1], -1))
    out = np.empty((M.shape[0], X2.shape[1]))
    cellwise.fill(product_rows, (M, X2), M.shape[0], (out,))
    return out.reshape((M.shape[0],) + np.shape(X)[1:])


def block_jacobi(M: np.ndarray, patch: np.ndarray, block: int = 2000) -> spla.LinearOperator:
    """The inverse of ``M``'s diagonal blocks, each a run of whole patches (``patch``: each row's,
    non-decreasing) of at least ``block`` rows, as a linear operator (double precision)."""
    n = M.shape[0]
    cuts = [0]
    for c in np.flatnonzero(np.diff(patch)) + 1:
        if c - cuts[-1] >= block:
            cuts.append(int(c))
    if n - cuts[-1] < block // 2 and len(cuts) > 1:  # a short tail joins the block before it
        cuts.pop()
    cuts.append(n)
    parts = [(a, b, sla.lu_factor(M[a:b, a:b].astype(np.float64), check_finite=False)) for a, b in itertools.pairwise(cuts)]

    def apply(r):
        r = np.asarray(r, float).reshape(n, -1)
        out = np.empty_like(r)
        for a, b, lu in parts:
            out[a:b] = sla.lu_solve(lu, r[a:b], check_finite=False)
        return out

    return spla.LinearOperator((n, n), matvec=apply, matmat=apply, dtype=float)


def solve_classwise(system, patch_nodes: np.ndarray | None = None, pairs=None, dtype=np.float32, rtol: float = 1e-10,
                    block: int = 2000, log=None):
    """:meth:`.solve.SurfaceSystem.solve` of ``system`` one class at a time (module notes).

    Parameters
    ----------
    system : the full :class:`.solve.SurfaceSystem` (its mirror planes found, or none).
    patch_nodes : deformed patch nodes (n_patches, 9, 3), m, or None (the reference).
    pairs : the scene's readout pairs (the ``C`` of the result).
    dtype : storage of each class's matrix (float32: 4 n_f^2 bytes, where :meth:`.solve.SurfaceSystem.solve`
        holds 8 |G| n_f^2).
    rtol : GMRES stops when every excitation's residual is below this fraction of its right-hand side.
    block : rows per diagonal block of the preconditioner (:func:`block_jacobi`).
    log : called with a line per class (unknowns, seconds, iterations), or None.

    Returns a :class:`.solve.SurfaceResult`; ``iterations`` is the most GMRES steps of any excitation.
    Raises RuntimeError if GMRES does not reach ``rtol``.
    """
    t0 = time.perf_counter()
    nodes = system.patches.nodes if patch_nodes is None else patch_nodes
    half = system._half(nodes) if system.mirrors else None
    if half is None:  # no plane holds: the full system is the one class of the trivial group
        G, fund = group((), system._ref_geometry["centre"]), system
        g = fund._ref_geometry if patch_nodes is None else fund.geometry(patch_nodes)
    else:
        G, fund = half
        g = fund._ref_geometry if patch_nodes is None else fund.geometry(patch_nodes, contact=False)
    n, nf = len(system), len(fund)
    centre = np.empty((n, 3))
    for k in range(G.order):
        centre[G.perm[k]] = G.apply(k, g["centre"])
    if patch_nodes is not None and half is not None:  # contact across a plane: every panel, the images included
        system._check_contact({"centre": centre, "diam": G.spread(g["diam"], n)})
    t1 = time.perf_counter()
    on_f = np.flatnonzero(fund.panels.electrode >= 0)
    b = G.split(system.rhs)
    x = np.zeros((G.order, nf, system.n_electrodes))
    E = np.zeros_like(x)
    steps = 0
    t_asm = 0.0
    for c in range(G.order):
        cols = np.flatnonzero(np.abs(b[c]).sum(axis=0) > 0)
        if cols.size == 0:  # no electrode has a part in this class
            continue
        ta = time.perf_counter()
        M, D = class_system(fund, G, g, c, dtype)
        tb = time.perf_counter()
        t_asm += tb - ta
        A = spla.LinearOperator((nf, nf), matvec=lambda v, M=M: _product(M, np.ravel(v)), dtype=float)
        P = block_jacobi(M, fund.panels.patch, block)
        most = 0
        solved: list = []  # (column, its solution): a mirror pair of electrodes gives +- the same column
        for e in cols:
            same = next(((sign, xs) for be, xs in solved for sign in (1.0, -1.0) if np.array_equal(b[c][:, e], sign * be)), None)
            if same is not None:
                x[c][:, e] = same[0] * same[1]
                continue
            count = [0]

            def step(_, count=count):
                count[0] += 1

            xe, info = spla.gmres(A, b[c][:, e], rtol=rtol, atol=0.0, restart=200, maxiter=5, M=P, callback=step,
                                  callback_type="pr_norm")
            res = np.linalg.norm(b[c][:, e] - A @ xe) / np.linalg.norm(b[c][:, e])
            if info != 0 and res > 10 * rtol:
                raise RuntimeError(f"GMRES did not converge in class {c}, excitation {e}: residual {res:.2e} of the "
                                   f"right-hand side after {count[0]} steps (rtol {rtol:g})")
            x[c][:, e] = xe
            solved.append((b[c][:, e], xe))
            most = max(most, count[0])
        E[c, on_f] = _product(D, x[c])
        steps = max(steps, most)
        if log is not None:
            log(f"class {c}: {nf} unknowns, assembly {tb - ta:.1f} s, GMRES {time.perf_counter() - tb:.1f} s, "
                f"at most {most} steps")
        del M, D, A, P
    c_full = G.join(x, n)
    E_full = G.join(E, n)[system.panels.electrode >= 0]
    area_w = G.spread(g["area_w"], n)
    K = system._maxwell(c_full, E_full, area_w)
    t3 = time.perf_counter()
    # the result's times: geometry, then the classes' assembly, then their solves
    return system._result(K, pairs, steps, len(G.mirrors), (t0, t1, t1 + t_asm, t3), centre,
                          EPS0 * area_w[:, None] * c_full)

