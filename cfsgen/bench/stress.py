"""Numerical stress tests: episodes far outside the defaults.

Each case either finishes and passes its conservation checks, or ends as a
reported failure with a reason; no case may return a number silently wrong.
Checks per converged frame of the mechanics:

* equilibrium of reactions: clamp reaction + applied tip force (dead force or
  plate force) = 0, relative to the largest force in play (the plate's
  reaction when the plate motion is prescribed).  For inflation the applied
  resultant is zero (a follower pressure on the closed chamber has none), so
  the clamp reaction itself must vanish against the pressure force on the
  chamber's largest face;
* gas law for inflation: |p_abs V - p_atm (V0 + Q t)| / (p_atm V);
* admissibility: min det F > 0;
* scaling cases (E_1kPa, E_1GPa): last tip displacement equal to the unscaled reference's;
* readouts (``electrostatics=True``): every converged frame gets them from the
  surface boundary elements (the scene's level: ``surface-lean`` for the arm, ``surface`` for the
  actuator), or fails with the
  solver's reason (a deformed surface that touches itself); a Maxwell matrix
  must be finite, with positive diagonal, negative off-diagonal entries and
  positive row sums (some flux of every conductor reaches infinity), and
  nearly symmetric (:data:`ASYMMETRY_TOL`).  The air grid is not asked: its map
  of a box ends such episodes (BENCHMARKS.md, "Air map").

A check that cannot be evaluated fails: a NaN (a missing reaction, pressure
or volume) is a failed check, never a skipped one.  The gas law applies to
the cases with a chamber only (elsewhere it is ``None``, "not applicable").
Each converged frame's reactions, pressure and volume are kept in
``CaseResult.frames`` so that a caller (the test suite) can check the physics
itself instead of trusting these booleans.

``cfs-bench stress`` prints the table and writes JSON; the test suite runs the
``short`` version of every case.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from cfsgen.config import Bending, Discretisation, Inflation, Scene, TwistBend, TwistElongate
from cfsgen.scenes import actuator, arm
from cfsgen.solvers.mechanics import FrameResult, Mechanics

__all__ = ["CASES", "StressCase", "run_case", "run", "format_table"]


def _at(scene: Scene, level: int | None = None, **disc) -> Scene:
    """``scene`` at mechanics ``level`` (None: the scene's default level)."""
    level = scene.discretisation.level if level is None else level
    return scene.model_copy(update={"discretisation": Discretisation(level=level, **disc)})


def _material(scene: Scene, **upd) -> Scene:
    return scene.model_copy(update={"material": scene.material.model_copy(update=upd)})


def _bending_scaled(E: float) -> Bending:
    """The paper's bending example with its force scaled by E / E_arm (same displacement)."""
    ref, E_arm = Bending(), arm().material.E
    return Bending(vx=ref.vx * E / E_arm, vy=ref.vy * E / E_arm)


@dataclass(frozen=True)
class StressCase:
    name: str
    what: str
    scene: Callable[[], Scene]
    family: object
    short_frames: int
    reference: Callable[[], tuple[Scene, object]] | None = None  # same physics, trusted setup
    expect: str = "converge"  # or "fail": a clean, reported failure is the right outcome


CASES: list[StressCase] = [
    StressCase("load_3x", "bending at 3x the largest sampled rate (12 N/frame per component: |F| = 17 N/frame, 679 N at frame 40)",
               lambda: _at(arm()), Bending(vx=-12.0, vy=12.0), 4),
    StressCase("twist_180", "rigid-plate twist to 180 deg (4.5 deg/frame) with free translation",
               lambda: _at(arm()), TwistBend(theta_deg=4.5, axis=(0.0, 0.0, -1.0), twist_frames=40, vx=0.0, vy=0.0), 4),
    StressCase("twist_180_elongate", "prescribed twist to 180 deg with 3 mm/frame elongation",
               lambda: _at(arm()), TwistElongate(theta_deg=4.5, axis=(0.05, -0.05, -1.0), d=3e-3), 4),
    StressCase("nu_049", "bending with nu = 0.49 on the default mesh (locking: tip vs the 4 x 4 x 40 mesh)",
               lambda: _material(_at(arm()), nu=0.49), Bending(), 1,
               reference=lambda: (_material(_at(arm(), 4), nu=0.49), Bending())),
    StressCase("nu_049_3x30", "bending with nu = 0.49 on 3 x 3 x 30 cells (locking: tip vs 4 x 4 x 40)",
               lambda: _material(_at(arm(), 3), nu=0.49), Bending(), 1,
               reference=lambda: (_material(_at(arm(), 4), nu=0.49), Bending())),
    StressCase("E_1kPa", "E = 1 kPa with the loads scaled by the same factor (displacement must not change)",
               lambda: _material(_at(arm()), E=1e3), _bending_scaled(1e3), 3,
               reference=lambda: (_at(arm()), Bending())),
    StressCase("E_1GPa", "E = 1 GPa with the loads scaled by the same factor",
               lambda: _material(_at(arm()), E=1e9), _bending_scaled(1e9), 3,
               reference=lambda: (_at(arm()), Bending())),
    StressCase("mesh_very_coarse", "bending on 1 x 1 x 4 quadratic cells",
               lambda: _at(arm(), 0, cells_xy=1, cells_z=4), Bending(), 3),
    StressCase("mesh_very_fine", "bending on 4 x 4 x 40 quadratic cells",
               lambda: _at(arm(), 4), Bending(), 2),
    StressCase("balloon", "inflation at 10x the inflow (7 m/s), far past the chamber's linear range",
               lambda: _at(actuator()), Inflation(inflow_speed=7.0), 2),
    StressCase("absurd_load", "bending at 1e6 N/frame: must fail cleanly, not return a number",
               lambda: _at(arm()), Bending(vx=1e6, vy=0.0), 1, expect="fail"),
]


@dataclass
class CaseResult:
    name: str
    what: str
    frames_requested: int
    frames_converged: int = 0
    converged: bool = False
    reason: str = ""
    newton_total: int = 0
    newton_max: int = 0
    substep_frames: int = 0
    min_J: float = float("nan")
    # None: not applicable (no converged frame; no chamber; no reference); NaN: could not be evaluated
    equilibrium_rel: float | None = None
    gas_law_rel: float | None = None
    reference_rel: float | None = None
    time_s: float = 0.0
    checks_pass: bool = False
    accuracy_pass: bool | None = None
    outcome: str = ""
    notes: list[str] = field(default_factory=list)
    # per converged frame (SI): frame, clamp_force, plate_force, plate_moment (None
    # where the case has no plate), pressure, chamber_volume (None without a chamber)
    frames: list[dict] = field(default_factory=list)
    rest_chamber_volume: float | None = None  # m^3, the solver's
    # readouts: frames that got them / were asked, the first failure's reason, the worst Maxwell check
    es_frames: int | None = None
    es_asked: int | None = None
    es_reason: str = ""
    es_kind: str = ""  # the solver's failure tag ("self_contact", "degenerate_panel"), or "maxwell"
    es_asymmetry: float | None = None
    es_pass: bool | None = None
    es_time_s: float = 0.0


def _vec(v) -> list[float] | None:
    return None if v is None else [float(c) for c in np.asarray(v, dtype=float)]


def _frame_data(rec: FrameResult) -> dict:
    return {
        "frame": int(rec.frame),
        "clamp_force": _vec(rec.clamp_force),
        "plate_force": _vec(rec.plate_force),
        "plate_moment": _vec(rec.plate_moment),
        "pressure": None if rec.pressure is None else float(rec.pressure),
        "chamber_volume": None if rec.chamber_volume is None else float(rec.chamber_volume),
    }


def _equilibrium(rec: FrameResult, size: float, chamber_face: float = 0.0) -> float:
    """|clamp reaction + applied force|, relative to the forces in play.

    The scale is the largest of the applied force, the clamp reaction, the
    plate moment over the body size ``size`` (m; a pure twist carries no net
    force) and the chamber pressure times ``chamber_face`` (m^2, the
    chamber's largest face; a closed chamber's pressure has no resultant)."""
    ld = rec.load
    if rec.clamp_force is None:
        return float("nan")  # no reaction to check: a failed check, not a skipped one
    if ld.plate_rotation is not None and ld.plate_translation is not None:
        applied = rec.plate_force
    elif ld.plate_rotation is not None:
        applied = ld.plate_force if ld.plate_force is not None else np.zeros(3)
    else:
        applied = ld.dead_force if ld.dead_force is not None else np.zeros(3)
    moment = np.linalg.norm(rec.plate_moment) / size if rec.plate_moment is not None else 0.0
    pressure = abs(rec.pressure) * chamber_face if rec.pressure is not None else 0.0
    scale = max(np.linalg.norm(applied), np.linalg.norm(rec.clamp_force), moment, pressure, 1e-30)
    return float(np.linalg.norm(rec.clamp_force + applied) / scale)


def _gas_law(rec: FrameResult, mech: Mechanics) -> float:
    """Relative gas-law residual of a frame of a chamber case (NaN if it cannot be evaluated)."""
    ld = rec.load
    if ld.admitted_volume is None or rec.pressure is None or rec.chamber_volume is None:
        return float("nan")  # a chamber case without its gas state: a failed check
    p_abs = rec.pressure + ld.p_atm
    return abs(p_abs * rec.chamber_volume - ld.p_atm * (mech.rest_chamber_volume + ld.admitted_volume)) / (ld.p_atm * rec.chamber_volume)


# Bounds of the checks.  Newton stops at ||r|| <= 1e-9 max(||r0||, ||f_ext||),
# so reactions balance to that order of the forces in play: measured at most
# 1.7e-9 (twist_180, short and full episodes alike; the other cases 1e-11 ..
# 2.4e-10), bound 1e-8.  The pressure is taken from the gas law of the deformed
# volume, so the law holds to the round-off of p V: measured 0.0 on both
# versions of the balloon, bound 1e-12.
EQUILIBRIUM_TOL = 1e-8
GAS_LAW_TOL = 1e-12
# nu = 0.49 tip displacement against the 4 x 4 x 40 mesh (level 4): an accuracy
# target, reported (the measured errors: BENCHMARKS.md, "Stress")
LOCKING_TOL = 0.02
SCALING_TOL = 1e-6
# largest |K_ij - K_ji| / |K_ij| of the readouts: a measure of the collocation's discretisation error,
# measured 1.8e-4 to 5.5e-4 over every frame of every arm case at the level `surface`, and 7.4e-5 to
# 3.2e-3 at `surface-lean` (the largest at 3x the sampled tip forces; BENCHMARKS.md, "Stress"); the
# bound, set at ten times `surface`'s largest: a frame far from symmetric is one the solver did not resolve
ASYMMETRY_TOL = 5e-3


def maxwell_ok(K: np.ndarray) -> bool:
    """A Maxwell capacitance matrix of conductors in open space: finite, K_ii > 0, K_ij < 0, rows sum > 0."""
    off = ~np.eye(len(K), dtype=bool)
    return bool(np.all(np.isfinite(K)) and np.all(np.diag(K) > 0) and np.all(K[off] < 0) and np.all(K.sum(axis=1) > 0))


def _readouts(res: "CaseResult", mech: Mechanics, loaded: list[FrameResult]) -> None:
    """Surface readouts of every converged frame of ``loaded``, checked (the module notes)."""
    from cfsgen.resolve import electrostatics_of
    from cfsgen.scenes import builtin_scene
    from cfsgen.solvers.bem.surface import SurfaceGeometryError, SurfaceSettings, SurfaceSolver

    t0 = time.perf_counter()
    es = electrostatics_of(mech.scene)
    if not isinstance(es, SurfaceSettings):  # a case at an air-grid level: the arm's default surface level
        es = electrostatics_of(builtin_scene("arm"))
    solver = SurfaceSolver(mech.scene, mech, es)
    res.es_asked, res.es_frames, res.es_asymmetry, ok = len(loaded), 0, 0.0, True
    for rec in loaded:
        try:
            r = solver.solve(rec.u)
        except SurfaceGeometryError as err:
            res.es_reason, res.es_kind = f"frame {rec.frame}: {err}", err.reason
            break
        good = maxwell_ok(r.K) and r.asymmetry <= ASYMMETRY_TOL
        res.es_asymmetry = max(res.es_asymmetry, float(r.asymmetry))
        if not good:
            res.es_reason, res.es_kind = f"frame {rec.frame}: Maxwell matrix check failed (asymmetry {r.asymmetry:.2g})", "maxwell"
            ok = False
            break
        res.es_frames += 1
    res.es_pass = ok and res.es_frames == res.es_asked
    res.es_time_s = time.perf_counter() - t0


def run_case(case: StressCase, short: bool = False, electrostatics: bool = True) -> CaseResult:
    """One case; ``electrostatics``: also the readouts of every converged frame."""
    n = case.short_frames if short else case.family.frames
    res = CaseResult(case.name, case.what, n)
    t0 = time.perf_counter()
    mech = Mechanics(case.scene())
    recs = list(mech.episode(case.family, frames=n))
    res.time_s = time.perf_counter() - t0
    loaded = [r for r in recs[1:] if r.converged]
    if electrostatics and loaded:
        _readouts(res, mech, loaded)
    res.frames_converged = len(loaded)
    res.converged = len(loaded) == n
    res.reason = "" if res.converged else recs[-1].reason
    if loaded:
        res.newton_total = sum(r.iterations for r in loaded)
        res.newton_max = max(r.iterations for r in loaded)
        res.substep_frames = sum(r.substeps > 1 for r in loaded)
        res.min_J = min(r.min_J for r in loaded)
        size = max(mech.scene.geometry.body.size)
        ch = mech.scene.geometry.chamber
        face = 0.0 if ch is None else max(ch.size[0] * ch.size[1], ch.size[1] * ch.size[2], ch.size[2] * ch.size[0])
        res.frames = [_frame_data(r) for r in loaded]
        # the largest over the frames, NaN if any frame's is NaN (np.max propagates it)
        res.equilibrium_rel = float(np.max([_equilibrium(r, size, face) for r in loaded]))
        if ch is not None:
            res.rest_chamber_volume = float(mech.rest_chamber_volume)
            res.gas_law_rel = float(np.max([_gas_law(r, mech) for r in loaded]))
    # every comparison with a NaN is False: a check that cannot be evaluated fails
    ok = bool(res.min_J > 0) if loaded else True
    if loaded:
        ok &= bool(res.equilibrium_rel <= EQUILIBRIUM_TOL)
        if res.gas_law_rel is not None:
            ok &= bool(res.gas_law_rel <= GAS_LAW_TOL)
    if case.reference is not None and res.converged:
        sc_ref, fam_ref = case.reference()
        ref = list(Mechanics(sc_ref).episode(fam_ref, frames=n))
        if ref[-1].converged:
            d, d_ref = loaded[-1].tip_displacement, ref[-1].tip_displacement
            res.reference_rel = float(np.linalg.norm(d - d_ref) / np.linalg.norm(d_ref))
            if case.name.startswith("nu_"):  # an accuracy measurement, reported beside the checks
                res.accuracy_pass = res.reference_rel <= LOCKING_TOL
            else:  # scaling invariance is exact: a conservation-type check
                ok &= res.reference_rel <= SCALING_TOL
        else:  # the check cannot be made: it fails, it is not skipped
            res.notes.append(f"reference failed: {ref[-1].reason}")
            if case.name.startswith("nu_"):
                res.accuracy_pass = False
            else:
                ok = False
    res.checks_pass = bool(ok)
    if res.es_pass is False and res.es_kind != "self_contact":
        res.checks_pass = False  # readouts missing for a reason other than a surface touching itself
    if case.expect == "fail":
        res.outcome = "failed cleanly (expected)" if not res.converged and res.reason else "DID NOT FAIL"
    elif res.converged:
        res.outcome = "converged, checks pass" if ok else "converged, CHECK FAILED"
        if res.accuracy_pass is False:
            res.outcome += ("; locking reference failed" if res.reference_rel is None else
                            f"; locking error {100 * res.reference_rel:.1f} % > {100 * LOCKING_TOL:.0f} %")
    else:
        res.outcome = f"reported failure at frame {res.frames_converged + 1}"
    return res


def run(short: bool = False, names: list[str] | None = None, electrostatics: bool = True) -> dict:
    rows = [run_case(c, short, electrostatics) for c in CASES if names is None or c.name in names]
    return {
        "benchmark": "stress",
        "short": short,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "tolerances": {"equilibrium": EQUILIBRIUM_TOL, "gas_law": GAS_LAW_TOL, "locking": LOCKING_TOL, "scaling": SCALING_TOL,
                       "asymmetry": ASYMMETRY_TOL},
        "rows": [r.__dict__ for r in rows],
    }


def format_table(res: dict) -> str:
    head = ("| case | frames ok/asked | outcome | Newton total/max | sub-stepped frames | min J | equilibrium | gas law | "
            "vs reference | readouts ok/asked | asymmetry | time (s) | readouts (s) | reason |")
    out = [head, "|" + "---|" * 14]
    # "-": not applicable; "NaN": could not be evaluated (and so failed)
    f = lambda v: "-" if v is None else "NaN" if isinstance(v, float) and np.isnan(v) else f"{v:.1e}"
    for r in res["rows"]:
        out.append(
            f"| {r['name']} | {r['frames_converged']}/{r['frames_requested']} | {r['outcome']} | {r['newton_total']}/{r['newton_max']} | "
            f"{r['substep_frames']} | {r['min_J']:.3f} | {f(r['equilibrium_rel'])} | {f(r['gas_law_rel'])} | {f(r['reference_rel'])} | "
            f"{'-' if r['es_asked'] is None else str(r['es_frames']) + '/' + str(r['es_asked'])} | {f(r['es_asymmetry'])} | "
            f"{r['time_s']:.1f} | {r['es_time_s']:.1f} | {(r['reason'] or r['es_reason'])[:60]} |"
        )
    return "\n".join(out)

