"""One episode = one pure call: (scene, load family, level) -> xarray dataset.

``cfs-sim`` runs one episode through :func:`run_episode`; ``cfs-gen`` runs many
through the same function.  The frames come from the mechanics generator;
per frame, the capacitance solve (when enabled) acts on that deformation.
"""

from __future__ import annotations

import json
import logging
import time
from typing import Callable

import numpy as np
import xarray as xr

from cfsgen.config import Scene, config_hash
from cfsgen.pipeline.coupling import FrameCapacitance, readout_coords
from cfsgen.solvers.mechanics import FrameResult, Mechanics

log = logging.getLogger(__name__)

__all__ = ["run_episode", "EpisodeFailed", "mechanics_dataset", "with_capacitances"]


class EpisodeFailed(RuntimeError):
    """A frame did not converge even after sub-stepping; the message says why."""


def run_episode(
    scene: Scene,
    load,
    *,
    mechanics: Mechanics | None = None,
    capacitance: bool = True,
    on_frame: Callable[[FrameResult], None] | None = None,
    keep_fields: bool = False,
    store_displacement: bool = False,
    store_surface: bool = False,
    electrostatics=None,
) -> xr.Dataset:
    """Simulate one episode and return it as a dataset (frames 1..n).

    Parameters
    ----------
    scene : the scene (its ``discretisation`` sets the level).
    load : a load-family config (``Bending``, ``TwistBend``, ...).
    mechanics : a prepared :class:`Mechanics` of this scene to reuse (its
        reference-geometry data is the expensive part of start-up).
    capacitance : also solve the electrostatics of every frame.
    on_frame : called with every frame record (progress bars hang here).
    keep_fields : keep every frame's displacement field in the records (memory).
    store_displacement : add the mechanics displacement of every node and frame
        (``node_displacement``, mm) so that figures can draw the deformed body.
    electrostatics : the scene's resolved electrostatics settings
        (:attr:`cfsgen.resolve.Resolved.es_level`), as the commands hand them
        over; None: resolved here from the scene.
    store_surface : keep the stored mechanics: the boundary nodes' displacement of
        every frame (``surface_displacement``, m, exact) and the mechanics digest, from
        which :func:`cfsgen.pipeline.stored.readouts_from_stored` gives the readouts of
        any other electrode layout without running the mechanics again.

    Raises
    ------
    EpisodeFailed
        when a frame does not converge.
    """
    if load.family not in scene.families:
        raise ValueError(f"scene {scene.name!r} does not support family {load.family!r} (supports {scene.families})")
    mech = mechanics or Mechanics(scene)
    cap = FrameCapacitance(scene, mech, electrostatics) if capacitance else None
    frames, caps, node_u, surf_u = _solve_frames(mech, cap, load, on_frame, keep_fields, store_displacement, store_surface)
    ds = mechanics_dataset(scene, load, mech, frames)
    if store_surface:
        from cfsgen.pipeline.stored import with_surface

        ds = with_surface(ds, scene, load, mech, surf_u)
    if store_displacement:
        ds["node_reference"] = (("node", "component"), 1e3 * mech.field.X, {"units": "mm", "long_name": "reference position of the mechanics nodes"})
        ds["node_displacement"] = (("frame", "node", "component"), np.array(node_u), {"units": "mm", "long_name": "displacement of the mechanics nodes"})
    if cap is not None:
        ds = with_capacitances(ds, scene, cap, caps)
    return ds


def _solve_frames(mech: Mechanics, cap: FrameCapacitance | None, load, on_frame, keep_fields: bool,
                  store_displacement: bool, store_surface: bool = False) -> tuple[list[FrameResult], list, list[np.ndarray], list[np.ndarray]]:
    """The frame loop: mechanics, then (with ``cap``) the capacitances of every frame after the rest state.

    Returns the records of frames 1..n, their capacitance results, (with ``store_displacement``)
    the nodal displacements in mm and (with ``store_surface``) the displacement vectors in m; raises :class:`EpisodeFailed` on the first frame that fails.
    """
    records: list[FrameResult] = []
    caps = []
    node_u: list[np.ndarray] = []
    surf_u: list[np.ndarray] = []
    for rec in mech.episode(load):
        if not rec.converged:
            if on_frame is not None:
                on_frame(rec)
            raise EpisodeFailed(f"frame {rec.frame} did not converge: {rec.reason}")
        if cap is not None and rec.frame > 0:
            try:
                caps.append(cap(rec))
                if keep_fields:
                    rec.potential = cap.potential_field()
            except Exception as err:  # an inverted air map is a failed frame, not a number
                raise EpisodeFailed(f"frame {rec.frame}: capacitance solve failed: {err}") from err
        records.append(rec)
        if store_displacement and rec.frame > 0:
            node_u.append(1e3 * rec.u.reshape(-1, 3))
        if store_surface and rec.frame > 0:
            surf_u.append(np.array(rec.u, copy=True))
        if not keep_fields:
            rec.u = None
        if on_frame is not None:
            on_frame(rec)
    return records[1:], caps, node_u, surf_u


