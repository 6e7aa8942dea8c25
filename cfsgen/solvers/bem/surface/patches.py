"""Patches: the curved quadrilaterals a surface is made of, and where its electrodes lie on them.

The solver's geometry is a set of 9-node patches (:mod:`.geometry`) with,
on each, the permittivities behind and in front and the electrode
rectangles in the patch's parameters.  :func:`mechanics_patches` takes them
from the mechanics' mesh: one patch per boundary face, whose nodes are
mechanics nodes (a hex27 face's 9), or fixed combinations of them (a 10-node
tetrahedron's 6-node face, collapsed into a patch by :mod:`.triangles`), so a
frame's displacement moves them exactly; the other builders make the
closed-form test bodies (cubed sphere, cube, disc, flat plates, and
:func:`triangle_patches` of any 6-node triangles).

Adjacency (which patch edges are shared, and whether at a fold of the
surface) is found from the reference nodes: two patches share an edge when
their edge-midpoint nodes coincide.  A collapsed edge (a triangle's apex,
its three nodes one point) is no edge: it has no neighbour, is no fold and
bounds no electrode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cfsgen.solvers.bem.surface.geometry import NODES_1D, evaluate
from cfsgen.solvers.core.fem import is_tetrahedral, side_nodes
from cfsgen.solvers.bem.surface.triangles import TRIANGLE_CORNERS, TRIANGLE_FLIP, TRIANGLE_WEIGHTS, collapse

__all__ = ["Patches", "mechanics_patches", "body_patches", "electrode_width", "sheet_gap", "box_patches", "sphere_patches",
           "disc_patches", "plate_patches", "triangle_patches"]

# the four edges of a patch: (which parameter is constant, its value, the node at the edge's middle)
EDGES = ((1, 0.0, 1), (0, 1.0, 5), (1, 1.0, 7), (0, 0.0, 3))
# the patch nodes along each edge of EDGES, from its running parameter's 0 to its 1
EDGE_NODES = ((0, 1, 2), (2, 5, 8), (6, 7, 8), (0, 3, 6))
FOLD_COS = np.cos(np.radians(20.0))  # our choice: normals more than 20 deg apart make a fold (body edge)
# an edge whose three nodes lie within this fraction of the patch's extent of each other is collapsed (a
# triangle's apex: its nodes are the same point to the bit, see .triangles; the margin is for test bodies)
_COLLAPSED_TOL = 1e-9


@dataclass
class Patches:
    """A surface of 9-node patches.

    Attributes
    ----------
    nodes : (n, 9, 3) reference node positions, m.
    eps_behind, eps_front : (n,) relative permittivity behind / in front.
    electrodes : per patch, a list of ``(electrode, s0, s1, t0, t1)``
        rectangles in parameters (electrode numbers 0-based).
    node_index : (n, k) mechanics nodes of each patch, or None (test bodies): the patch's own 9
        nodes (hex27 faces, k = 9), or the 6 nodes of a triangle (k = 6; order A, B, C, AB, BC, CA
        of :mod:`.triangles`) that ``node_weights`` combines into its 9.
    node_weights : (9, k) patch nodes from the mechanics nodes, ``nodes[p] = node_weights @ X[node_index[p]]``
        (:data:`.triangles.TRIANGLE_WEIGHTS` for triangles), or None: the identity (k = 9).
    neighbour : (n, 4) patch across each edge of :data:`EDGES`, or -1 (a free or collapsed edge).
    fold : (n, 4) whether that edge is a fold of the surface (or a free edge; never a collapsed one).
    collapsed : (n, 4) whether that edge is collapsed to a point (a triangle's apex), from the nodes.
    """

    nodes: np.ndarray
    eps_behind: np.ndarray
    eps_front: np.ndarray
    electrodes: list = field(default_factory=list)
    node_index: np.ndarray | None = None
    neighbour: np.ndarray | None = None
    fold: np.ndarray | None = None
    node_weights: np.ndarray | None = None
    collapsed: np.ndarray = field(init=False)

    def __post_init__(self):
        self.nodes = np.ascontiguousarray(self.nodes, dtype=float)
        n = len(self.nodes)
        if not self.electrodes:
            self.electrodes = [[] for _ in range(n)]
        if self.node_weights is not None:
            self.node_weights = np.asarray(self.node_weights, dtype=float)
        self.collapsed = _collapsed(self.nodes)
        if self.neighbour is None:
            self.neighbour, self.fold = _adjacency(self.nodes, self.collapsed)

    def __len__(self) -> int:
        return self.nodes.shape[0]

    def lengths(self) -> np.ndarray:
        """(n, 2) patch lengths along s (at t = 1/2) and along t (at s = 1/2), m (from the nodes).

        A patch with a collapsed edge (a triangle) narrows to nothing towards it, so a line through its
        middle is not its longest (along s it is half the base): there each length is the longest of
        the three node lines along that parameter, so that the panel sizes (:mod:`.panels`) bound the
        panels everywhere on the patch.
        """
        P = self.nodes.reshape(-1, 3, 3, 3)  # (n, j, i, 3)
        Ls = np.linalg.norm(P[:, 1, 1] - P[:, 1, 0], axis=-1) + np.linalg.norm(P[:, 1, 2] - P[:, 1, 1], axis=-1)
        Lt = np.linalg.norm(P[:, 1, 1] - P[:, 0, 1], axis=-1) + np.linalg.norm(P[:, 2, 1] - P[:, 1, 1], axis=-1)
        c = self.collapsed.any(axis=1)
        if c.any():
            Q = P[c]
            rows = np.linalg.norm(Q[:, :, 1] - Q[:, :, 0], axis=-1) + np.linalg.norm(Q[:, :, 2] - Q[:, :, 1], axis=-1)
            cols = np.linalg.norm(Q[:, 1] - Q[:, 0], axis=-1) + np.linalg.norm(Q[:, 2] - Q[:, 1], axis=-1)
            Ls[c], Lt[c] = rows.max(axis=1), cols.max(axis=1)
        return np.stack([Ls, Lt], axis=1)

    def corner_nodes(self) -> np.ndarray:
        """(n, 4) mechanics nodes at each patch's face corners in cyclic order, or (n, 3) a triangle's vertices."""
        if self.node_index is None:
            raise ValueError("corner_nodes: these patches are not made of mechanics nodes")
        if self.node_weights is None:
            return self.node_index[:, [0, 2, 8, 6]]
        if self.node_index.shape[1] != TRIANGLE_WEIGHTS.shape[1]:
            raise ValueError("corner_nodes: node weights of neither a quadrilateral nor a 6-node triangle")
        return self.node_index[:, list(TRIANGLE_CORNERS)]

    @property
    def n_electrodes(self) -> int:
        return 1 + max((r[0] for rs in self.electrodes for r in rs), default=-1)


# Across: another sheet of the surface faces a patch where the line to it runs within 60 deg of the
# patch's normal and the two normals are within 60 deg of (anti)parallel; our choice, so that a wall's
# other face or a gap's far side counts, and a face across a fold (normals 90 deg apart) does not.
_ACROSS_COS, _PARALLEL_COS = np.cos(np.radians(60.0)), 0.5
_SAMPLES = 5  # points per patch side where the other sheets are looked for (nodes and between)


def sheet_gap(p: Patches, reach: float) -> np.ndarray:
    """(n,) gap from each patch's centre to the nearest other sheet of the surface within ``reach``, m.

    The other sheet: points of a patch that touches this one nowhere, lies across it (the line
    to them within 60 deg of the normal) and is nearly parallel to it (normals within 60 deg of
    parallel or antiparallel): a wall's other face (through the silicone) or the far side of a
    gap (through air, e.g. across a chamber).  The gap is measured along the normal (to parallel
    sheets: their distance, wherever their nodes lie), from 5 x 5 points of each patch.  Both
    faces of a 3 mm wall carry charges 3 mm apart, which panels wider than that do not resolve
    (BENCHMARKS.md, "Surface boundary elements", the actuator); :class:`SurfaceSettings`
    ``h_sheet`` bounds the panels by it.  ``inf`` where no other sheet is within ``reach``
    (reference nodes, so the panels are the same in every frame).
    """
    from scipy.spatial import cKDTree

    n = len(p)
    X = p.nodes
    centre = X[:, 4]
    _, xs, xt = evaluate(X, np.full((n, 1), 0.5), np.full((n, 1), 0.5))
    normal = np.cross(xs[:, 0], xt[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    g = np.linspace(0.0, 1.0, _SAMPLES)
    S, T = np.meshgrid(g, g, indexing="ij")
    pts, _, _ = evaluate(X, np.broadcast_to(S.ravel(), (n, S.size)), np.broadcast_to(T.ravel(), (n, T.size)))
    owner = np.repeat(np.arange(n), S.size)
    pts = pts.reshape(-1, 3)
    tree = cKDTree(pts)
    nodes_tree = cKDTree(X.reshape(-1, 3))
    scale = np.ptp(X.reshape(-1, 3), axis=0).max()
    out = np.full(n, np.inf)
    for k, near in enumerate(tree.query_ball_point(centre, reach)):
        if not near:
            continue
        near = np.asarray(near)
        # patches that share a point with k (an edge or a corner) are the same sheet's neighbours
        touch = {i // 9 for t in nodes_tree.query_ball_point(X[k], 1e-9 * scale) for i in t}
        q = owner[near]
        keep = ~np.isin(q, np.fromiter(touch, dtype=np.int64)) & (np.abs(normal[q] @ normal[k]) >= _PARALLEL_COS)
        d = pts[near[keep]] - centre[k]
        along = np.abs(d @ normal[k])
        across = along >= _ACROSS_COS * np.linalg.norm(d, axis=1)
        if across.any():
            out[k] = float(along[across].min())
    return out


def _collapsed(nodes: np.ndarray) -> np.ndarray:
    """(n, 4) whether each edge of :data:`EDGES` is collapsed: its three nodes one point (to rounding)."""
    extent = np.ptp(nodes, axis=1).max(axis=1)  # (n,)
    out = np.empty((len(nodes), 4), dtype=bool)
    for e, run in enumerate(EDGE_NODES):
        x = nodes[:, list(run)]
        out[:, e] = np.linalg.norm(x - x[:, :1], axis=-1).max(axis=1) <= _COLLAPSED_TOL * extent
    return out


def _adjacency(nodes: np.ndarray, collapsed: np.ndarray | None = None, decimals: int = 9):
    """Neighbours across each edge and fold flags, from coinciding edge-midpoint nodes.

    A collapsed edge is left out: its middle node is its apex, which other triangles' apexes share
    without being across any edge from it (neighbour -1, no fold).
    """
    n = len(nodes)
    neighbour = -np.ones((n, 4), dtype=np.int64)
    fold = np.ones((n, 4), dtype=bool)
    if collapsed is None:
        collapsed = np.zeros((n, 4), dtype=bool)
    fold[collapsed] = False
    seen: dict = {}
    for p in range(n):
        for e, (_, _, a) in enumerate(EDGES):
            if not collapsed[p, e]:
                seen.setdefault(tuple(np.round(nodes[p, a], decimals)), []).append((p, e))
    # normals at edge midpoints (undefined at a collapsed edge's, which is never used)
    s = np.array([[0.5, 1.0, 0.5, 0.0]] * n)
    t = np.array([[0.0, 0.5, 1.0, 0.5]] * n)
    _, xs, xt = evaluate(nodes, s, t)
    nrm = np.cross(xs, xt)
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    for pairs in seen.values():
        if len(pairs) == 2:
            (p, e), (q, f) = pairs
            neighbour[p, e], neighbour[q, f] = q, p
            flat = float(nrm[p, e] @ nrm[q, f]) > FOLD_COS
            fold[p, e] = fold[q, f] = not flat
    return neighbour, fold


def _grid_nodes(corner_map, n: int) -> np.ndarray:
    """(n*n, 9, 3) nodes of an n x n split of the unit square mapped by ``corner_map(a, b) -> (..., 3)``."""
    out = []
    for j in range(n):
        for i in range(n):
            a = (i + NODES_1D)[None, :] / n + 0 * NODES_1D[:, None]  # (t, s)
            b = (j + NODES_1D)[:, None] / n + 0 * NODES_1D[None, :]
            out.append(corner_map(a, b).reshape(9, 3))
    return np.array(out)


def _face_frame(axis: int, sign: int):
    """(s axis, t axis) of a box face with outward normal ``sign`` e_axis (x_s x x_t outward)."""
    p, q = (axis + 1) % 3, (axis + 2) % 3
    return (p, q) if sign > 0 else (q, p)


def box_patches(lo, hi, n: int, project=None, eps_behind=1.0, eps_front=1.0, electrode: int | None = 0) -> Patches:
    """The surface of the box ``lo``..``hi`` (m), each face split into n x n patches, outward normals.

    ``project`` (x (..., 3) -> (..., 3)) moves the nodes (a cubed sphere);
    ``electrode``: every patch is that electrode (a conductor), or None.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    nodes = []
    for axis in range(3):
        for sign in (-1, 1):
            sa, ta = _face_frame(axis, sign)

            def fmap(a, b, axis=axis, sign=sign, sa=sa, ta=ta):
                x = np.empty(a.shape + (3,))
                x[..., axis] = hi[axis] if sign > 0 else lo[axis]
                x[..., sa] = lo[sa] + a * (hi[sa] - lo[sa])
                x[..., ta] = lo[ta] + b * (hi[ta] - lo[ta])
                return x if project is None else project(x)

            nodes.append(_grid_nodes(fmap, n))
    nodes = np.concatenate(nodes)
    m = len(nodes)
    elec = [[(electrode, 0.0, 1.0, 0.0, 1.0)] for _ in range(m)] if electrode is not None else []
    return Patches(nodes, np.full(m, float(eps_behind)), np.full(m, float(eps_front)), elec)


def sphere_patches(R: float, n: int, centre=(0.0, 0.0, 0.0), eps_behind=1.0, eps_front=1.0, electrode: int | None = 0) -> Patches:
    """An equiangular cubed sphere of radius ``R`` (m): 6 n^2 patches whose nodes lie on the sphere."""
    c = np.asarray(centre, float)

    def project(x):
        y = np.tan(np.pi / 4 * x)  # equiangular: equal angles per patch
        return c + R * y / np.linalg.norm(y, axis=-1, keepdims=True)

    return box_patches((-1, -1, -1), (1, 1, 1), n, project, eps_behind, eps_front, electrode)


def disc_patches(R: float, n: int, core: float = 0.5) -> Patches:
    """A zero-thickness disc of radius ``R`` (m) in the plane z = 0, normal +z, one conductor (electrode 0).

    Five macro patches (a centre square of half-side ``core R`` and four
    ring pieces blending its sides into the circle), each split n x n;
    every node lies on the exact disc and the rim's nodes on the circle.
    """
    a = core * R

    def centre(u, v):
        return np.stack([a * (2 * u - 1), a * (2 * v - 1), 0 * u], axis=-1)

    def ring(k):
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)

        def f(u, v):
            tau = 2 * v - 1
            th = np.pi / 4 * tau
            x = (1 - u) * a + u * R * np.cos(th)
            y = (1 - u) * a * tau + u * R * np.sin(th)
            return np.stack([c * x - s * y, s * x + c * y, 0 * u], axis=-1)

        return f

    nodes = np.concatenate([_grid_nodes(centre, n)] + [_grid_nodes(ring(k), n) for k in range(4)])
    m = len(nodes)
    return Patches(nodes, np.ones(m), np.ones(m), [[(0, 0.0, 1.0, 0.0, 1.0)] for _ in range(m)])


