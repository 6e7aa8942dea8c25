"""Deformed frames: the finite element readouts against the boundary element method on the deformed body.

    cfs-bench deformed [--frames 10,20,40] [--vy -4] [--fem-levels h20-sparse-coarsened,h20-sparse,h20] [--panels H:DELTA:GROWTH ...]
                       [--other-shells] [--json PATH]
    cfs-bench deformed --family twist_bend [...]
    cfs-bench deformed --family inflation [...]   (the actuator)

An independent check of what episodes report on *deformed* frames.  The arm
is bent in its y-z plane (tip force (0, vy t, 0) N, mechanics at the
scene's default level), which keeps the mirror plane x = 0, so the boundary
element solve (:mod:`cfsgen.solvers.bem.deformed`: the rest panels carried
by the displacement, flat, exact integrals, open space by construction)
splits into two classes.  For each panel set it reports the relative change
c = C / C_rest - 1 of every readout on the same panels, and the change of c
between panel sets (its discretisation error: the faceting of the bent
surface and the piecewise-constant charge, which largely cancel in c).
Then each finite element level's calibrated readouts (the same c, on its
own rest state, as episodes record them) against the finest panel set: per
readout, the largest error over the frames relative to the readout's
largest |c|, and the error of the anchored absolute readouts
C_rest,open (1 + c) (what episodes report).

``--family twist_bend`` runs the paper's twist_bend example instead (89 deg
of twist, then a tip force): no mirror symmetry survives, so the dense
solve is the full one (n^2 memory: keep the panel sets coarse).
``--family inflation`` runs the actuator's paper inflation (frames 5, 10,
20 by default): it keeps the mirror planes x = 0 and y = 0, so the solve
splits into four classes; the chamber walls are panels too.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cfsgen.bench.targets import DESCRIPTION, OF_LARGEST, calibrated_check
from cfsgen.config import Bending, Inflation, TwistBend
from cfsgen.io import write_json
from cfsgen.scenes import actuator, arm
from cfsgen.solvers.bem.deformed import capacitances_bem
from cfsgen.solvers.bem.panels import PanelSettings
from cfsgen.solvers.mechanics import Mechanics

# panel sets (h, smallest, growth), coarse to fine: our choice, measured by
# this command (the rest state's default is h = 40 mm, smallest 0.06 mm)
PANELS = ((0.04, 1e-3, 2.0), (0.02, 5e-4, 2.0), (0.01, 5e-4, 2.0))
# the actuator's (5x smaller; its rest reference uses h = 2 mm)
ACTUATOR_PANELS = ((0.004, 4e-4, 2.0), (0.002, 2e-4, 2.0))
DEFAULT_FRAMES = {"bending": (10, 20, 40), "twist_bend": (10, 20, 40), "inflation": (5, 10, 20)}


def _example(family: str, vy: float, n_frames: int):
    """(load, mirror axes the deformation keeps, description) of the compared example."""
    if family == "bending":  # the y-z bend keeps the plane x = 0
        return Bending(vx=0.0, vy=vy, frames=n_frames), (0,), f"arm bent in the y-z plane: tip force (0, {vy} t, 0) N"
    if family == "inflation":  # the chamber, its electrodes and the inflation are symmetric in x and y
        what = "actuator, the paper's inflation (mirror planes x = 0 and y = 0: four classes)"
        return Inflation(frames=n_frames), (0, 1), what
    return TwistBend(frames=n_frames), (), "arm, the paper's twist_bend example (no symmetry: full dense solves)"


def _mechanics(frames: list[int], load):
    sc = actuator() if load.family == "inflation" else arm()
    mech = Mechanics(sc)
    recs = list(mech.episode(load))
    bad = [r.frame for r in recs if not r.converged]
    if bad:
        raise RuntimeError(f"mechanics failed at frames {bad}")
    return sc, mech, {t: recs[t] for t in frames}


def _fem_levels(sc, names, other_shells: bool) -> list:
    """The compared FEM levels: each name's preset, followed by it with the other air shells if asked."""
    from cfsgen.solvers.electrostatics.levels import has_refined_air_shells, resolve_level, study_level, with_air_shells

    out = []
    for name in names:
        lev = study_level(name, chamber=sc.geometry.chamber is not None) or resolve_level(sc, name)
        out.append(lev)
        if other_shells:
            out.append(with_air_shells(lev, refined=not has_refined_air_shells(lev)))
    return out


