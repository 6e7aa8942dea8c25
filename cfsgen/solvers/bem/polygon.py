"""Potential and field of a uniformly charged flat polygon (triangle, quadrilateral): closed forms.

For a flat polygon with unit normal ``n`` (vertices counter-clockwise seen
from the side ``n`` points to) and a target point ``x``, let ``h = (x -
v_0) . n`` be the target's height over the plane and ``rho`` its projection.
For each edge from ``a`` to ``b`` with unit direction ``l`` and in-plane
outward normal ``u = l x n``:

    l+ = (b - rho) . l,  l- = (a - rho) . l,  t = (a - rho) . u,
    R0^2 = t^2 + h^2,    R+- = |b - x|, |a - x|,
    f = ln((R+ + l+) / (R- + l-)),
    beta = atan(t l+ / (R0^2 + |h| R+)) - atan(t l- / (R0^2 + |h| R-)),

and (Wilton et al., IEEE Trans. Antennas Propag. 32(3), 1984; Graglia, ibid.
41(10), 1993)

    I(x)      = integral of 1 / |x - y| dS(y) = sum over edges of  t f - |h| beta     (m)
    grad I(x) = - sum over edges of u f  -  sign(h) n  sum over edges of beta.

At ``h = 0`` (a target on the polygon's plane) the normal part is the
principal value, 0, as for the rectangles of :mod:`.rectangle`.  ``f`` uses
``(R- - l-) / (R+ - l+)`` instead where ``l+ + l- < 0``: the same value
(``(R + l)(R - l) = R0^2`` at both ends) without the cancellation of
``R + l`` for ``l < 0``.  The sums run over the polygon's boundary edges
only, so a target anywhere inside it (a collocation point at a panel's
centroid) is regular.  Far from a quadrilateral (distance above
:data:`FAR` times its diagonal) a 2 x 2 Gauss rule on its bilinear map
replaces the closed forms, as in :mod:`.rectangle`.

:func:`quad_pair` is the numba kernel; :func:`polygon_integrals_numpy` is
its plain numpy twin (closed form only, any flat polygon), used by the
tests.  Targets on a polygon's edge (where the field is singular) are not
supported.
"""

from __future__ import annotations

import numba
import numpy as np

from cfsgen.solvers.bem.rectangle import FAR

__all__ = ["FAR", "polygon_integrals_numpy", "quad_pair"]

_G = 0.5 / np.sqrt(3.0)  # Gauss points at +-1/sqrt(3) of the half-width
# |h| below this times sqrt(|d1 x d2|) (about the panel's size, m) is the
# round-off of a target on the panel's own plane: 1e-9 of the panel's size is
# far above round-off (1e-16 m at these coordinates) and far below the height
# of any other collocation point over it
_ON_PLANE = 1e-9


# ---------------------------------------------------------------- numpy twin
def polygon_integrals_numpy(x: np.ndarray, v: np.ndarray) -> tuple[float, np.ndarray]:
    """``I`` (m) and ``grad I`` (3,) of the flat polygon ``v`` (k, 3) at the target ``x`` (3,)."""
    x = np.asarray(x, float)
    v = np.asarray(v, float)
    k = len(v)
    nrm = np.cross(v[2 % k] - v[0], v[3 % k] - v[1]) if k == 4 else np.cross(v[1] - v[0], v[2] - v[0])
    n = nrm / np.linalg.norm(nrm)
    h = float((x - v[0]) @ n)
    if abs(h) <= _ON_PLANE * np.sqrt(np.linalg.norm(nrm)):
        h = 0.0  # a target on the plane (round-off): the principal value, not a one-sided limit
    rho = x - h * n
    I, grad, omega = 0.0, np.zeros(3), 0.0
    for i in range(k):
        a, b = v[i], v[(i + 1) % k]
        e = b - a
        l = e / np.linalg.norm(e)
        u = np.cross(l, n)
        lp, lm, t = (b - rho) @ l, (a - rho) @ l, (a - rho) @ u
        R02 = t * t + h * h
        Rp, Rm = np.linalg.norm(b - x), np.linalg.norm(a - x)
        if R02 <= 1e-30 * (e @ e):
            # target on the edge's line (t = 0): R = |l| at both ends; singular on the edge itself only
            f = np.sign(lp) * np.log(abs(lp) / abs(lm)) if lp * lm > 0 else np.inf
        elif lp + lm >= 0:
            f = np.log((Rp + lp) / (Rm + lm))
        else:
            f = np.log((Rm - lm) / (Rp - lp))
        beta = np.arctan(t * lp / (R02 + abs(h) * Rp)) - np.arctan(t * lm / (R02 + abs(h) * Rm))
        I += (t * f if t != 0.0 else 0.0) - abs(h) * beta
        grad -= u * f
        omega += beta
    grad -= np.sign(h) * n * omega
    return I, grad