def plate_patches(rects, n: int = 1, eps_behind=1.0, eps_front=1.0) -> Patches:
    """Flat rectangles ``(x0, x1, y0, y1)`` (m) in the plane z = 0, normal +z, rectangle k electrode k."""
    nodes, elec = [], []
    for k, (x0, x1, y0, y1) in enumerate(rects):
        f = lambda u, v, x0=x0, x1=x1, y0=y0, y1=y1: np.stack([x0 + u * (x1 - x0), y0 + v * (y1 - y0), 0 * u], axis=-1)
        g = _grid_nodes(f, n)
        nodes.append(g)
        elec += [[(k, 0.0, 1.0, 0.0, 1.0)] for _ in range(len(g))]
    nodes = np.concatenate(nodes)
    m = len(nodes)
    return Patches(nodes, np.full(m, float(eps_behind)), np.full(m, float(eps_front)), elec)


def mechanics_patches(scene, mechanics) -> Patches:
    """One patch per boundary face of the mechanics' hex27 mesh, with the scene's electrodes.

    A scene with electrode rectangles (``scene.electrodes``: the built-in
    boxes) takes the box path below; a body whose electrodes are its mesh's
    ``electrode_<n>`` boundaries (a body from a mesh file, any hex27 or tet10
    body) takes :func:`body_patches`.

    Parameters
    ----------
    scene : :class:`cfsgen.config.Scene` (electrodes, ``material.eps_r``).
    mechanics : :class:`cfsgen.solvers.mechanics.Mechanics` of that scene
        (its mesh and the Q2 node coordinates ``field.X``).

    The patch's nodes are the face's 9 mechanics nodes (found by their
    reference coordinates), oriented so that x_s x x_t points out of the
    silicone (into the air outside, or into the chamber); behind is the
    silicone (``eps_r``), in front the air (1).  Electrode rectangles
    (``scene.electrode_placements()``, in reference coordinates) are clipped
    to each face and kept in its parameters, so they stretch with the body.
    """
    if not scene.electrodes:
        return body_patches(mechanics, float(scene.material.eps_r))
    mesh = mechanics.body.mesh
    if is_tetrahedral(mesh):
        raise ValueError("mechanics_patches: electrode rectangles are clipped to a hexahedral mesh's faces; a "
                         "tetrahedral body's electrodes are its mesh's electrode_<n> faces (scene.electrodes = [])")
    X = np.asarray(mechanics.field.X)
    lookup = {tuple(np.round(x, 9)): k for k, x in enumerate(X)}
    bf = mesh.boundary_facets()
    cells = mesh.f2t[0, bf]
    corners = mesh.p[:, mesh.facets[:, bf]]  # (3, 4, nf)
    centres = corners.mean(axis=1).T
    cell_c = mesh.p[:, mesh.t[:, cells]].mean(axis=1).T
    eps = float(scene.material.eps_r)
    places = scene.electrode_placements()
    nodes, index, elec = [], [], []
    for f in range(bf.size):
        c = corners[:, :, f]
        axis = int(np.argmin(np.ptp(c, axis=1)))
        sign = 1 if centres[f, axis] > cell_c[f, axis] else -1
        sa, ta = _face_frame(axis, sign)
        s_lo, s_hi = c[sa].min(), c[sa].max()
        t_lo, t_hi = c[ta].min(), c[ta].max()
        idx = np.empty(9, dtype=np.int64)
        for j, tt in enumerate(NODES_1D):
            for i, ss in enumerate(NODES_1D):
                x = np.empty(3)
                x[axis] = centres[f, axis]
                x[sa] = s_lo + ss * (s_hi - s_lo)
                x[ta] = t_lo + tt * (t_hi - t_lo)
                idx[3 * j + i] = lookup[tuple(np.round(x, 9))]
        index.append(idx)
        nodes.append(X[idx])
        rects = []
        for e, pl in enumerate(places):
            if pl.normal_axis != axis or pl.sign != sign or abs(pl.plane - centres[f, axis]) > 1e-9:
                continue
            rng = {pl.s_axis: pl.s, 2: pl.z}
            (a0, a1), (b0, b1) = rng[sa], rng[ta]
            u0, u1 = (max(a0, s_lo) - s_lo) / (s_hi - s_lo), (min(a1, s_hi) - s_lo) / (s_hi - s_lo)
            v0, v1 = (max(b0, t_lo) - t_lo) / (t_hi - t_lo), (min(b1, t_hi) - t_lo) / (t_hi - t_lo)
            if u1 - u0 > 1e-9 and v1 - v0 > 1e-9:
                rects.append((e, u0, u1, v0, v1))
        elec.append(rects)
    nodes = np.array(nodes)
    m = len(nodes)
    return Patches(nodes, np.full(m, eps), np.ones(m), elec, node_index=np.array(index))


