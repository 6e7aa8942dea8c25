"""Mechanics convergence and speed on the paper's arm examples.

For each example (bending, twist_bend) and level: tip-centroid displacement
at frames 10, 20, 30, 40, its largest error over those frames against the
finest level, median time per frame (mechanics only), Newton iterations and
dofs; then the coarsest level within 0.5 % of the finest on every example.
``cfs-bench mechanics`` prints the tables and writes JSON.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from cfsgen.config import FAMILIES, Discretisation
from cfsgen.scenes import arm
from cfsgen.solvers.mechanics import Mechanics

REPORT_FRAMES = (10, 20, 30, 40)
TOLERANCE = 0.005  # issues 2 and 7: within 0.5 % of the finest level
EXAMPLES = ("bending", "twist_bend")


def _example_rows(family: str, levels: tuple[int, ...], factorize: str | None) -> list[dict]:
    from cfsgen.solvers.linear import FACTORIZERS

    rows = []
    for level in levels:
        sc = arm().model_copy(update={"discretisation": Discretisation(level=level)})
        mech = Mechanics(sc, factorize=FACTORIZERS[factorize]() if factorize else None)
        list(mech.episode(FAMILIES[family](frames=2)))  # warm-up: numba compile, caches
        t0 = time.perf_counter()
        recs = list(mech.episode(FAMILIES[family]()))
        wall = time.perf_counter() - t0
        if not all(r.converged for r in recs):
            raise RuntimeError(f"{family}, level {level}: frame {recs[-1].frame} failed: {recs[-1].reason}")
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
    ref = {t: np.array(rows[-1]["tip_mm"][t]) for t in REPORT_FRAMES}
    for r in rows:
        r["err_rel"] = float(max(np.linalg.norm(np.array(r["tip_mm"][t]) - ref[t]) / np.linalg.norm(ref[t]) for t in REPORT_FRAMES))
    return rows


def run(levels: tuple[int, ...] = (0, 1, 2, 3), factorize: str | None = None, examples: tuple[str, ...] = EXAMPLES) -> dict:
    """Run the paper's examples at each level; return the results as plain data."""
    per_example = {family: _example_rows(family, levels, factorize) for family in examples}
    chosen = next(
        (lv for i, lv in enumerate(levels) if all(rows[i]["err_rel"] <= TOLERANCE for rows in per_example.values())), None
    )
    return {
        "benchmark": "mechanics",
        "examples": {f: FAMILIES[f]().model_dump() for f in examples},
        "machine": {"cpus": __import__("os").cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "rows": per_example,
        "coarsest_within_tolerance": chosen,
        "scene_default": arm().discretisation.level,
        "tolerance_rel": TOLERANCE,
    }


def format_table(res: dict) -> str:
    out = []
    for family, rows in res["rows"].items():
        out += [
            f"arm {family} example, 40 frames; reference = finest level {rows[-1]['level']}",
            "",
            "| level | cells | dofs | tip @10 (mm) | tip @20 (mm) | tip @30 (mm) | tip @40 (mm) | err (frames 10-40) | ms/frame (median) | Newton mean/max | min J |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            tips = " | ".join("(" + ", ".join(f"{v:.1f}" for v in r["tip_mm"][t]) + ")" for t in REPORT_FRAMES)
            level = f"**{r['level']}** (default)" if r["level"] == res.get("scene_default") else str(r["level"])
            out.append(
                f"| {level} | {r['cells']} | {r['dofs']} | {tips} | {100 * r['err_rel']:.3f} % | "
                f"{r['median_frame_ms']:.1f} | {r['mean_newton']:.2f}/{r['max_newton']} | {r['min_J']:.3f} |"
            )
        out.append("")
    out.append(f"coarsest level within {100 * res['tolerance_rel']:.1f} % of the finest on every example: level {res['coarsest_within_tolerance']}")
    return "\n".join(out)
