"""Capacitances of every frame on its deformation: the coupling of the two solves.

Calibrated readouts follow the paper's Eq. 5, c = (C - C_rest) / C_rest, with
C_rest from the same scene and discretisation (cached on disk).  Two solvers
can make them, chosen by the scene's ``discretisation.electrostatics_level``:

* the surface boundary elements (``surface``, ``surface-x2``, ``surface-x4``:
  :mod:`cfsgen.solvers.bem.surface`): panels on the mechanics' own boundary
  faces, open space exact by construction (the arm's default);
* the finite elements on an air grid around a box (the ``h...`` presets:
  :mod:`cfsgen.solvers.electrostatics`).

Where the absolute readouts' rest value comes from is
``discretisation.rest_anchor``, for either solver: C = C_rest,anchor (1 + c),
with c the solver's own.  ``"extrapolated"`` (the arm's default): the surface
solver's own rest readouts at three refinements (``surface``, ``surface-x2``,
``surface-x4``) extrapolated to zero panel size with the order each readout
shows (:func:`extrapolated_rest`); ``"bem"``: the flat-panel boundary element
solver's open-space value (the actuator's default); ``"none"``: the solver's
own rest value at its level.  Both solvers converge at first order at rest
(the air grid's own values read 2-13 % high at the levels an episode can
afford, the surface level ``surface`` about 0.6-1.0 % low), while their
relative changes c are accurate to a fraction of their range
(``cfs-bench reference``, ``cfs-bench surface``, ``cfs-bench accuracy``).
"""

from __future__ import annotations

import numpy as np

from cfsgen.config import Scene, config_hash
from cfsgen.solvers.mechanics import FrameResult, Mechanics

__all__ = ["FrameCapacitance", "extrapolated_rest", "extrapolated_rest_path", "readout_coords", "surface_rest", "surface_rest_path", "ORDER_RANGE"]


def _mesh_file_digest(scene: Scene) -> str:
    """A digest of the body's mesh file's bytes ('' for a built-in body): a config names the file by its
    path, and a file meshed again at the same path must not find the old one's rest values."""
    import hashlib

    mesh = getattr(scene.geometry, "mesh", None)
    if mesh is None:
        return ""
    with open(mesh.path, "rb") as f:
        return "-" + hashlib.sha256(f.read()).hexdigest()[:12]


def surface_rest_path(scene: Scene, settings):
    """The cache file of ``scene``'s surface rest readouts at ``settings`` (a SurfaceSettings)."""
    from cfsgen.io import cache_dir
    from cfsgen.solvers.bem.surface_levels import settings_key

    key = settings_key(settings).replace(":", "-")
    return cache_dir() / f"crest-{scene.name}-{config_hash(scene)}{_mesh_file_digest(scene)}-{key}.h5"


def rest_surface_digest(scene: Scene) -> str:
    """A digest of what the surface rest readouts depend on: the body, its electrodes and layers, the
    permittivity and the mechanics mesh whose faces the panels refine (not the material's stiffness,
    the loads or the electrostatics level), so that scenes differing only in those share one value."""
    import hashlib
    import json

    d = scene.discretisation
    blob = {"geometry": scene.geometry.model_dump(mode="json"), "electrodes": [e.model_dump(mode="json") for e in scene.electrodes],
            "layers": scene.layers, "eps_r": scene.material.eps_r,
            "mesh": [d.level, d.cells_xy, d.cells_z, d.corner_grading]}
    if _mesh_file_digest(scene):  # only for file bodies: the built-ins' digests stay as shipped
        blob["mesh_file"] = _mesh_file_digest(scene)
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


def extrapolated_rest_path(scene: Scene):
    """The cache file of ``scene``'s extrapolated surface rest readouts (:func:`extrapolated_rest`)."""
    from cfsgen.io import cache_dir
    from cfsgen.solvers.bem.surface import SurfaceSettings
    from cfsgen.solvers.bem.surface_levels import settings_key

    key = settings_key(SurfaceSettings()).replace(":", "-")
    return cache_dir() / f"crest-extrapolated-{rest_surface_digest(scene)}-{key}.h5"  # no name: any scene with this body


def surface_rest(scene: Scene, solver, settings) -> np.ndarray:
    """C_rest (F) of every readout by the surface solver ``solver`` (of ``scene`` with ``settings``), cached on disk."""
    from cfsgen.io import cached_array
    from cfsgen.solvers.bem.surface_levels import settings_key

    path = surface_rest_path(scene, settings)

    def compute():
        res = solver.solve(None)
        return res.C, {"K": res.K}, {"scene": scene.name, "config_hash": config_hash(scene),
                                     "settings": settings_key(settings), "panels": int(res.panels)}

    return cached_array(path, compute)


#: observed orders an extrapolation accepts (the arm at rest: 1.0-1.9); outside, the finest value is used
ORDER_RANGE = (0.5, 3.0)


