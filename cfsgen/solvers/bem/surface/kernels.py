"""Numba kernels of the dense assembly: single layer and normal field, rows ``first:stop``.

``assemble_rows`` fills rows of

    S[i, j] = 1/(4 pi) int b_j(y) / |x_i - y| dS(y)              (1/m * m^2 = m: potential per unit s)
    D[i, j] = 1/(4 pi) int b_j(y) (x_i - y).n_i / |x_i - y|^3 dS(y)   (dimensionless: normal field)

for collocation points x_i (normals n_i) and panels j with density b_j (the
r^-1/2-weighted basis of :mod:`.panels`), choosing per entry the far Gauss
rule (precomputed points), the recursive near rule or the Duffy self rule of
:mod:`.quadrature` (whose numpy twin, :func:`.quadrature.assemble_numpy`,
the tests compare against).  Serial over a row range and ``nogil``, so
:func:`cfsgen.solvers.core.cellwise.fill` runs row ranges on threads.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["assemble_rows", "near_trees", "panel_point", "panel_points_rows", "point_terms", "product_rows", "tree_size"]

_MAX_STACK = 256
# Rule choices compare a distance with a multiple of a size.  On regular panel grids the two are often
# equal in exact arithmetic, and rounding would pick either rule (a 1e-6 change of K under a rigid
# motion); the factor makes such ties choose the finer rule whatever the rounding.
_TIE = 1.0 + 1e-9
INV_FOUR_PI = 1.0 / (4.0 * np.pi)


@numba.njit(cache=True, nogil=True, inline="always")
def _m(u, kind):
    # the parameter map of quadrature.param_map (weight times m' is 1)
    if kind == 1:
        return u * u
    if kind == 2:
        return 1.0 - (1.0 - u) * (1.0 - u)
    if kind == 3:
        return 0.5 * (1.0 - np.cos(np.pi * u))
    return u


@numba.njit(cache=True, nogil=True)
def panel_point(P, box, kind, u, v, out):
    """Point, and ``(s1-s0)(t1-t0) x_s x x_t`` of panel (nodes P (9, 3)) at (u, v): out[0:3], out[3:6]."""
    s = box[0] + (box[1] - box[0]) * _m(u, kind[0])
    t = box[2] + (box[3] - box[2]) * _m(v, kind[1])
    Ls0 = 2.0 * (s - 0.5) * (s - 1.0)
    Ls1 = -4.0 * s * (s - 1.0)
    Ls2 = 2.0 * s * (s - 0.5)
    Lt0 = 2.0 * (t - 0.5) * (t - 1.0)
    Lt1 = -4.0 * t * (t - 1.0)
    Lt2 = 2.0 * t * (t - 0.5)
    Ds0, Ds1, Ds2 = 4.0 * s - 3.0, 4.0 - 8.0 * s, 4.0 * s - 1.0
    Dt0, Dt1, Dt2 = 4.0 * t - 3.0, 4.0 - 8.0 * t, 4.0 * t - 1.0
    # x = sum_j Lt_j row_j, x_s = sum_j Lt_j drow_j, x_t = sum_j Dt_j row_j, with row_j = sum_i Ls_i P[3j+i]
    # (written out: an indexed tuple in a loop is a branch per access, 2x slower)
    x0 = x1 = x2 = 0.0
    a0 = a1 = a2 = 0.0
    b0 = b1 = b2 = 0.0
    for j in range(3):
        k = 3 * j
        r0 = Ls0 * P[k, 0] + Ls1 * P[k + 1, 0] + Ls2 * P[k + 2, 0]
        r1 = Ls0 * P[k, 1] + Ls1 * P[k + 1, 1] + Ls2 * P[k + 2, 1]
        r2 = Ls0 * P[k, 2] + Ls1 * P[k + 1, 2] + Ls2 * P[k + 2, 2]
        d0 = Ds0 * P[k, 0] + Ds1 * P[k + 1, 0] + Ds2 * P[k + 2, 0]
        d1 = Ds0 * P[k, 1] + Ds1 * P[k + 1, 1] + Ds2 * P[k + 2, 1]
        d2 = Ds0 * P[k, 2] + Ds1 * P[k + 1, 2] + Ds2 * P[k + 2, 2]
        lt = Lt0 if j == 0 else (Lt1 if j == 1 else Lt2)
        dt = Dt0 if j == 0 else (Dt1 if j == 1 else Dt2)
        x0 += lt * r0
        x1 += lt * r1
        x2 += lt * r2
        a0 += lt * d0
        a1 += lt * d1
        a2 += lt * d2
        b0 += dt * r0
        b1 += dt * r1
        b2 += dt * r2
    sc = (box[1] - box[0]) * (box[3] - box[2])
    out[0] = x0
    out[1] = x1
    out[2] = x2
    out[3] = (a1 * b2 - a2 * b1) * sc
    out[4] = (a2 * b0 - a0 * b2) * sc
    out[5] = (a0 * b1 - a1 * b0) * sc


@numba.njit(cache=True, nogil=True)
def _accumulate(P, box, kind, xi, ni, u0, u1, v0, v1, gp, gw, buf):
    # q x q Gauss on the square [u0, u1] x [v0, v1] of the panel: (S, D) contributions
    du, dv = u1 - u0, v1 - v0
    s_acc = 0.0
    d_acc = 0.0
    for g in range(gw.size):
        panel_point(P, box, kind, u0 + du * gp[g, 0], v0 + dv * gp[g, 1], buf)
        jw = np.sqrt(buf[3] ** 2 + buf[4] ** 2 + buf[5] ** 2) * gw[g] * du * dv
        r0, r1, r2 = xi[0] - buf[0], xi[1] - buf[1], xi[2] - buf[2]
        r2s = r0 * r0 + r1 * r1 + r2 * r2
        r = np.sqrt(r2s)
        s_acc += jw / r
        d_acc += jw * (r0 * ni[0] + r1 * ni[1] + r2 * ni[2]) / (r2s * r)
    return s_acc, d_acc


@numba.njit(cache=True, nogil=True)
def _near(P, box, kind, xi, ni, gp, gw, ratio, max_depth, buf, r0=0.0, r1=1.0, r2=0.0, r3=1.0, depth0=0.0):
    # recursive subdivision of the square [r0, r1] x [r2, r3] (explicit stack) until each piece is far enough
    stack = np.empty((_MAX_STACK, 5))
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = r0, r1, r2, r3, depth0
    top = 1
    s_acc = 0.0
    d_acc = 0.0
    c = np.empty(3)
    pa = np.empty(3)
    pb = np.empty(3)
    while top > 0:
        top -= 1
        u0, u1, v0, v1, depth = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4]
        uc, vc = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
        panel_point(P, box, kind, uc, vc, buf)
        c[0], c[1], c[2] = buf[0], buf[1], buf[2]
        # physical sizes of the piece along u and v (chords through its centre, both halves)
        panel_point(P, box, kind, u0, vc, buf)
        pa[0], pa[1], pa[2] = buf[0], buf[1], buf[2]
        panel_point(P, box, kind, u1, vc, buf)
        hu = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2) + np.sqrt(
            (pa[0] - c[0]) ** 2 + (pa[1] - c[1]) ** 2 + (pa[2] - c[2]) ** 2)
        panel_point(P, box, kind, uc, v0, buf)
        pb[0], pb[1], pb[2] = buf[0], buf[1], buf[2]
        panel_point(P, box, kind, uc, v1, buf)
        hv = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2) + np.sqrt(
            (pb[0] - c[0]) ** 2 + (pb[1] - c[1]) ** 2 + (pb[2] - c[2]) ** 2)
        size = max(hu, hv)
        dist = np.sqrt((xi[0] - c[0]) ** 2 + (xi[1] - c[1]) ** 2 + (xi[2] - c[2]) ** 2)
        if dist > ratio * size * _TIE or depth >= max_depth or top + 4 > _MAX_STACK:
            a, b = _accumulate(P, box, kind, xi, ni, u0, u1, v0, v1, gp, gw, buf)
            s_acc += a
            d_acc += b
            continue
        # split across the longer side only when the piece is elongated, else in four
        if hu > 2.0 * hv * _TIE:
            stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4] = u0, uc, v0, v1, depth + 1
            stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2], stack[top + 1, 3], stack[top + 1, 4] = uc, u1, v0, v1, depth + 1
            top += 2
        elif hv > 2.0 * hu * _TIE:
            stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4] = u0, u1, v0, vc, depth + 1
            stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2], stack[top + 1, 3], stack[top + 1, 4] = u0, u1, vc, v1, depth + 1
            top += 2
        else:
            for a in range(2):
                for b in range(2):
                    stack[top, 0] = u0 if a == 0 else uc
                    stack[top, 1] = uc if a == 0 else u1
                    stack[top, 2] = v0 if b == 0 else vc
                    stack[top, 3] = vc if b == 0 else v1
                    stack[top, 4] = depth + 1
                    top += 1
    return s_acc, d_acc


@numba.njit(cache=True, nogil=True)
def _self(P, box, kind, ni, gp, gw, dp, dw, near_ratio, max_depth, buf):
    # A panel's own integral at its point (1/2, 1/2), P relative to that point.  Duffy triangles are
    # accurate only on a near-square piece (measured: 12 x 24 points are 2e-7 off at 1.5:1, 9 % at 40:1),
    # so an elongated panel is cut into a square piece round the point (Duffy) and two end pieces
    # (the recursive near rule, which grades towards the point).
    c = np.empty(3)
    panel_point(P, box, kind, 0.0, 0.5, buf)
    c[0], c[1], c[2] = buf[0], buf[1], buf[2]
    panel_point(P, box, kind, 1.0, 0.5, buf)
    hu = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2)
    panel_point(P, box, kind, 0.5, 0.0, buf)
    c[0], c[1], c[2] = buf[0], buf[1], buf[2]
    panel_point(P, box, kind, 0.5, 1.0, buf)
    hv = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2)
    u0, u1, v0, v1 = 0.0, 1.0, 0.0, 1.0
    if hu > 1.5 * hv * _TIE:
        a = hv / hu
        u0, u1 = 0.5 - 0.5 * a, 0.5 + 0.5 * a
    elif hv > 1.5 * hu * _TIE:
        a = hu / hv
        v0, v1 = 0.5 - 0.5 * a, 0.5 + 0.5 * a
    du, dv = u1 - u0, v1 - v0
    s_acc = 0.0
    d_acc = 0.0
    for g in range(dw.size):
        panel_point(P, box, kind, u0 + du * dp[g, 0], v0 + dv * dp[g, 1], buf)
        jw = np.sqrt(buf[3] ** 2 + buf[4] ** 2 + buf[5] ** 2) * dw[g] * du * dv
        r0, r1, r2 = -buf[0], -buf[1], -buf[2]
        r2s = r0 * r0 + r1 * r1 + r2 * r2
        r = np.sqrt(r2s)
        s_acc += jw / r
        d_acc += jw * (r0 * ni[0] + r1 * ni[1] + r2 * ni[2]) / (r2s * r)
    zero = np.zeros(3)
    if u0 > 0.0:
        a, b = _near(P, box, kind, zero, ni, gp, gw, near_ratio, max_depth + 6, buf, 0.0, u0, 0.0, 1.0)
        s_acc += a
        d_acc += b
        a, b = _near(P, box, kind, zero, ni, gp, gw, near_ratio, max_depth + 6, buf, u1, 1.0, 0.0, 1.0)
        s_acc += a
        d_acc += b
    elif v0 > 0.0:
        a, b = _near(P, box, kind, zero, ni, gp, gw, near_ratio, max_depth + 6, buf, 0.0, 1.0, 0.0, v0)
        s_acc += a
        d_acc += b
        a, b = _near(P, box, kind, zero, ni, gp, gw, near_ratio, max_depth + 6, buf, 0.0, 1.0, v1, 1.0)
        s_acc += a
        d_acc += b
    return s_acc, d_acc


def tree_size(levels: int) -> int:
    """Pieces per panel in a near tree of ``levels`` levels below the panel (every piece split in four)."""
    return (4 ** (levels + 1) - 1) // 3


@numba.njit(cache=True, nogil=True)
def near_trees(nodes, box, kind, gp, gw, levels, first, stop, tbox, tc, tsize, tchild, tx, tw):
    """Panels ``first:stop``' near trees: the pieces of :func:`_near`'s subdivision down to ``levels``.

    :func:`_near` splits a piece by the piece's own shape (in four, or in two across an elongated
    piece's longer side) and accepts it by its distance from the point; only the acceptance depends
    on the point.  So the pieces and their Gauss points can be computed once per panel and frame
    and shared by every collocation point near it, instead of once per (point, panel) pair.

    Outputs, per panel and piece k (breadth first, piece 0 the panel, unused pieces left as they are):
    tbox (n, T, 4) the piece's square u0, u1, v0, v1; tc (n, T, 3) its centre, m; tsize (n, T) its
    size, m (:func:`_near`'s); tchild (n, T, 4) its pieces' indices or -1 (a leaf of the tree);
    tx (n, T, q^2, 3) and tw (n, T, q^2) its Gauss points (m) and weights (m^2) of the near rule.
    """
    T = tchild.shape[1]
    buf = np.empty(6)
    c = np.empty(3)
    pa = np.empty(3)
    pb = np.empty(3)
    for j in range(first, stop):
        P = nodes[j]
        tbox[j, 0, 0], tbox[j, 0, 1], tbox[j, 0, 2], tbox[j, 0, 3] = 0.0, 1.0, 0.0, 1.0
        n_used = 1
        level_start, level_stop = 0, 1
        for level in range(levels + 1):
            for k in range(level_start, level_stop):
                u0, u1, v0, v1 = tbox[j, k, 0], tbox[j, k, 1], tbox[j, k, 2], tbox[j, k, 3]
                uc, vc = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
                panel_point(P, box[j], kind[j], uc, vc, buf)
                c[0], c[1], c[2] = buf[0], buf[1], buf[2]
                panel_point(P, box[j], kind[j], u0, vc, buf)
                pa[0], pa[1], pa[2] = buf[0], buf[1], buf[2]
                panel_point(P, box[j], kind[j], u1, vc, buf)
                hu = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2) + np.sqrt(
                    (pa[0] - c[0]) ** 2 + (pa[1] - c[1]) ** 2 + (pa[2] - c[2]) ** 2)
                panel_point(P, box[j], kind[j], uc, v0, buf)
                pb[0], pb[1], pb[2] = buf[0], buf[1], buf[2]
                panel_point(P, box[j], kind[j], uc, v1, buf)
                hv = np.sqrt((buf[0] - c[0]) ** 2 + (buf[1] - c[1]) ** 2 + (buf[2] - c[2]) ** 2) + np.sqrt(
                    (pb[0] - c[0]) ** 2 + (pb[1] - c[1]) ** 2 + (pb[2] - c[2]) ** 2)
                tc[j, k, 0], tc[j, k, 1], tc[j, k, 2] = c[0], c[1], c[2]
                tsize[j, k] = max(hu, hv)
                du, dv = u1 - u0, v1 - v0
                for g in range(gw.size):
                    panel_point(P, box[j], kind[j], u0 + du * gp[g, 0], v0 + dv * gp[g, 1], buf)
                    tx[j, k, g, 0], tx[j, k, g, 1], tx[j, k, g, 2] = buf[0], buf[1], buf[2]
                    tw[j, k, g] = np.sqrt(buf[3] ** 2 + buf[4] ** 2 + buf[5] ** 2) * gw[g] * du * dv
                for a in range(4):
                    tchild[j, k, a] = -1
                if level == levels or n_used + 4 > T:
                    continue
                # the children, split as _near splits
                if hu > 2.0 * hv * _TIE or hv > 2.0 * hu * _TIE:  # in two, across the longer side
                    if hu > 2.0 * hv * _TIE:
                        pieces = ((u0, uc, v0, v1), (uc, u1, v0, v1))
                    else:
                        pieces = ((u0, u1, v0, vc), (u0, u1, vc, v1))
                    for a in range(2):
                        tbox[j, n_used, 0], tbox[j, n_used, 1], tbox[j, n_used, 2], tbox[j, n_used, 3] = pieces[a]
                        tchild[j, k, a] = n_used
                        n_used += 1
                else:
                    for a in range(2):
                        for b in range(2):
                            tbox[j, n_used, 0] = u0 if a == 0 else uc
                            tbox[j, n_used, 1] = uc if a == 0 else u1
                            tbox[j, n_used, 2] = v0 if b == 0 else vc
                            tbox[j, n_used, 3] = vc if b == 0 else v1
                            tchild[j, k, 2 * a + b] = n_used
                            n_used += 1
            level_start, level_stop = level_stop, n_used


@numba.njit(cache=True, nogil=True, error_model="numpy")
def point_terms(x0, x1, x2, n0, n1, n2, px, py, pz, pw, s_out, d_out):
    """``s_out[k] = pw[k] / r_k`` and ``d_out[k] = pw[k] (x - p_k).n / r_k^3`` for every point p_k.

    The far field of one collocation point x (normal n) over flat point arrays: no reduction and no
    branch, so the loop compiles to vector instructions (numpy's error model: a point on x, the
    collocation point's own panel, gives inf instead of raising; the caller overwrites that entry).
    """
    for k in range(pw.size):
        r0 = x0 - px[k]
        r1 = x1 - py[k]
        r2 = x2 - pz[k]
        inv = 1.0 / np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        t = pw[k] * inv
        s_out[k] = t
        d_out[k] = t * (r0 * n0 + r1 * n1 + r2 * n2) * (inv * inv)


@numba.njit(cache=True, nogil=True, inline="always")
def _piece_terms(j, k, xi, ni, tx, tw, s_acc, d_acc):
    # (S, D) sums s_acc, d_acc with the near rule's points of piece k of panel j's tree added, seen from
    # point xi (normal ni); added one point at a time onto the running sums, as the tree walk sums them
    for g in range(tw.shape[2]):
        r0 = xi[0] - tx[j, k, g, 0]
        r1 = xi[1] - tx[j, k, g, 1]
        r2 = xi[2] - tx[j, k, g, 2]
        r2s = r0 * r0 + r1 * r1 + r2 * r2
        r = np.sqrt(r2s)
        s_acc += tw[j, k, g] / r
        d_acc += tw[j, k, g] * (r0 * ni[0] + r1 * ni[1] + r2 * ni[2]) / (r2s * r)
    return s_acc, d_acc


@numba.njit(cache=True, nogil=True)
def _tree_near(j, xi, ni, nodes, box, kind, tbox, tc, tsize, tchild, tx, tw, gp, gw, ratio, max_depth, buf, Pl,
               stack, depth, zero):
    # _near over panel j with its precomputed pieces; below the tree, _near itself (relative coordinates)
    stack[0] = 0
    depth[0] = 0
    top = 1
    s_acc = 0.0
    d_acc = 0.0
    have_rel = False
    while top > 0:
        top -= 1
        k = stack[top]
        dk = depth[top]
        dist = np.sqrt((xi[0] - tc[j, k, 0]) ** 2 + (xi[1] - tc[j, k, 1]) ** 2 + (xi[2] - tc[j, k, 2]) ** 2)
        if dist > ratio * tsize[j, k] * _TIE or dk >= max_depth:
            s_acc, d_acc = _piece_terms(j, k, xi, ni, tx, tw, s_acc, d_acc)
            continue
        if tchild[j, k, 0] >= 0 and top + 4 <= stack.size:
            for a in range(4):
                if tchild[j, k, a] >= 0:
                    stack[top] = tchild[j, k, a]
                    depth[top] = dk + 1
                    top += 1
            continue
        if not have_rel:
            for a in range(9):
                for b in range(3):
                    Pl[a, b] = nodes[j, a, b] - xi[b]
            have_rel = True
        a_, b_ = _near(Pl, box[j], kind[j], zero, ni, gp, gw, ratio, max_depth, buf,
                       tbox[j, k, 0], tbox[j, k, 1], tbox[j, k, 2], tbox[j, k, 3], float(dk))
        s_acc += a_
        d_acc += b_
    return s_acc, d_acc


@numba.njit(cache=True, nogil=True)
def assemble_rows(xc, nc, nodes, box, kind, centre, diam, farthest, far_x, far_w, tbox, tc, tsize, tchild, tx, tw,
                  gp, gw, dp, dw, far_ratio, far2_ratio, near_ratio, max_depth, mix, kappa, diag, d_row, self_on, row0,
                  first, stop, A, D):
    """Rows ``first:stop`` of S and D (module notes), or of the system made of them.

    Parameters
    ----------
    xc, nc : (n, 3) collocation points (m) and unit normals.
    nodes : (n, 9, 3) patch nodes per panel, m; box (n, 4); kind (n, 2) int64.
    centre, diam : (n, 3), (n,) each panel's centre and diameter, m (far test).
    farthest : (4, q * n) the rule every entry starts from (the coarser far rule when it is on, else the
        far rule): x, y, z (m) and weights (m^2), point g of panel j at g * n + j.
    far_x, far_w : (n, q_far^2, 3), (n, q_far^2) the far rule, for the entries the coarser rule does not
        reach (unused when it is off).
    tbox, tc, tsize, tchild, tx, tw : the near trees of :func:`near_trees`.
    gp, gw : near rule on [0, 1]^2 (points (q^2, 2), weights).
    dp, dw : self (Duffy) rule on [0, 1]^2 for the point (1/2, 1/2).
    far_ratio, far2_ratio, near_ratio : distance / diameter beyond which the far rule, the coarser far
        rule / a near piece's Gauss rule is used (far2_ratio inf: no coarser rule).
    max_depth : limit of the near subdivision.
    mix, kappa, diag : (n,) bool, float, float: row i of ``A`` is ``-kappa_i D[i] + diag_i e_i`` where
        ``mix[i]`` (a dielectric panel's interface condition), else ``S[i]``.
    d_row : (n,) row of ``D`` that keeps row i of the normal field, or -1 (not kept).
    self_on : whether point i lies on panel i (its Duffy self term and ``diag``); False for the mirror
        images of the points (:mod:`.mirror`), which lie on no panel of the fundamental domain.
    row0 : row i is written to ``A[i - row0]`` (0: A holds every row; ``first``: A holds a block of rows).
    A, D : (rows, n) and (rows kept, n) outputs; rows first:stop of A, and their kept rows of D.

    With ``mix`` all False and ``d_row = arange(n)`` the outputs are S and D themselves.
    """
    n = box.shape[0]
    m = farthest.shape[1]
    q = m // n
    coarse = far2_ratio < np.inf
    buf = np.empty(6)
    xi = np.empty(3)
    ni = np.empty(3)
    s_pt = np.empty(m)
    d_pt = np.empty(m)
    S = np.empty((1, n))  # the row being built (row 0 here), then written out as the row asks
    Dr = np.empty((1, n))
    # Self and near panels below the trees are evaluated with their nodes relative to x_i (and x_i = 0):
    # x_i - y is then not a difference of two large coordinates, whose rounding 1/r^2 would amplify
    # (measured: a body moved 5 m away changed D's flat self terms by 5e-12 instead of 0, and K by 2e-6).
    Pl = np.empty((9, 3))
    stack = np.empty(64, np.int64)
    depth = np.empty(64, np.int64)
    zero = np.zeros(3)
    for i in range(first, stop):
        xi[0], xi[1], xi[2] = xc[i, 0], xc[i, 1], xc[i, 2]
        ni[0], ni[1], ni[2] = nc[i, 0], nc[i, 1], nc[i, 2]
        point_terms(xi[0], xi[1], xi[2], ni[0], ni[1], ni[2], farthest[0], farthest[1], farthest[2], farthest[3],
                    s_pt, d_pt)
        for j in range(n):
            S[0, j] = s_pt[j]
            Dr[0, j] = d_pt[j]
        for g in range(1, q):
            for j in range(n):
                S[0, j] += s_pt[g * n + j]
                Dr[0, j] += d_pt[g * n + j]
        for j in range(n):
            if j == i and self_on:
                for a in range(9):
                    for b in range(3):
                        Pl[a, b] = nodes[j, a, b] - xi[b]
                s_acc, d_acc = _self(Pl, box[j], kind[j], ni, gp, gw, dp, dw, near_ratio, max_depth, buf)
                S[0, j] = s_acc * INV_FOUR_PI
                Dr[0, j] = d_acc * INV_FOUR_PI
                continue
            dx = xi[0] - centre[j, 0]
            dy = xi[1] - centre[j, 1]
            dz = xi[2] - centre[j, 2]
            dist = np.sqrt(dx * dx + dy * dy + dz * dz)
            if dist > far2_ratio * diam[j] * _TIE:
                s_acc, d_acc = S[0, j], Dr[0, j]
            elif dist > far_ratio * diam[j] * _TIE:
                if coarse:
                    s_acc = 0.0
                    d_acc = 0.0
                    for g in range(far_w.shape[1]):
                        r0 = xi[0] - far_x[j, g, 0]
                        r1 = xi[1] - far_x[j, g, 1]
                        r2 = xi[2] - far_x[j, g, 2]
                        r2s = r0 * r0 + r1 * r1 + r2 * r2
                        r = np.sqrt(r2s)
                        s_acc += far_w[j, g] / r
                        d_acc += far_w[j, g] * (r0 * ni[0] + r1 * ni[1] + r2 * ni[2]) / (r2s * r)
                else:
                    s_acc, d_acc = S[0, j], Dr[0, j]
            else:
                # _tree_near's first test, inline: most points within far_ratio diameters are far enough from
                # the whole panel for its root piece, and the call itself was a large part of the assembly
                # (BENCHMARKS.md, "The near tree's root test inline").  The same expressions in the same order:
                # the same sums, bit for bit.
                dr = np.sqrt((xi[0] - tc[j, 0, 0]) ** 2 + (xi[1] - tc[j, 0, 1]) ** 2 + (xi[2] - tc[j, 0, 2]) ** 2)
                if dr > near_ratio * tsize[j, 0] * _TIE or max_depth <= 0:
                    s_acc, d_acc = _piece_terms(j, 0, xi, ni, tx, tw, 0.0, 0.0)
                else:
                    s_acc, d_acc = _tree_near(j, xi, ni, nodes, box, kind, tbox, tc, tsize, tchild, tx, tw, gp, gw,
                                              near_ratio, max_depth, buf, Pl, stack, depth, zero)
            S[0, j] = s_acc * INV_FOUR_PI
            Dr[0, j] = d_acc * INV_FOUR_PI
        ia = i - row0
        if mix[i]:
            for j in range(n):
                A[ia, j] = -kappa[i] * Dr[0, j]
            if self_on:
                A[ia, i] += diag[i]
        else:
            for j in range(n):
                A[ia, j] = S[0, j]
        if d_row[i] >= 0:
            for j in range(n):
                D[d_row[i], j] = Dr[0, j]


@numba.njit(cache=True, nogil=True)
def panel_points_rows(nodes, box, kind, uv, first, stop, x, J):
    """Panels ``first:stop`` at unit-square points ``uv`` (m, 2): points x (n, m, 3), m, and
    ``(s1-s0)(t1-t0) x_s x x_t`` J (n, m, 3), m^2 (:func:`panel_point`; the numba twin of
    :func:`.quadrature.panel_points`, which returns J's length and direction)."""
    buf = np.empty(6)
    for j in range(first, stop):
        for k in range(uv.shape[0]):
            panel_point(nodes[j], box[j], kind[j], uv[k, 0], uv[k, 1], buf)
            x[j, k, 0], x[j, k, 1], x[j, k, 2] = buf[0], buf[1], buf[2]
            J[j, k, 0], J[j, k, 1], J[j, k, 2] = buf[3], buf[4], buf[5]


@numba.njit(cache=True, nogil=True, fastmath=True)
def product_rows(M, X, first, stop, out):
    """Rows ``first:stop`` of ``M @ X`` in double precision, whatever ``M``'s storage (float32 or float64).

    M (n, m), X (m, k) float64, out (n, k).  Each entry of M is read once and widened to double before
    it is multiplied, so a single-precision M costs its own memory traffic only, and the product is
    that of M's stored values to double rounding.  (fastmath lets each row's sum be vectorised: a
    row's order of summation is fixed by the compiled loop, not by the thread count.)
    """
    k = X.shape[1]
    m = M.shape[1]
    if k == 1:
        for i in range(first, stop):
            acc = 0.0
            for j in range(m):
                acc += np.float64(M[i, j]) * X[j, 0]
            out[i, 0] = acc
        return
    acc_k = np.empty(k)
    for i in range(first, stop):
        for c in range(k):
            acc_k[c] = 0.0
        for j in range(m):
            a = np.float64(M[i, j])
            for c in range(k):
                acc_k[c] += a * X[j, c]
        for c in range(k):
            out[i, c] = acc_k[c]
