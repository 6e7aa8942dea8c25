"""The surface solver's numba assembly against its numpy twin, and its quadrature rules."""

import numpy as np
import pytest

from cfsgen.solvers.bem.surface import SurfaceSettings, SurfaceSystem
from cfsgen.solvers.bem.surface.geometry import evaluate, lagrange
from cfsgen.solvers.bem.surface.kernels import panel_point
from cfsgen.solvers.bem.surface.patches import box_patches, sphere_patches
from cfsgen.solvers.bem.surface.quadrature import assemble_numpy, duffy_rule, gauss_square, panel_points, param_map, weight_at


def _slab():
    """A dielectric slab (eps_r 3) with two electrodes on its top face: folds, weighted edges, thin panels."""
    p = box_patches((0, 0, 0), (1, 1, 0.3), 1, eps_behind=3.0, eps_front=1.0, electrode=None)
    p.electrodes[5] = [(0, 0.1, 0.4, 0.2, 0.8), (1, 0.6, 0.9, 0.2, 0.8)]  # patch 5: the +z face
    return p


def test_lagrange_partition_and_nodes():
    s = np.linspace(0, 1, 7)
    assert np.allclose(lagrange(s).sum(axis=1), 1.0)
    assert np.allclose(lagrange(np.array([0.0, 0.5, 1.0])), np.eye(3))


def test_panel_point_numba_twin():
    """The numba point map (kernels.panel_point) equals the numpy one (quadrature.panel_points)."""
    p = sphere_patches(1.0, 1)
    rng = np.random.default_rng(0)
    nodes = p.nodes[:1] + 0.05 * rng.standard_normal((1, 9, 3))
    box = np.array([[0.2, 0.7, 0.1, 0.4]])
    for kind in ([0, 0], [1, 2], [3, 0], [2, 3]):
        k = np.array([kind])
        uv = rng.random((5, 2))
        x, nrm, jw = panel_points(nodes, box, k, uv)
        out = np.empty(6)
        for m in range(5):
            panel_point(nodes[0], box[0], k[0], uv[m, 0], uv[m, 1], out)
            assert np.allclose(out[:3], x[0, m], rtol=0, atol=1e-14)
            assert np.isclose(np.linalg.norm(out[3:]), jw[0, m], rtol=1e-13)
            assert np.allclose(out[3:] / np.linalg.norm(out[3:]), nrm[0, m], atol=1e-13)


def test_weight_maps_absorb_the_edge_weight():
    """w(m(u)) m'(u) = 1 for every kind, and each weight has mean 1 (so panels keep their charge)."""
    u = np.linspace(0.01, 0.99, 50)
    h = 1e-6
    for kind in range(4):
        dm = (param_map(u + h, kind) - param_map(u - h, kind)) / (2 * h)
        assert np.allclose(weight_at(param_map(u, kind), kind) * dm, 1.0, rtol=1e-8)
    x, w = np.polynomial.legendre.leggauss(40)  # mean of w over s^ by its own map: int_0^1 1 du = 1
    u, w = 0.5 * (x + 1), 0.5 * w
    for kind in range(4):
        dm = (param_map(u + h, kind) - param_map(u - h, kind)) / (2 * h)
        assert np.isclose((w * weight_at(param_map(u, kind), kind) * dm).sum(), 1.0, rtol=1e-8)


def test_duffy_rule_integrates_one_over_r():
    """int over [0,1]^2 of 1/|x - (1/2, 1/2)| = 4 ln(1 + sqrt 2) (8 right triangles of legs 1/2: (1/2) asinh(1) each)."""
    p, w = duffy_rule(12, 24)
    r = np.linalg.norm(p - 0.5, axis=1)
    exact = 4 * np.log(1 + np.sqrt(2))
    assert np.isclose((w / r).sum(), exact, rtol=1e-12)


# The kernel checked with rules fine enough to show its implementation (FINE), and with the defaults,
# whose entry-wise error is what they trade for speed (bounds: twice the measured figures below).
FINE = dict(q_near=4, n_radial=12, n_angular=24)
DEFAULT_BOUNDS = {"slab": (7e-5, 2.5e-4, 6e-7), "slab-far2": (7e-5, 2.5e-4, 6e-7), "sphere": (7e-6, 1.3e-4, 7e-9)}


@pytest.mark.parametrize("rules", ["fine", "default"])
@pytest.mark.parametrize("body", ["slab", "sphere", "slab-far2"])
def test_assembly_numba_against_numpy_twin(body, rules):
    """S and D from the numba kernel (adaptive near rule, far Gauss, Duffy self) against brute force numpy.

    Measured (2026-12-23), the twin converged (8 x 8 and 16 x 16 squares of 4 x 4 Gauss agree to 1e-12).
    Fine rules (4 x 4 near pieces, 12 x 24 Duffy): slab (80 panels) S within 3.5e-6 and D within 6.0e-6
    of their largest entries (the same with the coarser far rule beyond 6 diameters), from the near rule
    at near_ratio 1.5; self terms within 1e-10 (split into a square Duffy piece and end pieces; Duffy
    alone was 2e-4 off on 8:1 panels, 9 % on 40:1); sphere (96 curved panels) S 5e-8, D 2.9e-6.
    Tolerance 3e-5: a factor 5 above the largest measured; the self terms to 1e-8.
    Default rules (3 x 3 near pieces, 2 x 2 far Gauss beyond 5 diameters, 6 x 12 Duffy): slab S 3.2e-5,
    D 1.1e-4, self terms 2.8e-7; sphere S 3.0e-6, D 6.2e-5, self 3.2e-9 (on the arm these move the
    readouts by 2e-5: BENCHMARKS.md, "Surface boundary elements").
    """
    kw = FINE if rules == "fine" else {}
    if body.startswith("slab"):
        far2 = 6.0 if body == "slab-far2" else (None if rules == "fine" else SurfaceSettings().far2_ratio)
        sysm = SurfaceSystem(_slab(), SurfaceSettings(h_max=1.0, h_edge=0.2, h_body=0.4, far2_ratio=far2, **kw))
    else:
        far2 = None if rules == "fine" else SurfaceSettings().far2_ratio
        sysm = SurfaceSystem(sphere_patches(1.0, 1), SurfaceSettings(h_max=0.7, h_edge=1, h_body=1, far2_ratio=far2, **kw))
    g = sysm._ref_geometry
    S, D = sysm.assemble(g)
    S2, D2 = assemble_numpy(g["nodes"], sysm.panels.box, sysm.panels.kind, g["centre"], g["normal"], m=8, q=4, n_self=24)
    assert len(sysm) > 40
    tol_s, tol_d, tol_self = (3e-5, 3e-5, 1e-8) if rules == "fine" else DEFAULT_BOUNDS[body]
    assert np.abs(S - S2).max() / np.abs(S).max() < tol_s
    assert np.abs(D - D2).max() / np.abs(D).max() < tol_d
    assert np.allclose(np.diag(S), np.diag(S2), rtol=tol_self, atol=0)


