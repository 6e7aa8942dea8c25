"""The condensed capacitance system on a fixed reference mesh.

Every electrode is a Dirichlet set (the excited one at 1 V, all others at
0 V), the outer boundary carries the first-order absorbing condition
dphi/dn + (x - c).n / |x - c|^2 phi = 0 (exact for the monopole field of a
charge at c; it sits in the far air, which the air map moves rigidly, so the
term is assembled once).  With the free unknowns f and electrode nodes d,

    K_ff phi_f = - K_fd g_i,        Q_j = sum_{d in j} (K phi)_d,

and C_ij = -Q_j (charges as reactions).  Summing K_fd's columns per
electrode gives the dense coupling ``B`` (n_free, n_electrodes) and the
electrode block ``D`` (n_electrodes, n_electrodes), so that
Q_j = B[:, j] . phi_f + D[j, i]: no sparse slicing per frame.

Hanging nodes of a grid with coarsened far shells carry no unknown: a local
entry (a, b) of a cell touching one is split over the parents of a and b
with the product of their interpolation weights (the constrained space
P^T K P, assembled directly).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from skfem import BilinearForm, ElementHex1, FacetBasis, MeshHex, asm

from cfsgen.solvers.electrostatics.grid import EsGrid
from cfsgen.solvers.electrostatics.kernels import DN_CORNER, DN_GAUSS, W_GAUSS, local_stiffness, scatter, scatter_weighted

log = logging.getLogger(__name__)

__all__ = ["CondensedSystem", "EPS0"]

EPS0 = 8.8541878128e-12  # F/m (CODATA 2018)


@dataclass
class Assembled:
    kdata: np.ndarray  # upper-triangle CSR values of K_ff (eps_r m)
    B: np.ndarray  # (n_free, n_el)
    D: np.ndarray  # (n_el, n_el)
    jmin: np.ndarray  # per cell


class CondensedSystem:
    """Index maps from local cell matrices to the condensed system of a grid.

    Parameters
    ----------
    grid : the electrostatic mesh (see :meth:`from_mesh` for any hex mesh).
    outer : ``"robin"`` (first-order absorbing condition) or ``"dirichlet"``
        (grounded outer boundary, phi = 0 there; for measuring truncation).
    """

    def __init__(self, grid: EsGrid, outer: str = "robin"):
        # the absorbing condition is assembled on the deformed outer quads
        # every frame (below), so skip the reference assembly: skfem's facet
        # basis cannot invert the very elongated outer quads of a grid graded
        # towards the electrode edges
        self.__init_generic(
            grid.mesh, grid.eps_r, grid.electrode_nodes, grid.outer_facets, grid.centre, outer,
            reference_robin=False, hanging=(grid.hanging, grid.hang_parents, grid.hang_weights),
        )
        self.grid = grid
        # the outer boundary moves with the air map (which need not be rigid
        # there): its absorbing condition is assembled on the deformed quads
        # every frame, about the deformed body's centroid
        self._quads = None
        if self.outer == "robin":
            self._setup_deformed_robin(grid.outer_quads, grid.node_volume)

    def _setup_deformed_robin(self, quads: np.ndarray, node_volume: np.ndarray) -> None:
        fid = -np.ones(self.mesh.p.shape[1], dtype=np.int64)
        fid[self.free_nodes] = np.arange(self.n_free)
        a, b = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
        fi = fid[quads[a.ravel()]]  # (16, nq)
        fj = fid[quads[b.ravel()]]
        keep = (fi >= 0) & (fj >= 0) & (fi <= fj)
        keys = np.where(keep, fi * self.n_free + fj, 0)
        pos = np.searchsorted(self.ukeys, keys)
        pos = np.minimum(pos, self.ukeys.size - 1)
        if not np.all(self.ukeys[pos][keep] == keys[keep]):
            raise RuntimeError("outer quads outside the stiffness pattern")
        self._quads = quads
        self._robin_keep = keep
        self._robin_pos = pos
        self._vol = node_volume / node_volume.sum()
        # 3 x 3 Gauss: beta = (x - c).n / |x - c|^2 is not polynomial
        g = 0.5 + 0.5 * np.array([-1.0, 0.0, 1.0]) * np.sqrt(0.6)
        gw = np.array([5.0, 8.0, 5.0]) / 18.0
        U, V = np.meshgrid(g, g, indexing="ij")
        U, V = U.ravel(), V.ravel()
        self._qw = np.outer(gw, gw).ravel()
        self._qN = np.stack([(1 - U) * (1 - V), (1 - U) * V, U * (1 - V), U * V], axis=1)  # (4 q, 4 a)
        self._qdu = np.stack([-(1 - V), -V, 1 - V, V], axis=1)
        self._qdv = np.stack([-(1 - U), 1 - U, -U, U], axis=1)

    def robin_data(self, x: np.ndarray) -> np.ndarray:
        """Absorbing-condition values (CSR data layout) on the deformed outer boundary.

        int_S beta phi v dS with beta = (x - c).n / |x - c|^2, c the deformed
        body's volume centroid (2 x 2 Gauss points per quad).
        """
        out = np.zeros(self.ukeys.size)
        if self._quads is None:
            return self.robin.copy()
        c = x @ self._vol
        y = x[:, self._quads]  # (3, 4, nq)
        M = np.zeros((4, 4, y.shape[2]))
        for q in range(self._qw.size):
            xq = np.einsum("a,ian->in", self._qN[q], y)
            t1 = np.einsum("a,ian->in", self._qdu[q], y)
            t2 = np.einsum("a,ian->in", self._qdv[q], y)
            nA = np.cross(t1, t2, axis=0)
            r = xq - c[:, None]
            bdA = np.abs((r * nA).sum(axis=0)) / (r * r).sum(axis=0)
            M += self._qw[q] * self._qN[q][:, None, None] * self._qN[q][None, :, None] * bdA[None, None]
        M = M.reshape(16, -1)
        np.add.at(out, self._robin_pos[self._robin_keep], M[self._robin_keep])
        return out

    @classmethod
    def from_mesh(
        cls,
        mesh: MeshHex,
        eps_r: np.ndarray,
        electrode_nodes: list[np.ndarray],
        outer_facets: np.ndarray | None = None,
        centre: np.ndarray | None = None,
        outer: str = "robin",
    ) -> "CondensedSystem":
        """A system on any hex mesh (node order of :data:`.grid.LOCAL_XI`).

        ``outer_facets`` carry the absorbing condition about ``centre``
        (``outer="robin"``) or are grounded (``"dirichlet"``); without them
        the rest of the boundary is insulating (zero normal flux).
        """
        self = cls.__new__(cls)
        self.__init_generic(mesh, eps_r, electrode_nodes, outer_facets, centre, outer)
        self.grid = None
        self._quads = None  # reference-assembled condition (rigid far field)
        return self

    def __init_generic(self, mesh, eps_r, electrode_nodes, outer_facets, centre, outer, reference_robin=True, hanging=None):
        self.mesh = mesh
        self.outer_facets = np.asarray(outer_facets if outer_facets is not None else [], dtype=np.int64)
        self.centre = np.zeros(3) if centre is None else np.asarray(centre, dtype=float)
        n = mesh.p.shape[1]
        ne = len(electrode_nodes)
        self.n_el = ne
        el = -np.ones(n, dtype=np.int64)
        for e, nodes in enumerate(electrode_nodes):
            el[nodes] = e
        fixed = el >= 0
        if outer == "dirichlet":
            grounded = np.unique(mesh.facets[:, self.outer_facets])
            fixed = fixed.copy()
            fixed[grounded] = True
        elif outer != "robin":
            raise ValueError(f"outer must be 'robin' or 'dirichlet', not {outer!r}")
        self.outer = outer
        is_hang = np.zeros(n, dtype=bool)
        if hanging is not None and hanging[0].size:
            is_hang[hanging[0]] = True
            if np.any(fixed[hanging[0]]):
                raise ValueError("a hanging node on an electrode or a grounded boundary")
        free = ~fixed & ~is_hang
        fid = -np.ones(n, dtype=np.int64)
        fid[free] = np.arange(free.sum())
        self.free_nodes = np.nonzero(free)[0]
        self.n_free = int(free.sum())
        nf = self.n_free

        t = mesh.t
        I = np.repeat(t.T, 8, axis=1).ravel()  # (c, a, b) -> t[a, c]
        J = np.tile(t.T, (1, 8)).ravel()  # (c, a, b) -> t[b, c]
        # entries touching a hanging node carry none of its own (it has no fid
        # and is no electrode, so they classify as dropped) and are added again
        # split over its parents
        hx = self._hanging_entries(I, J, is_hang, hanging) if is_hang.any() else None
        src, wt, pi, pj = hx if hx is not None else (None, None, I[:0], J[:0])
        ukeys = np.unique(np.concatenate([self._upper_keys(fid[I], fid[J], nf), self._upper_keys(fid[pi], fid[pj], nf)]))
        self.kind, self.pos = self._classify(fid[I], fid[J], el[I], el[J], ukeys, nf, ne)
        self.hanging_entries = None
        if hx is not None:
            xkind, xpos = self._classify(fid[pi], fid[pj], el[pi], el[pj], ukeys, nf, ne)
            keep = xkind > 0
            self.hanging_entries = (src[keep], wt[keep], xkind[keep], xpos[keep])
        rows = ukeys // nf
        self.indices = (ukeys % nf).astype(np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nf))]).astype(np.int64)
        self.ukeys = ukeys
        self.eps = np.asarray(eps_r, dtype=float)
        use_robin = outer == "robin" and self.outer_facets.size > 0 and reference_robin
        self.robin = self._robin_data() if use_robin else np.zeros(ukeys.size)

    @staticmethod
    def _upper_keys(fi, fj, nf):
        """Keys fi * nf + fj of the free-free entries in the upper triangle."""
        k1 = (fi >= 0) & (fj >= 0) & (fi <= fj)
        return fi[k1] * nf + fj[k1]

    @staticmethod
    def _classify(fi, fj, ei, ej, ukeys, nf, ne):
        """Where each entry (free ids fi, fj; electrode ids ei, ej; -1 if none) goes: ``kind``, ``pos``.

        kind 1: upper triangle of the free-free block, ``pos`` into ``ukeys``
        (the CSR data); kind 2: free row, electrode column, ``pos`` into B
        (n_free, n_el); kind 3: electrode-electrode, ``pos`` into D; kind 0:
        dropped (a lower-triangle twin, or a Dirichlet row).
        """
        kind = np.zeros(fi.size, dtype=np.int8)
        pos = np.zeros(fi.size, dtype=np.int64)
        k1 = (fi >= 0) & (fj >= 0) & (fi <= fj)
        kind[k1] = 1
        pos[k1] = np.searchsorted(ukeys, fi[k1] * nf + fj[k1])
        k2 = (fi >= 0) & (ej >= 0)
        kind[k2] = 2
        pos[k2] = fi[k2] * ne + ej[k2]
        k3 = (ei >= 0) & (ej >= 0)
        kind[k3] = 3
        pos[k3] = ei[k3] * ne + ej[k3]
        return kind, pos

    @staticmethod
    def _hanging_entries(I, J, is_hang, hanging):
        """(src, weight, parent of a, parent of b) of every local entry touching a hanging node."""
        h, parents, weights = hanging
        n = is_hang.size
        P = np.repeat(np.arange(n)[:, None], 4, axis=1)
        W = np.zeros((n, 4))
        W[:, 0] = 1.0
        P[h], W[h] = parents, weights
        e = np.nonzero(is_hang[I] | is_hang[J])[0]
        a, b = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
        a, b = a.ravel(), b.ravel()
        wt = W[I[e]][:, a] * W[J[e]][:, b]  # (m, 16)
        pi = P[I[e]][:, a]
        pj = P[J[e]][:, b]
        src = np.repeat(e[:, None], 16, axis=1)
        nz = wt != 0.0
        return src[nz], wt[nz], pi[nz], pj[nz]

    @property
    def nnz(self) -> int:
        return int(self.ukeys.size)

    def _robin_data(self) -> np.ndarray:
        fb = FacetBasis(self.mesh, ElementHex1(), facets=self.outer_facets, intorder=6)
        c = self.centre

        @BilinearForm
        def robin(u, v, w):
            r = w.x - c[:, None, None]
            beta = (r * w.n).sum(axis=0) / (r * r).sum(axis=0)
            return beta * u * v

        R = asm(robin, fb).tocoo()
        fid = -np.ones(self.mesh.p.shape[1], dtype=np.int64)
        fid[self.free_nodes] = np.arange(self.n_free)
        fi, fj = fid[R.row], fid[R.col]
        keep = (fi >= 0) & (fj >= 0) & (fi <= fj) & (R.data != 0)
        keys = fi[keep] * self.n_free + fj[keep]
        p = np.searchsorted(self.ukeys, keys)
        if not np.all(self.ukeys[p] == keys):
            raise RuntimeError("Robin term outside the stiffness pattern")
        out = np.zeros(self.ukeys.size)
        np.add.at(out, p, R.data[keep])
        return out

    def assemble(self, x: np.ndarray) -> Assembled:
        """Assemble the condensed system for deformed nodal positions ``x`` (3, n), m."""
        m = self.mesh
        Ke, jmin = local_stiffness(x, m.p, m.t, self.eps, DN_GAUSS, W_GAUSS, DN_CORNER)
        kdata = self.robin_data(x) if self._quads is not None else self.robin.copy()
        B = np.zeros((self.n_free, self.n_el))
        D = np.zeros((self.n_el, self.n_el))
        scatter(Ke, self.kind, self.pos, kdata, B, D)
        if self.hanging_entries is not None:
            scatter_weighted(Ke, *self.hanging_entries, kdata, B, D)
        return Assembled(kdata=kdata, B=B, D=D, jmin=jmin)

    @staticmethod
    def maxwell_rows(asm_: Assembled, phi_f: np.ndarray, excited: np.ndarray) -> np.ndarray:
        """Charges Q[k, j] on electrode j when electrode ``excited[k]`` is at 1 V (eps_r m units)."""
        Q = phi_f.T @ asm_.B  # (n_exc, n_el)
        Q += asm_.D[:, excited].T
        return Q
