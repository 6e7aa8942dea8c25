"""Mechanics convergence and speed on a scene's paper examples, for every recorded output.

For each example episode of the scene (arm: bending, twist_bend,
twist_elongate; actuator: inflation) and each mechanics discretisation, the
error against the last (finest) discretisation of every output an episode
records:

* tip-centroid displacement (every scene that has a tip face);
* plate reaction force and moment about the plate's current centroid
  (rigid-plate families);
* chamber volume and gauge pressure (chamber scenes);
* the calibrated readouts c = C / C_rest - 1 through one fixed
  electrostatics level (default: the scene's own) on a few frames: the cost in c of
  the mechanics level alone, since the electrostatics is the same.

How each error is normalised (the table headers say it too): a vector output
by the largest norm over the episode of the reference solution,
max_t |x_h(t) - x_ref(t)| / max_t |x_ref(t)|; the pressure likewise by its
largest |p|; the chamber volume by the reference's largest volume change
(the rest volume is exact on every mesh, so relative to the volume itself
the error would read ~1000x smaller); the calibrated readouts by the
episode's largest |c| over readouts and the sampled frames.  Then the
cheapest discretisation (fewest dofs) within 0.5 % on every output of every
example.  Beside each row's median time per frame, what the time is made
of: Newton iterations, tangents assembled and factorised, and element-kernel
calls (passes over the mesh: the tangents and the residual-only evaluations
of the line search and of the corrections with a kept factorisation), each
per frame.  Discretisations are mechanics levels (``2``) or explicit cell
counts (``3x10``: cells across the section x cells along the body; for
chamber bodies cells through each wall x cells along z, see
:func:`cfsgen.solvers.mechanics.mesh.mechanics_cells`), either with a suffix ``gN``
that grades a chamber body's cells towards the chamber's edges in N
halvings (``0g3``; ``Discretisation.corner_grading``).  ``cfs-bench
mechanics`` prints the tables and writes JSON.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from cfsgen.config import FAMILIES, Discretisation, Scene
from cfsgen.scenes import builtin_scene
from cfsgen.solvers.mechanics import FrameResult, Mechanics

TOLERANCE = 0.005  # the 0.5 % tip target of docs/scenes.md, held here by every recorded output (issue 20)
EXAMPLES = {"arm": ("bending", "twist_bend", "twist_elongate"), "actuator": ("inflation",)}
# output key -> (column heading, how it is normalised)
OUTPUTS = {
    "tip": ("tip displacement", "max norm d"),
    "plate_force": ("plate force", "max norm F"),
    "plate_moment": ("plate moment", "max norm M"),
    "chamber_volume": ("chamber volume", "max abs(V - V0)"),
    "pressure": ("pressure", "max abs p"),
    "calibrated": ("calibrated c", "max abs c"),
}


@dataclass(frozen=True)
class Candidate:
    """One mechanics discretisation of the sweep: a level, or explicit cell counts."""

    label: str
    disc: Discretisation


def parse_candidates(text: str, scene: Scene) -> list[Candidate]:
    """Candidates from ``"0,1,3x10,2,0g3"``: integers are levels, ``AxB`` explicit cell counts.

    A suffix ``gN`` (chamber bodies) grades the cells towards the chamber's
    edges in N halvings (``Discretisation.corner_grading``); without it a
    candidate is uniform, whatever the scene's default.  Raises
    ``ValueError`` naming the bad token (before any work starts).
    """
    out = []
    base = scene.discretisation
    for tok in (t.strip() for t in text.split(",")):
        try:
            mesh, _, grading = tok.partition("g")
            if "x" in mesh:
                a, b = (int(v) for v in mesh.split("x"))
                upd = {"cells_xy": a, "cells_z": b}
            else:
                upd = {"level": int(mesh), "cells_xy": None, "cells_z": None}
            upd["corner_grading"] = int(grading) if grading else 0
            disc = Discretisation.model_validate(base.model_dump() | upd)
            scene.model_validate(scene.model_dump() | {"discretisation": disc.model_dump()})
        except (ValueError, TypeError) as err:
            raise ValueError(f"{tok!r}: expected a level (e.g. 2) or cells across x along (e.g. 3x10), "
                             f"optionally graded towards a chamber's edges (e.g. 0g3) ({err})") from None
        out.append(Candidate(tok, disc))
    if len(out) < 2:
        raise ValueError("give at least two discretisations: the last is the reference")
    return out


def calibrated_readouts(scene: Scene, mech: Mechanics, recs: list[FrameResult], frames, es_level: str) -> np.ndarray:
    """c = C / C_rest - 1 (frames, readouts) of ``recs[t]`` for t in ``frames``, at one electrostatics level.

    The capacitance solve is the one an episode runs (:class:`cfsgen.pipeline.coupling.FrameCapacitance`,
    air-map fallbacks included), on the deformation of ``mech``'s level; the scene's own mechanics
    discretisation does not enter, so one solver serves every mechanics level.
    """
    from cfsgen.pipeline.coupling import FrameCapacitance

    disc = scene.discretisation.model_copy(update={"electrostatics_level": es_level, "rest_anchor": "none"})
    cap = FrameCapacitance(scene.model_copy(update={"discretisation": disc}), mech)
    C = np.array([cap(recs[t]).C for t in frames])
    return C / cap.C_rest - 1.0


def _outputs(mech: Mechanics, recs: list[FrameResult]) -> dict[str, np.ndarray]:
    loaded = recs[1:]
    out: dict[str, np.ndarray] = {}
    if mech.scene.geometry.chamber is None:
        out["tip"] = 1e3 * np.array([r.tip_displacement for r in loaded])  # mm
        if loaded[0].plate_force is not None:
            out["plate_force"] = np.array([r.plate_force for r in loaded])  # N
            out["plate_moment"] = np.array([r.plate_moment for r in loaded])  # N m
    else:
        out["chamber_volume"] = 1e9 * np.array([r.chamber_volume for r in loaded])  # mm^3
        out["pressure"] = np.array([r.pressure for r in loaded])  # Pa
    return out


def _run_one(scene: Scene, cand: Candidate, load, c_frames, es_level: str | None, factorize) -> dict:
    from cfsgen.solvers.core.linear import FACTORIZERS

    sc = scene.model_copy(update={"discretisation": cand.disc})
    mech = Mechanics(sc, factorize=FACTORIZERS[factorize]() if factorize else None)
    family = load.family
    list(mech.episode(load, frames=1))  # warm-up: numba compile, caches
    fact0 = getattr(mech.factorize, "factorizations", None)
    t0 = time.perf_counter()
    recs = list(mech.episode(load))
    wall = time.perf_counter() - t0
    fact = None if fact0 is None else mech.factorize.factorizations - fact0
    if not all(r.converged for r in recs):
        raise RuntimeError(f"{family}, {cand.label}: frame {recs[-1].frame} failed: {recs[-1].reason}")
    loaded = recs[1:]
    row = {
        "label": cand.label,
        "level": cand.disc.level,
        "cells_xy": cand.disc.cells_xy,
        "cells_z": cand.disc.cells_z,
        "corner_grading": cand.disc.corner_grading,
        "cells": int(mech.field.n_cells),
        "dofs": int(mech.n_dofs),
        "median_frame_ms": 1e3 * float(np.median([r.time_s for r in loaded])),
        "mean_newton": float(np.mean([r.iterations for r in loaded])),
        # what a frame's time is made of: tangents assembled and factorised, and
        # the element-kernel passes over the mesh (with a tangent, and of the residual alone)
        "tangents_per_frame": float(np.mean([r.tangents for r in loaded])),
        # the factorizer's own count where it keeps one (Pardiso), else one per tangent
        "factorisations_per_frame": (fact if fact is not None else sum(r.tangents for r in loaded)) / len(loaded),
        "kernel_calls_per_frame": float(np.mean([r.tangents + r.residuals for r in loaded])),
        "residual_calls_per_frame": float(np.mean([r.residuals for r in loaded])),
        "max_newton": int(max(r.iterations for r in loaded)),
        "substeps": int(sum(r.substeps for r in loaded)),
        "episode_s": wall,
        "min_J": float(min(r.min_J for r in recs)),
        "mesh": _mesh_spec(sc),
        "outputs": {k: v.tolist() for k, v in _outputs(mech, recs).items()},
    }
    if mech.scene.geometry.chamber is not None:
        row["chamber_volume_rest_mm3"] = 1e9 * mech.rest_chamber_volume
    if es_level is not None and scene.readout_pairs():
        t1 = time.perf_counter()
        row["outputs"]["calibrated"] = calibrated_readouts(scene, mech, recs, c_frames, es_level).tolist()
        row["electrostatics_s"] = time.perf_counter() - t1
    return row


def _mesh_spec(scene: Scene) -> dict:
    from cfsgen.solvers.mechanics.mesh import body_mesh, mechanics_cells

    return {"cell_sizes_m": mechanics_cells(scene), "cells": int(body_mesh(scene).mesh.t.shape[1])}


def _reusable(prev: dict | None, scene: Scene, cand: Candidate, load, es_level: str | None) -> dict | None:
    """The row of ``cand`` in an earlier result ``prev`` if it was computed for the same mesh, episode
    and electrostatics level (its times are that run's), else None."""
    if not prev or prev.get("electrostatics_level") != es_level or prev.get("scene") != scene.name:
        return None
    if prev.get("examples", {}).get(load.family) != load.model_dump(mode="json"):
        return None
    spec = _mesh_spec(scene.model_copy(update={"discretisation": cand.disc}))
    for row in prev.get("rows", {}).get(load.family, []):
        if row["label"] == cand.label and row.get("mesh", spec) == spec and row["cells"] == spec["cells"]:
            return dict(row, reused=True)
    return None


def output_error(key: str, value, reference, reference_rest: float | None = None) -> float:
    """Error of one output over an episode, normalised as the module docstring says.

    ``value`` and ``reference`` are (frames, ...) arrays; ``reference_rest`` is the
    reference's rest value of a scalar output measured from it (the chamber volume).
    """
    a, b = np.asarray(value, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"{key}: shapes {a.shape} and {b.shape} differ")
    if key == "calibrated":
        scale = np.abs(b).max()
        return float(np.abs(a - b).max() / scale) if scale > 0 else 0.0
    diff = np.abs(a - b) if a.ndim == 1 else np.linalg.norm(a - b, axis=-1)
    size = np.abs(b - (reference_rest or 0.0)) if b.ndim == 1 else np.linalg.norm(b, axis=-1)
    scale = size.max()
    if scale == 0:  # a prescribed output that stays zero (no force during a pure twist): exact or not
        return 0.0 if diff.max() == 0 else float("inf")
    return float(diff.max() / scale)


def _errors(rows: list[dict]) -> None:
    ref = rows[-1]
    for r in rows:
        r["err"] = {
            k: output_error(k, v, ref["outputs"][k], ref.get("chamber_volume_rest_mm3") if k == "chamber_volume" else None)
            for k, v in r["outputs"].items()
        }
        r["err_worst"] = max(r["err"].values())


def grading_sequence(cands: list[Candidate]) -> bool:
    """Whether the last three candidates are one mesh graded in N, N+1 and N+2 halvings (N >= 1)."""
    if len(cands) < 3:
        return False
    keys = [_mesh_key(x.disc) for x in cands[-3:]]
    ungraded, gradings = {k[:-1] for k in keys}, [k[-1] for k in keys]
    return len(ungraded) == 1 and gradings[0] >= 1 and gradings == [gradings[0], gradings[0] + 1, gradings[0] + 2]


def reference_error(rows: list[dict]) -> dict[str, dict]:
    """The reference's own error per output, from the two rows before it, when they converge geometrically.

    If the last three rows refine one parameter by equal steps (the corner
    gradings of :func:`grading_sequence`) and each output's error falls as
    q^step, their errors e1 and e2 against the reference give q = r / (1 - r)
    with r = e2 / e1, and the reference's own error e2 q / (1 - q), in the
    same normalisation.  Returns ``{output: {"q": q, "error": estimate}}``;
    ``q`` outside (0, 1) (no geometric convergence seen) gives error None.
    """
    out = {}
    for k, e1 in rows[-3]["err"].items():
        e2 = rows[-2]["err"][k]
        r = e2 / e1 if e1 > 0 else float("nan")
        q = r / (1 - r) if 0 < r < 0.5 else float("nan")
        out[k] = {"q": q, "error": e2 * q / (1 - q) if 0 < q < 1 else None}
    return out


def run(
    scene_name: str = "arm",
    candidates: str = "0,1,2,3,4",
    es_level: str | None = "scene",
    examples: tuple[str, ...] | None = None,
    factorize: str | None = None,
    frames: int | None = None,
    reuse: dict | None = None,
) -> dict:
    """Run the scene's paper examples with each candidate; return the results as plain data.

    ``es_level``: "scene" the scene's own electrostatics level, None skips the calibrated readouts; ``frames`` shortens every example (tests);
    ``reuse`` is an earlier result whose rows are taken instead of solving again where they
    were computed for the same mesh, episode and electrostatics level (so that adding a
    candidate does not rerun the reference).
    """
    scene = builtin_scene(scene_name)
    if es_level == "scene":
        es_level = scene.discretisation.electrostatics_level
    cands = parse_candidates(candidates, scene)
    examples = tuple(examples or EXAMPLES[scene_name])
    per_example = {}
    ref_err: dict[str, dict] = {}
    c_frames = {}
    for family in examples:
        load = FAMILIES[family]() if frames is None else FAMILIES[family](frames=frames)
        n = load.frames
        c_frames[family] = sorted({max(1, n // 4), max(1, n // 2), max(1, 3 * n // 4), n})
        rows = [
            _reusable(reuse, scene, c, load, es_level) or _run_one(scene, c, load, c_frames[family], es_level, factorize)
            for c in cands
        ]
        _errors(rows)
        per_example[family] = rows
        if grading_sequence(cands):
            ref_err[family] = reference_error(rows)
    # the cheapest (fewest dofs) candidate below the reference within the tolerance on every example
    n_c = len(cands)
    worst = [max(per_example[f][i]["err_worst"] for f in examples) for i in range(n_c)]
    passing = [i for i in range(n_c - 1) if worst[i] <= TOLERANCE]
    chosen = min(passing, key=lambda i: per_example[examples[0]][i]["dofs"]) if passing else None
    # the check needs a reference whose own error is below half the tolerance
    unchecked = sorted({f"{f}: {k}" for f, est in ref_err.items() for k, v in est.items()
                        if v["error"] is None or v["error"] > TOLERANCE / 2})
    default = scene.discretisation
    default_label = next((c.label for c in cands if _same_mesh(c.disc, default)), None)
    return {
        "benchmark": "mechanics",
        "scene": scene_name,
        "examples": {f: (FAMILIES[f]() if frames is None else FAMILIES[f](frames=frames)).model_dump() for f in examples},
        "calibrated_frames": c_frames,
        "electrostatics_level": es_level,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "normalisation": {k: v[1] for k, v in OUTPUTS.items()},
        "rows": per_example,
        "worst_over_examples": dict(zip((c.label for c in cands), worst)),
        "cheapest_within_tolerance": None if chosen is None else cands[chosen].label,
        "reference_error": ref_err,
        "reference_too_coarse_for": unchecked,
        "scene_default": default_label,
        "tolerance_rel": TOLERANCE,
    }


def _mesh_key(d: Discretisation) -> tuple:
    """What sets a mechanics mesh (the grading last)."""
    return (d.level, d.cells_xy, d.cells_z, d.corner_grading)


def _same_mesh(a: Discretisation, b: Discretisation) -> bool:
    return _mesh_key(a) == _mesh_key(b)


def _per_frame(row: dict, key: str) -> str:
    """A per-frame count of a row, or "-" for a row of an earlier run that did not record it."""
    return f"{row[key]:.2f}" if key in row else "-"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.3f} %"


def format_table(res: dict) -> str:
    out = []
    for family, rows in res["rows"].items():
        keys = [k for k in OUTPUTS if k in rows[-1]["outputs"]]
        n = res["examples"][family]["frames"]
        c_note = ""
        if "calibrated" in keys:
            c_note = f"; c through `{res['electrostatics_level']}` on frames {res['calibrated_frames'][family]}"
        out += [
            f"{res['scene']} {family} example, frames 1-{n}; reference = {rows[-1]['label']}; each error is the largest over "
            f"the frames of norm(x_h - x_ref), as % of the reference's largest value over the episode (in brackets){c_note}",
            "",
            "| mechanics | cells | dofs | ms/frame (median) | Newton mean/max | factorisations/frame | kernel calls/frame | "
            + " | ".join(f"err {OUTPUTS[k][0]} (of {OUTPUTS[k][1]})" for k in keys)
            + " | worst |",
            "|---" * (8 + len(keys)) + "|",
        ]
        for r in rows:
            label = f"**{r['label']}** (default)" if r["label"] == res.get("scene_default") else r["label"]
            label += " (earlier run)" if r.get("reused") else ""
            out.append(
                f"| {label} | {r['cells']} | {r['dofs']} | {r['median_frame_ms']:.1f} | {r['mean_newton']:.2f}/{r['max_newton']} | "
                f"{_per_frame(r, 'factorisations_per_frame')} | {_per_frame(r, 'kernel_calls_per_frame')} | "
                + " | ".join(_pct(r["err"][k]) for k in keys)
                + f" | {_pct(r['err_worst'])} |"
            )
        est = res.get("reference_error", {}).get(family)
        if est:
            parts = ", ".join(f"{OUTPUTS[k][0]} {_pct(v['error'])} (q {v['q']:.2f})" if v["error"] is not None
                              else f"{OUTPUTS[k][0]} not estimable (no geometric convergence)" for k, v in est.items())
            out += ["", f"the reference's own error, from the last two gradings' errors falling by q per halving "
                        f"(the other cell sizes are not refined, so this is a lower bound): {parts}"]
        out.append("")
    worst = ", ".join(f"{k}: {_pct(v)}" for k, v in res["worst_over_examples"].items())
    out.append(f"worst error over outputs and examples: {worst}")
    out.append(
        f"cheapest (fewest dofs) within {100 * res['tolerance_rel']:.1f} % of the reference on every output of every example: "
        f"{res['cheapest_within_tolerance'] or 'none'}"
    )
    if res.get("reference_too_coarse_for"):
        out.append(f"but the reference's own error is not below half the tolerance ({50 * res['tolerance_rel']:.2f} %) on "
                   f"{', '.join(res['reference_too_coarse_for'])}: that choice is not checked there")
    return "\n".join(out)