def extrapolated_rest(scene: Scene, mech: Mechanics, use_cache: bool = True) -> tuple[np.ndarray, dict]:
    """The surface solver's open-space C_rest (F) of every readout, extrapolated to zero panel size.

    Three solves at refinements 0, 1, 2 of the default panels (every panel size halved each
    time; ``surface``, ``surface-x2``, ``surface-x4``), and per readout the order the three show,
    ``p = log2((C1 - C0) / (C2 - C1))``: checked, not assumed.  Within :data:`ORDER_RANGE` the
    value is ``C2 + (C2 - C1) / (2^p - 1)``, else (a sequence not yet in its asymptotic range)
    the finest value C2, logged.  Cached on disk by the scene, the solver's version and the
    panels; returns the values and a record of a computed extrapolation (its orders and how many
    readouts fell back; empty when the values come from the cache, whose file keeps the same as
    attributes beside the three sequences).  The key is :func:`rest_surface_digest`: the refinements' solves
    cost tens of seconds (10,688 panels on the arm), once per body, electrodes and mesh.
    """
    import json
    import logging

    from cfsgen.io import cached_array
    from cfsgen.solvers.bem.surface import SurfaceSettings, SurfaceSolver
    from cfsgen.solvers.bem.surface_levels import settings_key

    base = SurfaceSettings()
    path = extrapolated_rest_path(scene)
    record = {}

    def compute():
        C = np.array([SurfaceSolver(scene, mech, base.refined(k)).solve(None).C for k in range(3)])
        d1, d2 = C[1] - C[0], C[2] - C[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.log2(d1 / d2)
        ok = np.isfinite(p) & (p >= ORDER_RANGE[0]) & (p <= ORDER_RANGE[1])
        ext = np.where(ok, C[2] + d2 / np.where(ok, 2.0 ** p - 1.0, 1.0), C[2])
        if not ok.all():
            logging.getLogger(__name__).warning(
                "rest extrapolation: %d readout(s) outside the order range %s; their finest value is used",
                int((~ok).sum()), ORDER_RANGE)
        attrs = {"scene": scene.name, "surface_digest": rest_surface_digest(scene), "settings": settings_key(base),
                 "orders": json.dumps(np.where(np.isfinite(p), p, -1.0).round(3).tolist()),
                 "fell_back": int((~ok).sum())}
        record.update(attrs)
        return ext, {"sequence": C}, attrs

    return cached_array(path, compute, use_cache), record


class FrameCapacitance:
    """Computes each frame's readouts on the frame's deformed body.

    ``kind`` is ``"surface"`` or ``"grid"`` (which solver), ``level`` the preset's name and
    ``settings`` a description of its settings, as datasets record them.
    """

    def __init__(self, scene: Scene, mech: Mechanics, es=None):
        from cfsgen.resolve import electrostatics_of
        from cfsgen.solvers.electrostatics.levels import EsLevel

        self.scene = scene
        self.mech = mech
        self.es_level = es if es is not None else electrostatics_of(scene)
        self.level = scene.discretisation.electrostatics_level  # the preset's name, as datasets record it
        self.C_open = None
        if isinstance(self.es_level, EsLevel):
            from cfsgen.solvers.electrostatics import get_solver, rest_capacitances
            from cfsgen.solvers.electrostatics.api import level_key

            self.kind = "grid"
            self.settings = level_key(self.es_level)
            self.solver = get_solver(scene, self.es_level)
            self.C_rest = rest_capacitances(scene, self.es_level)
        else:
            from cfsgen.solvers.bem.surface import SurfaceSolver
            from cfsgen.solvers.bem.surface_levels import settings_key

            self.kind = "surface"
            self.settings = settings_key(self.es_level)
            self.solver = SurfaceSolver(scene, mech, self.es_level)
            self.C_rest = surface_rest(scene, self.solver, self.es_level)
        anchor = scene.discretisation.rest_anchor
        if anchor == "bem":
            from cfsgen.solvers.bem.api import open_space_rest

            self.C_open = open_space_rest(scene)
        elif anchor == "extrapolated":
            self.C_open, _ = extrapolated_rest(scene, mech)
        self._last = None

    def anchored(self, C: np.ndarray) -> np.ndarray:
        """Absolute readouts (same units as ``C``, F) of readouts ``C`` (..., readout): the solver's own
        (``rest_anchor="none"``), else the anchor's rest value times C / C_rest (module notes)."""
        if self.C_open is None:
            return C
        return self.C_open * (C / self.C_rest)

    def __call__(self, rec: FrameResult):
        """Capacitance result (``.C`` in F, ``.timings``, diagnostics) of one converged frame."""
        if self.kind == "surface":
            self._last = self.solver.solve(rec.u)
        else:
            self._last = self.solver.solve(self.mech.displacement_function(rec.u))
        return self._last

    def potential_field(self, margin: float = 0.15):
        """The last frame's field of the first excitation, for VTK output, or None.

        Air grid: (points (n, 3) m, hexahedra (m, 8) in VTK vertex order, phi (n,) V)
        restricted to cells whose reference centroid lies within ``margin`` (m)
        of the body's box (the far air would make every file tens of MB).  The
        surface solver has no volume field: None (its panels' charges are in
        the solve's result).
        """
        if self.kind == "surface":
            return None
        from cfsgen.plots.vtk import vtk_hex_order

        x, phi = self.solver.last_potential(0)
        mesh = self.solver.last_grid.mesh
        lo = np.array(self.scene.geometry.body.lo) - margin
        hi = np.array(self.scene.geometry.body.hi) + margin
        c = mesh.p[:, mesh.t].mean(axis=1)
        keep = np.all((c >= lo[:, None]) & (c <= hi[:, None]), axis=0)
        t = mesh.t[:, keep]
        used, inv = np.unique(t, return_inverse=True)
        cells = inv.reshape(t.shape).T[:, vtk_hex_order(mesh)]
        return x[:, used].T, cells, phi[used]


def readout_coords(scene: Scene) -> dict[str, tuple[str, np.ndarray]]:
    """Coordinates naming each readout's layer and electrodes (1-based)."""
    pairs = np.array(scene.readout_pairs())
    return {
        "layer": ("readout", pairs[:, 0], {"units": "1", "long_name": "electrode layer of the readout (1-based)"}),
        "electrode_i": ("readout", pairs[:, 1], {"units": "1", "long_name": "first electrode of the readout (1-based)"}),
        "electrode_j": ("readout", pairs[:, 2], {"units": "1", "long_name": "second electrode of the readout (1-based)"}),
    }
