"""6-node triangles in the surface solver as collapsed 9-node patches: the identity itself, closed-form
capacitances with their observed orders, and bodies of 10-node tetrahedra (faces, electrodes, the same
box as hex27 patches, rigid motions, displacements, degenerate apexes, the arm end to end).

Figures measured on 2026-12-24 (default quadrature).  Orders are ``log2(e_k / e_{k+1})`` for errors
against the closed form, halving panel and patch sizes.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from skfem import Basis, ElementHex2, ElementTetP2, MeshHex, MeshTet, MeshTet2

from cfsgen.solvers.bem.surface import EPS0, SurfaceGeometryError, SurfaceSettings, SurfaceSolver, SurfaceSystem, solve_patches
from cfsgen.solvers.bem.surface.geometry import evaluate
from cfsgen.solvers.bem.surface.patches import body_patches, box_patches, electrode_width, triangle_patches
from cfsgen.solvers.bem.surface.triangles import (TRIANGLE_EDGES, TRIANGLE_FLIP, TRIANGLE_WEIGHTS, collapse,
                                                  collapsed_area_element, p2_triangle)
from cfsgen.solvers.mechanics.mesh import BodyMesh

EPS_R = 3.0


def _orders(errors):
    e = np.abs(np.asarray(errors))
    return np.log2(e[:-1] / e[1:])


def _p2_derivatives(tri, xi, eta):
    """x_xi, x_eta of the P2 triangle ``tri`` (6, 3) at (xi, eta) (m,): the shape functions' derivatives by hand."""
    l0 = 1 - xi - eta
    d_xi = np.stack([-(4 * l0 - 1), 4 * xi - 1, 0 * xi, 4 * (l0 - xi), 4 * eta, -4 * eta], axis=-1)
    d_eta = np.stack([-(4 * l0 - 1), 0 * xi, 4 * eta - 1, -4 * xi, 4 * xi, 4 * (l0 - eta)], axis=-1)
    return d_xi @ tri, d_eta @ tri


# ------------------------------------------------------------------ the collapse identity
def test_a_collapsed_patch_is_its_p2_triangle():
    """A random curved P2 triangle: the 9-node patch of TRIANGLE_WEIGHTS equals the triangle's map composed
    with xi = s (1 - t), eta = t at many points, to rounding, and so do its tangents
    (x_s = (1 - t) x_xi, x_t = -s x_xi + x_eta); its edges are AB, BC, AC and its edge t = 1 is C, bit for bit;
    the collapsed area element there is the triangle's own x_xi x x_eta at C."""
    rng = np.random.default_rng(7)
    tri = rng.normal(size=(6, 3))
    nodes = collapse(tri[None])
    s, t = rng.random((2, 1, 400))
    s[0, :4], t[0, :4] = [0, 1, 0.3, 0.7], [0, 0, 1, 1]  # corners of the square, and two points on the apex
    x, xs, xt = evaluate(nodes, s, t)
    xi, eta = s[0] * (1 - t[0]), t[0]
    assert np.abs(x[0] - p2_triangle(xi, eta) @ tri).max() < 1e-13
    dxi, deta = _p2_derivatives(tri, xi, eta)
    assert np.abs(xs[0] - (1 - t[0])[:, None] * dxi).max() < 1e-13
    assert np.abs(xt[0] - (-s[0][:, None] * dxi + deta)).max() < 1e-13
    assert np.abs(np.cross(xs[0], xt[0]) - (1 - t[0])[:, None] * np.cross(dxi, deta)).max() < 1e-13
    P = nodes[0]
    assert all(np.array_equal(P[a], tri[k]) for a, k in ((0, 0), (2, 1), (6, 2), (7, 2), (8, 2), (1, 3), (5, 4), (3, 5)))
    assert np.allclose(TRIANGLE_WEIGHTS.sum(axis=1), 1.0, rtol=0, atol=1e-15)
    g = collapsed_area_element(nodes, np.array([0.4]), np.array([1.0]), np.array([1]), np.array([1.0]))
    dxi_c, deta_c = _p2_derivatives(tri, np.array([0.0]), np.array([1.0]))
    assert np.allclose(g, np.cross(dxi_c, deta_c), rtol=0, atol=1e-13)
    p = triangle_patches(tri[None])
    assert p.collapsed.tolist() == [[False, False, True, False]]
    assert p.neighbour.tolist() == [[-1, -1, -1, -1]] and p.fold.tolist() == [[True, True, False, True]]
    # turned over: the same triangle, the normal reversed everywhere
    q = collapse(tri[list(TRIANGLE_FLIP)][None])
    x2, xs2, xt2 = evaluate(q, np.full((1, 1), 0.5), np.full((1, 1), 1 / 3))
    x1, xs1, xt1 = evaluate(nodes, np.full((1, 1), 0.5), np.full((1, 1), 1 / 3))
    assert np.allclose(x1, x2, atol=1e-14) and np.allclose(np.cross(xs1, xt1), -np.cross(xs2, xt2), atol=1e-13)


