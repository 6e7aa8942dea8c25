"""The shipped rest readouts (``cfsgen/anchors.json``): which cases, and how to regenerate them.

:mod:`cfsgen.anchors` reads the table; this module computes it.
``tests/pipeline/test_anchors.py`` checks that every shipped case is still
found and recomputes one.  Regenerate after a change that alters the keys
(``cfs-bench anchors``).
"""

from __future__ import annotations

import json
import sys

from cfsgen.anchors import SHIPPED_PATH, shipped
from cfsgen.config import describe_mechanics

__all__ = ["SHIPPED_CASES", "shipped", "shipped_scene", "cache_names", "compute_all", "regenerate"]

#: (built-in scene, mechanics level or None for the scene's, electrostatics level or None, rest anchor or
#: None for the scene's): the defaults, the arm's at mechanics level 0 (the tests' and quick runs'), the arm at level 0 on the air grid's "h20-sparse-coarsened" and
#: "h20-sparse" levels anchored to the flat-panel rest value (the workflow's presets of the earlier results,
#: and what a scene built on ``Discretisation(level=0)`` gets), and the actuator on the air grid's
#: default, anchored likewise (its former default, the independent check of its surface default)
SHIPPED_CASES = (("arm", None, None, None), ("actuator", None, None, None), ("arm", 0, None, None),
                 ("arm", 0, "h20-sparse-coarsened", "bem"), ("arm", 0, "h20-sparse", "bem"),
                 ("actuator", None, "h20-sparse-coarsened", "bem"))


def shipped_scene(name: str, level: int | None, es_level: str | None, anchor: str | None = None):
    """The resolved scene of one of :data:`SHIPPED_CASES`."""
    from cfsgen.resolve import resolve_scene

    extra = [f"discretisation.rest_anchor={anchor}"] if anchor else []
    return resolve_scene(name, level=level, es_level=es_level, overrides=extra)


def cache_names(scene, es_level) -> dict[str, str]:
    """The cache file names of ``scene``'s rest results at ``es_level`` (an EsLevel or SurfaceSettings):
    the solver's own (``"fem"`` or ``"surface"``) and its anchor's (``"bem"`` or ``"extrapolated"``)."""
    from cfsgen.pipeline.coupling import extrapolated_rest_path, surface_rest_path
    from cfsgen.solvers.bem.api import open_space_path
    from cfsgen.solvers.electrostatics.api import rest_path
    from cfsgen.solvers.electrostatics.levels import EsLevel

    own = {"fem": rest_path(scene, es_level).name} if isinstance(es_level, EsLevel) else \
        {"surface": surface_rest_path(scene, es_level).name}
    anchor = scene.discretisation.rest_anchor
    if anchor == "bem":
        own["bem"] = open_space_path(scene).name
    elif anchor == "extrapolated":
        own["extrapolated"] = extrapolated_rest_path(scene).name
    return own


def compute_all(keep: dict | None = None) -> dict:
    """Recompute every shipped case (no cache read or written): the table :func:`regenerate` writes.

    ``keep``: entries to take as they are where their name matches (a name holds every setting its
    value depends on, so an unchanged name is an unchanged value); None: everything afresh.
    """
    keep = keep or {}
    from cfsgen.pipeline.coupling import extrapolated_rest
    from cfsgen.solvers.bem.api import open_space_rest
    from cfsgen.solvers.bem.surface import SurfaceSolver
    from cfsgen.solvers.electrostatics import rest_capacitances
    from cfsgen.solvers.mechanics import Mechanics

    entries = {}
    for name, level, es_level, anchor in SHIPPED_CASES:
        r = shipped_scene(name, level, es_level, anchor)
        sc, names = r.scene, cache_names(r.scene, r.es_level)
        d = sc.discretisation
        what = f"{name}, mechanics {describe_mechanics(d.level, d.corner_grading)}, electrostatics level {d.electrostatics_level}"
        mech = None
        if all(n in keep for n in names.values()):
            entries.update({n: keep[n] for n in names.values()})
            continue
        if "fem" in names:
            C = rest_capacitances(sc, r.es_level, use_cache=False)
            entries[names["fem"]] = {"what": f"finite element rest readouts: {what}", "C_F": C.tolist()}
        else:
            mech = Mechanics(sc)
            C = SurfaceSolver(sc, mech, r.es_level).solve(None).C
            entries[names["surface"]] = {"what": f"surface boundary element rest readouts: {what}", "C_F": C.tolist()}
        if "bem" in names and names["bem"] not in entries:
            entries[names["bem"]] = {"what": f"open-space rest readouts (boundary elements): {name}",
                                     "C_F": open_space_rest(sc, use_cache=False).tolist()}
        if "extrapolated" in names and names["extrapolated"] not in entries:
            C, rec = extrapolated_rest(sc, mech or Mechanics(sc), use_cache=False)
            entries[names["extrapolated"]] = {"what": f"surface rest readouts extrapolated to zero panel size "
                                              f"(orders {rec.get('orders')}): {what}", "C_F": C.tolist()}
    return entries


def regenerate(reuse: bool = False) -> dict:
    """``cfs-bench anchors``: :func:`compute_all`, written to ``cfsgen/anchors.json``; returns the entries.

    ``reuse``: keep the shipped entries whose names are unchanged (``--reuse``).
    """
    from cfsgen.anchors import _table
    from cfsgen.io import atomic_write_text

    entries = compute_all(dict(_table()) if reuse else None)
    text = json.dumps({"note": "written by cfs-bench anchors; see cfsgen/pipeline/anchors.py",
                       "entries": entries}, indent=1)
    atomic_write_text(SHIPPED_PATH, text + "\n")
    print(f"wrote {len(entries)} entries to {SHIPPED_PATH}", file=sys.stderr)
    return entries
