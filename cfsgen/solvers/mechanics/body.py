"""The body: its energy parts, internal forces and gravity (reference-geometry data).

:class:`Solid` is FElupe's ``SolidBody`` in our terms: the material law
integrated over the reference mesh, with one quadrature rule per energy part
(selective reduced integration of split laws), the cell internal forces and
tangents at a displacement, and the dead gravity load.
"""

from __future__ import annotations

import logging
from typing import Callable, NamedTuple

import numpy as np
from skfem import MeshHex

from cfsgen.config import ConfigError, Material
from cfsgen.solvers.core.fem import ReferenceField, is_tetrahedral, reference_field
from cfsgen.solvers.mechanics.kernels import element_forces, scatter_vector
from cfsgen.solvers.mechanics.law_kernels import element_forces_for
from cfsgen.solvers.mechanics.materials import material_law, volumetric_split

log = logging.getLogger(__name__)

__all__ = ["GRAVITY", "TET_QUADRATURE_ORDERS", "REDUCED_QUADRATURE_ORDER", "QuadratureTerm", "integration_terms", "internal_forces", "Solid"]

GRAVITY = 9.81  # m/s^2, along -z
# Exact degree of the reduced rule of selective reduced integration: 2x2x2
# Gauss, 8 volumetric constraints per 27-node cell instead of 27 (on
# parallelepiped cells, by the Malkus-Hughes equivalence, the mixed element
# with a discontinuous trilinear pressure).  It still integrates grad N dV
# exactly on trilinear cells, so the patch test holds (tests/solvers/mechanics/test_sri.py).
REDUCED_QUADRATURE_ORDER = 3
# 10-node tetrahedra are always integrated in full (our choice).  A reduced
# rule does not help them: the 4-point rule of degree 2 integrates (div u)^2
# of a straight tetrahedron exactly, so at small strain it is full
# integration; the one-point rule (one volumetric constraint per cell, P2/P0)
# is far too soft on coarse meshes and does not converge monotonically
# (a nu = 0.49 cantilever: BENCHMARKS.md, "Any soft body: tetrahedra").
# The degrees whose skfem rule on the tetrahedron has only positive weights, of those a config
# may ask (3 to 9): the rules of degree 3, 4, 8 and 9 have negative weights, with which the
# discrete energy need not be positive under large strain.
TET_QUADRATURE_ORDERS = (5, 6, 7)


class QuadratureTerm(NamedTuple):
    """One part of the stored energy: a point law integrated with one quadrature rule."""

    field: ReferenceField
    kernel: Callable
    params: np.ndarray


def integration_terms(mesh: MeshHex, material: Material, quadrature_order: int = 5, sri: bool = True) -> list[QuadratureTerm]:
    """The energy parts of ``material`` on ``mesh`` and the rule each is integrated with.

    Without a split (or with ``sri`` False): one term, the whole law at the
    rule of exact degree ``quadrature_order``.  With selective reduced
    integration of a split law: the isochoric part at that rule and the
    volumetric part at 2x2x2 Gauss (tetrahedra: always one term, see above).  The first term's field is the full-rule
    field.  Both fields are reference-geometry data, computed here once.
    """
    if is_tetrahedral(mesh):
        if quadrature_order not in TET_QUADRATURE_ORDERS:
            raise ConfigError(f"discretisation.quadrature_order: {quadrature_order} on tetrahedra is a rule with negative "
                              f"weights; use one of {', '.join(map(str, TET_QUADRATURE_ORDERS))} (5 is the default)")
        if sri and volumetric_split(material) is not None:
            log.warning("tetrahedra are integrated in full: selective reduced integration applies to hexahedra only, and a "
                        "nearly incompressible law locks on tetrahedra (the actuator's rubber: pressure 27-29 %% high on "
                        "its level-0 mesh); mesh such a body with hexahedra")
    full = reference_field(mesh, intorder=quadrature_order)
    split = volumetric_split(material) if sri and not is_tetrahedral(mesh) else None
    if split is None:
        law = material_law(material)
        return [QuadratureTerm(full, law.kernel, law.params)]
    reduced = reference_field(mesh, intorder=REDUCED_QUADRATURE_ORDER)
    if not np.array_equal(reduced.conn, full.conn):  # both must scatter through one pattern
        raise RuntimeError("full and reduced quadrature fields number their dofs differently")
    iso, vol = split
    return [QuadratureTerm(full, iso.kernel, iso.params), QuadratureTerm(reduced, vol.kernel, vol.params)]