# ------------------------------------------------------------------ closed forms
def _icosahedron():
    g = (1 + 5**0.5) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g], [0, 1, -g],
                  [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.array(f)


def icosphere_triangles(R: float, n: int) -> np.ndarray:
    """(20 n^2, 6, 3) P2 triangles of a sphere of radius R: each icosahedron face split into n^2, all 6 nodes
    projected on the sphere, turned to face out."""
    v, faces = _icosahedron()
    out = []
    for a, b, c in faces:
        A, B, C = v[a], v[b], v[c]

        def at(i, j):
            return A + (B - A) * i / n + (C - A) * j / n

        for i in range(n):
            for j in range(n - i):
                subs = [(at(i, j), at(i + 1, j), at(i, j + 1))]
                if i + j < n - 1:
                    subs.append((at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)))
                for P, Q, S in subs:
                    six = np.array([P, Q, S, (P + Q) / 2, (Q + S) / 2, (S + P) / 2])
                    out.append(R * six / np.linalg.norm(six, axis=1, keepdims=True))
    T = np.array(out)
    flip = np.einsum("nk,nk->n", np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), T[:, 0]) < 0
    T[flip] = T[flip][:, list(TRIANGLE_FLIP)]
    return T


def test_sphere_of_triangles_4_pi_eps0_R():
    """A sphere of 20 n^2 curved P2 triangles (icosahedral), one panel each: measured errors -1.276e-2,
    -8.196e-4, -5.590e-5, -3.382e-6 (n = 1, 2, 4, 8; orders 3.96, 3.87, 4.05), as the cubed sphere's quad
    patches (orders 4.2, 4.1: the smooth charge on curved geometry O(h^3) from the sphere).  4-10 panels per
    patch instead of one move the errors by 6-13 % only (-1.111e-2, -7.51e-4, -5.28e-5, -3.18e-6): what is
    left is the quadratic geometry's, the same at any panel count, each patch being its triangle exactly.
    Asserted: every order > 3.6, finest within 4.5e-6 (1.33x the measured)."""
    R = 0.3
    err = []
    for n in (1, 2, 4, 8):
        p = triangle_patches(icosphere_triangles(R, n))
        assert np.allclose(np.linalg.norm(p.nodes[:, [0, 1, 2, 3, 5, 6]], axis=-1), R, rtol=1e-14)
        r = solve_patches(p, SurfaceSettings(h_max=1.5 * R / n, h_edge=10, h_body=10))
        assert r.panels == len(p)
        err.append(r.K[0, 0] / (4 * np.pi * EPS0 * R) - 1)
    assert np.all(np.array(err) < 0)
    assert np.all(_orders(err) > 3.6), (err, _orders(err))
    assert abs(err[-1]) < 4.5e-6, err


def cube_triangles(n: int) -> np.ndarray:
    """(12 n^2, 6, 3) flat P2 triangles of the unit cube: each face's n x n squares split along a diagonal,
    outward (the apexes C at cube corners for n = 1)."""
    P = box_patches((0, 0, 0), (1, 1, 1), n).nodes.reshape(-1, 3, 3, 3)
    out = []
    for Q in P:
        a, b, c, d = Q[0, 0], Q[0, 2], Q[2, 2], Q[2, 0]  # counter-clockwise seen from outside
        for A, B, C in ((a, b, c), (a, c, d)):
            out.append([A, B, C, (A + B) / 2, (B + C) / 2, (C + A) / 2])
    return np.array(out)


