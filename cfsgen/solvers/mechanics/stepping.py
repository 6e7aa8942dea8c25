"""Stepping through a load program: frames, sub-steps and the extrapolating predictor.

FElupe's ``Step`` in our terms, and independent of finite elements: the
caller gives ``solve(load, q0) -> NewtonResult`` (the Newton solve at one
load state, its options bound by the caller) and a load program ``s ->
LoadState``; :func:`frames` yields one :class:`Step` per frame t = 1 .. n,
each the equilibrium at s = t continued from the previous one.  A frame
whose Newton solve fails (an element inverts, or no convergence) is cut
into halves, recursively, up to ``max_depth`` times.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, Iterator, NamedTuple

import numpy as np

from cfsgen.solvers.core.extrapolation import WEIGHTS, extrapolate
from cfsgen.solvers.mechanics.loads import LoadState
from cfsgen.solvers.mechanics.newton import NewtonResult

log = logging.getLogger(__name__)

__all__ = ["Step", "frames", "advance"]

Solve = Callable[[LoadState, np.ndarray], NewtonResult]


class Step(NamedTuple):
    """One frame's outcome: its reduced unknowns (None if it failed) and solver statistics.

    ``stats`` holds ``iterations`` (all Newton iterations of the frame),
    ``substeps`` (converged sub-steps), ``history`` (residual norms of the
    last sub-step), ``reason`` (why it failed, else empty), and what the
    frame's solves cost: ``tangents`` (tangents assembled and factorised)
    and ``residuals`` (evaluations of the residual alone).
    """

    frame: int
    converged: bool
    q: np.ndarray | None
    load: LoadState
    stats: dict
    time_s: float


def frames(
    solve: Solve, program: Callable[[float], LoadState], n: int, q0: np.ndarray, max_depth: int = 7, predictor: bool = True,
    degree: int = 3,
) -> Iterator[Step]:
    """Solve frames 1 .. ``n`` of ``program`` from the equilibrium ``q0`` at s = 0.

    With ``predictor``, each frame starts from the polynomial extrapolation
    of degree ``degree`` (1: the secant; at most 3) through the last frames
    (fewer at an episode's start; the frame steps are equal).  The load
    paths are smooth, so the cubic's error is O(h^4) against the secant's
    O(h^2): on the arm's bending it starts Newton with residuals 10-100x
    smaller (BENCHMARKS.md, "Mechanics near its limit").  A guess from which
    Newton fails is retried from the previous frame (:func:`advance`).  The
    first frame that fails after ``max_depth`` halvings is yielded with
    ``converged=False`` and the iteration stops.
    """
    if degree not in WEIGHTS:
        raise ValueError(f"extrapolation degree {degree}: expected one of {sorted(WEIGHTS)}")
    q = q0
    history: list[np.ndarray] = [q0]  # the last frames' equilibria, newest first
    for t in range(1, n + 1):
        t0 = time.perf_counter()
        guess = q
        if predictor and len(history) > 1:
            guess = extrapolate(history, degree)
        stats = {"iterations": 0, "substeps": 0, "history": [], "reason": "", "tangents": 0, "residuals": 0}
        ok, q_new = advance(solve, program, q, guess, t - 1.0, float(t), 0, max_depth, stats)
        elapsed = time.perf_counter() - t0
        if not ok:
            log.warning("frame %d failed: %s", t, stats["reason"])
            yield Step(t, False, None, program(float(t)), stats, elapsed)
            return
        q = q_new
        history = [q, *history[:degree]]
        yield Step(t, True, q, program(float(t)), stats, elapsed)


def advance(solve: Solve, program, q_start, guess, s0: float, s1: float, depth: int, max_depth: int, stats: dict):
    """Equilibrium at s1 from the one at s0 (``q_start``), Newton starting from ``guess``.

    Returns ``(ok, q)``; accumulates into ``stats`` (see :class:`Step`).
    """
    res = solve(program(s1), guess)
    if not res.converged and guess is not q_start:
        res2 = solve(program(s1), q_start)  # the predictor may have hurt: retry plainly
        res2.iterations += res.iterations
        res2.tangents += res.tangents
        res2.residuals += res.residuals
        res = res2
    stats["iterations"] += res.iterations
    stats["tangents"] += res.tangents
    stats["residuals"] += res.residuals
    if res.converged:
        stats["substeps"] += 1
        stats["history"] = res.residual_history
        return True, res.x
    stats["reason"] = res.reason
    if depth >= max_depth:
        stats["reason"] = f"{res.reason} (after {depth} step halvings)"
        return False, None
    sm = 0.5 * (s0 + s1)
    log.info("sub-stepping %.4g -> %.4g (%s)", s0, s1, res.reason)
    ok, q_mid = advance(solve, program, q_start, q_start, s0, sm, depth + 1, max_depth, stats)
    if not ok:
        return False, None
    return advance(solve, program, q_mid, q_mid, sm, s1, depth + 1, max_depth, stats)