# ---------------------------------------------------------------- numba kernel
@numba.njit(cache=True, inline="always")
def _edge(x, a, b, n, h, out_g):
    """One edge's ``t f - |h| beta`` (returned), ``- u f`` added to ``out_g``, and ``beta`` (second value)."""
    ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    le = np.sqrt(ex * ex + ey * ey + ez * ez)
    lx, ly, lz = ex / le, ey / le, ez / le
    ux, uy, uz = ly * n[2] - lz * n[1], lz * n[0] - lx * n[2], lx * n[1] - ly * n[0]
    rx, ry, rz = x[0] - h * n[0], x[1] - h * n[1], x[2] - h * n[2]
    lp = (b[0] - rx) * lx + (b[1] - ry) * ly + (b[2] - rz) * lz
    lm = (a[0] - rx) * lx + (a[1] - ry) * ly + (a[2] - rz) * lz
    t = (a[0] - rx) * ux + (a[1] - ry) * uy + (a[2] - rz) * uz
    R02 = t * t + h * h
    Rp = np.sqrt((b[0] - x[0]) ** 2 + (b[1] - x[1]) ** 2 + (b[2] - x[2]) ** 2)
    Rm = np.sqrt((a[0] - x[0]) ** 2 + (a[1] - x[1]) ** 2 + (a[2] - x[2]) ** 2)
    if R02 <= 1e-30 * le * le:
        # target on the edge's line; on the edge itself (not supported) f is infinite
        f = np.sign(lp) * np.log(abs(lp) / abs(lm)) if lp * lm > 0 else np.inf
        t = 0.0
    elif lp + lm >= 0:
        f = np.log((Rp + lp) / (Rm + lm))
    else:
        f = np.log((Rm - lm) / (Rp - lp))
    ah = abs(h)
    beta = np.arctan(t * lp / (R02 + ah * Rp)) - np.arctan(t * lm / (R02 + ah * Rm))
    out_g[0] -= ux * f
    out_g[1] -= uy * f
    out_g[2] -= uz * f
    return (t * f if t != 0.0 else 0.0) - ah * beta, beta


@numba.njit(cache=True, inline="always")
def _quad(x, q, g):
    """``I`` of the flat quadrilateral ``q`` (4, 3) at ``x``; ``grad I`` added to ``g``."""
    d1 = q[2] - q[0]
    d2 = q[3] - q[1]
    nx = d1[1] * d2[2] - d1[2] * d2[1]
    ny = d1[2] * d2[0] - d1[0] * d2[2]
    nz = d1[0] * d2[1] - d1[1] * d2[0]
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    n = np.array([nx / nn, ny / nn, nz / nn])
    h = (x[0] - q[0, 0]) * n[0] + (x[1] - q[0, 1]) * n[1] + (x[2] - q[0, 2]) * n[2]
    if abs(h) <= _ON_PLANE * np.sqrt(nn):
        h = 0.0  # a target on the plane (round-off): the principal value, not a one-sided limit
    val = 0.0
    omega = 0.0
    for k in range(4):
        v, b = _edge(x, q[k], q[(k + 1) % 4], n, h, g)
        val += v
        omega += b
    s = 1.0 if h > 0 else (-1.0 if h < 0 else 0.0)
    g[0] -= s * n[0] * omega
    g[1] -= s * n[1] * omega
    g[2] -= s * n[2] * omega
    return val


@numba.njit(cache=True)
def quad_pair(x, nv, q, far):
    """(I, grad I . nv) of the flat quadrilateral ``q`` (4, 3) at the target ``x``."""
    cx = 0.25 * (q[0, 0] + q[1, 0] + q[2, 0] + q[3, 0]) - x[0]
    cy = 0.25 * (q[0, 1] + q[1, 1] + q[2, 1] + q[3, 1]) - x[1]
    cz = 0.25 * (q[0, 2] + q[1, 2] + q[2, 2] + q[3, 2]) - x[2]
    d1 = q[2] - q[0]
    d2 = q[3] - q[1]
    diag2 = max(d1[0] ** 2 + d1[1] ** 2 + d1[2] ** 2, d2[0] ** 2 + d2[1] ** 2 + d2[2] ** 2)
    g = np.zeros(3)
    if cx * cx + cy * cy + cz * cz > far * far * diag2:
        s = 0.0
        for u in (0.5 - _G, 0.5 + _G):
            for v in (0.5 - _G, 0.5 + _G):
                # bilinear map y(u, v) of corners 0 (0,0), 1 (1,0), 2 (1,1), 3 (0,1)
                yu = (1 - v) * (q[1] - q[0]) + v * (q[2] - q[3])
                yv = (1 - u) * (q[3] - q[0]) + u * (q[2] - q[1])
                jx = yu[1] * yv[2] - yu[2] * yv[1]
                jy = yu[2] * yv[0] - yu[0] * yv[2]
                jz = yu[0] * yv[1] - yu[1] * yv[0]
                w = 0.25 * np.sqrt(jx * jx + jy * jy + jz * jz)
                y = (1 - u) * (1 - v) * q[0] + u * (1 - v) * q[1] + u * v * q[2] + (1 - u) * v * q[3]
                rx, ry, rz = y[0] - x[0], y[1] - x[1], y[2] - x[2]
                r2 = rx * rx + ry * ry + rz * rz
                ir = 1.0 / np.sqrt(r2)
                ir3 = ir / r2
                s += w * ir
                # grad_x (1/|x - y|) = (y - x) / r^3
                g[0] += w * rx * ir3
                g[1] += w * ry * ir3
                g[2] += w * rz * ir3
        return s, g[0] * nv[0] + g[1] * nv[1] + g[2] * nv[2]
    val = _quad(x, q, g)
    return val, g[0] * nv[0] + g[1] * nv[1] + g[2] * nv[2]