def test_unit_cube_of_triangles():
    """C / (4 pi eps0 a) = 0.66067815409957 (Helsing and Perfekt 2013), each face two flat triangles, panels
    graded towards the 12 edges (folds; the faces' diagonals are flat joins, no fold) and not towards the
    8 apexes.  Measured errors -5.620e-3, -2.029e-3, -7.333e-4, -2.686e-4 at 192 / 564 / 1884 / 6828 panels:
    orders 1.47, 1.47, 1.45 (the quad patches' 1.25-1.31; the r^-1/3 charge at the cube's edges, unweighted);
    the last level takes 8 s and is left out.  Asserted over the first three: orders > 1.3, finest within
    8.5e-4 (1.16x the measured), and the fold flags exactly the cube's edges."""
    ref = 0.66067815409957
    p = triangle_patches(cube_triangles(1))
    assert p.collapsed[:, 2].all() and not p.collapsed[:, [0, 1, 3]].any()
    assert np.all(p.neighbour[~p.collapsed] >= 0) and np.all(p.neighbour[p.collapsed] == -1)
    assert np.count_nonzero(p.fold) == 2 * 12  # each cube edge from both sides; diagonals and apexes none
    err = []
    for k in range(3):
        r = solve_patches(p, SurfaceSettings(h_max=0.5, h_edge=1, h_body=0.2).refined(k))
        err.append(r.K[0, 0] / (4 * np.pi * EPS0) / ref - 1)
    assert np.all(_orders(err) > 1.3), (err, _orders(err))
    assert abs(err[-1]) < 8.5e-4, err


@pytest.mark.slow
def test_assembly_on_collapsed_panels_against_the_numpy_twin():
    """The numba kernel on collapsed patches (the icosahedral sphere, 20 patches, 80 panels, half of them at
    an apex) against the brute-force numpy twin (quadrature.assemble_numpy; 14 s), with the kernel
    tests' fine rules (4 x 4 near pieces, 12 x 24 Duffy).  Measured: S within 1.1e-7, D within 3.3e-6 of
    their largest entries (the twin's own 8 x 8 against 16 x 16 squares: 1.6e-8, 2.2e-6), self terms
    2.9e-9.  Asserted as for the quad patches (test_surface_kernels): 3e-5, self terms 1e-8.

    With the default rules the apex panels' self terms are the least accurate (6 x 12 Duffy on their
    skewed parameter square: 3.2e-4 on the tet box, 4.6e-6 elsewhere), but K moves by 1.7e-6 on the tet
    box and 1.9e-6 on the sphere against much finer rules, as on the hex27 box (2.5e-6).
    """
    from cfsgen.solvers.bem.surface.quadrature import assemble_numpy

    sysm = SurfaceSystem(triangle_patches(icosphere_triangles(1.0, 1)),
                         SurfaceSettings(h_max=0.6, h_edge=1, h_body=1, far2_ratio=None, q_near=4, n_radial=12, n_angular=24))
    assert len(sysm) == 80 and np.count_nonzero(sysm.panels.box[:, 3] == 1.0) == 40
    g = sysm._ref_geometry
    S, D = sysm.assemble(g)
    S2, D2 = assemble_numpy(g["nodes"], sysm.panels.box, sysm.panels.kind, g["centre"], g["normal"], m=8, q=4, n_self=24)
    assert np.abs(S - S2).max() / np.abs(S).max() < 3e-5
    assert np.abs(D - D2).max() / np.abs(D).max() < 3e-5
    assert np.allclose(np.diag(S), np.diag(S2), rtol=1e-8, atol=0)


