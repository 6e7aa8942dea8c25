"""Quasi-static finite-strain mechanics of a scene's body (total Lagrangian, Q2 hexahedra).

:class:`Mechanics` puts together, for one scene and discretisation, the
parts of the problem, each in its module the way FElupe separates body,
boundary conditions, step and job:

* :mod:`.body`: the solid, its energy parts (selective reduced integration),
  internal forces and gravity;
* :mod:`.constraints`: the clamp, the rigid tip plate (master-slave
  elimination) and the dead tip loads;
* :mod:`.chamber`: the follower pressure on the chamber walls and the gas law;
* :mod:`.equilibrium`: residual and tangent at one load;
* :mod:`.stepping`: frames, sub-stepping and the predictor;
* :mod:`.records`: :class:`FrameResult` and the post-processing of a frame;
* :mod:`.probes`: the displacement at points, for the electrostatics.

Everything here depends only on the reference geometry (mesh, quadrature
data, sparsity patterns) and is computed once; :meth:`Mechanics.episode` is
a generator of :class:`FrameResult` records, one per frame, each an
equilibrium continued from the previous one, with automatic sub-stepping
where Newton fails or an element inverts.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, Iterator

import numpy as np

from cfsgen.config import Discretisation, Scene
from cfsgen.solvers.core.fem import FacetField, ReferenceField, facet_field
from cfsgen.solvers.core.linear import default_factorizer
from cfsgen.solvers.mechanics.loads import LoadState, load_program
from cfsgen.solvers.mechanics.materials import material_law
from cfsgen.solvers.mechanics import stepping
from cfsgen.solvers.mechanics.body import Solid
from cfsgen.solvers.mechanics.chamber import ChamberLoad, is_pressurised
from cfsgen.solvers.mechanics.constraints import Constraints, Supports
from cfsgen.solvers.mechanics.equilibrium import evaluator
from cfsgen.solvers.mechanics.probes import DisplacementProbes
from cfsgen.solvers.mechanics.records import FrameResult, record
from cfsgen.solvers.mechanics.mesh import BodyMesh, body_mesh
from cfsgen.solvers.mechanics.meshfile import scene_body_mesh
from cfsgen.solvers.mechanics.newton import Evaluation, NewtonResult, TangentStore, newton, quasi_newton

log = logging.getLogger(__name__)

__all__ = ["Mechanics", "scene_mesh"]


def scene_mesh(scene: Scene, disc: Discretisation | None = None) -> BodyMesh:
    """The body mesh the mechanics of ``scene`` runs on: a structured box mesh at the level (trilinear
    cells), the O-grid of a cylinder at the level (curved cells, :mod:`.roundmesh`), or the scene's mesh
    file (read and checked; the level is not used)."""
    if scene.geometry.mesh is not None:
        return scene_body_mesh(scene)
    return body_mesh(scene, disc)  # a box, or a cylinder's O-grid


class Mechanics:
    """Reference-geometry data and solvers of a scene's mechanics.

    Parameters
    ----------
    scene : the scene (geometry, material, discretisation).
    disc : override of ``scene.discretisation``.
    factorize : linear solver, ``factorize(A) -> solve`` (see :mod:`cfsgen.solvers.core.linear`);
        default Pardiso if available, else SuperLU.

    Notes
    -----
    Selective reduced integration (SRI; ``disc.selective_reduced_integration``,
    on by default, OUR choice).  For a law with an isochoric/volumetric split,
    W = W_iso + bulk/2 (J - 1)^2 (Ogden), the isochoric part is integrated at
    the full rule (``quadrature_order``, 3x3x3 Gauss) and the volumetric part
    at 2x2x2 Gauss: two calls of the same element kernel on two quadrature
    sets, summed.  Energy, residual and tangent are those of one discrete
    energy (the sum of both quadratures), so Newton and its line search see a
    consistent potential.  Why: with nu = 0.49 the fully integrated 27-node
    hexahedron locks volumetrically; SRI removes most of the actuator's
    level-0 pressure error and of a nu = 0.49 cantilever's tip error
    (BENCHMARKS.md, "Actuator mechanics: selective reduced integration";
    tests/solvers/mechanics/test_sri.py).  Cost: one more kernel pass over 8 points per
    cell (the sparse factorisation dominates a frame) and one more numba
    kernel, compiled once and cached on disk (:mod:`cfsgen.solvers.mechanics.law_kernels`).
    SVK and the compressible neo-Hookean law have no such split and are
    always fully integrated (see :func:`cfsgen.solvers.mechanics.materials.volumetric_split`).
    """

    def __init__(self, scene: Scene, disc: Discretisation | None = None, factorize=None):
        self.scene = scene
        self.disc = disc or scene.discretisation
        # Every law is hyperelastic and every episode's load dead, prescribed or
        # a uniform pressure on a closed chamber (conservative: its load
        # stiffness is symmetric), so the tangents are symmetric and Pardiso
        # factorises them faster as such (BENCHMARKS.md, "Throughput" and
        # "Actuator mechanics: where its time goes").  The factorizer checks
        # only the first matrix of each pattern, so a load that breaks the
        # symmetry later (a wall pressure that differs between facets, as the
        # flow-skip study applies) gets a general factorizer of its own
        # (:meth:`factorizer_for`).
        self.factorize = factorize or default_factorizer(symmetric=True)
        self._general = None if factorize else default_factorizer(symmetric=False)
        self.body: BodyMesh = scene_mesh(scene, self.disc)
        q = self.disc.quadrature_order
        # the whole law, for point evaluations; cell forces go through self.solid
        self.law, self.law_numpy, self.params = material_law(scene.material)
        self.solid = Solid(self.body.mesh, scene.material, q, self.disc.selective_reduced_integration,
                           density=scene.material.density if scene.gravity else None)
        self.field: ReferenceField = self.solid.field
        self.field_reduced: ReferenceField | None = self.solid.field_reduced
        self._edofs = self.solid.element_dofs
        bounds = self.body.boundaries
        self.tip: FacetField = facet_field(self.body.mesh, bounds["tip"], intorder=q)
        self.chamber: FacetField | None = facet_field(self.body.mesh, bounds["chamber"], intorder=q) if "chamber" in bounds else None
        self.chamber_load = ChamberLoad(self.chamber, self.field.X) if self.chamber is not None else None
        basis = self.field.basis
        tip_nodes = np.unique(basis.get_dofs(bounds["tip"]).all())
        w = self.tip.nodal_weights(self.field.n_nodes)
        self.supports = Supports(
            self.field.X,
            clamp_nodes=np.unique(basis.get_dofs(bounds["clamp"]).all()),
            tip_nodes=tip_nodes,
            tip_weights=w[tip_nodes] / w[tip_nodes].sum(),  # area weights, sum 1
            element_dofs=self._edofs,
            chamber_conn=None if self.chamber is None else self.chamber.conn,
        )
        self.clamp_nodes = self.supports.clamp_nodes
        self.tip_nodes = self.supports.tip_nodes
        self.tip_weights = self.supports.tip_weights
        self.tip_centroid = self.supports.tip_centroid
        # characteristic force: E * L^2 (stiffness scale of the whole body)
        size = max(scene.geometry.body.size)
        stiff = getattr(scene.material, "E", None) or 3 * scene.material.shear_modulus
        self.force_scale = stiff * size**2
        self.probes = DisplacementProbes(basis)

    # ----------------------------------------------------------- structure
    @property
    def n_dofs(self) -> int:
        return self.field.n_dofs

    @property
    def selective_reduced_integration(self) -> bool:
        """Whether the volumetric energy is integrated at the reduced rule (see the class notes)."""
        return self.field_reduced is not None

    def internal_forces(self, u: np.ndarray, tangent: bool):
        """Cell internal forces, tangents, energies and smallest det F at displacement ``u`` (m).

        See :func:`cfsgen.solvers.mechanics.body.internal_forces` (with or without selective reduced integration).
        """
        return self.solid.internal_forces(u, tangent)

    def constraints(self, kind: str) -> Constraints:
        """Dof elimination for ``kind`` in {"clamp", "plate_free", "plate_fixed"} (cached)."""
        return self.supports.constraints(kind)

    def _chamber(self) -> ChamberLoad:
        if self.chamber_load is None:
            raise ValueError(f"scene {self.scene.name!r} has no chamber")
        return self.chamber_load

    @property
    def rest_chamber_volume(self) -> float:
        """Chamber volume at rest, m^3 (from the same surface integral as every frame)."""
        return self._chamber().rest_volume

    @property
    def chamber_walls(self) -> tuple[np.ndarray, np.ndarray]:
        """Which chamber wall each chamber facet lies on, and the facets' reference centroids.

        See :attr:`cfsgen.solvers.mechanics.chamber.ChamberLoad.walls`: ``wall``
        (n_facets,) numbers the walls of :data:`~cfsgen.solvers.mechanics.chamber.CHAMBER_WALLS`, ``centroid``
        (n_facets, 3) in m, in the order of ``self.chamber.facets``.
        """
        return self._chamber().walls

    def _chamber_args(self):
        return self._chamber().args

    # ----------------------------------------------------------- state maps
    def prescribed(self, load: LoadState) -> np.ndarray:
        """The affine part g of u = g + T q (plate motion; zero elsewhere), m."""
        return self.supports.prescribed(load)

    def displacement(self, q: np.ndarray, load: LoadState, cons: Constraints) -> np.ndarray:
        """Full displacement (n_dofs,) from reduced unknowns q, m."""
        return self.supports.displacement(q, load, cons)

    # ----------------------------------------------------------- evaluation
    def evaluator(self, load: LoadState, cons: Constraints) -> tuple[Callable[[np.ndarray, bool], Evaluation], dict]:
        """``evaluate(q, tangent)`` for Newton at ``load``, and a dict it fills with diagnostics.

        See :func:`cfsgen.solvers.mechanics.equilibrium.evaluator`.
        """
        if is_pressurised(load) and self.chamber_load is None:
            raise ValueError(f"scene {self.scene.name!r} has no chamber to pressurise")
        return evaluator(self.solid, self.supports, self.chamber_load, self.factorizer_for(load), load, cons)

    def factorizer_for(self, load: LoadState):
        """The tangent's linear solver at ``load``: the symmetric one, or the general
        one where a wall pressure that differs between facets makes the tangent
        non-symmetric (its follower stiffness is symmetric only for a uniform
        pressure on the closed chamber).  A factorizer given to the constructor
        is used for every load."""
        if self._general is None or _symmetric_tangent(load):
            return self.factorize
        return self._general

    def solve_load(self, load: LoadState, q0: np.ndarray, cons: Constraints, store: TangentStore | None = None,
                   **newton_opts) -> tuple[NewtonResult, dict]:
        """One Newton solve at ``load`` from ``q0`` (no sub-stepping); ``newton_opts`` go to
        :func:`cfsgen.solvers.mechanics.newton.newton`, or, with a ``store`` of the last
        factorised tangent, to :func:`cfsgen.solvers.mechanics.newton.quasi_newton`
        (same convergence test and tolerance)."""
        evaluate, diag = self.evaluator(load, cons)
        tol = {"scale": max(diag["f_ext_norm"], 1e-12 * self.force_scale), "atol": 1e-13 * self.force_scale}
        if store is None:
            return newton(q0, evaluate, **tol, **newton_opts), diag
        return quasi_newton(q0, evaluate, store, **tol, **newton_opts), diag

    # ----------------------------------------------------------- frames
    def resolve(self, rec: FrameResult, load: LoadState, max_iter: int = 25) -> FrameResult:
        """The equilibrium of frame ``rec.frame`` under a modified ``load``, from ``rec``'s state.

        For perturbations of one recorded frame (an extra wall pressure, say):
        equilibria here depend only on the load, not on the path, so Newton
        starts from the recorded displacement without sub-stepping.  ``rec``
        must be a converged frame with its displacement kept; the load must
        use the same kind of boundary condition.  Raises if Newton fails.
        """
        if rec.u is None or not rec.converged:
            raise ValueError(f"frame {rec.frame}: resolve needs a converged record with its displacement")
        if load.constraint_kind != rec.load.constraint_kind:
            raise ValueError(f"frame {rec.frame}: load has constraint {load.constraint_kind!r}, the record {rec.load.constraint_kind!r}")
        cons = self.constraints(load.constraint_kind)
        q0 = self.supports.reduced_unknowns(rec.u, rec.load, cons)
        t0 = time.perf_counter()
        res, _ = self.solve_load(load, q0, cons, max_iter=max_iter)
        if not res.converged:
            raise RuntimeError(f"frame {rec.frame}: Newton failed under the modified load ({res.reason})")
        stats = {"iterations": res.iterations, "substeps": 1, "history": res.residual_history}
        return self._record(rec.frame, res.x, load, cons, stats, True, time.perf_counter() - t0)

    def episode(
        self,
        family,
        frames: int | None = None,
        max_depth: int = 7,
        predictor: bool = True,
        keep_u: bool = True,
        max_iter: int = 25,
        reuse_tangent: bool = True,
        predictor_degree: int = 3,
    ) -> Iterator[FrameResult]:
        """Solve frames 0 (rest) .. n of ``family``, yielding one record per frame.

        ``max_iter`` Newton iterations are allowed per (sub-)step.  With
        ``reuse_tangent`` (the default) the episode keeps its last factorised
        tangent from solve to solve and frame to frame, and corrects with it
        (:func:`cfsgen.solvers.mechanics.newton.quasi_newton`), factorising
        anew only where the residual stops contracting; without it, every
        Newton iteration factorises its own tangent
        (:func:`cfsgen.solvers.mechanics.newton.newton`).  Both stop on the
        same test, so their frames agree within Newton's tolerance.  With
        ``predictor``, a frame starts from the extrapolation of degree
        ``predictor_degree`` through the last frames
        (:func:`cfsgen.solvers.mechanics.stepping.frames`).

        A frame that fails even after ``max_depth`` halvings of its load step
        is yielded with ``converged=False`` and the episode stops there
        (see :mod:`cfsgen.solvers.mechanics.stepping`).
        """
        program = load_program(family)
        n = family.frames if frames is None else frames
        cons = self.constraints(program(0.0).constraint_kind)

        store = TangentStore() if reuse_tangent else None

        def solve(load: LoadState, q0: np.ndarray) -> NewtonResult:
            # the quasi-Newton updates are BFGS's, for a residual that is an
            # energy's gradient: loads whose tangent is not symmetric take Newton
            return self.solve_load(load, q0, cons, store if _symmetric_tangent(load) else None, max_iter=max_iter)[0]

        q0 = np.zeros(cons.n_red)
        yield self._record(0, q0, program(0.0), cons, None, keep_u)
        for step in stepping.frames(solve, program, n, q0, max_depth=max_depth, predictor=predictor,
                                    degree=predictor_degree):
            if not step.converged:
                s = step.stats
                yield FrameResult(frame=step.frame, converged=False, iterations=s["iterations"], substeps=s["substeps"],
                                  residual_history=s["history"], time_s=step.time_s, reason=s["reason"], load=step.load)
                return
            yield self._record(step.frame, step.q, step.load, cons, step.stats, keep_u, step.time_s)

    def _record(self, t, q, load, cons, stats, keep_u, elapsed=0.0) -> FrameResult:
        return record(self.solid, self.supports, self.chamber_load, t, q, load, cons, stats, keep_u, elapsed)

    # ----------------------------------------------------------- probes
    def displacement_at(self, u: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Evaluate a displacement field at reference points (3, n) inside the body, m -> (3, n) (cached matrices)."""
        return self.probes.at(u, points)

    def displacement_function(self, u: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """``u`` as a callable X (3, n) -> u (3, n) (the interface of the capacitance solver)."""
        return self.probes.function(u)


def _symmetric_tangent(load: LoadState) -> bool:
    """Whether the tangent at ``load`` is symmetric: every load but a wall pressure that
    differs between facets is conservative (see :meth:`Mechanics.factorizer_for`)."""
    wall = load.wall_pressure
    return wall is None or np.ptp(np.asarray(wall, dtype=float)) == 0
