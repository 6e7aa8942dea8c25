"""O-grid meshes of a circular cylinder: curved (isoparametric) 27-node hexahedra, with named boundaries.

The cross-section is a square core of half-width ``a = CORE_FRACTION * R``
and four curved blocks between the core's sides and the circle (an O-grid):
no cell degenerates at the axis, and every cell has the circle's curvature
only where it touches it.  Along the body the mesh is a tensor product with
axial lines through every electrode's z edges (``axis_nodes``).

Each cell's 27 nodes come from a smooth map of its block evaluated at the
cell's nodes in reference coordinates: the core is the straight tensor grid
(x_i, y_j); an outer block blends the core's side (a straight segment,
parametrised linearly) and the circle arc (parametrised linearly in angle)
along the radius, ``X = (1 - rho) c(alpha) + rho R e(theta(alpha))``, so that
the mantle nodes, mid-nodes included, lie on the circle and the arcs are
interpolated by the quadratic geometry of the cell (:class:`skfem.MeshHex2`).
The angular lines of an outer block are the rays through the core side's
nodes, which pass through every electrode's angular edges: each electrode is
an exact union of boundary facets.

Levels (:data:`ROUND_LEVELS`, our choice): cells per quarter of the circle
(the core has as many per side), cells from the core to the mantle, and the
target number of cells along the body (the arm's ``SOLID_LEVELS`` idea;
measured on the paper's three examples: docs/scenes.md, "Scene round_arm").
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skfem import ElementHex2, MeshHex2

from cfsgen.config import Discretisation, Scene
from cfsgen.solvers.mechanics.mesh import BodyMesh, axis_nodes

__all__ = ["CORE_FRACTION", "ROUND_LEVELS", "round_cells", "round_body_mesh", "quarter_angles"]

#: half-width of the square core over the radius (our choice: at 1/2 the outer blocks' cells are
#: 0.5 R deep on the axes and 0.29 R at 45 deg, and the core's cells of the same size as the blocks')
CORE_FRACTION = 0.5
#: (cells per quarter circle, cells from the core to the mantle, target cells along the body) per level
ROUND_LEVELS: tuple[tuple[int, int, int], ...] = ((3, 1, 10), (3, 1, 15), (3, 2, 15), (6, 2, 30), (6, 3, 40), (9, 4, 60))
_TOL = 1e-9  # m, coincident nodes
# The reference coordinates of skfem's 27 local nodes as its meshes number the corners (MeshHex().doflocs;
# its element's reference is their point reflection): cells mapped from these are oriented as the box
# meshes' cells are, and a mesh file of them as a file of the box meshes.
_REF = 1.0 - ElementHex2().doflocs


def round_cells(scene: Scene, disc: Discretisation | None = None) -> tuple[int, int, int]:
    """(cells per quarter circle, radial cells, target cells along the body) of ``disc``'s level.

    ``cells_xy`` overrides the quarter's cells (radial: a third of it, at least one) and ``cells_z``
    the axial target.
    """
    disc = disc or scene.discretisation
    nq, nr, nz = ROUND_LEVELS[disc.level]
    if disc.cells_xy is not None:
        nq, nr, nz = disc.cells_xy, max(1, disc.cells_xy // 3), 10 * disc.cells_xy
    return nq, nr, disc.cells_z or nz


def _split(breaks: np.ndarray, n: int) -> np.ndarray:
    """Nodes through the sorted ``breaks`` with ``n`` cells in all (at least one per piece),
    shared out in proportion to the pieces' lengths (largest remainders)."""
    b = np.sort(breaks)
    b = b[np.concatenate([[True], np.diff(b) > 1e-9])]  # breaks of two quarters meet to rounding
    lengths = np.diff(b)
    if n < lengths.size:
        raise ValueError(f"{n} cells cannot pass through {b.size} angular breaks; use at least {lengths.size}")
    share = lengths / lengths.sum() * n
    count = np.maximum(1, np.floor(share).astype(int))
    while count.sum() < n:
        count[np.argmax(share - count)] += 1
    while count.sum() > n:
        over = np.where(count > 1, count - share, -np.inf)
        count[np.argmax(over)] -= 1
    return np.concatenate([b[:1]] + [np.linspace(a, c, k + 1)[1:] for a, c, k in zip(b[:-1], b[1:], count)])