def _term_forces(u: np.ndarray, t: QuadratureTerm, tangent: bool):
    """One term's cell forces: the law's disk-cached specialisation if it has
    one (no compile in a new process), else the generic kernel."""
    kern = element_forces_for(t.kernel)
    if kern is not None:
        return kern(u, t.field.conn, t.field.dNdX, t.field.w, t.params, tangent)
    return element_forces(u, t.field.conn, t.field.dNdX, t.field.w, t.kernel, t.params, tangent)


def internal_forces(u: np.ndarray, terms: list[QuadratureTerm], tangent: bool):
    """Cell internal forces, tangents, energies and smallest det F, summed over ``terms``.

    ``u`` is the displacement (n_dofs,), m.  Returns ``(re, Ke, energy, min_J)``
    as :func:`cfsgen.solvers.mechanics.kernels.element_forces` does (N, N/m, J, -): the
    sums over the energy parts (each integrated with its own rule), so
    residual and tangent are the exact first and second derivatives of the
    summed discrete energy; min_J is the smallest det F over all point sets.
    """
    t0, *rest = terms
    re, Ke, energy, min_J = _term_forces(u, t0, tangent)
    for t in rest:
        re2, Ke2, energy2, min_J2 = _term_forces(u, t, tangent)
        re += re2
        if tangent:
            Ke += Ke2
        energy += energy2
        np.minimum(min_J, min_J2, out=min_J)
    return re, Ke, energy, min_J


class Solid:
    """A hyperelastic body on a reference mesh: energy parts, internal forces, gravity.

    Parameters
    ----------
    mesh : the body's hexahedral or tetrahedral mesh (reference coordinates, m; quadratic fields on it).
    material : the material law's config.
    quadrature_order : exact degree of the full rule.
    sri : integrate the volumetric part of split laws at 2x2x2 Gauss (see
        :class:`cfsgen.solvers.mechanics.Mechanics`).
    density : mass density for the gravity load, kg/m^3, or None for none.
    """

    def __init__(self, mesh: MeshHex, material: Material, quadrature_order: int, sri: bool, density: float | None = None):
        self.terms = integration_terms(mesh, material, quadrature_order, sri)
        self.field: ReferenceField = self.terms[0].field
        self.field_reduced: ReferenceField | None = self.terms[1].field if len(self.terms) > 1 else None
        self.element_dofs = self.field.element_dofs()
        self.gravity = np.zeros(self.field.n_dofs)  # dead load, N
        if density is not None:
            vol_w = np.bincount(self.field.conn.ravel(), weights=_shape_integrals(self.field).ravel(), minlength=self.field.n_nodes)
            self.gravity[2::3] = -density * GRAVITY * vol_w

    @property
    def n_dofs(self) -> int:
        return self.field.n_dofs

    def internal_forces(self, u: np.ndarray, tangent: bool):
        """Cell forces, tangents, energies and smallest det F at ``u`` (m); see :func:`internal_forces`."""
        return internal_forces(u, self.terms, tangent)

    def nodal_forces(self, u: np.ndarray) -> np.ndarray:
        """Assembled internal forces at ``u`` (m): ``(f_int, min_J)``, f_int (n_nodes, 3) in N,
        min_J the smallest det F of each cell (over all point sets)."""
        re, _, _, min_J = self.internal_forces(u, False)
        f_int = np.zeros(self.n_dofs)
        scatter_vector(re, self.element_dofs, f_int)
        return f_int.reshape(-1, 3), min_J


def _shape_integrals(fld) -> np.ndarray:
    """(n_cells, n_a) integral of each shape function over its cell, m^3."""
    vals = np.stack([fld.basis.basis[a][0].value for a in range(fld.n_local)], axis=0)  # (n_a, nel, nqp)
    return np.einsum("ceq,eq->ec", vals, fld.w)
