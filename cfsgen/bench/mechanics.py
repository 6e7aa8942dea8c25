"""Mechanics convergence and speed on the paper's bending example.

For each level: tip-centroid displacement at frames 10, 20, 30, 40, median
time per frame (mechanics only), Newton iterations and dofs; then the
coarsest level whose frame-40 tip displacement is within 0.5 % of the
finest level's.  ``cfs-bench mechanics`` prints the table and writes JSON.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from cfsgen.config import Bending, Discretisation
from cfsgen.scenes import arm
from cfsgen.solvers.mechanics import Mechanics

REPORT_FRAMES = (10, 20, 30, 40)
TOLERANCE = 0.005  # issue 2: within 0.5 % of the finest level at frame 40


def run(levels: tuple[int, ...] = (0, 1, 2, 3), factorize: str | None = None) -> dict:
    """Run the bending example at each level; return the results as plain data."""
    from cfsgen.solvers.linear import FACTORIZERS

    rows = []
    for level in levels:
        sc = arm().model_copy(update={"discretisation": Discretisation(level=level)})
        mech = Mechanics(sc, factorize=FACTORIZERS[factorize]() if factorize else None)
        list(mech.episode(Bending(frames=2)))  # warm-up: numba compile, caches
        t0 = time.perf_counter()
        recs = list(mech.episode(Bending()))
        wall = time.perf_counter() - t0
        if not all(r.converged for r in recs):
            raise RuntimeError(f"level {level}: frame {recs[-1].frame} failed: {recs[-1].reason}")
        loaded = recs[1:]
        rows.append(
            {
                "level": level,
                "cells": int(mech.field.n_cells),
                "dofs": int(mech.n_dofs),
                "tip_mm": {t: (1e3 * recs[t].tip_displacement).tolist() for t in REPORT_FRAMES},
                "median_frame_ms": 1e3 * float(np.median([r.time_s for r in loaded])),
                "mean_newton": float(np.mean([r.iterations for r in loaded])),
                "max_newton": int(max(r.iterations for r in loaded)),
                "substeps": int(sum(r.substeps for r in loaded)),
                "episode_s": wall,
                "min_J": float(min(r.min_J for r in recs)),
            }
        )
    finest = np.array(rows[-1]["tip_mm"][40])
    for r in rows:
        r["err_frame40_rel"] = float(np.linalg.norm(np.array(r["tip_mm"][40]) - finest) / np.linalg.norm(finest))
    chosen = next(r["level"] for r in rows if r["err_frame40_rel"] <= TOLERANCE)
    return {
        "benchmark": "mechanics",
        "example": "arm bending, v = (-0.613, -3.953) N/frame, 40 frames",
        "machine": {"cpus": __import__("os").cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "rows": rows,
        "coarsest_within_tolerance": chosen,
        "tolerance_rel": TOLERANCE,
    }


def format_table(res: dict) -> str:
    out = [
        f"{res['example']}; reference = finest level {res['rows'][-1]['level']}",
        "",
        "| level | cells | dofs | tip @10 (mm) | tip @20 (mm) | tip @30 (mm) | tip @40 (mm) | err @40 | ms/frame (median) | Newton mean/max | min J |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        tips = " | ".join("(" + ", ".join(f"{v:.1f}" for v in r["tip_mm"][t]) + ")" for t in REPORT_FRAMES)
        out.append(
            f"| {r['level']} | {r['cells']} | {r['dofs']} | {tips} | {100 * r['err_frame40_rel']:.3f} % | "
            f"{r['median_frame_ms']:.1f} | {r['mean_newton']:.2f}/{r['max_newton']} | {r['min_J']:.3f} |"
        )
    out.append("")
    out.append(f"coarsest level within {100 * res['tolerance_rel']:.1f} % of the finest at frame 40: level {res['coarsest_within_tolerance']}")
    return "\n".join(out)