def mechanics_dataset(scene: Scene, load, mech: Mechanics, frames: list[FrameResult]) -> xr.Dataset:
    """The episode's dataset schema for the mechanics outputs of ``frames`` (1..n) and the provenance attributes."""
    n = len(frames)
    t = np.arange(1, n + 1)
    comp = ["x", "y", "z"]
    ds = xr.Dataset(coords={"frame": ("frame", t, {"units": "1", "long_name": "frame (load step) number"}),
                            "component": ("component", comp, {"long_name": "Cartesian component"})})
    ds["newton_iterations"] = ("frame", np.array([r.iterations for r in frames]), {"units": "1", "long_name": "Newton steps of the frame (corrections on a kept factorisation count as steps)"})
    ds["factorisations"] = ("frame", np.array([r.tangents for r in frames]), {"units": "1", "long_name": "tangents assembled and factorised for the frame"})
    ds["substeps"] = ("frame", np.array([r.substeps for r in frames]), {"units": "1", "long_name": "load sub-steps of the frame"})
    ds["mechanics_time"] = ("frame", np.array([r.time_s for r in frames]), {"units": "s", "long_name": "wall time of the mechanics solve"})
    ds["min_jacobian"] = ("frame", np.array([r.min_J for r in frames]), {"units": "1", "long_name": "smallest det F of the body"})
    if load.family != "inflation":  # the tip's loads (a body may have a chamber it does not pressurise)
        ds["tip_force"] = (("frame", "component"), np.array([_applied_force(r) for r in frames]), {"units": "N", "long_name": "force applied to the tip"})
        ds["tip_displacement"] = (("frame", "component"), 1e3 * np.array([r.tip_displacement for r in frames]), {"units": "mm", "long_name": "displacement of the tip-face centroid"})
        if frames and frames[0].plate_force is not None:
            ds["plate_reaction_force"] = (("frame", "component"), np.array([r.plate_force for r in frames]), {"units": "N", "long_name": "reaction force on the clamped plate"})
            ds["plate_reaction_moment"] = (("frame", "component"), np.array([r.plate_moment for r in frames]), {"units": "N m", "long_name": "reaction moment on the clamped plate"})
    else:
        ds["pressure"] = ("frame", np.array([r.pressure for r in frames]), {"units": "Pa", "long_name": "chamber gauge pressure"})
        ds["chamber_volume"] = ("frame", 1e9 * np.array([r.chamber_volume for r in frames]), {"units": "mm^3", "long_name": "chamber volume"})
        ds.attrs["chamber_volume_rest_mm3"] = 1e9 * mech.rest_chamber_volume
    ds.attrs.update(
        {
            "scene": scene.name,
            "family": load.family,
            "scene_config": json.dumps(scene.model_dump(mode="json"), sort_keys=True),
            "load_config": json.dumps(load.model_dump(mode="json"), sort_keys=True),
            "config_hash": config_hash(scene),
            "level": scene.discretisation.level,
            "corner_grading": scene.discretisation.corner_grading,
            "mechanics_dofs": mech.n_dofs,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
    )
    for k, v in load.model_dump(mode="json").items():
        ds.attrs[f"load_{k}"] = json.dumps(v) if isinstance(v, (list, tuple)) else v
    return ds


def with_capacitances(ds: xr.Dataset, scene: Scene, cap: FrameCapacitance, caps: list) -> xr.Dataset:
    """``ds`` with the readouts of every frame (pF), their rest values and the electrostatics' own records.

    Every data file records which solver made its readouts and with which settings: the attributes
    ``electrostatics_solver`` ("surface" or "grid"), ``electrostatics_level`` (the preset's name) and
    ``electrostatics_settings`` (the settings' key, with the solver's version).
    """
    C_own = np.array([c.C for c in caps])  # F
    C_h, C0_h = C_own * 1e12, cap.C_rest * 1e12
    calibrated = (C_h - C0_h) / C0_h  # the solver's own rest state: same discretisation (Eq. 5)
    C, C0 = cap.anchored(C_own) * 1e12, cap.anchored(cap.C_rest) * 1e12
    ds = ds.assign_coords({"readout": ("readout", np.arange(C.shape[1]), {"units": "1", "long_name": "readout (electrode pair) index"})}
                          | readout_coords(scene))
    times = np.array([c.timings.get("total", np.nan) for c in caps])
    anchor = scene.discretisation.rest_anchor
    own = ("boundary elements on the deformed body's surface, this level" if cap.kind == "surface"
           else "finite elements, this discretisation")
    how_rest = {"bem": "open space, flat-panel boundary elements (extrapolated in the smallest panel)",
                "extrapolated": "open space, the surface boundary elements at three refinements extrapolated to zero "
                                "panel size where their order is in range, else the finest",
                "none": own}[anchor]
    how = how_rest if anchor == "none" else f"rest value ({how_rest}) times this solver's C / C_rest"
    ds["capacitance"] = (("frame", "readout"), C, {"units": "pF", "long_name": f"mutual capacitance C_ij: {how}"})
    ds["capacitance_rest"] = ("readout", C0, {"units": "pF", "long_name": f"C_ij at rest: {how_rest}"})
    ds["calibrated"] = (("frame", "readout"), calibrated, {"units": "1", "long_name": "(C - C_rest) / C_rest (paper Eq. 5), rest state of the same discretisation"})
    ds["electrostatics_time"] = ("frame", times, {"units": "s", "long_name": "wall time of the electrostatics solve"})
    ds.attrs["rest_anchor"] = anchor
    if cap.kind == "surface":
        if anchor != "none":
            ds["capacitance_rest_own"] = ("readout", C0_h, {"units": "pF", "long_name": f"C_ij at rest: {own}"})
        ds["capacitance_asymmetry"] = ("frame", np.array([c.asymmetry for c in caps]), {"units": "1", "long_name": "largest |K_ij - K_ji| / |K_ij| over the readouts (collocation: a measure of the discretisation error)"})
        ds["electrostatics_corrections"] = ("frame", np.array([c.iterations for c in caps]), {"units": "1", "long_name": "corrections with the episode's kept factorisation (0: a fresh LU)"})
        ds["electrostatics_mirrors"] = ("frame", np.array([c.mirrors for c in caps]), {"units": "1", "long_name": "mirror planes of the deformed surface the solve split by (0: the full system; the same readouts to rounding)"})
        ds.attrs["electrostatics_dofs"] = int(caps[0].panels) if caps else 0
    else:
        ds["capacitance_rest_fem"] = ("readout", C0_h, {"units": "pF", "long_name": f"C_ij at rest: {own}"})
        ds["min_jacobian_air"] = ("frame", np.array([c.min_j_air for c in caps]), {"units": "1", "long_name": "smallest det F of the air map"})
        ds["air_map_variant"] = ("frame", np.array([c.air_map_variant for c in caps]), {"units": "1", "long_name": "air map used: 0 the level's, k > 0 its k-th fallback margins; n + k (n = 1 + fallbacks): map k on the level's grid without far-shell coarsening"})
        ds.attrs["electrostatics_dofs"] = int(caps[0].dofs) if caps else 0
    ds.attrs["electrostatics_solver"] = cap.kind
    ds.attrs["electrostatics_level"] = str(cap.level)
    ds.attrs["electrostatics_settings"] = str(cap.settings)
    return ds


def _applied_force(rec: FrameResult) -> np.ndarray:
    ld = rec.load
    if ld.plate_translation is not None:  # prescribed plate motion: the force it takes
        return rec.plate_force
    if ld.dead_force is not None:
        return np.asarray(ld.dead_force, dtype=float)
    if ld.plate_force is not None:
        return np.asarray(ld.plate_force, dtype=float)
    return np.zeros(3)