def test_threads_give_the_same_matrix():
    """Row ranges on threads write exactly the rows of one serial call (each row depends on its inputs only)."""
    import numba
    from cfsgen.solvers.core import cellwise
    from cfsgen.solvers.bem.surface.kernels import assemble_rows

    sysm = SurfaceSystem(_slab(), SurfaceSettings(h_max=1.0, h_edge=0.2, h_body=0.4))
    g = sysm._ref_geometry
    S, D = sysm.assemble(g)
    n = len(sysm)
    S1, D1 = np.empty((n, n)), np.empty((n, n))
    assemble_rows(*sysm.assembly_args(g), 0, n, S1, D1)
    assert np.array_equal(S, S1) and np.array_equal(D, D1)


def test_panel_points_rows_numba_twin():
    """The geometry's numba point map (kernels.panel_points_rows) equals quadrature.panel_points to rounding."""
    from cfsgen.solvers.bem.surface.kernels import panel_points_rows

    p = sphere_patches(1.0, 1)
    rng = np.random.default_rng(1)
    nodes = np.ascontiguousarray(p.nodes[:3] + 0.05 * rng.standard_normal((3, 9, 3)))
    box = np.array([[0.2, 0.7, 0.1, 0.4], [0.0, 1.0, 0.0, 1.0], [0.5, 0.6, 0.0, 0.3]])
    kind = np.array([[0, 0], [1, 2], [3, 3]])
    uv = rng.random((7, 2))
    x, J = np.empty((3, 7, 3)), np.empty((3, 7, 3))
    panel_points_rows(nodes, box, kind, uv, 0, 3, x, J)
    x2, nrm, jw = panel_points(nodes, box, kind, uv)
    assert np.allclose(x, x2, rtol=0, atol=1e-14)
    assert np.allclose(np.linalg.norm(J, axis=-1), jw, rtol=1e-13, atol=0)
    assert np.allclose(J / np.linalg.norm(J, axis=-1)[..., None], nrm, rtol=0, atol=1e-13)


def test_point_terms_against_numpy():
    """The vectorised far-field loop (kernels.point_terms) against the formula written in numpy."""
    from cfsgen.solvers.bem.surface.kernels import point_terms

    rng = np.random.default_rng(2)
    p = rng.standard_normal((4, 50))
    p[3] = np.abs(p[3])
    x, n = np.array([3.0, -1.0, 2.0]), np.array([0.0, 0.6, 0.8])
    s, d = np.empty(50), np.empty(50)
    point_terms(*x, *n, p[0], p[1], p[2], p[3], s, d)
    r = x[:, None] - p[:3]
    dist = np.linalg.norm(r, axis=0)
    assert np.allclose(s, p[3] / dist, rtol=1e-14, atol=0)
    assert np.allclose(d, p[3] * (n @ r) / dist**3, rtol=1e-13, atol=1e-16)


@pytest.mark.parametrize("levels", [0, 1, 3])
def test_near_trees_change_nothing_but_cost(levels):
    """The near pieces computed once per panel (tree_levels) are _near's own: S and D agree to rounding at any depth."""
    from dataclasses import replace

    st = SurfaceSettings(h_max=1.0, h_edge=0.2, h_body=0.4)
    ref = SurfaceSystem(_slab(), st)
    S0, D0 = ref.assemble(ref._ref_geometry)
    sysm = SurfaceSystem(_slab(), replace(st, tree_levels=levels))
    S, D = sysm.assemble(sysm._ref_geometry)
    assert np.abs(S - S0).max() <= 1e-13 * np.abs(S0).max()
    assert np.abs(D - D0).max() <= 1e-13 * np.abs(D0).max()


def test_system_rows_are_those_of_s_and_d():
    """assemble_system writes each dielectric row as its interface condition and keeps the electrode rows of D."""
    sysm = SurfaceSystem(_slab(), SurfaceSettings(h_max=1.0, h_edge=0.2, h_body=0.4))
    g = sysm._ref_geometry
    S, D = sysm.assemble(g)
    A, D_on = sysm.assemble_system(g)
    on = sysm.panels.electrode >= 0
    off = np.flatnonzero(~on)
    A2 = S.copy()
    A2[off] = -sysm.kappa[off, None] * D[off]
    A2[off, off] += sysm.b_self[off]
    assert on.any() and off.size
    assert np.array_equal(A, A2)
    assert np.array_equal(D_on, D[on])