# ------------------------------------------------------------------ bodies of tetrahedra
LINES = (np.array([0, 0.02, 0.08, 0.1]), np.array([0, 0.02, 0.08, 0.1]), np.array([0, 0.05, 0.12, 0.18, 0.25, 0.3]))
# electrode n: (normal axis, plane, (axis, lo, hi), (axis, lo, hi)), m: two on the face x = 0.1, two on y = 0.1
RECTS = [(0, 0.1, (1, 0.02, 0.08), (2, 0.05, 0.12)), (0, 0.1, (1, 0.02, 0.08), (2, 0.18, 0.25)),
         (1, 0.1, (0, 0.02, 0.08), (2, 0.05, 0.12)), (1, 0.1, (0, 0.02, 0.08), (2, 0.18, 0.25))]


def box_body(kind: str, X=None):
    """The 0.1 x 0.1 x 0.3 m box, its mesh lines through the electrodes' edges: a stand-in for the mechanics
    (``body``, ``field.basis``, ``field.X``) with tet10 (``"tet"``: skfem's MeshTet, 6 per cube, P2) or hex27
    (``"hex"``) cells, and four electrodes of 60 x 70 mm as ``electrode_<n>`` faces."""
    Mesh, Element = (MeshTet, ElementTetP2) if kind == "tet" else (MeshHex, ElementHex2)
    mesh = Mesh.init_tensor(*LINES)
    basis = Basis(mesh, Element())
    bf = mesh.boundary_facets()
    c = mesh.p[:, mesh.facets[:, bf]].mean(axis=1)
    boundaries = {"outer": bf}
    for n, (ax, v, (a1, lo1, hi1), (a2, lo2, hi2)) in enumerate(RECTS, start=1):
        on = (np.abs(c[ax] - v) < 1e-12) & (c[a1] > lo1) & (c[a1] < hi1) & (c[a2] > lo2) & (c[a2] < hi2)
        boundaries[f"electrode_{n}"] = bf[on]
    X = basis.doflocs.T.copy() if X is None else X
    return SimpleNamespace(body=BodyMesh(mesh, boundaries), field=SimpleNamespace(basis=basis, X=X))


def stand_in_scene(pairs=((0, 1, 2), (0, 1, 3), (0, 1, 4))):
    """What SurfaceSolver reads of a scene whose electrodes are its body's faces."""
    return SimpleNamespace(electrodes=[], material=SimpleNamespace(eps_r=EPS_R), electrode_placements=lambda: [],
                           readout_pairs=lambda: list(pairs))


def flux_volume(p, origin):
    """(1/3) sum over the patches of the integral of (x - origin) . n dA over the parameter square (exact:
    a collapsed patch's square is its triangle), the enclosed volume when every patch faces out."""
    g, w = np.polynomial.legendre.leggauss(4)
    g, w = 0.5 * (g + 1), 0.5 * w
    s, t = (a.reshape(1, -1) for a in np.meshgrid(g, g, indexing="ij"))
    x, xs, xt = evaluate(p.nodes, np.repeat(s, len(p), 0), np.repeat(t, len(p), 0))
    return float(np.einsum("nmk,nmk,m->", x - origin, np.cross(xs, xt), np.outer(w, w).ravel()) / 3)


@pytest.fixture(scope="module")
def tet_box():
    return box_body("tet")


@pytest.fixture(scope="module")
def box_K(tet_box):
    """K of the tet and hex boxes at levels 1 and 2 (default settings, length the electrode width): 848 /
    2796 and 432 / 1152 panels."""
    out = {}
    for kind, mech in (("tet", tet_box), ("hex", box_body("hex"))):
        p = body_patches(mech, EPS_R)
        out[kind] = [SurfaceSystem(p, SurfaceSettings().refined(k), electrode_width(p)).solve().K for k in (1, 2)]
    return out