def run(frames=None, vy: float = -4.0, fem_levels=("h20-sparse-coarsened", "h20-sparse", "h20"), panels=None,
        family: str = "bending", other_shells: bool = False) -> dict:
    """Compare ``fem_levels`` (names; with ``other_shells`` each also with the other air-shell
    sequence) with the boundary element solution of the deformed body.

    ``frames`` and ``panels`` default to the family's (:data:`DEFAULT_FRAMES`; the
    actuator's :data:`ACTUATOR_PANELS`, else :data:`PANELS`); ``vy`` is used by
    ``bending`` only.
    """
    import gc

    from cfsgen.solvers.electrostatics import CapacitanceSolver

    frames = list(frames or DEFAULT_FRAMES[family])
    if panels is None:
        panels = ACTUATOR_PANELS if family == "inflation" else PANELS
    load, axes, what = _example(family, vy, max(frames))
    sc, mech, recs = _mechanics(frames, load)
    if load.family == "inflation":  # what the frame is: gauge pressure (Pa) and chamber volume (V / V0)
        kind = "gauge pressure (Pa), chamber volume (V / V0)"
        state = {t: [recs[t].pressure, recs[t].chamber_volume / mech.rest_chamber_volume] for t in frames}
    else:
        kind = "tip displacement (mm)"
        state = {t: (1e3 * recs[t].tip_displacement).tolist() for t in frames}
    bem_rows = []
    for h, delta, growth in panels:
        s = PanelSettings(h=h, smallest=delta, growth=growth)
        t0 = time.perf_counter()
        rest = capacitances_bem(sc, s, None, axes=axes)
        cs, walls = [], []
        for t in frames:
            t1 = time.perf_counter()
            r = capacitances_bem(sc, s, mech.displacement_function(recs[t].u), axes=axes)
            walls.append(time.perf_counter() - t1)
            cs.append((r.C_pF / rest.C_pF - 1.0).tolist())
        row = {"h": h, "smallest": delta, "growth": growth, "panels": rest.panels, "C_rest_pF": rest.C_pF.tolist(),
               "c": cs, "s_per_solve": float(np.median(walls)), "wall_s": time.perf_counter() - t0}
        bem_rows.append(row)
        print(f"  BEM h={h * 1e3:g} mm smallest={delta * 1e3:g} mm growth={growth:g}: {rest.panels} panels, "
              f"{row['s_per_solve']:.1f} s per solve", flush=True)
    ref_c = np.array(bem_rows[-1]["c"])  # (frames, readouts)
    scale = np.maximum(np.abs(ref_c).max(axis=0), 1e-12)  # each readout's largest |c| over the frames
    for row in bem_rows:
        d = np.abs(np.array(row["c"]) - ref_c)
        row["change_vs_finest_of_largest"] = float(d.max() / scale.max())
        row["change_vs_finest_per_readout_median"] = float(np.median(d.max(axis=0) / scale))
    fem_rows = []
    for lev in _fem_levels(sc, fem_levels, other_shells):
        # not the process-wide cache: a dozen levels up to `h5` (about 5 GB each) would not fit
        solver = CapacitanceSolver(sc, lev)
        C0 = solver.rest_C()
        cs, times, uncoarsened = [], [], []
        for t in frames:
            res = solver.solve(mech.displacement_function(recs[t].u))
            cs.append((res.C / C0 - 1.0).tolist())
            times.append(res.timings["total"])
            if solver.last_grid is not solver.grid:  # its coarse far cells inverted: solved uncoarsened
                uncoarsened.append(t)
        c = np.array(cs)
        per = np.abs(c - ref_c).max(axis=0) / scale
        fem_rows.append({
            "level": lev.name, "dofs": solver.dofs, "frames_uncoarsened": uncoarsened,
            "ms_per_frame": 1e3 * float(np.median(times)), "c": cs,
            "air_shells": {"growth": lev.grid.growth, "max_air": lev.grid.max_air, "coarsen": list(lev.grid.coarsen)},
            "err_of_largest": float(np.abs(c - ref_c).max() / scale.max()),
            "err_per_readout_median": float(np.median(per)), "err_per_readout_max": float(per.max()),
            "readouts_within_2pc": int(np.sum(per <= 0.02)),
            # anchored absolute readouts C_open (1 + c): relative error against C_open (1 + c_BEM)
            "err_anchored": float(np.max(np.abs(c - ref_c) / (1.0 + ref_c))),
        })
        del solver, res  # before the next level is built: one level's factors in memory at a time
        gc.collect()
    return score({"benchmark": "deformed", "scene": sc.name, "load": load.model_dump(), "description": what,
                  "frames": frames, "state_kind": kind, "state": state, "mechanics_level": sc.discretisation.level,
                  "bem": bem_rows, "fem": fem_rows,
                  "pairs": [list(p) for p in sc.readout_pairs()],
                  "largest_c_per_readout": scale.tolist()})


