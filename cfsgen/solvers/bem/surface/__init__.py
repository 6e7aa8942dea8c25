"""Surface boundary elements: open-space capacitances on the mechanics' own curved surface.

The electrostatics of a frame without any air: the potential is the single
layer of the total (free + polarisation) surface charge on the body's
surface, so open space is exact by construction.  The surface is the
mechanics' own: one 9-node patch per boundary face of the hex27 mesh (or
per 6-node triangle of a tet10 mesh, collapsed into a patch), moved by the
frame's nodal displacement, so the deformed geometry is exactly the
mechanics' (biquadratic, or quadratic on triangles; no faceting) and the
electrodes, rectangles in reference coordinates, stretch with the body.

Modules, one idea each:

* :mod:`.geometry`: the biquadratic patch map; :class:`SurfaceGeometryError`;
* :mod:`.triangles`: a 6-node triangle as the patch collapsed at one edge (exact);
* :mod:`.patches`: patches from the mechanics mesh (:func:`~.patches.mechanics_patches`)
  and closed-form test bodies (cubed sphere, cube, disc, plates, any 6-node triangles);
* :mod:`.panels`: recursive refinement of each patch's parameter square towards
  electrode edges and folds (thin across, long along, never a line across the
  surface), and the r^-1/2 weighted basis of panels along an electrode edge;
* :mod:`.quadrature`: rules (Gauss, Duffy, the weight-absorbing parameter maps)
  and :func:`~.quadrature.assemble_numpy`, the numpy twin of the kernel;
* :mod:`.kernels`: the numba assembly of the dense single-layer and
  normal-field matrices over row ranges;
* :mod:`.mirror`: the mirror planes of the panels, and the split of a frame that keeps
  them into their classes of charge on one fundamental domain (exact, 2^m times less work);
* :mod:`.solve`: settings, the collocation system and its LU solve.

Public API (for the episode)::

    from cfsgen.solvers.bem.surface import SurfaceSettings, SurfaceSolver, SurfaceGeometryError

    solver = SurfaceSolver(scene, mechanics, SurfaceSettings())   # once per scene
    res = solver.solve(frame.u)          # frame.u: FrameResult.u (n_dofs,), m; None or zeros = rest
    res.K          # (n_e, n_e) Maxwell matrix, F
    res.C          # readouts, F, in scene.readout_pairs() order (as CapacitanceResult.C)
    res.panels, res.iterations, res.mirrors, res.timings, res.points, res.charge, res.electrode

``SurfaceSettings`` is a frozen dataclass (defaults are our choice, sizes in
units of the smallest electrode width); ``settings.key()`` names it for caches
and datasets, ``settings.refined(k)`` halves every panel size k times.
``solve`` raises :class:`SurfaceGeometryError` (``.reason`` "degenerate_panel"
or "self_contact") where the deformed surface cannot carry the solve; the
episode should record ``str(err)`` as the frame's failure reason.
"""

from cfsgen.solvers.bem.surface.geometry import SurfaceGeometryError
from cfsgen.solvers.bem.surface.solve import (
    EPS0,
    KeptFactor,
    SurfaceResult,
    SurfaceSettings,
    SurfaceSolver,
    SurfaceSystem,
    solve_patches,
)

__all__ = ["EPS0", "KeptFactor", "SurfaceGeometryError", "SurfaceResult", "SurfaceSettings", "SurfaceSolver", "SurfaceSystem",
           "solve_patches"]