def quarter_angles(scene: Scene, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Angular nodes (rad, in [-pi/4, pi/4]) of the x-facing and y-facing quarters, n cells each.

    The quarters facing +x and -x share the core's y lines, those facing +y and -y its x lines; the
    nodes pass through the angular edges of every electrode (mapped into its quarter).
    """
    cyl = scene.geometry.cylinder
    q = np.pi / 4
    breaks = {0: [-q, q], 1: [-q, q]}  # 0: lines y = a tan(psi) (quarters +-x), 1: x = a tan(psi) (quarters +-y)
    for e in cyl.electrodes:
        half = 0.5 * e.width / cyl.radius
        for th in (np.deg2rad(e.angle_deg) - half, np.deg2rad(e.angle_deg) + half):
            th = (th + q) % (2 * np.pi) - q  # in [-pi/4, 7 pi/4)
            quarter = min(3, int((th + q) // (np.pi / 2)))  # 0: +x, 1: +y, 2: -x, 3: -y
            psi = th - quarter * np.pi / 2  # the ray's angle in its quarter, [-pi/4, pi/4)
            # where the ray meets the core: +x: y = a tan psi; +y: x = -a tan psi; -x: y = -a tan psi; -y: x = a tan psi
            breaks[quarter % 2].append((1, -1, -1, 1)[quarter] * psi)
    return _split(np.array(breaks[0]), n), _split(np.array(breaks[1]), n)


def _core_nodes(psi: np.ndarray, a: float) -> np.ndarray:
    """Core coordinates a tan(psi), the ends exactly -a and a."""
    t = a * np.tan(psi)
    t[0], t[-1] = -a, a
    return t


def _cells_of(ref: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n_cells, 27) parameters lo + ref (hi - lo) of one axis."""
    return lo[:, None] + ref[None, :] * (hi - lo)[:, None]


def _outer_block(side: np.ndarray, R: float, rho: np.ndarray, z: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The (n_cells, 27, 3) node coordinates of the block between the core side ``side`` ((n+1, 2)
    points in order) and the circle, radial parameters ``rho`` in [0, 1], axial nodes ``z``."""
    theta = np.unwrap(np.arctan2(side[:, 1], side[:, 0]))

    def nodes(ia: int, ir: int) -> np.ndarray:
        al, be = ref[:, ia], ref[:, ir]  # reference coordinates along the side and along the radius
        c = side[:-1, None, :] + al[None, :, None] * (side[1:] - side[:-1])[:, None, :]  # (n, 27, 2)
        th = _cells_of(al, theta[:-1], theta[1:])  # (n, 27)
        e = R * np.stack([np.cos(th), np.sin(th)], axis=-1)
        r = _cells_of(be, rho[:-1], rho[1:])  # (m, 27)
        xy = (1 - r)[None, :, :, None] * c[:, None] + r[None, :, :, None] * e[:, None]  # (n, m, 27, 2)
        zz = _cells_of(ref[:, 2], z[:-1], z[1:])  # (nz, 27)
        shape = (xy.shape[0], xy.shape[1], zz.shape[0], 27)
        out = np.empty(shape + (3,))
        out[..., :2] = xy[:, :, None]
        out[..., 2] = zz[None, None]
        return out.reshape(-1, 27, 3)

    P = nodes(0, 1)
    if _orientation(P) < 0:  # the side runs the other way round: swap the reference axes
        P = nodes(1, 0)
    return P


def _orientation(P: np.ndarray) -> float:
    """Sign of the Jacobian of the first cell's map from :data:`_REF`."""
    ref = _REF
    i0 = int(np.argmin(np.abs(ref - [0, 0, 0]).sum(1)))
    ix, iy, iz = (int(np.argmin(np.abs(ref - d).sum(1))) for d in ([1, 0, 0], [0, 1, 0], [0, 0, 1]))
    p = P[0]
    return float(np.linalg.det(np.stack([p[ix] - p[i0], p[iy] - p[i0], p[iz] - p[i0]], axis=1)))


def round_body_mesh(scene: Scene, disc: Discretisation | None = None) -> BodyMesh:
    """The O-grid mesh of ``scene``'s cylinder (``geometry.cylinder``), curved 27-node hexahedra.

    Boundaries: ``clamp`` and ``tip`` (the end faces named by ``geometry.clamp`` / ``tip``),
    ``outer`` (the mantle and both ends, as on the box meshes) and ``electrode_<n>`` (the mantle
    facets of each electrode, an exact union).
    """
    g = scene.geometry
    cyl = g.cylinder
    if cyl is None:
        raise ValueError(f"scene {scene.name!r} has no geometry.cylinder")
    R = cyl.radius
    a = CORE_FRACTION * R
    nq, nr, nz = round_cells(scene, disc)
    psi_y, psi_x = quarter_angles(scene, nq)
    ys, xs = _core_nodes(psi_y, a), _core_nodes(psi_x, a)
    z0, z1 = g.body.lo[2], g.body.hi[2]
    zb = [z0, z1] + [v for e in cyl.electrodes for v in e.z]
    z = axis_nodes(zb, (z1 - z0) / nz)
    rho = np.linspace(0.0, 1.0, nr + 1)
    ref = _REF  # (27, 3) skfem's local nodes in [0, 1]^3
    # the core: a straight tensor grid
    X = _cells_of(ref[:, 0], xs[:-1], xs[1:])  # (nx, 27)
    Y = _cells_of(ref[:, 1], ys[:-1], ys[1:])
    Z = _cells_of(ref[:, 2], z[:-1], z[1:])
    core = np.empty((X.shape[0], Y.shape[0], Z.shape[0], 27, 3))
    core[..., 0] = X[:, None, None]
    core[..., 1] = Y[None, :, None]
    core[..., 2] = Z[None, None]
    blocks = [core.reshape(-1, 27, 3)]
    # the four outer blocks, counter-clockwise sides of the core
    sides = (np.stack([np.full_like(ys, a), ys], 1), np.stack([xs[::-1], np.full_like(xs, a)], 1),
             np.stack([np.full_like(ys, -a), ys[::-1]], 1), np.stack([xs, np.full_like(xs, -a)], 1))
    blocks += [_outer_block(s, R, rho, z, ref) for s in sides]
    P = np.concatenate(blocks).reshape(-1, 3)
    # one node per place: the cells compute shared nodes each from their own block
    pairs = cKDTree(P).query_pairs(_TOL, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P), len(P)))
    n, label = connected_components(graph, directed=False)
    first = np.full(n, len(P))
    np.minimum.at(first, label, np.arange(len(P)))
    mesh = MeshHex2(np.ascontiguousarray(P[first].T), np.ascontiguousarray(label.reshape(-1, 27).T.astype(np.int32)))
    return BodyMesh(mesh=mesh, boundaries=_round_boundaries(mesh, scene))


def _round_boundaries(mesh: MeshHex2, scene: Scene) -> dict[str, np.ndarray]:
    g, cyl = scene.geometry, scene.geometry.cylinder
    bf = mesh.boundary_facets()
    corners = mesh.p[:, mesh.facets[:, bf]]  # (3, 4, nb)
    mid = corners.mean(axis=1)
    z_of = {"z-": g.body.lo[2], "z+": g.body.hi[2]}
    out = {"clamp": bf[np.all(np.abs(corners[2] - z_of[g.clamp]) < _TOL, axis=0)],
           "tip": bf[np.all(np.abs(corners[2] - z_of[g.tip]) < _TOL, axis=0)], "outer": bf}
    mantle = np.all(np.abs(np.hypot(corners[0], corners[1]) - cyl.radius) < _TOL, axis=0)
    angle = np.arctan2(mid[1], mid[0])
    for n, e in enumerate(cyl.electrodes, start=1):
        off = np.abs((angle - np.deg2rad(e.angle_deg) + np.pi) % (2 * np.pi) - np.pi)
        sel = mantle & (off < 0.5 * e.width / cyl.radius) & (mid[2] > e.z[0]) & (mid[2] < e.z[1])
        out[f"electrode_{n}"] = bf[sel]
    return out