def test_every_triangle_faces_out_and_the_surface_is_closed(tet_box):
    """The tet box's 156 boundary triangles: each a patch of its 6 P2 dofs, normal = the face's outward axis
    at its centroid; the flux volume is the box's from two origins; every directed side once and once the
    other way round, every side but the apex has one neighbour (which points back), apexes none; folds
    exactly the box's edges; the electrodes are whole triangles, 60 x 70 mm each, width 60 mm."""
    mech = tet_box
    p = body_patches(mech, EPS_R)
    assert len(p) == 156 and p.node_index.shape == (156, 6) and p.node_weights is TRIANGLE_WEIGHTS
    X = mech.field.X
    assert np.array_equal(p.nodes, collapse(X[p.node_index]))
    x, xs, xt = evaluate(p.nodes, np.full((len(p), 1), 0.5), np.full((len(p), 1), 1 / 3))
    x, n = x[:, 0], np.cross(xs[:, 0], xt[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lo, hi = np.zeros(3), np.array([0.1, 0.1, 0.3])
    on_hi, on_lo = np.abs(x - hi) < 1e-12, np.abs(x - lo) < 1e-12
    assert np.all(on_hi.sum(axis=1) + on_lo.sum(axis=1) == 1)
    assert np.all(n[on_hi] > 1 - 1e-12) and np.all(n[on_lo] < -1 + 1e-12)
    for origin in (np.zeros(3), np.array([0.3, -0.2, 0.7])):
        assert flux_volume(p, origin) == pytest.approx(0.1 * 0.1 * 0.3, rel=1e-12)
    assert np.all(p.eps_behind == EPS_R) and np.all(p.eps_front == 1.0)
    # closed and consistently oriented
    edges = [tuple(p.node_index[k, list(r)]) for k in range(len(p)) for r in TRIANGLE_EDGES]
    assert len(set(edges)) == len(edges) and all(e[::-1] in set(edges) for e in edges)
    assert p.collapsed[:, 2].all() and not p.collapsed[:, [0, 1, 3]].any()
    nb = p.neighbour
    assert np.all(nb[:, 2] == -1) and not p.fold[:, 2].any()
    for k in range(len(p)):
        for e in (0, 1, 3):
            assert nb[k, e] >= 0 and k in nb[nb[k, e]]
            assert p.fold[k, e] == (n[k] @ n[nb[k, e]] < 0.5)
    assert np.count_nonzero(p.fold) == 2 * sum(4 * (len(L) - 1) for L in LINES)  # the box's 12 edges, both sides
    assert np.array_equal(p.corner_nodes(), p.node_index[:, :3])
    # electrodes
    g, w = np.polynomial.legendre.leggauss(4)
    g, w = 0.5 * (g + 1), 0.5 * w
    s, t = (a.reshape(1, -1) for a in np.meshgrid(g, g, indexing="ij"))
    for e in range(4):
        ks = [k for k in range(len(p)) if p.electrodes[k] == [(e, 0.0, 1.0, 0.0, 1.0)]]
        assert len(ks) == 2  # the mesh square of a 60 x 70 mm rectangle: two triangles
        _, xs, xt = evaluate(p.nodes[ks], np.repeat(s, len(ks), 0), np.repeat(t, len(ks), 0))
        area = np.einsum("nm,m->", np.linalg.norm(np.cross(xs, xt), axis=-1), np.outer(w, w).ravel())
        assert area == pytest.approx(0.06 * 0.07, rel=1e-12)
    assert sum(map(len, p.electrodes)) == 4 * 2
    assert electrode_width(p) == pytest.approx(0.06, rel=1e-12)


def test_tet_box_panels_refine_towards_electrode_sides_not_apexes(tet_box):
    """Panels of the tet box (default settings): across every triangle side between an electrode and
    another face at most h_edge wide on both sides, the electrode's panels there r^-1/2 weighted towards it;
    no feature line along a collapsed edge and no panel weighted towards an apex (t = 1)."""
    from cfsgen.solvers.bem.surface.panels import W_BOTH, W_HI, features
    from tests.solvers.bem.test_surface_meshfile import refined_electrode_sides

    p = body_patches(tet_box, EPS_R)
    sysm = SurfaceSystem(p, SurfaceSettings(), electrode_width(p))
    pan = sysm.panels
    h_edge = SurfaceSettings().h_edge * sysm.length
    at_apex = np.abs(pan.box[:, 3] - 1.0) < 1e-12
    assert at_apex.any() and not np.isin(pan.kind[at_apex, 1], (W_HI, W_BOTH)).any()
    for k in range(len(p)):
        assert all(not (d == 1 and c == 1.0) for d, c, *_ in features(p, k))  # nothing along the collapsed edge
    assert refined_electrode_sides(p, pan, h_edge) == 4 * 4 * 2  # each electrode's 4 sides (2 triangle sides each), from both faces


def test_tet_box_maxwell_matrix_and_the_same_box_of_hex27_patches(box_K):
    """The box's Maxwell matrix from its triangles: symmetric within its discretisation error, positive
    definite, and the hex27 box's within the two discretisations' errors.

    Measured (fF; levels 0 / 1 / 2 / 3 of the default settings, 308 / 848 / 2796 / 10052 panels): K_11 tet
    5710.6 / 5755.8 / 5775.2 / 5782.6 (changes 45.3, 19.4, 7.4: order 1.2-1.4); hex (192 / 432 / 1152 /
    3368 / 11048 panels, to level 4) 5802.3 / 5795.8 / 5791.5 / 5789.5 / 5787.8 (changes 6.5, 4.3, 2.1,
    1.6): the two converge from either side onto the same box.  Tet against hex at level 2: every entry
    within 0.33 % of the diagonal (K_11 0.28 %), at most 0.70 of the sum of both last changes |K(2) - K(1)|;
    symmetrised, tet level 3 against hex level 4 within 0.14 % entrywise.  The tet K is not symmetric
    (collocation, and skfem's tets are not the box's mirror image): largest |K_ij - K_ji| / |K_ij| 6.1 %,
    1.4 %, 0.40 %, 0.11 % at levels 0-3 (order 1.8-2.1), at most 0.39 of the last change; the hex box's is
    to rounding (its mesh is symmetric).  Asserted at level 2: |K_tet - K_hex| below the sum of both
    levels' last changes entrywise and below 0.5 % of the diagonal; the asymmetry below the last change
    entrywise and below 0.5 %, and shrinking more than 3x from level 1."""
    (t1, t2), (h1, h2) = box_K["tet"], box_K["hex"]
    change = np.abs(t2 - t1) + np.abs(h2 - h1)
    assert np.all(np.abs(t2 - h2) <= change), np.abs(t2 - h2) / change
    assert np.abs(t2 - h2).max() < 5e-3 * np.diag(h2).min()
    off = ~np.eye(4, dtype=bool)
    asym = [(np.abs(K - K.T)[off] / np.abs(K)[off]).max() for K in (t1, t2)]
    assert np.all(np.abs(t2 - t2.T) <= np.abs(t2 - t1) + np.abs(t2 - t1).T)
    assert asym[1] < 5e-3 and asym[0] > 3 * asym[1], asym
    for K in (t2, h2):
        Ks = 0.5 * (K + K.T)
        assert np.all(np.diag(Ks) > 0) and np.all(Ks[off] < 0)
        assert np.all(np.linalg.eigvalsh(Ks) > 0)
        assert np.all(Ks.sum(axis=1) > 0)  # open space: part of each electrode's flux goes to infinity


def test_rigid_motion_and_displacements_of_a_tet_body(tet_box):
    """The solver on a tet body (a stand-in scene): a displacement u moves the patches exactly as building them
    on the moved nodes does (to rounding); a rigid motion as u gives the rest's K and readouts to rounding;
    the rest's own nodes pass the degenerate check (the apexes' zero area element is the collapse's).
    Measured: K 1.4e-12 and the readouts 3.2e-13 from the rest's (220 panels), asserted 1e-10 as for hex27."""
    mech = tet_box
    st = SurfaceSettings(h_max=3.0, h_edge=0.5, h_body=2.0)
    solver = SurfaceSolver(stand_in_scene(), mech, st)
    rest = solver.solve(None)
    assert np.array_equal(solver.system.solve(solver.patches.nodes.copy()).K, rest.K)  # checked at rest: no error
    X = mech.field.X
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    R = R @ np.array([[1, 0, 0], [0, np.cos(1.1), -np.sin(1.1)], [0, np.sin(1.1), np.cos(1.1)]])
    u_rigid = X @ R.T + np.array([0.3, -2.0, 5.0]) - X
    rng = np.random.default_rng(3)
    u_soft = 2e-3 * rng.normal(size=X.shape) + 0.05 * np.stack([0 * X[:, 0], 0 * X[:, 0], X[:, 0] ** 2], axis=1)
    for u in (u_rigid, u_soft):
        moved = body_patches(box_body("tet", X + u), EPS_R)
        assert np.array_equal(moved.node_index, solver.patches.node_index)
        assert np.abs(solver.deformed_nodes(u.ravel()) - moved.nodes).max() < 1e-14  # m; measured 1.8e-15 at 5 m
    moved = solver.solve(u_rigid.ravel())
    assert np.allclose(moved.K, rest.K, rtol=1e-10, atol=0)
    assert np.allclose(moved.C, rest.C, rtol=1e-10, atol=0) and rest.C.size == 3


def test_a_triangle_folded_at_its_apex_fails_the_frame():
    """The unit triangle (two panels) with its side CA's middle node moved by d_y towards C: its area element
    at the apex, x_xi x x_eta = 1 - 4 d_y, turns over for d_y > 1/4, which folds the surface at C, while at
    d_y = 0.26 the area element at every 3 x 3 check point of both panels is still positive (measured 1.4e-3
    at least) and so are the corners off the apex.  The apex check catches it (reason degenerate_panel);
    d_y = 0.2 (1 - 4 d_y = 0.2 at C) passes."""
    A, B, C = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    tri = np.array([A, B, C, (A + B) / 2, (B + C) / 2, (C + A) / 2])
    sysm = SurfaceSystem(triangle_patches(tri[None]), SurfaceSettings(h_max=1.0, h_edge=10, h_body=10))
    pan = sysm.panels
    assert len(pan) == 2
    fp = sysm.far_rule[0]
    s = pan.box[:, [0]] + (pan.box[:, [1]] - pan.box[:, [0]]) * fp[None, :, 0]
    t = pan.box[:, [2]] + (pan.box[:, [3]] - pan.box[:, [2]]) * fp[None, :, 1]
    for dy, fails in ((0.2, False), (0.26, True)):
        bent = tri.copy()
        bent[5, 1] += dy
        nodes = collapse(bent[None])
        _, xs, xt = evaluate(np.repeat(nodes, len(pan), 0), s, t)
        assert np.all(np.cross(xs, xt)[..., 2] > 0)  # the 3 x 3 checks alone would let it pass
        g = collapsed_area_element(nodes, np.array([0.0]), np.array([1.0]), np.array([1]), np.array([1.0]))
        assert g[0, 2] == pytest.approx(1 - 4 * dy, rel=1e-12)
        if fails:
            with pytest.raises(SurfaceGeometryError) as err:
                sysm.solve(nodes)
            assert err.value.reason == "degenerate_panel"
        else:
            sysm.solve(nodes)


def test_a_curved_tet_ball_faces_out_and_gives_4_pi_eps0_R():
    """skfem's tetrahedral ball as MeshTet2 with its boundary's P2 nodes projected on the unit sphere: every
    patch on the sphere and facing out (normal . x > 0 at the centroid), the flux volume is the curved
    mesh's own volume, and with every face an electrode (a conductor in vacuum: eps_r 1) K_11 = 4 pi eps0 R.
    Measured errors -6.04e-3, -4.35e-4, -2.80e-5 (32 / 128 / 512 triangles, one panel each; orders 3.80,
    3.96), as the icosahedral sphere's.  Asserted: orders > 3.5, finest within 3.5e-5 (1.25x the measured)."""
    err = []
    for refs in (1, 2, 3):
        q = MeshTet2.from_mesh(MeshTet.init_ball(refs))
        x = q.doflocs.copy()
        bf = q.boundary_facets()
        basis = Basis(q, ElementTetP2())
        bdofs = np.unique(np.concatenate([basis.nodal_dofs[0][q.facets[:, bf]].ravel(),
                                          basis.edge_dofs[0][q.f2e[:, bf]].ravel()]))
        x[:, bdofs] /= np.linalg.norm(x[:, bdofs], axis=0)
        ball = MeshTet2(x, q.t)
        basis = Basis(ball, ElementTetP2(), intorder=6)
        mech = SimpleNamespace(body=BodyMesh(ball, {"outer": bf, "electrode_1": bf}),
                               field=SimpleNamespace(basis=basis, X=ball.doflocs.T.copy()))
        p = body_patches(mech, 1.0)
        assert np.allclose(np.linalg.norm(p.nodes[:, [0, 1, 2, 3, 5, 6]], axis=-1), 1.0, rtol=1e-14)
        xc, xs, xt = evaluate(p.nodes, np.full((len(p), 1), 0.5), np.full((len(p), 1), 1 / 3))
        assert np.all(np.einsum("nk,nk->n", np.cross(xs[:, 0], xt[:, 0]), xc[:, 0]) > 0)
        assert flux_volume(p, np.array([0.1, -0.2, 0.3])) == pytest.approx(float(basis.dx.sum()), rel=1e-12)
        r = solve_patches(p, SurfaceSettings(h_max=10, h_edge=10, h_body=10))
        assert r.panels == len(p) == 2 * 4 ** (refs + 1)
        err.append(r.K[0, 0] / (4 * np.pi * EPS0) - 1)
    assert np.all(_orders(err) > 3.5), (err, _orders(err))
    assert abs(err[-1]) < 3.5e-5, err


def test_the_arm_as_tetrahedra_gives_the_hex27_arms_readouts(tmp_path):
    """End to end: the arm's level-0 body (electrode edges on mesh lines) through a mesh file as hex27 and,
    split six ways (mechanics.mesh.tetrahedral_body), as tet10; its mechanics over the paper's bending
    example in two load steps (frames 20, 40) and the surface level 'surface'.  The surfaces have the same
    flat faces (420 triangles, 2912 panels; 210 quadrilaterals, 1530 panels), so what differs is the
    discretisation of both solvers.  Measured: rest readouts 0.26 % apart, calibrated c (up to 0.097)
    0.47 % of the largest |c| apart; for scale, the hex27 file arm against the built-in arm differ by
    0.20 % and 0.28 %, and the surface level's own error is 0.7-0.9 % at rest
    (test_surface_meshfile.py).  Bounds: 1.5x the measured."""
    from cfsgen.config import Bending
    from cfsgen.solvers.bem.surface_levels import surface_settings
    from cfsgen.solvers.mechanics import Mechanics
    from cfsgen.solvers.mechanics.mesh import body_mesh, tetrahedral_body
    from cfsgen.solvers.mechanics.meshfile import write_mesh_file
    from tests.conftest import arm_at
    from tests.solvers.bem.test_surface_meshfile import file_scene

    hexes = body_mesh(arm_at(0), align_electrodes=True)
    load = Bending(vx=20 * -0.613, vy=20 * -3.953, frames=2)
    out = {}
    for kind, body in (("hex", hexes), ("tet", tetrahedral_body(hexes))):
        write_mesh_file(body, tmp_path / f"{kind}.msh", "mm")
        scene = file_scene(tmp_path / f"{kind}.msh")
        mech = Mechanics(scene)
        solver = SurfaceSolver(scene, mech, surface_settings("surface"))
        out[kind] = np.array([solver.solve(None).C] + [solver.solve(f.u).C for f in mech.episode(load) if f.frame > 0])
        if kind == "tet":
            assert solver.patches.node_weights is TRIANGLE_WEIGHTS and len(solver.patches) == 420
    A, B = out["hex"], out["tet"]
    assert A.shape == B.shape == (3, 24)
    assert np.max(np.abs(B[0] / A[0] - 1)) < 0.0039
    cA, cB = A[1:] / A[0] - 1, B[1:] / B[0] - 1
    assert np.abs(cA).max() > 0.09
    assert np.max(np.abs(cB - cA)) < 0.007 * np.abs(cA).max()
