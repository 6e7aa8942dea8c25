"""Panels: rectangles in a patch's parameters, refined towards electrode edges and folds.

Each patch (:mod:`.patches`) is split recursively, rectangle by rectangle,
never along a line through the whole surface:

1. a rectangle that an electrode edge crosses is cut along that edge, so
   that every electrode is a union of panels;
2. a rectangle wider *across* a feature line (an electrode edge, or a fold
   of the surface: the body's edges) than ``max(h_feature, growth * d)``
   (``d`` its distance from the line) is halved across that line only, so
   panels are thin across an edge and long along it;
3. no panel is longer than ``h_max`` on either side (a bound per patch: the
   solver's ``h_sheet`` lowers it where another sheet of the surface is near).

Sizes are measured in the reference configuration (m), from the patch's
lengths.  Electrode panels whose side lies on their electrode's edge carry
the edge singularity: their charge density is ``c * w(s) w(t)`` with
``w ~ d^(-1/2)`` towards that side (normalised to mean 1 over the panel),
the known behaviour of the charge at the edge of a thin conductor; the
quadrature (:mod:`.quadrature`) absorbs that weight by a change of variable.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from cfsgen.solvers.bem.surface.patches import EDGES, Patches

__all__ = ["Panels", "build_panels", "features"]

_TOL = 1e-9  # parameter tolerance (patches are >= 1e-4 m, panels >= 1e-9 of a patch)
# weight kinds of a panel along one parameter: none, r^-1/2 at the low end, at the high end, at both
W_NONE, W_LO, W_HI, W_BOTH = 0, 1, 2, 3


@dataclass
class Panels:
    """Panels on patches.

    Attributes
    ----------
    patch : (n,) patch of each panel.
    box : (n, 4) ``s0, s1, t0, t1`` in the patch's parameters.
    kind : (n, 2) weight kind along s and t (``W_*``).
    electrode : (n,) electrode (0-based) or -1 for a bare dielectric panel.
    eps_behind, eps_front : (n,) relative permittivity behind / in front.
    """

    patch: np.ndarray
    box: np.ndarray
    kind: np.ndarray
    electrode: np.ndarray
    eps_behind: np.ndarray
    eps_front: np.ndarray

    def __len__(self) -> int:
        return self.patch.size

    def take(self, index: np.ndarray) -> "Panels":
        """The panels ``index`` (an index array), in that order."""
        return Panels(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


def features(p: Patches, k: int) -> list[tuple]:
    """Feature lines of patch ``k``: ``(direction, c, a, b, what, electrode)``.

    ``direction`` 0: the line s = c for t in [a, b]; 1: t = c for s in [a, b].
    ``what``: "E" an edge of ``electrode``, "B" a fold or free edge of the
    surface (``electrode`` -1).  A collapsed patch edge (a triangle's apex) is
    a point, not a line: no feature (its fold flag is False), and no
    electrode's side, so no panel is refined or weighted towards it.
    """
    out = []
    for e, s0, s1, t0, t1 in p.electrodes[k]:
        # each side of the rectangle; a side on the patch's edge is an electrode edge only if the
        # neighbour across does not carry the same electrode
        sides = ((0, s0, t0, t1, 3, s0 < _TOL), (0, s1, t0, t1, 1, s1 > 1 - _TOL),
                 (1, t0, s0, s1, 0, t0 < _TOL), (1, t1, s0, s1, 2, t1 > 1 - _TOL))
        for d, c, a, b, edge, on_edge in sides:
            if on_edge:
                if p.collapsed[k, edge]:
                    continue
                q = p.neighbour[k, edge]
                if q >= 0 and any(r[0] == e for r in p.electrodes[q]):
                    continue
            out.append((d, c, a, b, "E", e))
    out += _edges_from_neighbours(p, k)
    for edge, (d, c, _) in enumerate(EDGES):
        if p.fold[k, edge]:
            out.append((d, c, 0.0, 1.0, "B", -1))
    return out


# the patch nodes where each edge of EDGES starts and ends (its running parameter at 0 and 1)
_EDGE_ENDS = ((0, 2), (2, 8), (6, 8), (0, 6))


def _edges_from_neighbours(p: Patches, k: int) -> list[tuple]:
    """Electrode edges on patch ``k``'s edges from the electrodes of the patches across them.

    An electrode whose side lies on a patch edge (an electrode face next to a bare face, as
    electrodes made of whole mesh faces are) has its edge on both patches: the bare one needs its
    panels refined towards it too, where the charge grows like r^-1/2 from both sides.
    """
    out = []
    for edge, (d, c, _) in enumerate(EDGES):
        q = int(p.neighbour[k, edge])
        if q < 0 or not p.electrodes[q]:
            continue
        mine = {r[0] for r in p.electrodes[k]}
        back = [f for f in range(4) if p.neighbour[q, f] == k
                and np.allclose(p.nodes[q, EDGES[f][2]], p.nodes[k, EDGES[edge][2]], rtol=0.0, atol=1e-12)]
        if not back:
            continue
        f = back[0]
        df, cf, _ = EDGES[f]
        a0, a1 = _EDGE_ENDS[edge]
        b0, _ = _EDGE_ENDS[f]
        same = np.linalg.norm(p.nodes[q, b0] - p.nodes[k, a0]) < np.linalg.norm(p.nodes[q, b0] - p.nodes[k, a1])
        for e, s0, s1, t0, t1 in p.electrodes[q]:
            if e in mine:
                continue
            lo, hi = (s0, s1, t0, t1)[2 * df], (s0, s1, t0, t1)[2 * df + 1]
            if abs((lo if cf == 0.0 else hi) - cf) > _TOL:
                continue  # this side of the rectangle is not on the shared edge
            a, b = (t0, t1) if df == 0 else (s0, s1)
            out.append((d, c, a, b, "E", e) if same else (d, c, 1.0 - b, 1.0 - a, "E", e))
    return out


def _split(box, L, feats, h_max, h_edge, h_body, growth, out):
    """Split ``box`` = [s0, s1, t0, t1] recursively (see the module notes); append leaves to ``out``."""
    stack = [box]
    while stack:
        s0, s1, t0, t1 = stack.pop()
        lo, hi = (s0, t0), (s1, t1)
        cut = None
        # 1. cut along an electrode edge crossing the interior
        for d, c, a, b, what, _ in feats:
            o = 1 - d
            if what == "E" and lo[d] + _TOL < c < hi[d] - _TOL and min(b, hi[o]) - max(a, lo[o]) > _TOL:
                cut = (d, c)
                break
        if cut is None:
            need = [False, False]
            for d in (0, 1):
                w = (hi[d] - lo[d]) * L[d]
                if w > h_max * (1 + 1e-9):
                    need[d] = True
                    continue
                o = 1 - d
                for dd, c, a, b, what, _ in feats:
                    if dd != d:
                        continue
                    across = max(0.0, lo[d] - c, c - hi[d]) * L[d]
                    along = max(0.0, a - hi[o], lo[o] - b) * L[o]
                    dist = np.hypot(across, along)
                    h = h_edge if what == "E" else h_body
                    if w > max(h, growth * dist) * (1 + 1e-9):
                        need[d] = True
                        break
            # split across the wider direction first (one cut at a time keeps panels long along an edge)
            if need[0] and need[1]:
                w0, w1 = (hi[0] - lo[0]) * L[0], (hi[1] - lo[1]) * L[1]
                if abs(w0 - w1) <= 1e-9 * max(w0, w1):
                    # A square piece that needs both cuts takes both at once.  Taking one first by the
                    # rounding of w0 against w1 made a patch and its mirror image (its parameters
                    # reversed) take different cuts, so that their panels were no mirror images.
                    sc, tc = 0.5 * (s0 + s1), 0.5 * (t0 + t1)
                    stack += [(s0, sc, t0, tc), (s0, sc, tc, t1), (sc, s1, t0, tc), (sc, s1, tc, t1)]
                    continue
                d = 0 if w0 > w1 else 1
                cut = (d, 0.5 * (lo[d] + hi[d]))
            elif need[0] or need[1]:
                d = 0 if need[0] else 1
                cut = (d, 0.5 * (lo[d] + hi[d]))
        if cut is None:
            out.append((s0, s1, t0, t1))
            continue
        d, c = cut
        if d == 0:
            stack += [(s0, c, t0, t1), (c, s1, t0, t1)]
        else:
            stack += [(s0, s1, t0, c), (s0, s1, c, t1)]


def build_panels(p: Patches, h_max, h_edge: float, h_body: float, growth: float = 1.0,
                 edge_weights: bool = True) -> Panels:
    """Panels of the patches ``p``.

    Parameters
    ----------
    h_max : largest panel side, m: one for every patch, or (n,) one per patch.
    h_edge : panel width across an electrode edge next to it, m.
    h_body : panel width across a fold (body edge) next to it, m.
    growth : a panel at distance d from a feature may be ``growth * d`` wide across it.
    edge_weights : put the r^-1/2 weight on electrode panels along their edges.
    """
    L_all = p.lengths()
    h_patch = np.broadcast_to(np.asarray(h_max, dtype=float), (len(p),))
    patch, boxes, kinds, elec = [], [], [], []
    for k in range(len(p)):
        feats = features(p, k)
        leaves: list = []
        _split((0.0, 1.0, 0.0, 1.0), L_all[k], feats, float(h_patch[k]), h_edge, h_body, growth, leaves)
        for s0, s1, t0, t1 in leaves:
            sc, tc = 0.5 * (s0 + s1), 0.5 * (t0 + t1)
            e = -1
            for r in p.electrodes[k]:
                if r[1] < sc < r[2] and r[3] < tc < r[4]:
                    e = r[0]
                    break
            kind = [W_NONE, W_NONE]
            if e >= 0 and edge_weights:
                lo, hi, mid = (s0, t0), (s1, t1), (sc, tc)
                for d, c, a, b, what, fe in feats:
                    if what != "E" or fe != e:
                        continue
                    o = 1 - d
                    if not (a - _TOL < mid[o] < b + _TOL):
                        continue
                    if abs(lo[d] - c) < _TOL:
                        kind[d] |= W_LO
                    if abs(hi[d] - c) < _TOL:
                        kind[d] |= W_HI
            patch.append(k)
            boxes.append((s0, s1, t0, t1))
            kinds.append(kind)
            elec.append(e)
    patch = np.array(patch, dtype=np.int64)
    return Panels(patch, np.array(boxes, float), np.array(kinds, dtype=np.int64), np.array(elec, dtype=np.int64),
                  p.eps_behind[patch].copy(), p.eps_front[patch].copy())