def body_patches(mechanics, eps_r: float) -> Patches:
    """One patch per boundary face of any hex27 or tet10 body, its electrodes the mesh's ``electrode_<n>`` faces.

    Parameters
    ----------
    mechanics : :class:`cfsgen.solvers.mechanics.Mechanics` (its ``body``: the mesh and its named
        boundaries, facet indices; its ``field``: the quadratic field whose dofs are the nodes).
    eps_r : relative permittivity of the silicone.

    A tetrahedral body (skfem ``MeshTet`` or curved ``MeshTet2``: triangular facets) takes
    :func:`_tet_patches`: its 6-node faces collapsed into patches, oriented against each
    tetrahedron's fourth vertex; permittivities and electrodes as below.

    A face's 9 nodes are the quadratic field's dofs on it (4 corners, the 4
    edges' and the face's own), wherever they lie: on a curved body (mid-nodes
    on a circle) the patch is the curved face.  The patch is oriented so that
    x_s x x_t at its centre points away from its cell's centre node: out of
    the silicone, into the air outside or into a chamber (the silicone behind,
    ``eps_r``; air in front, 1).  Electrode ``electrode_<n>`` (1-based) is
    electrode n - 1 on each of its faces, the whole face: ``(n - 1, 0, 1, 0, 1)``.
    """
    body = mechanics.body
    mesh = body.mesh
    if is_tetrahedral(mesh):
        return _tet_patches(mechanics, eps_r)
    basis = mechanics.field.basis
    X = np.asarray(mechanics.field.X)
    bf = mesh.boundary_facets()
    corners = mesh.facets[:, bf]  # (4, nf): a cycle round each face
    nodal, facet, interior = basis.nodal_dofs[0], basis.facet_dofs[0], basis.interior_dofs[0]
    index = np.empty((bf.size, 9), dtype=np.int64)
    # patch node a = 3 j + i at (s_i, t_j): corners at (0,0) (1,0) (1,1) (0,1) <- the cycle c0 c1 c2 c3
    for a, k in zip((0, 2, 8, 6), range(4)):
        index[:, a] = nodal[corners[k]]
    index[:, [1, 5, 7, 3]] = side_nodes(mesh, basis, corners, ((0, 1), (1, 2), (2, 3), (3, 0)))
    index[:, 4] = facet[bf]
    nodes = X[index]
    # outward: the normal at the patch's centre against the direction from the cell's centre node
    _, xs, xt = evaluate(nodes, np.full((bf.size, 1), 0.5), np.full((bf.size, 1), 0.5))
    away = nodes[:, 4] - X[interior[mesh.f2t[0, bf]]]
    flip = np.einsum("nk,nk->n", np.cross(xs[:, 0], xt[:, 0]), away) < 0
    index[flip] = index[flip].reshape(-1, 3, 3).transpose(0, 2, 1).reshape(-1, 9)  # swap s and t
    nodes = X[index]
    m = bf.size
    return Patches(nodes, np.full(m, float(eps_r)), np.ones(m), _whole_face_electrodes(body, bf), node_index=index)


