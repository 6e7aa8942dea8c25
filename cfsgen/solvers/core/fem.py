"""Reference-geometry data of a quadratic field: 27-node hexahedra or 10-node tetrahedra.

Everything here depends only on the reference mesh, so it is computed once per
scene and discretisation and reused by every Newton iteration of every frame:
shape-function gradients at the quadrature points, quadrature weights, the
element-to-dof map, the CSR sparsity pattern and the scatter map from element
matrices into it, and facet data for surface loads.

The geometry map of a cell is its mesh's: on a :class:`skfem.MeshHex` (the box
meshes) the trilinear map of its 8 corners, on a :class:`skfem.MeshHex2` (the
O-grid of a cylinder, a mesh file's curved cells) the quadratic isoparametric
map of its 27 nodes, so that ``X``, ``dNdX`` and ``w`` (and the facets' normals
and weights) are those of the curved cell; the kernels see only these arrays.
A straight-sided cell's quadratic map equals its trilinear one up to rounding
only, so straight meshes stay :class:`~skfem.MeshHex` (bit for bit as before).
Tetrahedral meshes (a mesh file's 10-node tetrahedra) carry skfem's
:class:`~skfem.ElementTetP2` the same way: the affine map of a
:class:`~skfem.MeshTet`'s 4 corners, or the quadratic map of a
:class:`~skfem.MeshTet2`'s 10 nodes; ``n_a`` below is the element's node count.

Axis conventions (used by the kernels): ``dNdX[e, q, a, J]`` is the gradient of
local shape function ``a`` (of ``n_a``: 27 or 10) with respect to reference coordinate ``X_J`` at
quadrature point ``q`` of cell ``e`` (1/m); ``w[e, q]`` the quadrature weight
times the Jacobian (m^3, or m^2 on facets); vector dof ``3 * node + i``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementHex2, ElementTetP2, FacetBasis, MeshHex, MeshHex2, MeshTet, MeshTet2

__all__ = ["ReferenceField", "FacetField", "reference_field", "facet_field", "csr_pattern", "is_curved", "is_tetrahedral",
           "quadratic_element", "side_nodes"]


@dataclass(frozen=True)
class ReferenceField:
    """Quadrature data of a vector quadratic field on a hexahedral or tetrahedral mesh."""

    basis: Basis  # scalar quadratic basis (skfem), for probes and post-processing
    X: np.ndarray  # (n_nodes, 3) reference node coordinates, m
    conn: np.ndarray  # (n_cells, n_a) node numbers
    dNdX: np.ndarray  # (n_cells, n_qp, n_a, 3)
    w: np.ndarray  # (n_cells, n_qp), m^3

    @property
    def n_nodes(self) -> int:
        return self.X.shape[0]

    @property
    def n_dofs(self) -> int:
        return 3 * self.X.shape[0]

    @property
    def n_cells(self) -> int:
        return self.conn.shape[0]

    @property
    def volume(self) -> float:
        return float(self.w.sum())

    @property
    def n_local(self) -> int:
        """Nodes per cell: 27 (hexahedra) or 10 (tetrahedra)."""
        return self.conn.shape[1]

    def element_dofs(self) -> np.ndarray:
        """(n_cells, 3 n_a) vector dofs of each cell, ordered 3 a + i."""
        return (3 * self.conn[:, :, None] + np.arange(3)).reshape(self.n_cells, 3 * self.n_local)


@dataclass(frozen=True)
class FacetField:
    """Quadrature data of the quadratic field on a set of boundary facets.

    Each facet carries the n_a shape functions of the cell it bounds, so facet
    matrices scatter through that cell's entries of the volume pattern.
    """

    facets: np.ndarray  # (n_facets,) facet numbers
    cells: np.ndarray  # (n_facets,) adjacent cell of each facet
    conn: np.ndarray  # (n_facets, n_a)
    N: np.ndarray  # (n_facets, n_qp, n_a) shape-function values
    dNdX: np.ndarray  # (n_facets, n_qp, n_a, 3)
    normal: np.ndarray  # (n_facets, n_qp, 3) reference outward unit normal
    w: np.ndarray  # (n_facets, n_qp), m^2

    @property
    def area(self) -> float:
        return float(self.w.sum())

    def nodal_weights(self, n_nodes: int) -> np.ndarray:
        """Integral of every shape function over these facets, (n_nodes,), m^2."""
        return np.bincount(self.conn.ravel(), weights=np.einsum("fqa,fq->fa", self.N, self.w).ravel(), minlength=n_nodes)


def is_curved(mesh: MeshHex | MeshTet) -> bool:
    """Whether ``mesh``'s cells carry the quadratic (27- or 10-node) geometry map rather than the
    trilinear (affine) one of their corners."""
    return isinstance(mesh, (MeshHex2, MeshTet2))


def is_tetrahedral(mesh) -> bool:
    """Whether ``mesh`` is made of tetrahedra (:class:`~skfem.MeshTet` or :class:`~skfem.MeshTet2`)."""
    return isinstance(mesh, MeshTet)


def quadratic_element(mesh):
    """The complete quadratic Lagrange element of ``mesh``'s cells: :class:`~skfem.ElementHex2`
    (27 nodes) on hexahedra, :class:`~skfem.ElementTetP2` (10 nodes) on tetrahedra."""
    if isinstance(mesh, MeshTet):
        return ElementTetP2()
    if isinstance(mesh, MeshHex):
        return ElementHex2()
    raise TypeError(f"the mechanics needs a hexahedral or tetrahedral mesh, not {type(mesh).__name__}")


def side_nodes(mesh, basis: Basis, corners: np.ndarray, sides) -> np.ndarray:
    """The quadratic field's node on each side of each facet: (n_facets, len(sides)) dof numbers.

    ``corners`` (k, n_facets) are the facets' vertex numbers, ``sides`` pairs (k0, k1) of rows of it:
    the side from corner k0 to corner k1, a mesh edge, whose node is ``basis``'s edge dof there.
    """
    edge_of = {(int(a), int(b)): k for k, (a, b) in enumerate(np.sort(mesh.edges, axis=0).T)}
    edge = basis.edge_dofs[0]
    out = np.empty((corners.shape[1], len(sides)), dtype=np.int64)
    for j, (k0, k1) in enumerate(sides):
        lo, hi = np.minimum(corners[k0], corners[k1]), np.maximum(corners[k0], corners[k1])
        out[:, j] = edge[[edge_of[(int(u), int(v))] for u, v in zip(lo, hi)]]
    return out


def reference_field(mesh: MeshHex | MeshTet, intorder: int = 5) -> ReferenceField:
    """Quadrature data of a quadratic field on ``mesh``; ``intorder`` is the exact degree.

    On hexahedra 5 is 3x3x3 Gauss (the full rule); 3 is 2x2x2 Gauss, the
    reduced rule of the volumetric energy under selective reduced integration
    (cfsgen/solvers/mechanics/body.py).  On tetrahedra skfem's rule of that
    degree (5: 14 points, all weights positive).
    On a curved mesh (:class:`~skfem.MeshHex2`, :class:`~skfem.MeshTet2`) the
    field is isoparametric: gradients and weights are those of each cell's
    quadratic map, and ``X`` its nodes (the field's dofs number the mesh's
    nodes the mesh's way).
    """
    element = quadratic_element(mesh)
    basis = Basis(mesh, element, intorder=intorder)
    n_a = element.doflocs.shape[0]
    grads = np.stack([basis.basis[a][0].grad for a in range(n_a)], axis=0)  # (n_a, 3, nel, nqp)
    dNdX = np.ascontiguousarray(grads.transpose(2, 3, 0, 1))
    X = basis.doflocs
    if is_curved(mesh):  # the nodes themselves, not their images under the map
        if mesh.doflocs.shape != X.shape:
            raise ValueError(f"a curved mesh has {mesh.doflocs.shape[1]} nodes, its Q2 field {X.shape[1]} dofs")
        X = mesh.doflocs
    return ReferenceField(
        basis=basis,
        X=np.ascontiguousarray(X.T),
        conn=np.ascontiguousarray(basis.element_dofs.T.astype(np.int64)),
        dNdX=dNdX,
        w=np.ascontiguousarray(basis.dx),
    )


def facet_field(mesh: MeshHex | MeshTet, facets: np.ndarray, intorder: int = 5) -> FacetField:
    """Quadrature data of the quadratic field on boundary ``facets`` (numbers of ``mesh``), on the
    facets' geometry: flat (bilinear, or affine triangles) on a straight mesh, quadratic on a curved one."""
    facets = np.asarray(facets, dtype=np.int64)
    element = quadratic_element(mesh)
    fb = FacetBasis(mesh, element, facets=facets, intorder=intorder)
    n_a = element.doflocs.shape[0]
    vals = np.stack([fb.basis[a][0].value for a in range(n_a)], axis=0)  # (n_a, nf, nqp)
    grads = np.stack([fb.basis[a][0].grad for a in range(n_a)], axis=0)  # (n_a, 3, nf, nqp)
    return FacetField(
        facets=facets,
        cells=mesh.f2t[0, facets].astype(np.int64),
        conn=np.ascontiguousarray(fb.element_dofs.T.astype(np.int64)),
        N=np.ascontiguousarray(vals.transpose(1, 2, 0)),
        dNdX=np.ascontiguousarray(grads.transpose(2, 3, 0, 1)),
        normal=np.ascontiguousarray(fb.normals.transpose(1, 2, 0)),
        w=np.ascontiguousarray(fb.dx),
    )


@dataclass(frozen=True)
class CSRPattern:
    """A fixed CSR sparsity pattern and the scatter map of cell matrices into it.

    ``scatter[e, p, q]`` is the position in ``data`` of entry (p, q) of cell
    ``e``'s local matrix, or -1 where that entry is dropped (a constrained dof).
    """

    indptr: np.ndarray
    indices: np.ndarray
    scatter: np.ndarray  # (n_cells, n_local, n_local) int64
    shape: tuple[int, int]
    rhs_map: np.ndarray = field(repr=False)  # (n_cells, n_local) reduced row of each local dof, or -1

    @property
    def nnz(self) -> int:
        return self.indices.size

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)


def csr_pattern(element_rows: np.ndarray, n_rows: int) -> CSRPattern:
    """Pattern of a matrix assembled from cells whose local dofs map to ``element_rows``.

    ``element_rows`` (n_cells, n_local) gives the global (possibly reduced) row
    of every local dof, -1 for dofs that are eliminated.  Several local dofs may
    map to one row (a rigid plate's nodes all map to its translation).
    """
    n_cells, n_loc = element_rows.shape
    r = np.broadcast_to(element_rows[:, :, None], (n_cells, n_loc, n_loc))
    c = np.broadcast_to(element_rows[:, None, :], (n_cells, n_loc, n_loc))
    keep = (r >= 0) & (c >= 0)
    keys = r.astype(np.int64) * n_rows + c
    uniq = np.unique(keys[keep])
    rows = uniq // n_rows
    indices = (uniq % n_rows).astype(np.int32)
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    np.add.at(indptr, rows + 1, 1)
    np.cumsum(indptr, out=indptr)
    scatter = np.full(keys.shape, -1, dtype=np.int64)
    scatter[keep] = np.searchsorted(uniq, keys[keep])
    return CSRPattern(indptr=indptr, indices=indices, scatter=scatter, shape=(n_rows, n_rows), rhs_map=element_rows)