def score(res: dict) -> dict:
    """Add the calibrated target of docs/scenes.md (:func:`cfsgen.bench.targets.calibrated_check`) to
    every FEM row of ``res``, against the finest boundary element set, and the boundary element
    solution's own uncertainty: the change between its two finest panel sets, as a multiple of
    the same tolerances (docs/scenes.md asks it to be below half of each target it checks).
    Works on a stored result too (``--rescore``)."""
    ref = res["bem"][-1]
    ref_c, C0 = np.array(ref["c"]), 1e-12 * np.array(ref["C_rest_pF"])  # anchored: both on the BEM rest value
    for row in res["fem"]:
        row["calibrated_target"] = calibrated_check(row["c"], ref_c, C0)
    res["bem_uncertainty"] = calibrated_check(res["bem"][-2]["c"], ref_c, C0) if len(res["bem"]) > 1 else None
    return res


def _state_line(res: dict) -> str:
    """What the compared frames are: ``state_kind: frame: values; ...``."""
    st = res["state"]

    def values(t):
        v = st[t] if t in st else st[str(t)]  # int keys in memory, str keys read back from JSON
        return ", ".join(f"{x:.3f}" if abs(x) < 10 else f"{x:.0f}" for x in v)

    return f"{res['state_kind']}: " + "; ".join(f"{t}: ({values(t)})" for t in res["frames"])