def _whole_face_electrodes(body, bf: np.ndarray) -> list:
    """Per boundary facet of ``bf``, its electrode rectangles: ``electrode_<n>`` (1-based) whole, ``(n - 1, 0, 1, 0, 1)``."""
    patch_of = {int(f): k for k, f in enumerate(bf)}
    elec: list = [[] for _ in range(bf.size)]
    for name in body.electrode_names:
        e = int(name.split("_")[1]) - 1
        for f in np.asarray(body.boundaries[name]):
            elec[patch_of[int(f)]].append((e, 0.0, 1.0, 0.0, 1.0))
    return elec


def _tet_patches(mechanics, eps_r: float) -> Patches:
    """:func:`body_patches` of a tetrahedral body: one collapsed patch (:mod:`.triangles`) per boundary triangle.

    A triangle's 6 nodes are the P2 field's dofs on it, its 3 vertices' and its 3 edges', in the local
    order A, B, C, AB, BC, CA; the patch's nodes are their :data:`.triangles.TRIANGLE_WEIGHTS`
    combination (``node_weights``), so on a curved body (``MeshTet2``, mid-nodes off the chords) the
    patch is the curved face, and a displacement of the dofs moves it exactly.  The triangle is turned
    over (:data:`.triangles.TRIANGLE_FLIP`) where x_s x x_t at its centroid points towards its
    tetrahedron's fourth vertex: every patch faces out of the silicone (``eps_r`` behind, air in front).
    """
    body = mechanics.body
    mesh = body.mesh
    basis = mechanics.field.basis
    X = np.asarray(mechanics.field.X)
    bf = mesh.boundary_facets()
    tri = mesh.facets[:, bf]  # (3, nf) vertex numbers
    nodal = basis.nodal_dofs[0]
    index = np.empty((bf.size, 6), dtype=np.int64)
    index[:, :3] = nodal[tri].T
    index[:, 3:] = side_nodes(mesh, basis, tri, ((0, 1), (1, 2), (2, 0)))
    # the tetrahedron's vertex off the face: its 4 vertices' sum less the face's 3
    opposite = mesh.t[:, mesh.f2t[0, bf]].sum(axis=0) - tri.sum(axis=0)
    # outward: the normal at the centroid (xi = eta = 1/3: s = 1/2, t = 1/3) against the direction from that vertex
    nodes = collapse(X[index])
    x, xs, xt = evaluate(nodes, np.full((bf.size, 1), 0.5), np.full((bf.size, 1), 1.0 / 3.0))
    away = x[:, 0] - X[nodal[opposite]]
    flip = np.einsum("nk,nk->n", np.cross(xs[:, 0], xt[:, 0]), away) < 0
    index[flip] = index[flip][:, list(TRIANGLE_FLIP)]
    nodes = collapse(X[index])
    m = bf.size
    return Patches(nodes, np.full(m, float(eps_r)), np.ones(m), _whole_face_electrodes(body, bf), node_index=index,
                   node_weights=TRIANGLE_WEIGHTS)


