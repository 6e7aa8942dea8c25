"""Point evaluation of a displacement field (the interface of the capacitance solver)."""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
from skfem import Basis

__all__ = ["DisplacementProbes"]

# point sets kept before the cache is cleared (bounds its memory)
_MAX_CACHED = 8
# skfem's element finder holds (points, cells, 3) doubles at once: points go to it in chunks of at most
# this many point-cell pairs (about 0.5 GB; the flat-panel solver's 131,568 points on the actuator's
# 9,821 cells would otherwise ask for 29 GB)
FINDER_PAIRS = 20_000_000


class DisplacementProbes:
    """Displacements at reference points inside the body, for a scalar Q2 ``basis``.

    The evaluation matrix of a point set depends only on the reference
    geometry, so it is cached (the capacitance solver asks for the same
    points every frame).
    """

    def __init__(self, basis: Basis):
        self.basis = basis
        self._cache: dict = {}

    def at(self, u: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Evaluate the displacement ``u`` (n_dofs,) at reference ``points`` (3, n), m -> (3, n)."""
        points = np.ascontiguousarray(points, dtype=float)
        key = (points.shape, hash(points.tobytes()))
        P = self._cache.get(key)
        if P is None:
            if len(self._cache) > _MAX_CACHED:
                self._cache.clear()
            P = self._cache[key] = self._probes(points)
        return np.asarray(P @ u.reshape(-1, 3)).T

    def _probes(self, points: np.ndarray):
        """skfem's evaluation matrix at ``points`` (3, n), built chunk by chunk (:data:`FINDER_PAIRS`);
        each row depends on its point alone, so the chunks stack to the same matrix."""
        step = max(1, FINDER_PAIRS // max(1, self.basis.mesh.t.shape[1]))
        n = points.shape[1]
        if n <= step:
            return self.basis.probes(points)
        return sp.vstack([self.basis.probes(points[:, i:i + step]) for i in range(0, n, step)], format="coo")

    def function(self, u: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """``u`` as a callable X (3, n) -> u (3, n)."""
        return lambda X: self.at(u, X)