def format_table(res: dict) -> str:
    fr = res["frames"]
    out = [f"{res['description']}, frames {fr}, mechanics level {res['mechanics_level']}",
           _state_line(res),
           "largest |c| over the frames: " + f"{min(res['largest_c_per_readout']):.2e} .. {max(res['largest_c_per_readout']):.2e}",
           "",
           "| BEM panels (h / smallest / growth) | panels | s per solve | change of c vs finest (of largest c) | (median readout) |",
           "|---|---|---|---|---|"]
    for r in res["bem"]:
        out.append(f"| {r['h'] * 1e3:g} mm / {r['smallest'] * 1e3:g} mm / {r['growth']:g} | {r['panels']} | {r['s_per_solve']:.1f} | "
                   f"{100 * r['change_vs_finest_of_largest']:.2f} % | {100 * r['change_vs_finest_per_readout_median']:.2f} % |")
    out += ["", "| FEM level | dofs | ms/frame | err c (of largest c) | readouts within 2 % of their largest c | (median readout) | (worst readout) | err anchored C |",
            "|---|---|---|---|---|---|---|---|"]
    n = len(res["largest_c_per_readout"])
    for r in res["fem"]:
        fell = r.get("frames_uncoarsened")
        fallback = f" (frames {', '.join(map(str, fell))} uncoarsened)" if fell else ""
        out.append(f"| {r['level']}{fallback} | {r['dofs']} | {r['ms_per_frame']:.0f} | {100 * r['err_of_largest']:.2f} % | {r['readouts_within_2pc']}/{n} | "
                   f"{100 * r['err_per_readout_median']:.2f} % | {100 * r['err_per_readout_max']:.1f} % | {100 * r['err_anchored']:.3f} % |")
    if all("calibrated_target" in r for r in res["fem"]):
        out += ["", f"{DESCRIPTION}; against the finest BEM set", "",
                "| FEM level | readouts on target | tolerance floored at 0.1 fF | worst readout (x tolerance) | err c (of largest c) | both targets |",
                "|---|---|---|---|---|---|"]
        for r in res["fem"]:
            t = r["calibrated_target"]
            both = "yes" if t["per_readout_ok"] and t["of_largest_ok"] else "no"
            out.append(f"| {r['level']} | {t['within']}/{t['readouts']} | {t['floored']} | {t['worst_ratio']:.2f} | {100 * t['of_largest']:.2f} % | {both} |")
        u = res.get("bem_uncertainty")
        if u:
            out.append(f"BEM's own uncertainty (its two finest panel sets): worst readout {u['worst_ratio']:.2f} x tolerance, "
                       f"{100 * u['of_largest']:.3f} % of the largest |c|; it can check a target where that is below half of it "
                       f"(per readout: {'yes' if u['worst_ratio'] < 0.5 else 'no'}; of largest |c|: "
                       f"{'yes' if u['of_largest'] < 0.5 * OF_LARGEST else 'no'})")
        else:
            out.append("BEM's own uncertainty: not estimated (one panel set; pass two --panels, coarse to fine)")
    within = [r["level"] for r in res["fem"] if r["err_anchored"] <= 0.01]
    out += ["", "FEM levels whose anchored readouts are within 1 % of the open-space values of the deformed body "
            f"(issue 6's target; add the rest anchor's 0.2 %): {', '.join(within) if within else 'none'}"]
    return "\n".join(out)


def parse_panels(spec: str, option: str = "--panels") -> tuple[float, float, float]:
    """``"H:SMALLEST:GROWTH"`` (m) -> (h, smallest, growth); ValueError naming ``option`` and the bad entry."""
    try:
        h, d, g = (float(v) for v in spec.split(":"))
        PanelSettings(h=h, smallest=d, growth=g)
    except ValueError as err:
        raise ValueError(f"{option} {spec!r}: expected H:SMALLEST:GROWTH in m, e.g. 0.02:5e-4:2 ({err})") from None
    return h, d, g


def rescore(path: str | Path) -> dict:
    """``cfs-bench deformed --rescore``: the table of a stored result with the target columns recomputed, printed;
    ValueError naming the file if it is not one."""
    import json

    try:
        res = score(json.loads(Path(path).read_text()))
        print(format_table(res))
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"--rescore {path}: not a stored cfs-bench deformed result ({type(err).__name__}: {err})") from None
    return res


def bench(frames: list[int], vy: float = -4.0, fem_levels=("h20-sparse-coarsened", "h20-sparse", "h20"), panels=None,
          family: str = "bending", other_shells: bool = False, json: str | Path = "bench-deformed.json") -> dict:
    """``cfs-bench deformed``: :func:`run`, its table printed and the JSON written; returns the result."""
    res = run(frames, vy, list(fem_levels), tuple(panels) if panels else None, family, other_shells)
    print(format_table(res))
    write_json(res, json)
    print(f"wrote {json}")
    return res