def triangle_patches(triangles: np.ndarray, eps_behind=1.0, eps_front=1.0, electrode: int | None = 0) -> Patches:
    """Patches of 6-node triangles ``triangles`` (n, 6, 3), m, local order A, B, C, AB, BC, CA (:mod:`.triangles`).

    Each is the collapsed patch of its triangle, its front the side of ``(B - A) x (C - A)``;
    ``electrode``: every patch is that electrode (a conductor), or None.
    """
    nodes = collapse(triangles)
    m = len(nodes)
    elec = [[(electrode, 0.0, 1.0, 0.0, 1.0)] for _ in range(m)] if electrode is not None else []
    return Patches(nodes, np.full(m, float(eps_behind)), np.full(m, float(eps_front)), elec)


def electrode_width(p: Patches) -> float:
    """The narrowest electrode's width, m, in the reference configuration: for each electrode (a
    union of whole patches) the shorter side of the rectangle of its area A and perimeter P,
    ``P / 4 - sqrt(P^2 / 16 - A)`` (exact for a rectangle, curved or not; a rounder shape, whose
    P^2 / 16 falls below A, a disc say, gets ``P / 4``).

    The level sizes of :class:`~cfsgen.solvers.bem.surface.SurfaceSettings` are in units of it,
    as they are of the narrowest rectangle's side on the built-in scenes, so a level means the
    same panels however many mesh faces an electrode spans.
    """
    gp, gw = _gauss(6)
    n_e = p.n_electrodes
    area, perimeter = np.zeros(n_e), np.zeros(n_e)
    for k, rects in enumerate(p.electrodes):
        for e, s0, s1, t0, t1 in rects:
            if (s0, s1, t0, t1) != (0.0, 1.0, 0.0, 1.0):
                raise ValueError("electrode_width: electrodes must be whole patches")
            s, t = np.meshgrid(gp, gp, indexing="ij")
            _, xs, xt = evaluate(p.nodes[k:k + 1], s.reshape(1, -1), t.reshape(1, -1))
            area[e] += float(np.linalg.norm(np.cross(xs[0], xt[0]), axis=-1) @ np.outer(gw, gw).ravel())
            for edge, (d, c, _) in enumerate(EDGES):
                q = p.neighbour[k, edge]
                if p.collapsed[k, edge] or (q >= 0 and any(r[0] == e for r in p.electrodes[q])):
                    continue  # a triangle's apex is no side; a side shared with the same electrode is inside it
                ss, tt = (np.full_like(gp, c), gp) if d == 0 else (gp, np.full_like(gp, c))
                _, xs, xt = evaluate(p.nodes[k:k + 1], ss[None], tt[None])
                perimeter[e] += float(np.linalg.norm((xt if d == 0 else xs)[0], axis=-1) @ gw)
    if not n_e:
        raise ValueError("electrode_width: the patches carry no electrode")
    q = perimeter / 4
    return float(np.min(q - np.sqrt(np.maximum(q * q - area, 0.0))))


def _gauss(q: int):
    """Gauss-Legendre points and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(q)
    return 0.5 * (x + 1), 0.5 * w
