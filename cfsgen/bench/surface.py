"""Benchmark of the surface boundary element solver (:mod:`cfsgen.solvers.bem.surface`) on the paper's examples.

For one scene and load family: the mechanics of the paper's example episode
(``Mechanics(scene).episode``), then at every refinement level of the
surface solver (``SurfaceSettings().refined(k)``) the rest readouts and the
readouts of the chosen frames, their time per frame and panel counts.
Convergence is judged the way issue 32 asks: successive levels must move
every calibrated readout c by less than a quarter of its target (0.5 % of
the episode's largest |c|, and the per-readout target of docs/scenes.md:
2 % of the readout's own largest |Delta C| over the frames shown, or 0.1 fF,
whichever is larger).  Optionally the flat-panel solver
(:func:`cfsgen.solvers.bem.deformed.capacitances_bem`) at given panel
settings (one set, or a sequence) cross-checks one frame, and c
extrapolated from the last two levels at an observed order is the
reference every level and flat set is measured against.

Use: ``python -m cfsgen.bench.surface arm bending`` (not wired into the
command line), or ``run(...)`` and ``table(result)``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

from cfsgen.config import FAMILIES
from cfsgen.scenes import builtin_scene
from cfsgen.solvers.bem.surface import SurfaceSettings, SurfaceSolver
from cfsgen.solvers.mechanics import Mechanics

__all__ = ["PAPER_FRAMES", "FAMILY_FRAMES", "mechanics_levels", "mechanics_table", "mirror_pairs", "mirror_table", "run", "table"]

# the frames issue 32 asks for, per (scene, family)
PAPER_FRAMES = {("arm", "bending"): (10, 20, 40), ("arm", "twist_bend"): (13, 26, 40), ("actuator", "inflation"): (10, 20)}
# another body (the round arm) under the same family takes the arm's frames of it
FAMILY_FRAMES = {"bending": (10, 20, 40), "twist_bend": (13, 26, 40), "twist_elongate": (10, 20, 40), "inflation": (10, 20)}
OF_LARGEST = 0.005  # docs/scenes.md: c within 0.5 % of the episode's largest |c|
PER_READOUT = 0.02  # ... and within 2 % of the readout's own largest |Delta C|
FLOOR = 0.1e-15  # ... or 0.1 fF, whichever is larger (F)


def _family_frames(scene, family: str | None, frames: tuple[int, ...] | None) -> tuple[str, tuple[int, ...]]:
    """The load family (default: inflation for a chamber body, else bending) and the frames (default:
    :data:`PAPER_FRAMES`, else the family's :data:`FAMILY_FRAMES`) of a benchmark of ``scene``."""
    family = family or ("inflation" if scene.geometry.chamber is not None else "bending")
    return family, tuple(frames or PAPER_FRAMES.get((scene.name, family), FAMILY_FRAMES[family]))


def _episode(scene, family: str, frames: tuple[int, ...], load: dict | None = None):
    """Nodal displacements (m) of ``frames`` of the paper's example of ``family`` (fields changed by
    ``load``), and the mechanics."""
    mech = Mechanics(scene)
    fam = FAMILIES[family](**(load or {}))
    last = max(frames)
    u = {}
    t0 = time.perf_counter()
    for rec in mech.episode(fam.model_copy(update={"frames": last})):
        if not rec.converged:
            raise RuntimeError(f"mechanics failed at frame {rec.frame}: {rec.reason}")
        if rec.frame in frames:
            u[rec.frame] = rec.u.copy()
    return mech, u, time.perf_counter() - t0


def run(scene_name: str = "arm", family: str | None = None, frames: tuple[int, ...] | None = None,
        levels: tuple[int, ...] = (0, 1, 2), settings: SurfaceSettings | None = None,
        flat: dict | list[dict] | None = None, flat_frame: int | None = None, flat_axes: tuple[int, ...] = (),
        load: dict | None = None, h_edge: float | None = None, extrapolate: float | None = None,
        classwise_from: float | None = None) -> dict:
    """Readouts of the surface solver at a refinement sequence, on the paper's example frames.

    Parameters
    ----------
    scene_name : a built-in scene ("arm", "actuator", "round_arm").
    family : load family (default: bending for the arm, inflation for the actuator).
    frames : frames to solve (default :data:`PAPER_FRAMES`, else the family's of :data:`FAMILY_FRAMES`).
    levels : refinement levels k of ``settings.refined(k)`` (-0.5: ``surface-lean`` with the default settings).
    settings : base settings (default ``SurfaceSettings()``).
    flat : flat-panel cross-check, ``PanelSettings`` keyword arguments (``h``, ``smallest``,
        ``growth``) of :mod:`cfsgen.solvers.bem.panels`, a list of them (a sequence), or None for none.
    flat_frame : the frame of that cross-check (default: the last of ``frames``); its rest state too.
    flat_axes : mirror planes the flat-panel solve may use (``capacitances_bem``'s ``axes``; only for
        loads that keep them, e.g. a bend in the y-z plane: ``(0,)``).
    load : fields of the family's config to change (e.g. ``{"vx": 0.0, "vy": -4.0}``).
    h_edge : the electrode-edge panel width (relative, as ``SurfaceSettings.h_edge``) at every level,
        not refined with the other sizes: a sequence in the other sizes with the edges resolved.
    extrapolate : also extrapolate c from the last two levels at this order p (c_N + (c_N - c_N-1) /
        (2^p - 1), the order the caller has observed) and measure every level and flat set against it.
    classwise_from : levels k at or above this are solved one mirror class at a time with a single-precision
        operator and GMRES (:mod:`cfsgen.solvers.bem.surface.classwise`: panel sets beyond a dense double
        matrix; readouts within about 1e-8 of themselves of the dense solve's), the others as episodes do.

    Returns a JSON-able dict: per level the panel count, times (s), rest readouts and frame readouts
    (pF), calibrated readouts, and the convergence checks.
    """
    scene = builtin_scene(scene_name)
    family, frames = _family_frames(scene, family, frames)
    settings = settings or SurfaceSettings()
    default = settings == SurfaceSettings()  # only then is refinement k a preset
    mech, U, t_mech = _episode(scene, family, frames, load)
    out = {"scene": scene_name, "family": family, "load": load or {}, "frames": list(frames), "settings": repr(settings),
           "pairs": [list(p) for p in scene.readout_pairs()], "mechanics_s": t_mech, "levels": []}
    for k in levels:
        st = settings.refined(k)
        if h_edge is not None:
            st = replace(st, h_edge=h_edge)
        t0 = time.perf_counter()
        solver = SurfaceSolver(scene, mech, st)
        t_build = time.perf_counter() - t0
        classwise = classwise_from is not None and k >= classwise_from
        rest = _solve(solver, None, classwise)
        row = {"level": k, "preset": _preset(k) if default and h_edge is None else "", "key": st.key(), "h_edge": st.h_edge, "panels": solver.n_panels, "build_s": t_build,
               "solve": "classwise" if classwise else "dense", "rest_pF": (rest.C * 1e12).tolist(), "rest_s": rest.timings,
               "frames": {}}
        for t in frames:
            r = _solve(solver, U[t], classwise)
            row["frames"][t] = {"C_pF": (r.C * 1e12).tolist(), "c": (r.C / rest.C - 1).tolist(), "timings": r.timings,
                                "asymmetry": r.asymmetry}
        row["time_per_frame_s"] = float(np.mean([row["frames"][t]["timings"]["total"] for t in frames]))
        out["levels"].append(row)
        print(f"[bench surface] {scene_name} {family} level {k}: {solver.n_panels} panels, "
              f"{row['time_per_frame_s']:.2f} s per frame", file=sys.stderr, flush=True)
    _convergence(out)
    if extrapolate is not None:
        _extrapolation(out, extrapolate)
    if isinstance(flat, dict):
        out["flat"] = _flat_check(scene, mech, U, flat, flat_frame or max(frames), out, tuple(flat_axes))
    elif flat:
        out["flat_sequence"] = []
        for f in flat:
            try:
                out["flat_sequence"].append(_flat_check(scene, mech, U, f, flat_frame or max(frames), out, tuple(flat_axes)))
            except ValueError as err:  # e.g. a frame that breaks a mirror plane asked for: keep the rest
                out["flat_sequence"].append({"settings": f, "error": str(err)})
    return out


def _solve(solver, u, classwise: bool):
    """``solver.solve(u)``, or (``classwise``) the same frame one mirror class at a time in single precision."""
    if not classwise:
        return solver.solve(u)
    from cfsgen.solvers.bem.surface.classwise import solve_classwise

    return solve_classwise(solver.system, solver.deformed_nodes(u), solver.pairs,
                           log=lambda line: print(f"[bench surface]   {line}", file=sys.stderr, flush=True))


def _extrapolation(out: dict, p: float) -> None:
    """c extrapolated from the last two levels at order ``p``; every level's c against it."""
    lv = out["levels"]
    if len(lv) < 2:
        raise ValueError("extrapolation needs at least two levels")
    frames = out["frames"]
    a, b = (np.array([row["frames"][t]["c"] for t in frames]) for row in lv[-2:])
    c_inf = b + (b - a) / (2.0**p - 1.0)
    largest = float(np.abs(c_inf).max())
    out["extrapolated"] = {"order": p, "c": {t: c_inf[i].tolist() for i, t in enumerate(frames)}, "largest_abs_c": largest}
    C_rest = np.array(lv[-1]["rest_pF"]) * 1e-12
    per = _per_readout_target(np.abs(c_inf).max(axis=0) * C_rest, C_rest)
    for row in lv:
        d = np.abs(np.array([row["frames"][t]["c"] for t in frames]) - c_inf)
        row["c_vs_extrapolated_of_largest"] = float(d.max() / largest)
        row["c_vs_extrapolated_of_per_readout"] = float((d / per[None]).max())


def _per_readout_target(dC: np.ndarray, C_rest: np.ndarray) -> np.ndarray:
    """Each readout's target in c: 2 % of its largest |Delta C| (F), or 0.1 fF, over its rest value (F)."""
    return np.maximum(PER_READOUT * dC, FLOOR) / C_rest


def _preset(k: float) -> str:
    """The surface preset of refinement ``k`` of the default settings, or '' (a study's own level)."""
    from cfsgen.solvers.bem.surface_levels import REFINEMENTS

    return next((name for name, r in REFINEMENTS.items() if r == k), "")


def _convergence(out: dict) -> None:
    """Successive-level changes of c against the targets; rest readouts against the finest level."""
    lv = out["levels"]
    fin = lv[-1]
    C_rest = np.array(fin["rest_pF"]) * 1e-12
    dC = np.max([np.abs(np.array(fin["frames"][t]["C_pF"]) * 1e-12 - C_rest) for t in out["frames"]], axis=0)
    c_all = np.array([fin["frames"][t]["c"] for t in out["frames"]])
    largest = float(np.abs(c_all).max())
    per = _per_readout_target(dC, C_rest)
    out["largest_abs_c"] = largest
    for a, b in zip(lv[:-1], lv[1:]):
        d = np.array([np.abs(np.array(b["frames"][t]["c"]) - np.array(a["frames"][t]["c"])) for t in out["frames"]])
        b["dc_of_largest"] = float(d.max() / largest)  # against OF_LARGEST / 4
        b["dc_of_per_readout"] = float((d / per[None]).max())  # against 1/4
        b["converged"] = bool(d.max() / largest < OF_LARGEST / 4 and (d / per[None]).max() < 0.25)
        b["rest_change"] = float(np.max(np.abs(np.array(b["rest_pF"]) / np.array(a["rest_pF"]) - 1)))
    for row in lv:
        row["rest_vs_finest"] = float(np.max(np.abs(np.array(row["rest_pF"]) * 1e-12 / C_rest - 1)))
        c = np.array([row["frames"][t]["c"] for t in out["frames"]])
        row["c_vs_finest_of_largest"] = float(np.abs(c - c_all).max() / largest)


def _flat_check(scene, mech, U, flat: dict, t: int, out: dict, axes: tuple[int, ...] = ()) -> dict:
    """The flat-panel solver's rest and frame ``t`` readouts, and the surface solver's finest against them."""
    from cfsgen.solvers.bem.deformed import capacitances_bem
    from cfsgen.solvers.bem.panels import PanelSettings

    s = PanelSettings(**flat)
    t0 = time.perf_counter()
    rest = capacitances_bem(scene, s, None, axes=axes)
    fr = capacitances_bem(scene, s, mech.displacement_function(U[t]), axes=axes)
    wall = time.perf_counter() - t0
    c_flat = fr.C_pF / rest.C_pF - 1
    fin = out["levels"][-1]
    c_surf = np.array(fin["frames"][t]["c"])
    per_level = [float(np.abs(np.array(row["frames"][t]["c"]) - c_flat).max() / out["largest_abs_c"]) for row in out["levels"]]
    if "extrapolated" in out:
        ex = out["extrapolated"]
        extra = {"c_vs_extrapolated_of_largest": float(np.abs(np.array(ex["c"][t]) - c_flat).max() / ex["largest_abs_c"])}
    else:
        extra = {}
    return {**extra, "c_levels_vs_flat_of_largest": per_level,"settings": flat, "frame": t, "panels": rest.panels, "time_s": wall, "rest_pF": rest.C_pF.tolist(),
            "C_pF": fr.C_pF.tolist(), "c": c_flat.tolist(),
            "rest_surface_vs_flat": float(np.max(np.abs(np.array(fin["rest_pF"]) / rest.C_pF - 1))),
            "c_surface_vs_flat_of_largest": float(np.abs(c_surf - c_flat).max() / out["largest_abs_c"])}


def table(result: dict) -> str:
    """The benchmark as a markdown table (one row per level) with the flat-panel check below it."""
    r = result
    load = f" {r['load']}" if r.get("load") else ""
    lines = [f"{r['scene']} {r['family']}{load}, frames {', '.join(map(str, r['frames']))}; largest |c| {r['largest_abs_c']:.4g}",
             "", "| level | panels | s per frame | rest vs finest | max dc vs previous (of largest c) | (of per-readout target) | c vs finest (of largest c) | converged |",
             "|---|---|---|---|---|---|---|---|"]
    for row in r["levels"]:
        prev = (f"{100 * row['dc_of_largest']:.3f} %", f"{row['dc_of_per_readout']:.2f}", "yes" if row["converged"] else "no") if "dc_of_largest" in row else ("", "", "")
        name = row["preset"] if "preset" in row else _preset(row["level"])
        lines.append(f"| {row['level']:g}{f' ({name})' if name else ''} | {row['panels']} | {row['time_per_frame_s']:.2f} | {100 * row['rest_vs_finest']:.3f} % | "
                     f"{prev[0]} | {prev[1]} | {100 * row['c_vs_finest_of_largest']:.3f} % | {prev[2]} |")
    fin = r["levels"][-1]
    lines += ["", "rest readouts (pF) at the finest level: " + ", ".join(f"{c:.4f}" for c in fin["rest_pF"][:6]) + " ..."]
    if "extrapolated" in r:
        ex = r["extrapolated"]
        lines.append(f"c extrapolated from the last two levels at order {ex['order']:g} (largest |c| {ex['largest_abs_c']:.4g}); "
                     "each level against it: " + ", ".join(
                         f"{row['level']:g}: {100 * row['c_vs_extrapolated_of_largest']:.3f} % ({row['c_vs_extrapolated_of_per_readout']:.2f} of per-readout)"
                         for row in r["levels"]))
    for f in ([r["flat"]] if "flat" in r else []) + r.get("flat_sequence", []):
        if "error" in f:
            lines.append(f"flat panels {f['settings']}: failed: {f['error']}")
            continue
        vs = (f", {100 * f['c_vs_extrapolated_of_largest']:.3f} % from the extrapolation" if "c_vs_extrapolated_of_largest" in f else "")
        lines.append(f"flat panels ({f['panels']} panels, {f['settings']}, frame {f['frame']}, {f['time_s']:.0f} s): rest "
                     f"differs from the finest surface level by up to {100 * f['rest_surface_vs_flat']:.2f} %, c by "
                     f"{100 * f['c_surface_vs_flat_of_largest']:.3f} % of the largest |c|{vs} (per level: "
                     + ", ".join(f"{100 * e:.3f} %" for e in f["c_levels_vs_flat_of_largest"]) + ")")
    return "\n".join(lines)


def mirror_pairs(scene_name: str = "actuator", family: str | None = None, rounds: int = 2) -> dict:
    """The scene's surface level over every frame of its example episode, in order as an episode runs
    them (kept factorisations), with and without the mirror planes (:mod:`cfsgen.solvers.bem.surface.mirror`),
    alternated ``rounds`` times in this process.

    Returns a JSON-able dict: per run the median, mean and first frame's time of a frame's surface
    solve (s), corrections per frame, factorisations, the planes each frame used; and the largest
    difference of the readouts between the two (of the largest |C|).
    """
    from cfsgen.resolve import electrostatics_of

    scene = builtin_scene(scene_name)
    family = _family_frames(scene, family, None)[0]
    n = FAMILIES[family]().frames
    mech, U, t_mech = _episode(scene, family, tuple(range(1, n + 1)))
    settings = electrostatics_of(scene)
    if not isinstance(settings, SurfaceSettings):
        raise ValueError(f"scene {scene_name!r}: its electrostatics is not a surface level")
    out = {"scene": scene_name, "family": family, "frames": n, "settings": settings.key(), "mechanics_s": t_mech, "runs": []}
    C = {}
    for rnd in range(rounds):
        for mirrors in (True, False):
            sol = SurfaceSolver(scene, mech, settings, mirrors=mirrors)
            t, it, planes, Cs = [], [], [], []
            for k in range(1, n + 1):
                t0 = time.perf_counter()
                r = sol.solve(U[k])
                t.append(time.perf_counter() - t0)
                it.append(r.iterations)
                planes.append(r.mirrors)
                Cs.append(r.C)
            C.setdefault(mirrors, np.array(Cs))
            out["runs"].append({"round": rnd + 1, "mirrors": mirrors, "panels": sol.n_panels, "median_s": float(np.median(t)),
                                "mean_s": float(np.mean(t)), "first_s": t[0], "corrections_per_frame": float(np.mean(it[1:])),
                                "factorisations": sol.kept.factorisations, "planes": planes})
    out["C_difference_of_largest"] = float(np.abs(C[True] - C[False]).max() / np.abs(C[False]).max())
    return out


def mirror_table(result: dict) -> str:
    """:func:`mirror_pairs` as a markdown table."""
    r = result
    lines = [f"{r['scene']} {r['family']}, {r['frames']} frames in episode order, {r['runs'][0]['panels']} panels ({r['settings']})", "",
             "| round | surface solve | planes per frame | median per frame | mean | first frame | corrections per frame | factorisations |",
             "|---|---|---|---|---|---|---|---|"]
    for row in r["runs"]:
        planes = sorted(set(row["planes"]))
        lines.append(f"| {row['round']} | {'with its mirror planes' if row['mirrors'] else 'full system'} | {', '.join(map(str, planes))} | "
                     f"{row['median_s']:.3f} s | {row['mean_s']:.3f} s | {row['first_s']:.3f} s | {row['corrections_per_frame']:.2f} | "
                     f"{row['factorisations']} |")
    lines += ["", f"readouts with and without the planes differ by at most {r['C_difference_of_largest']:.2g} of the largest |C|"]
    return "\n".join(lines)


def mechanics_levels(scene_name: str, family: str | None, levels: tuple[int, ...], frames: tuple[int, ...] | None = None,
                     es_level: str | None = None) -> dict:
    """Calibrated readouts of ``frames`` at mechanics ``levels`` (the scene's surface level, or ``es_level``).

    The panels follow each level's boundary faces, so a row moves both discretisations; the last
    level is the reference.  Returns per level the panel count, mechanics dofs, the episode's
    mechanics time (s) and c, and each level's largest |c - c_finest| over the largest |c|.
    """
    from cfsgen.solvers.bem.surface_levels import is_surface_level, surface_settings

    base = builtin_scene(scene_name)
    family, frames = _family_frames(base, family, frames)
    es = es_level or base.discretisation.electrostatics_level
    if not is_surface_level(es):
        raise ValueError(f"electrostatics level {es!r} is not a surface level")
    out = {"scene": scene_name, "family": family, "frames": list(frames), "es_level": es, "levels": []}
    for L in levels:
        sc = base.model_copy(update={"discretisation": base.discretisation.model_copy(update={"level": L})})
        mech, U, t_mech = _episode(sc, family, frames)
        solver = SurfaceSolver(sc, mech, surface_settings(es))
        rest = solver.solve(None)
        c = [(solver.solve(U[t]).C / rest.C - 1).tolist() for t in frames]
        out["levels"].append({"level": L, "dofs": int(U[frames[0]].size), "panels": solver.n_panels,
                              "mechanics_s": t_mech, "c": c})
        print(f"[bench surface] {scene_name} {family} mechanics level {L}: {solver.n_panels} panels", file=sys.stderr, flush=True)
    ref = np.array(out["levels"][-1]["c"])
    out["largest_abs_c"] = largest = float(np.abs(ref).max())
    for row in out["levels"]:
        row["c_vs_finest_of_largest"] = float(np.abs(np.array(row["c"]) - ref).max() / largest)
    return out


def mechanics_table(result: dict) -> str:
    """:func:`mechanics_levels` as a markdown table."""
    r = result
    lines = [f"{r['scene']} {r['family']}, frames {', '.join(map(str, r['frames']))}, electrostatics {r['es_level']}; "
             f"largest |c| {r['largest_abs_c']:.4g}", "",
             "| mechanics level | dofs | panels | mechanics s (episode) | c vs the last level (of largest c) |", "|---|---|---|---|---|"]
    for row in r["levels"]:
        lines.append(f"| {row['level']} | {row['dofs']} | {row['panels']} | {row['mechanics_s']:.1f} | "
                     f"{100 * row['c_vs_finest_of_largest']:.3f} % |")
    return "\n".join(lines)
