"""The next of equally spaced steps (an episode's frames), extrapolated from the last ones.

Frames are even steps of a smooth load path, so a state (the mechanics'
displacement, the surface charges) is predicted by the polynomial through
the last frames: of degree 3 its error is O(h^4) against the secant's
O(h^2).  Both solvers start their frame from it (BENCHMARKS.md, "Mechanics
near its limit" and "Surface boundary elements").
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["WEIGHTS", "extrapolate"]

#: Weights of the last 2, 3 or 4 states (newest first): the secant, and the quadratic and
#: cubic through them.
WEIGHTS = {1: (2.0, -1.0), 2: (3.0, -3.0, 1.0), 3: (4.0, -6.0, 4.0, -1.0)}


def extrapolate(history: Sequence[np.ndarray], degree: int) -> np.ndarray:
    """The next state from ``history`` (newest first, at least one): the polynomial of degree
    ``degree`` (1-3) through its newest ``degree + 1`` states, or of the degree the history allows
    (one state: itself)."""
    if degree not in WEIGHTS:
        raise ValueError(f"extrapolation degree {degree}: expected one of {sorted(WEIGHTS)}")
    if len(history) == 1:
        return np.array(history[0], copy=True)
    weights = WEIGHTS[min(degree, len(history) - 1)]
    return sum(c * h for c, h in zip(weights, history))
