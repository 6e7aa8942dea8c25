"""Potential and field of a uniformly charged, axis-aligned rectangle: closed forms.

For the rectangle ``p in [p1, p2], q in [q1, q2]`` in the plane ``w = w0``
(``p, q, w`` a permutation of ``x, y, z``) and a target point ``x``, with
``a = p - x_p``, ``b = q - x_q``, ``z = x_w - w0`` and ``r = sqrt(a^2 + b^2 + z^2)``:

    I(x)   = integral of 1 / |x - y| over the rectangle           (m)
           = sum over corners (+ - - +) of  a ln(b + r) + b ln(a + r) - |z| atan(a b / (|z| r))
    dI/dx_p = L(a1) - L(a2),  L(a) = ln(b2 + r(a, b2)) - ln(b1 + r(a, b1))
    dI/dx_q = M(b1) - M(b2),  M(b) = ln(a2 + r(a2, b)) - ln(a1 + r(a1, b))
    dI/dz   = - sum over corners (+ - - +) of atan(a b / (z r))    (0 for z = 0: the principal value)

A surface charge of density ``sigma`` on the rectangle gives the potential
``sigma I / (4 pi eps0)`` and the field ``-sigma grad I / (4 pi eps0)``.
The logarithms use ``ln(b + r) = ln((a^2 + z^2) / (r - b))`` for ``b < 0``,
which keeps full precision where ``b + r`` cancels.  Far from the rectangle
(distance above :data:`FAR` times its diagonal) a 2 x 2 Gauss rule replaces
the closed form: it is cheaper there and the closed form's corner sums cancel
digits (relative error of the rule ~ (diagonal / distance)^4 / 100 < 1e-6).

:func:`panel_integrals` is the numba kernel; :func:`panel_integrals_numpy` is
its plain numpy twin (closed form only), used by the tests.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["FAR", "panel_integrals", "panel_integrals_numpy", "panel_pair", "rect_potential_numpy", "rect_gradient_numpy"]

FAR = 8.0  # distance / diagonal above which the 2 x 2 Gauss rule is used
_G = 0.5 / np.sqrt(3.0)  # Gauss points at +-1/sqrt(3) of the half-width


# ---------------------------------------------------------------- numpy twin
def _log_plus(b, r, rho2):
    """ln(b + r) without cancellation (b + r -> 0 for b < 0, rho2 = r^2 - b^2)."""
    b, r, rho2 = np.broadcast_arrays(np.asarray(b, float), np.asarray(r, float), np.asarray(rho2, float))
    out = np.empty(b.shape)
    pos = b >= 0
    out[pos] = np.log(b[pos] + r[pos])
    neg = ~pos
    out[neg] = np.log(rho2[neg] / (r[neg] - b[neg]))
    return out


def _corner_F(a, b, z):
    r = np.sqrt(a * a + b * b + z * z)
    az = np.abs(z)
    t1 = np.where(a != 0.0, a * _log_plus(b, r, a * a + z * z), 0.0)
    t2 = np.where(b != 0.0, b * _log_plus(a, r, b * b + z * z), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t3 = np.where(az > 0.0, az * np.arctan(a * b / (az * r)), 0.0)
    return t1 + t2 - t3


def rect_potential_numpy(p, q, z, p1, p2, q1, q2):
    """``I`` at local target coordinates ``(p, q, z)`` (arrays) for one rectangle (m)."""
    a1, a2, b1, b2 = p1 - p, p2 - p, q1 - q, q2 - q
    return _corner_F(a2, b2, z) - _corner_F(a1, b2, z) - _corner_F(a2, b1, z) + _corner_F(a1, b1, z)


def _L(a, b1, b2, z):
    r1 = np.sqrt(a * a + b1 * b1 + z * z)
    r2 = np.sqrt(a * a + b2 * b2 + z * z)
    rho2 = a * a + z * z
    return _log_plus(b2, r2, rho2) - _log_plus(b1, r1, rho2)


def rect_gradient_numpy(p, q, z, p1, p2, q1, q2):
    """``(dI/dp, dI/dq, dI/dz)`` at local target coordinates (dimensionless)."""
    a1, a2, b1, b2 = p1 - p, p2 - p, q1 - q, q2 - q
    gp = _L(a1, b1, b2, z) - _L(a2, b1, b2, z)
    gq = _L(b1, a1, a2, z) - _L(b2, a1, a2, z)

    def at(a, b):
        r = np.sqrt(a * a + b * b + z * z)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(z != 0.0, np.arctan(a * b / (z * r)), 0.0)

    gz = -(at(a2, b2) - at(a1, b2) - at(a2, b1) + at(a1, b1))
    return gp, gq, gz


def _local(axis):
    """In-plane axes (p, q) of a panel whose normal is ``axis``."""
    return [(1, 2), (2, 0), (0, 1)][axis]


def panel_integrals_numpy(targets, normals, lo, hi, axis):
    """Numpy twin of :func:`panel_integrals` (closed form for every pair).

    Parameters
    ----------
    targets : (n, 3) target points, m.
    normals : (n, 3) unit vectors along which the gradient is projected.
    lo, hi : (m, 3) panel bounds, m (``lo[axis] == hi[axis]``).
    axis : (m,) normal axis of each panel (0, 1, 2).

    Returns
    -------
    I : (n, m) integral of 1/|x - y| over each panel, m.
    Dn : (n, m) normal derivative ``grad_x I . n`` at each target.
    """
    targets = np.asarray(targets, float)
    n, m = len(targets), len(lo)
    I = np.empty((n, m))
    Dn = np.empty((n, m))
    for j in range(m):
        k = int(axis[j])
        ip, iq = _local(k)
        p, q, z = targets[:, ip], targets[:, iq], targets[:, k] - lo[j, k]
        I[:, j] = rect_potential_numpy(p, q, z, lo[j, ip], hi[j, ip], lo[j, iq], hi[j, iq])
        gp, gq, gz = rect_gradient_numpy(p, q, z, lo[j, ip], hi[j, ip], lo[j, iq], hi[j, iq])
        Dn[:, j] = gp * normals[:, ip] + gq * normals[:, iq] + gz * normals[:, k]
    return I, Dn


# --------------------------------------------------------------- numba kernel
@numba.njit(cache=True, inline="always")
def _lp(b, r, rho2):
    if b >= 0.0:
        return np.log(b + r)
    return np.log(rho2 / (r - b))


@numba.njit(cache=True, inline="always")
def _F(a, b, z):
    r = np.sqrt(a * a + b * b + z * z)
    az = abs(z)
    out = 0.0
    if a != 0.0:
        out += a * _lp(b, r, a * a + z * z)
    if b != 0.0:
        out += b * _lp(a, r, b * b + z * z)
    if az > 0.0:
        out -= az * np.arctan(a * b / (az * r))
    return out


@numba.njit(cache=True, inline="always")
def _Lk(a, b1, b2, z):
    rho2 = a * a + z * z
    return _lp(b2, np.sqrt(rho2 + b2 * b2), rho2) - _lp(b1, np.sqrt(rho2 + b1 * b1), rho2)


@numba.njit(cache=True, inline="always")
def _at(a, b, z):
    if z == 0.0:
        return 0.0
    return np.arctan(a * b / (z * np.sqrt(a * a + b * b + z * z)))


@numba.njit(cache=True)
def panel_pair(x, nv, lo, hi, k, far):
    """(I, grad I . nv) of the panel ``lo..hi`` (normal axis ``k``) at the target ``x``."""
    ip = (k + 1) % 3
    iq = (k + 2) % 3
    p1, p2, q1, q2 = lo[ip], hi[ip], lo[iq], hi[iq]
    z = x[k] - lo[k]
    dp, dq = p2 - p1, q2 - q1
    cp, cq = 0.5 * (p1 + p2) - x[ip], 0.5 * (q1 + q2) - x[iq]
    if cp * cp + cq * cq + z * z > far * far * (dp * dp + dq * dq):
        # 2 x 2 Gauss rule (weights area / 4)
        s = 0.0
        gp = 0.0
        gq = 0.0
        gz = 0.0
        for u in (-_G, _G):
            for v in (-_G, _G):
                ap = cp + u * dp
                bq = cq + v * dq
                r2 = ap * ap + bq * bq + z * z
                ir = 1.0 / np.sqrt(r2)
                ir3 = ir / r2
                s += ir
                # grad_x (1/|x - y|) = (y - x) / r^3
                gp += ap * ir3
                gq += bq * ir3
                gz -= z * ir3
        w = 0.25 * dp * dq
        return w * s, w * (gp * nv[ip] + gq * nv[iq] + gz * nv[k])
    a1, a2 = p1 - x[ip], p2 - x[ip]
    b1, b2 = q1 - x[iq], q2 - x[iq]
    val = _F(a2, b2, z) - _F(a1, b2, z) - _F(a2, b1, z) + _F(a1, b1, z)
    gp = _Lk(a1, b1, b2, z) - _Lk(a2, b1, b2, z)
    gq = _Lk(b1, a1, a2, z) - _Lk(b2, a1, a2, z)
    gz = -(_at(a2, b2, z) - _at(a1, b2, z) - _at(a2, b1, z) + _at(a1, b1, z))
    return val, gp * nv[ip] + gq * nv[iq] + gz * nv[k]


@numba.njit(cache=True, parallel=True)
def panel_integrals(targets, normals, lo, hi, axis, far=FAR):
    """``I`` (n, m) and ``Dn`` (n, m) for every target and panel; see :func:`panel_integrals_numpy`."""
    n, m = targets.shape[0], lo.shape[0]
    I = np.empty((n, m))
    Dn = np.empty((n, m))
    for i in numba.prange(n):
        for j in range(m):
            I[i, j], Dn[i, j] = panel_pair(targets[i], normals[i], lo[j], hi[j], axis[j], far)
    return I, Dn
