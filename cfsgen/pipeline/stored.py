"""Stored mechanics: an episode's deformed surface kept per frame, and the readouts of any layout from it.

Electrodes have no stiffness: an episode's mechanics is the same for every
electrode layout, only its electrostatics differs.  An episode run with
``run_episode(..., store_surface=True)`` keeps, per frame, the displacement
of every node of the body's boundary (``surface_displacement``, m, over
``surface_node``, the mechanics' node numbers) and a digest of what its
mechanics depends on (``mechanics_digest``: the scene without its
electrodes and layers, the mechanics mesh and the load).
:func:`readouts_from_stored` then computes the readouts of another layout of
the same body from those surfaces alone, without running the mechanics; the
surface boundary element solver reads nothing but the boundary nodes, so the
readouts equal a full run's of that layout bit for bit
(``tests/pipeline/test_stored_mechanics.py``).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import xarray as xr

from cfsgen.config import Scene

__all__ = ["mechanics_digest", "surface_nodes", "with_surface", "readouts_from_stored", "StoredMechanicsError"]

#: what the mechanics of an episode does not depend on (the electrodes ride on the surface), and the
#: discretisation settings that only the electrostatics reads
_LAYOUT_FIELDS = ("electrodes", "layers")
_ELECTROSTATICS_SETTINGS = ("electrostatics_level", "rest_anchor")


class StoredMechanicsError(ValueError):
    """A stored episode cannot give this scene's readouts; the message says why."""


def mechanics_digest(scene: Scene, load) -> str:
    """A digest of everything an episode's mechanics depends on: the scene less its layout, its mesh, the load."""
    from cfsgen.solvers.mechanics.mesh import mechanics_cells

    body = {k: v for k, v in scene.model_dump(mode="json").items() if k not in _LAYOUT_FIELDS}
    for k in _ELECTROSTATICS_SETTINGS:
        body["discretisation"].pop(k, None)
    blob = json.dumps({"scene": body, "mechanics": mechanics_cells(scene), "load": load.model_dump(mode="json")},
                      sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def surface_nodes(scene: Scene, mech) -> np.ndarray:
    """The mechanics' node numbers of the body's boundary faces (every node the surface solver reads), sorted.

    They depend on the mesh alone, not on the electrodes.
    """
    from cfsgen.solvers.bem.surface.patches import mechanics_patches

    return np.unique(mechanics_patches(scene, mech).node_index)


def with_surface(ds: xr.Dataset, scene: Scene, load, mech, displacements: list[np.ndarray]) -> xr.Dataset:
    """``ds`` with the boundary nodes' displacement of frames 1..n (m, exact bits) and the mechanics digest."""
    nodes = surface_nodes(scene, mech)
    U = np.array([np.asarray(u, float).reshape(-1, 3)[nodes] for u in displacements])
    ds = ds.assign_coords(surface_node=("surface_node", nodes, {"units": "1", "long_name": "mechanics node number of a boundary node"}))
    ds["surface_reference"] = (("surface_node", "component"), np.asarray(mech.field.X)[nodes],
                               {"units": "m", "long_name": "reference position of the boundary nodes"})
    ds["surface_displacement"] = (("frame", "surface_node", "component"), U,
                                  {"units": "m", "long_name": "displacement of the boundary nodes (the stored mechanics)"})
    ds.attrs["mechanics_digest"] = mechanics_digest(scene, load)
    return ds


def readouts_from_stored(stored: xr.Dataset, scene: Scene, load) -> xr.Dataset:
    """The episode ``stored`` (made with ``store_surface=True``) with the readouts of ``scene``'s layout.

    ``scene`` must be the stored episode's body with any electrodes and layers (its mechanics
    digest must match) and name a surface electrostatics level; the mechanics is not run
    again.  The stored episode's own readouts are dropped; the result records where its
    mechanics came from (``mechanics_from``: the stored file's config hash and commit).
    """
    from cfsgen.pipeline.coupling import FrameCapacitance
    from cfsgen.pipeline.episode import with_capacitances
    from cfsgen.solvers.mechanics import Mechanics

    if "surface_displacement" not in stored:
        raise StoredMechanicsError("the episode has no stored surface (run it with store_surface=True)")
    want, got = mechanics_digest(scene, load), stored.attrs.get("mechanics_digest")
    if got != want:
        raise StoredMechanicsError(f"the stored mechanics ({got}) is not this scene's and load's ({want}): "
                                   "only the electrodes and layers may differ")
    mech = Mechanics(scene)
    cap = FrameCapacitance(scene, mech)
    if cap.kind != "surface":
        raise StoredMechanicsError(f"discretisation.electrostatics_level: {cap.level!r} needs the air grid's map of the "
                                   "whole body; a stored surface serves the surface levels only")
    nodes = stored["surface_node"].values
    if not np.array_equal(nodes, surface_nodes(scene, mech)):
        raise StoredMechanicsError("the stored boundary nodes are not this mesh's")
    u = np.zeros(mech.n_dofs)
    caps = []
    for U in stored["surface_displacement"].values:
        full = u.reshape(-1, 3).copy()
        full[nodes] = U
        caps.append(cap.solver.solve(full.reshape(-1)))
    keep = [v for v in stored.data_vars if v not in _READOUT_VARIABLES]
    ds = stored[keep]
    ds = ds.drop_vars([c for c in ds.coords if "readout" in ds[c].dims])
    ds.attrs = {k: v for k, v in stored.attrs.items() if not k.startswith("electrostatics_") and k != "rest_anchor"}
    ds.attrs["mechanics_from"] = json.dumps({"config_hash": stored.attrs.get("config_hash"),
                                             "commit": stored.attrs.get("cfsgen_commit"),
                                             "mechanics_digest": got}, sort_keys=True)
    ds.attrs["scene_config"] = json.dumps(scene.model_dump(mode="json"), sort_keys=True)
    from cfsgen.config import config_hash

    ds.attrs["config_hash"] = config_hash(scene)
    return with_capacitances(ds, scene, cap, caps)


#: the variables an episode's electrostatics adds (replaced by :func:`readouts_from_stored`)
_READOUT_VARIABLES = ("capacitance", "capacitance_rest", "capacitance_rest_fem", "capacitance_rest_own", "calibrated",
                      "electrostatics_time", "capacitance_asymmetry", "electrostatics_corrections", "electrostatics_mirrors",
                      "min_jacobian_air", "air_map_variant")
