"""Mirror symmetries of a scene at rest, used to split the BEM system into classes.

The arm and the actuator at rest are each symmetric under the reflections in
the three planes through the body's centre (x, y and z mirrored; the
electrode set maps onto itself).  A charge distribution that transforms under
the group of these reflections by one of its characters (``+1`` or ``-1``
per mirror) has a collocation system that involves only the panels of one
fundamental domain, so the dense problem of n panels splits into ``2^m``
problems of ``n / 2^m`` (m mirrors): the factorisation costs ``4^m`` times
less in total (64 times for m = 3), and the memory ``2^m`` times less.  Any
excitation is a sum of such parts.  Exact: nothing is approximated.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.spatial import cKDTree

from cfsgen.config import Scene
from cfsgen.solvers.bem.panels import Panels

__all__ = ["Symmetry", "characters", "mirror_axes", "panel_symmetry", "trivial_symmetry"]

_TOL = 1e-9  # m


def _close(a, b) -> bool:
    return abs(a - b) < _TOL


def mirror_axes(scene: Scene) -> tuple[int, ...]:
    """Axes ``a`` for which the scene is symmetric under ``x_a -> 2 c_a - x_a`` (``c`` the body centre)."""
    body, ch = scene.geometry.body, scene.geometry.chamber
    c = body.centre
    flip = {"+x": "-x", "-x": "+x", "+y": "-y", "-y": "+y"}
    out = []
    for a in range(3):
        if ch is not None and not (_close(ch.lo[a] - c[a], c[a] - ch.hi[a])):
            continue

        def image(e, a=a):
            face, s, z = e.face, e.s, e.z
            if a == 2:
                z = (2 * c[2] - z[1], 2 * c[2] - z[0])
            elif face[1] == "xy"[a]:
                face = flip[face]
            else:  # s runs along axis a on this face
                s = (2 * c[a] - s[1], 2 * c[a] - s[0])
            return face, s, z

        def key(face, s, z):
            return (face,) + tuple(round(v / _TOL) for v in (*s, *z))

        have = {key(e.face, e.s, e.z) for e in scene.electrodes}
        if all(key(*image(e)) in have for e in scene.electrodes):
            out.append(a)
    return tuple(out)


@dataclass(frozen=True)
class Symmetry:
    """Orbits of the panels under a group of reflections.

    Attributes
    ----------
    fundamental : (n_f,) indices of the panels of one fundamental domain.
    perm : (n_g, n_f) index of the image of each fundamental panel under
        each group element (row 0: the identity).
    chi : (n_c, n_g) character table (+-1); class ``c`` has charges with
        ``s(g j) = chi[c, g] s(j)``.
    """

    fundamental: np.ndarray
    perm: np.ndarray
    chi: np.ndarray

    @property
    def order(self) -> int:
        return self.perm.shape[0]


def characters(m: int) -> tuple[list[tuple[int, ...]], np.ndarray]:
    """The elements of the group of ``m`` commuting mirrors (which mirrors each applies, 0 or 1 per
    mirror; element 0 the identity) and its character table ``chi`` (2^m, 2^m) of +-1: class ``c``
    changes sign under element ``g`` by ``chi[c, g]``."""
    elements = list(product((0, 1), repeat=m))
    chi = np.array([[(-1.0) ** sum(b * w for b, w in zip(cls, which)) for which in elements] for cls in elements])
    return elements, chi


def trivial_symmetry(n: int) -> Symmetry:
    """The identity only: the full problem."""
    return Symmetry(np.arange(n), np.arange(n)[None, :], np.ones((1, 1)))


def panel_symmetry(p: Panels, axes: tuple[int, ...], centre) -> Symmetry:
    """The orbits of panels ``p`` under reflections in the planes ``x_a = centre[a]``, ``a`` in ``axes``.

    Raises ``ValueError`` if the panel set is not mapped onto itself (the
    panel grid must contain the mirror planes as lines).
    """
    if not axes:
        return trivial_symmetry(len(p))
    m = len(axes)

    def coords(lo, hi, axis, sign):
        # bounds plus (axis, sign) scaled far apart, so only like panels match
        return np.column_stack([lo, hi, 10.0 * (axis * 2 + (sign > 0))])

    tree = cKDTree(coords(p.lo, p.hi, p.axis, p.sign))
    cen = p.centroids
    fund = np.flatnonzero(np.all(np.stack([cen[:, a] > centre[a] + _TOL for a in axes]), axis=0))
    if len(fund) * 2**m != len(p):
        raise ValueError(f"{len(p)} panels do not split into 2^{m} images of {len(fund)} fundamental ones")
    elements, chi = characters(m)
    perm = np.empty((len(elements), len(fund)), dtype=np.int64)
    for g, which in enumerate(elements):
        lo, hi, sign = p.lo[fund].copy(), p.hi[fund].copy(), p.sign[fund].copy()
        for flag, a in zip(which, axes):
            if flag:
                lo[:, a], hi[:, a] = 2 * centre[a] - hi[:, a], 2 * centre[a] - lo[:, a]
                sign = np.where(p.axis[fund] == a, -sign, sign)
        dist, idx = tree.query(coords(lo, hi, p.axis[fund], sign))
        if np.any(dist > _TOL):
            raise ValueError(f"panels are not symmetric under reflection {which} about axes {axes}")
        perm[g] = idx
    return Symmetry(fund, perm, chi)
