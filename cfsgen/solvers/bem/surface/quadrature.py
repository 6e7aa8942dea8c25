"""Quadrature on curved, weighted panels, and the numpy twin of the assembly kernel.

A panel is integrated in its own unit square (u, v) in [0, 1]^2.  Along each
parameter the map ``s = s0 + (s1 - s0) m(u)`` depends on the panel's weight
kind (:mod:`.panels`): ``m(u) = u`` (none), ``u^2`` (an r^-1/2 weight at the
low end), ``1 - (1 - u)^2`` (high end), ``(1 - cos(pi u)) / 2`` (both).  The
maps are chosen so that weight times ``m'(u)`` is exactly 1, hence for any f

    integral over the panel of f b dS = (s1 - s0)(t1 - t0) int int f(x) |x_s x x_t| du dv

with the r^-1/2 density b absorbed and the integrand smooth apart from the
kernel's own singularity.  The rules on the unit square:

* far: a q x q Gauss rule (``q_far``), and optionally a coarser one
  (``q_far2``) for the farthest panels (``far2_ratio``, off by default);
* near: the square split recursively (across its longer physical side, or
  both) until each piece is ``near_ratio`` of its size away from the point,
  then q x q Gauss (``q_near``); the same in :mod:`.kernels`;
* self (the collocation point (1/2, 1/2) of the panel itself): four Duffy
  triangles with their apex at the point, whose Jacobian cancels 1/r
  (``n_radial`` x ``n_angular`` Gauss points each), on a near-square piece
  of the panel round the point; an elongated panel's two end pieces get the
  near rule (Duffy alone on a 40:1 panel is 9 % off).

:func:`assemble_numpy` is the brute-force numpy twin of
:func:`cfsgen.solvers.bem.surface.kernels.assemble_rows`: every column panel
split into a uniform m x m grid of Gauss squares, the self term by a finer
Duffy rule on the square piece and geometrically graded Gauss cells on the
end pieces (:func:`self_rule_numpy`).  Tests compare the two.
"""

from __future__ import annotations

import numpy as np

from cfsgen.solvers.bem.surface.geometry import evaluate
from cfsgen.solvers.bem.surface.panels import W_BOTH, W_HI, W_LO, W_NONE

__all__ = ["gauss_square", "duffy_rule", "param_map", "weight_at", "panel_points", "assemble_numpy"]

FOUR_PI = 4.0 * np.pi


def gauss_square(q: int) -> tuple[np.ndarray, np.ndarray]:
    """q x q Gauss-Legendre rule on [0, 1]^2: points (q^2, 2) (u, v), weights (q^2,), sum 1."""
    x, w = np.polynomial.legendre.leggauss(q)
    x, w = 0.5 * (x + 1), 0.5 * w
    U, V = np.meshgrid(x, x, indexing="ij")
    return np.stack([U.ravel(), V.ravel()], axis=1), np.outer(w, w).ravel()


