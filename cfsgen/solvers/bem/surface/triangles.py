"""Quadratic triangles as collapsed patches: a 6-node triangle is exactly a 9-node patch.

A 6-node (P2) triangle maps the reference triangle A = (0, 0), B = (1, 0),
C = (0, 1) by ``x(xi, eta) = sum_k N_k(xi, eta) x_k``, quadratic in
(xi, eta).  Composed with the Duffy collapse ``xi = s (1 - t), eta = t`` of
the unit square onto that triangle, it is a polynomial of degree <= 2 in s
and <= 2 in t: exactly the biquadratic patch of :mod:`.geometry` whose node
``a = 3 j + i`` is ``x(s_i (1 - t_j), t_j)``.  So the surface solver carries
a triangle with no change of its patch map, its kernels or its quadrature,
and with no faceting: the patch *is* the triangle.

The patch's edge t = 0 is the triangle's edge AB, s = 1 is BC, s = 0 is AC,
and its edge t = 1 is collapsed onto the vertex C (nodes 6, 7, 8 all at C).
There ``x_s = 0``: the area element ``|x_s x x_t| = (1 - t) |x_xi x x_eta|``
vanishes linearly, a zero of the parametrisation only (the triangle is
smooth at C), which :func:`collapsed_area_element` divides out.

The local order of a triangle's 6 nodes is ours (and skfem's
``ElementTriP2``'s): the vertices A, B, C, then the midsides AB, BC, CA.
Lengths in m.
"""

from __future__ import annotations

import numpy as np

from cfsgen.solvers.bem.surface.geometry import NODES_1D, lagrange, lagrange_d

__all__ = ["TRIANGLE_WEIGHTS", "TRIANGLE_CORNERS", "TRIANGLE_FLIP", "TRIANGLE_EDGES", "p2_triangle", "collapse",
           "collapsed_area_element"]


def p2_triangle(xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """The 6 quadratic shape functions of the triangle (order A, B, C, AB, BC, CA) at (xi, eta) (...,) -> (..., 6)."""
    xi, eta = np.broadcast_arrays(np.asarray(xi, float), np.asarray(eta, float))
    l0, l1, l2 = 1.0 - xi - eta, xi, eta  # barycentric coordinates of A, B, C
    return np.stack([l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1), 4 * l0 * l1, 4 * l1 * l2, 4 * l2 * l0],
                    axis=-1)


def _weights() -> np.ndarray:
    # patch node a = 3 j + i at (s_i, t_j) is the triangle's point xi = s_i (1 - t_j), eta = t_j.  Every
    # row but node 4's (xi, eta) = (1/4, 1/2) is a unit vector, in exact arithmetic and in floating point
    # (the collapsed row t = 1 is C's exactly): those patch nodes are the triangle's own nodes, bit for bit.
    s, t = np.meshgrid(NODES_1D, NODES_1D, indexing="xy")  # (j, i)
    return p2_triangle((s * (1 - t)).ravel(), t.ravel())


#: (9, 6) patch nodes from the triangle's 6 nodes: ``patch = TRIANGLE_WEIGHTS @ triangle``
TRIANGLE_WEIGHTS = _weights()
#: the local nodes at the triangle's vertices, in the patch's boundary sense (A, B, C)
TRIANGLE_CORNERS = (0, 1, 2)
#: the triangle's sides as (start, middle, end) local nodes, in the patch's boundary sense (t = 0, s = 1, s = 0)
TRIANGLE_EDGES = ((0, 3, 1), (1, 4, 2), (2, 5, 0))
#: the local order of the same triangle turned over (A, C, B: its normal reversed, its apex B)
TRIANGLE_FLIP = (0, 2, 1, 5, 4, 3)


def collapse(triangles: np.ndarray) -> np.ndarray:
    """(n, 9, 3) patch nodes of 6-node triangles ``triangles`` (n, 6, 3), m (collapsed at t = 1 onto C)."""
    return np.einsum("ak,nkd->nad", TRIANGLE_WEIGHTS, np.asarray(triangles, float))


def collapsed_area_element(nodes: np.ndarray, s: np.ndarray, t: np.ndarray, d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The area element of patches at points of a collapsed edge, its zero divided out: (n, 3), m^2.

    Parameters
    ----------
    nodes : (n, 9, 3) patch nodes, m.
    s, t : (n,) a point on a collapsed edge of each patch.
    d, c : (n,) that edge is ``s = c`` (d = 0) or ``t = c`` (d = 1), c in {0, 1}.

    Along a collapsed edge the tangent along it vanishes, so ``x_s x x_t = q g + O(q^2)`` with q
    the parameter distance from the edge; this returns g = d(x_s x x_t)/dq there, whose direction is
    the surface's normal at the collapsed point and whose size is the triangle's own area element
    (``|x_xi x x_eta|`` at C for :func:`collapse`'s patches).  With x_s = 0 on t = c,
    ``dJ/dq = -+ x_st x x_t``; with x_t = 0 on s = c, ``dJ/dq = +- x_s x x_st`` (sign + for c = 0).
    """
    P = np.asarray(nodes, float).reshape(-1, 3, 3, 3)  # (n, j, i, 3)
    Ls, Lt, Ds, Dt = lagrange(s), lagrange(t), lagrange_d(s), lagrange_d(t)
    xs = np.einsum("ni,nj,njik->nk", Ds, Lt, P)
    xt = np.einsum("ni,nj,njik->nk", Ls, Dt, P)
    xst = np.einsum("ni,nj,njik->nk", Ds, Dt, P)
    sign = np.where(np.asarray(c) == 0, 1.0, -1.0)[:, None]
    return sign * np.where((np.asarray(d) == 1)[:, None], np.cross(xst, xt), np.cross(xs, xst))
