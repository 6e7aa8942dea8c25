"""Boundary conditions of the body: the clamp, the rigid tip plate and the dead tip loads.

The clamp face is fixed.  A rigid tip plate with a prescribed rotation R is
an affine constraint u(X) = c + (R - I)(X - Xc) on the tip-face nodes,
eliminated exactly (master-slave): the plate's translation c is either three
extra unknowns (work conjugate: the applied plate force) or prescribed.  The
full displacement is u = g + T q with g the prescribed part and q the
reduced unknowns.  Dead forces are spread uniformly over the tip face
(consistent nodal weights).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cfsgen.solvers.core.fem import CSRPattern, csr_pattern
from cfsgen.solvers.mechanics.loads import LoadState

__all__ = ["Constraints", "Supports"]

CONSTRAINT_KINDS = ("clamp", "plate_free", "plate_fixed")


@dataclass(frozen=True)
class Constraints:
    """Dof elimination for one kind of boundary condition.

    ``dof_map[d]`` is the reduced unknown of full dof d, or -1 where d is
    prescribed.  With a free plate, the last three unknowns are the plate's
    translation c and every plate dof maps to its component of c.
    """

    kind: str
    dof_map: np.ndarray
    n_red: int
    plate_red: np.ndarray | None
    pattern: CSRPattern
    chamber_rows: np.ndarray | None


def _node_dofs(nodes: np.ndarray) -> np.ndarray:
    return (3 * nodes[:, None] + np.arange(3)).ravel()


class Supports:
    """The clamp and tip faces of a body and the dof eliminations they define.

    Parameters
    ----------
    X : (n_nodes, 3) reference node coordinates, m.
    clamp_nodes, tip_nodes : node numbers of the clamp and tip faces.
    tip_weights : (n_tip,) area weights of the tip nodes, sum 1.
    element_dofs : (n_cells, 3 n_a) vector dofs of each cell (n_a nodes per cell: 27 or 10).
    chamber_conn : (n_facets, n_a) nodes of each chamber facet's cell, or None.
    """

    def __init__(self, X, clamp_nodes, tip_nodes, tip_weights, element_dofs, chamber_conn=None):
        self.X = X
        self.n_dofs = 3 * X.shape[0]
        self.clamp_nodes = clamp_nodes
        self.tip_nodes = tip_nodes
        self.tip_weights = tip_weights
        self.tip_centroid = tip_weights @ X[tip_nodes]
        self._element_dofs = element_dofs
        self._chamber_conn = chamber_conn
        self._cache: dict[str, Constraints] = {}

    def constraints(self, kind: str) -> Constraints:
        """Dof elimination for ``kind`` in {"clamp", "plate_free", "plate_fixed"} (cached)."""
        if kind in self._cache:
            return self._cache[kind]
        if kind not in CONSTRAINT_KINDS:
            raise ValueError(f"unknown constraint kind {kind!r}")
        fixed = np.zeros(self.n_dofs, dtype=bool)
        fixed[_node_dofs(self.clamp_nodes)] = True
        plate = np.zeros(self.n_dofs, dtype=bool)
        if kind != "clamp":
            plate[_node_dofs(self.tip_nodes)] = True
        free = ~fixed & ~plate
        dof_map = np.full(self.n_dofs, -1, dtype=np.int64)
        dof_map[free] = np.arange(free.sum())
        n_red = int(free.sum())
        plate_red = None
        if kind == "plate_free":
            plate_red = np.arange(n_red, n_red + 3)
            for i in range(3):
                dof_map[3 * self.tip_nodes + i] = n_red + i
            n_red += 3
        pattern = csr_pattern(dof_map[self._element_dofs], n_red)
        chamber_rows = None
        if self._chamber_conn is not None:
            chamber_rows = dof_map[(3 * self._chamber_conn[:, :, None] + np.arange(3)).reshape(len(self._chamber_conn), -1)]
        c = Constraints(kind, dof_map, n_red, plate_red, pattern, chamber_rows)
        self._cache[kind] = c
        return c

    def prescribed(self, load: LoadState) -> np.ndarray:
        """The affine part g of u = g + T q (plate motion; zero elsewhere), m."""
        g = np.zeros(self.n_dofs)
        if load.plate_rotation is not None:
            Xr = self.X[self.tip_nodes] - self.tip_centroid
            up = Xr @ (load.plate_rotation - np.eye(3)).T
            if load.plate_translation is not None:
                up = up + load.plate_translation
            g.reshape(-1, 3)[self.tip_nodes] = up
        return g

    def displacement(self, q: np.ndarray, load: LoadState, cons: Constraints) -> np.ndarray:
        """Full displacement (n_dofs,) from reduced unknowns q, m."""
        u = self.prescribed(load)
        m = cons.dof_map >= 0
        u[m] += q[cons.dof_map[m]]
        return u

    def reduced_unknowns(self, u: np.ndarray, load: LoadState, cons: Constraints) -> np.ndarray:
        """The reduced unknowns q of a full displacement ``u`` that satisfies ``load``'s constraints."""
        m = cons.dof_map >= 0
        q = np.zeros(cons.n_red)
        q[cons.dof_map[m]] = (u - self.prescribed(load))[m]
        return q

    def external_forces(self, load: LoadState, cons: Constraints, body_force: np.ndarray) -> np.ndarray:
        """Reduced dead external forces (n_red,), N: ``body_force`` (n_dofs,),
        the load's nodal forces, its dead tip force and its plate force."""
        f = body_force.copy()
        if load.nodal_force is not None:
            f += load.nodal_force
        if load.dead_force is not None:
            f.reshape(-1, 3)[self.tip_nodes] += np.outer(self.tip_weights, load.dead_force)
        fr = np.bincount(cons.dof_map[cons.dof_map >= 0], weights=f[cons.dof_map >= 0], minlength=cons.n_red)
        if load.plate_force is not None and cons.plate_red is not None:
            fr[cons.plate_red] += load.plate_force
        return fr