def duffy_rule(n_radial: int, n_angular: int, apex=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """Rule on [0, 1]^2 for integrands with a 1/r singularity at ``apex``: points (m, 2), weights (m,).

    Four triangles (apex, corner k, corner k+1); on each the Duffy map
    P + xi ((1 - eta) A + eta B - P) has Jacobian xi |det(A - P, B - P)|,
    which cancels the 1/r.
    """
    xr, wr = np.polynomial.legendre.leggauss(n_radial)
    xa, wa = np.polynomial.legendre.leggauss(n_angular)
    xr, wr, xa, wa = 0.5 * (xr + 1), 0.5 * wr, 0.5 * (xa + 1), 0.5 * wa
    P = np.asarray(apex, float)
    C = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    pts, wts = [], []
    for k in range(4):
        A, B = C[k], C[(k + 1) % 4]
        det = abs((A - P)[0] * (B - P)[1] - (A - P)[1] * (B - P)[0])
        xi, eta = np.meshgrid(xr, xa, indexing="ij")
        w = np.outer(wr, wa) * xi * det
        base = (1 - eta)[..., None] * A + eta[..., None] * B
        pts.append((P + xi[..., None] * (base - P)).reshape(-1, 2))
        wts.append(w.ravel())
    return np.concatenate(pts), np.concatenate(wts)


def param_map(u: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """m(u) of :mod:`this module's <.quadrature>` notes for weight ``kind`` (broadcast)."""
    u, kind = np.broadcast_arrays(np.asarray(u, float), kind)
    out = u.copy()
    out = np.where(kind == W_LO, u * u, out)
    out = np.where(kind == W_HI, 1 - (1 - u) ** 2, out)
    out = np.where(kind == W_BOTH, 0.5 * (1 - np.cos(np.pi * u)), out)
    return out


def weight_at(sh: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Normalised weight w(s^) (mean 1 over [0, 1]) of ``kind`` at local parameter ``sh``."""
    sh, kind = np.broadcast_arrays(np.asarray(sh, float), kind)
    with np.errstate(divide="ignore"):
        out = np.ones_like(sh)
        out = np.where(kind == W_LO, 0.5 / np.sqrt(sh), out)
        out = np.where(kind == W_HI, 0.5 / np.sqrt(1 - sh), out)
        out = np.where(kind == W_BOTH, 1 / (np.pi * np.sqrt(sh * (1 - sh))), out)
    return out


def panel_points(nodes, box, kind, uv):
    """Points, unit normals and weights of panels at unit-square points ``uv``.

    Parameters
    ----------
    nodes : (n, 9, 3) patch nodes of each panel, m.
    box : (n, 4) s0, s1, t0, t1.  kind : (n, 2).
    uv : (m, 2) or (n, m, 2) points in the unit square.

    Returns
    -------
    x (n, m, 3) m; normal (n, m, 3); jw (n, m): ``(s1 - s0)(t1 - t0) |x_s x x_t|``, m^2 (times a
    rule's weight this integrates f b dS).
    """
    n = len(box)
    uv = np.broadcast_to(uv, (n,) + np.shape(uv)[-2:])
    sh = param_map(uv[..., 0], kind[:, 0:1])
    th = param_map(uv[..., 1], kind[:, 1:2])
    s = box[:, 0:1] + (box[:, 1:2] - box[:, 0:1]) * sh
    t = box[:, 2:3] + (box[:, 3:4] - box[:, 2:3]) * th
    x, xs, xt = evaluate(nodes, s, t)
    J = np.cross(xs, xt)
    a = np.linalg.norm(J, axis=-1)
    scale = ((box[:, 1] - box[:, 0]) * (box[:, 3] - box[:, 2]))[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):  # 0 / 0 at a triangle's apex (.triangles): no normal there
        return x, J / a[..., None], a * scale


def assemble_numpy(nodes, box, kind, xc, nc, m: int = 8, q: int = 4, n_self: int = 24):
    """Brute-force single-layer and normal-field matrices (numpy twin of :func:`.kernels.assemble_rows`).

    ``S[i, j] = 1/(4 pi) int b_j / r dS``, ``D[i, j] = 1/(4 pi) int b_j (x_i - y).n_i / r^3 dS``
    at the collocation points ``xc`` (n, 3) with normals ``nc``; 1/m (1/m^2 of m x m uniform
    squares, q x q Gauss each), self terms by an ``n_self`` x ``n_self`` Duffy rule.
    For tests (n up to a few hundred): O(n^2 m^2 q^2) memory-light loops over rows.
    """
    n = len(box)
    g, gw = gauss_square(q)
    sub = []
    for a in range(m):
        for b in range(m):
            sub.append((g + np.array([a, b])) / m)
    uv = np.concatenate(sub)
    w = np.tile(gw, m * m) / (m * m)
    y, _, jw = panel_points(nodes, box, kind, uv)  # (n, M, 3), (n, M)
    wt = jw * w[None]
    S = np.empty((n, n))
    D = np.empty((n, n))
    for i in range(n):
        d = xc[i][None, None, :] - y
        r = np.linalg.norm(d, axis=-1)
        S[i] = (wt / r).sum(axis=1) / FOUR_PI
        D[i] = (wt * (d @ nc[i]) / r**3).sum(axis=1) / FOUR_PI
    for i in range(n):
        uv, w = self_rule_numpy(nodes[i:i + 1], box[i:i + 1], kind[i:i + 1], n_self)
        ys, _, js = panel_points(nodes[i:i + 1], box[i:i + 1], kind[i:i + 1], uv)
        d = (xc[i][None, :] - ys[0])
        r = np.linalg.norm(d, axis=-1)
        S[i, i] = (js[0] * w / r).sum() / FOUR_PI
        D[i, i] = (js[0] * w * (d @ nc[i]) / r**3).sum() / FOUR_PI
    return S, D


def self_rule_numpy(nodes, box, kind, n_self: int = 24, levels: int = 30, q: int = 6):
    """A rule on [0, 1]^2 for one panel's own integral at (1/2, 1/2): points (m, 2), weights (m,).

    The twin of the kernel's self rule, built differently: a square piece round the point (an
    ``n_self`` x ``n_self`` Duffy rule), and on each end piece of an elongated panel a composite Gauss
    rule graded geometrically (ratio 2, ``levels`` cells) towards the square, times ``q`` x ``q``.
    """
    e = np.array([[0.0, 0.5], [1.0, 0.5], [0.5, 0.0], [0.5, 1.0]])
    x, _, _ = panel_points(nodes, box, kind, e)
    hu, hv = np.linalg.norm(x[0, 1] - x[0, 0]), np.linalg.norm(x[0, 3] - x[0, 2])
    dp, dw = duffy_rule(n_self, n_self)
    if max(hu, hv) <= 1.5 * min(hu, hv):
        return dp, dw
    along = 0 if hu > hv else 1
    a = min(hu, hv) / max(hu, hv)
    lo, hi = 0.5 - 0.5 * a, 0.5 + 0.5 * a
    pts = dp.copy()
    pts[:, along] = lo + a * dp[:, along]
    wts = [dw * a]
    pts = [pts]
    g, gw = np.polynomial.legendre.leggauss(q)
    g, gw = 0.5 * (g + 1), 0.5 * gw
    # cells across the panel: graded towards v = 1/2 as well (the point is at the centre)
    c = 0.5 - 0.5 * 0.5 ** np.arange(levels)
    cross = np.unique(np.concatenate([c, [0.5], 1 - c]))
    for end in (0, 1):
        # cells from the square's side outwards, doubling: [lo - L 2^-k ...]
        L = lo
        edges = np.unique(np.concatenate([[0.0], lo - L * 0.5 ** np.arange(levels), [lo]]))
        if end == 1:
            edges = np.unique(1.0 - edges)
        for a0, a1 in zip(edges[:-1], edges[1:]):
            for b0, b1 in zip(cross[:-1], cross[1:]):
                U, V = np.meshgrid(a0 + (a1 - a0) * g, b0 + (b1 - b0) * g, indexing="ij")
                W = np.outer(gw, gw) * (a1 - a0) * (b1 - b0)
                p = np.stack([U.ravel(), V.ravel()], axis=1)
                if along == 1:
                    p = p[:, ::-1]
                pts.append(p)
                wts.append(W.ravel())
    return np.concatenate(pts), np.concatenate(wts)
