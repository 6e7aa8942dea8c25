"""A body from a gmsh mesh file: 27-node hexahedra or 10-node tetrahedra and named physical groups, checked before any work.

:func:`read_mesh_file` reads a gmsh MSH 4.1 file (with meshio) in a stated
length unit and returns the :class:`~cfsgen.solvers.mechanics.mesh.BodyMesh`
the mechanics takes: straight-sided hexahedra (the 19 higher-order nodes where
the trilinear map of the corners puts them) as an skfem :class:`~skfem.MeshHex`
of their corners (trilinear geometry, as the built-in box meshes, bit for bit),
a file with curved hexahedra as an :class:`~skfem.MeshHex2` of all 27 nodes
(the quadratic isoparametric geometry of every cell; the solvers put quadratic
fields on either); 10-node tetrahedra likewise, as an skfem
:class:`~skfem.MeshTet` of their corners (straight-sided) or a
:class:`~skfem.MeshTet2` of all 10 nodes (curved), their surface groups
triangles; and the facet sets of the file's
surface groups under the names the built-in meshes use (``clamp``, ``tip``,
``outer``, ``chamber``, ``electrode_<n>``).  :func:`scene_body_mesh` adds the
checks against the scene (its layers' electrodes, its bounding box).
:func:`write_mesh_file` writes a body mesh in the same form, as hexahedra of
27 nodes or tetrahedra of 10 with their physical groups (the built-in arm as
a file, say, or split into tetrahedra by :func:`~cfsgen.solvers.mechanics.mesh.tetrahedral_body`).

Physical groups (docs/meshes.md): ``body`` (volume), ``clamp`` and ``tip``
(surfaces), ``electrode_1`` .. ``electrode_N`` (surfaces, numbered without
gaps) and an optional ``chamber`` (a closed inner surface).  Every problem
found is a :class:`MeshFileError` (a :class:`~cfsgen.config.ConfigError`:
the commands report it as bad input, exit status 2) naming the file and the
problem; reading the file does no other work and writes nothing.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from skfem import ElementHex2, ElementTetP2, MeshHex, MeshHex2, MeshTet, MeshTet2
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTet

from cfsgen.solvers.core.fem import is_curved, is_tetrahedral, side_nodes

from cfsgen.config import ConfigError, Scene
from cfsgen.io import atomic_path
from cfsgen.solvers.mechanics.mesh import BodyMesh

__all__ = ["MeshFileError", "UNIT_SCALE", "GROUPS", "read_mesh_file", "scene_body_mesh", "write_mesh_file"]

#: metres per unit of a mesh file's coordinates
UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
#: the physical groups a mesh file needs (name: dimension); electrode_<n> (2) and chamber (2) besides
GROUPS = {"body": 3, "clamp": 2, "tip": 2}
_ELECTRODE = re.compile(r"^electrode_(\d+)$")

# Reference coordinates (in [0, 1]^3) of the 27 nodes of a hexahedron in meshio's
# order (the VTK triquadratic hexahedron; meshio converts gmsh's order on reading
# and writing): 8 corners, 12 edge midpoints, 6 face centres, the centre.
_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
_FACES = ((0, 4, 7, 3), (1, 2, 6, 5), (0, 1, 5, 4), (3, 2, 6, 7), (0, 1, 2, 3), (4, 5, 6, 7))
HEX27_REFERENCE = np.vstack([_CORNERS, [_CORNERS[list(e)].mean(0) for e in _EDGES],
                             [_CORNERS[list(f)].mean(0) for f in _FACES], [[0.5, 0.5, 0.5]]])
# the trilinear shape functions of the corners at those points, (27, 8)
_S = np.prod(np.where(_CORNERS[None] == 1, HEX27_REFERENCE[:, None], 1 - HEX27_REFERENCE[:, None]), axis=2)
# skfem's corner order: skfem corner i is meshio corner _TO_SKFEM[i]
_TO_SKFEM = np.array([int(np.nonzero((_CORNERS == d).all(axis=1))[0][0]) for d in MeshHex().doflocs.T])
# skfem's 27 local nodes (ElementHex2): skfem node j is meshio node _TO_SKFEM27[j], and back.  skfem's
# element reference is the point reflection x -> 1 - x of the corner order of its meshes (MeshHex().doflocs,
# which _TO_SKFEM follows); the same reflection for all 27 nodes keeps the corners as _TO_SKFEM numbers them.
_TO_SKFEM27 = np.array([int(np.nonzero((HEX27_REFERENCE == 1 - d).all(axis=1))[0][0]) for d in ElementHex2().doflocs])
assert np.array_equal(_TO_SKFEM27[:8], _TO_SKFEM)
_FROM_SKFEM27 = np.argsort(_TO_SKFEM27)


def _lagrange2(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and derivatives of the 1-D quadratic Lagrange polynomials of the nodes 0, 1/2, 1 at ``x``, (n, 3)."""
    v = np.stack([2 * (x - 0.5) * (x - 1), 4 * x * (1 - x), 2 * x * (x - 0.5)], axis=-1)
    d = np.stack([4 * x - 3, 4 - 8 * x, 4 * x - 1], axis=-1)
    return v, d


def _quadratic_gradients(points: np.ndarray) -> np.ndarray:
    """(n_points, 27, 3) reference gradients of the 27 quadratic shape functions (meshio's order) at ``points``."""
    idx = np.rint(2 * HEX27_REFERENCE).astype(int)  # which of 0, 1/2, 1 along each axis
    v, d = zip(*(_lagrange2(points[:, k]) for k in range(3)))
    out = np.empty((points.shape[0], 27, 3))
    for k in range(3):
        out[:, :, k] = np.prod([(d if j == k else v)[j][:, idx[:, j]] for j in range(3)], axis=0)
    return out


# where a cell's Jacobian is checked: its 27 nodes and the 3 x 3 x 3 Gauss points
_G = 0.5 + 0.5 * np.sqrt(0.6) * np.array([-1.0, 0.0, 1.0])
_CHECK_POINTS = np.vstack([HEX27_REFERENCE, np.stack(np.meshgrid(_G, _G, _G, indexing="ij"), -1).reshape(-1, 3)])
_DQ = _quadratic_gradients(_CHECK_POINTS)

# 10-node tetrahedra: meshio's order (the VTK quadratic tetrahedron; meshio converts gmsh's, whose last two
# edge nodes are the other way round) is skfem's ElementTetP2 order: 4 corners, then the midpoints of the
# edges (0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3).
_TET_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))
TET10_REFERENCE = np.vstack([np.eye(4, 3, -1), [np.eye(4, 3, -1)[list(e)].mean(0) for e in _TET_EDGES]])
assert np.allclose(TET10_REFERENCE, ElementTetP2().doflocs)


def _tet_gradients(points: np.ndarray) -> np.ndarray:
    """(n_points, 10, 3) reference gradients of the 10 quadratic shape functions (meshio's order) at ``points``:
    N_i = L_i (2 L_i - 1) at the corners and 4 L_i L_j at the edges, barycentric L = (1 - x - y - z, x, y, z)."""
    L = np.column_stack([1 - points.sum(axis=1), points])  # (n, 4)
    dL = np.vstack([-np.ones(3), np.eye(3)])  # (4, 3)
    out = np.empty((points.shape[0], 10, 3))
    for i in range(4):
        out[:, i] = (4 * L[:, i] - 1)[:, None] * dL[i]
    for k, (i, j) in enumerate(_TET_EDGES):
        out[:, 4 + k] = 4 * (L[:, i, None] * dL[j] + L[:, j, None] * dL[i])
    return out


# where a tetrahedron's Jacobian is checked: its 10 nodes and the points of the degree-5 rule
_TET_CHECK_POINTS = np.vstack([TET10_REFERENCE, get_quadrature(RefTet, 5)[0].T])
_TET_DQ = _tet_gradients(_TET_CHECK_POINTS)
_TET_AFFINE = np.column_stack([1 - TET10_REFERENCE.sum(axis=1), TET10_REFERENCE])  # (10, 4) corner weights of the nodes


class _Kind:
    """What the checks need of one element kind: its meshio names, corners, nodes and Jacobian data."""

    def __init__(self, name, plural, corners, gradients, straight_map, face_types, face_word):
        self.name, self.plural, self.corners, self.gradients, self.straight_map = name, plural, corners, gradients, straight_map
        self.face_types, self.face_word = face_types, face_word


_HEX = _Kind("hexahedron", "hexahedra", 8, _DQ, _S, {"quad": 4, "quad9": 9}, "quadrilaterals")
_TET = _Kind("tetrahedron", "tetrahedra", 4, _TET_DQ, _TET_AFFINE, {"triangle": 3, "triangle6": 6}, "triangles")
_KINDS = {"hexahedron27": _HEX, "tetra10": _TET}
_LINEAR_HINT = ("in gmsh, mesh with second-order elements, complete: `gmsh -3 -order 2` with "
                "Mesh.SecondOrderIncomplete = 0, or in a .geo file `Mesh.ElementOrder = 2; "
                "Mesh.SecondOrderIncomplete = 0;`")
_REFUSED_VOLUMES = {
    "hexahedron": "its hexahedra are linear (8 nodes); cfsgen needs 27-node hexahedra: " + _LINEAR_HINT,
    "hexahedron20": "its hexahedra have 20 nodes (incomplete second order); cfsgen needs 27-node hexahedra: " + _LINEAR_HINT,
    "tetra": "its tetrahedra are linear (4 nodes); cfsgen needs 10-node tetrahedra: " + _LINEAR_HINT,
}
_REL_TOL = 1e-6  # geometric tolerance relative to an element's size (node positions, Jacobians, coincident faces)


class MeshFileError(ConfigError):
    """A mesh file cannot be used; the message names the file and the problem."""


def read_mesh_file(path: str | Path, unit: str) -> BodyMesh:
    """The body mesh of the gmsh MSH 4.1 file ``path``, coordinates in ``unit`` ("m" or "mm").

    Raises :class:`MeshFileError` for every problem the module docstring
    lists: an unreadable file or another format version, a missing or empty
    group, a group of the wrong dimension, elements that are not 27-node
    hexahedra or 10-node tetrahedra (or a mix of both), inverted or
    degenerate elements, a surface group with faces that are not faces of
    the body's elements or not on its boundary,
    overlapping electrodes, electrodes not numbered 1..N, a boundary that is
    not closed, a chamber that is not a closed surface.
    """
    path = Path(path)

    def bad(msg: str) -> MeshFileError:
        return MeshFileError(f"mesh file {path}: {msg}")

    if unit not in UNIT_SCALE:
        raise bad(f"unit {unit!r}: the length unit of its coordinates must be given, 'm' or 'mm'")
    m = _read(path, bad)
    groups = _groups(m, bad)
    cells, kind = _volume_cells(m, groups["body"], bad)
    X = np.asarray(m.points, dtype=float)[:, :3]
    corners, curved = _check_elements(X, cells, kind, bad, unit)
    used, t = np.unique(corners, return_inverse=True)
    t = t.reshape(corners.shape)
    if curved:
        mesh = _curved_mesh(UNIT_SCALE[unit] * X, cells, kind, bad)
    elif kind is _TET:
        mesh = MeshTet(np.ascontiguousarray(UNIT_SCALE[unit] * X[used].T), np.ascontiguousarray(t.T, dtype=np.int32))
    else:
        mesh = MeshHex(np.ascontiguousarray(UNIT_SCALE[unit] * X[used].T), np.ascontiguousarray(t[:, _TO_SKFEM].T, dtype=np.int32))
    local = np.full(X.shape[0], -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    boundary = mesh.boundary_facets()
    _check_closed(mesh, boundary, bad, unit)
    facet_of = {tuple(f): i for i, f in enumerate(np.sort(mesh.facets, axis=0).T)}
    on_boundary = np.zeros(mesh.facets.shape[1], dtype=bool)
    on_boundary[boundary] = True
    out: dict[str, np.ndarray] = {}
    for name, blocks in groups.items():
        if name == "body":
            continue
        facets = _surface_facets(m, name, blocks, local, facet_of, kind, bad)
        inside = np.count_nonzero(~on_boundary[facets])
        if inside:
            what = "electrode group" if name.startswith("electrode_") else "group"
            raise bad(f"{what} {name!r} is not on the body's boundary: {inside} of its {facets.size} faces lie inside the body")
        out[name] = facets
    _check_disjoint(out, bad)
    if "chamber" in out:
        _check_closed_surface(mesh, out["chamber"], bad)
    out["outer"] = np.setdiff1d(boundary, out.get("chamber", np.empty(0, dtype=boundary.dtype)))
    order = ["clamp", "tip", "outer"] + (["chamber"] if "chamber" in out else []) + _electrode_names(out)
    return BodyMesh(mesh=mesh, boundaries={k: out[k] for k in order})


def scene_body_mesh(scene: Scene) -> BodyMesh:
    """The body mesh of ``scene``'s ``geometry.mesh`` file, checked against the scene.

    Besides :func:`read_mesh_file`'s checks: every electrode a layer names
    is a group of the file, ``geometry.body`` is the mesh's bounding box, and
    a scene with the ``inflation`` family has a ``chamber`` group.
    """
    spec = scene.geometry.mesh
    if spec is None:
        raise ValueError(f"scene {scene.name!r} names no mesh file (geometry.mesh)")
    body = read_mesh_file(spec.path, spec.unit)
    if "inflation" in scene.families and "chamber" not in body.boundaries:
        raise MeshFileError(f"mesh file {spec.path}: the scene's families include 'inflation', and the file has no "
                            "'chamber' group (the closed inner surface to pressurise)")
    n = len(body.electrode_names)
    for k, layer in enumerate(scene.layers):
        missing = [e for e in layer if e > n]
        if missing:
            have = f"electrode_1 .. electrode_{n}" if n else "no electrode groups"
            raise MeshFileError(f"mesh file {spec.path}: layers[{k}] names electrode {missing[0]}, "
                                f"and the file has {have}")
    p = body.mesh.p
    lo, hi = p.min(axis=1), p.max(axis=1)
    box = scene.geometry.body
    tol = _REL_TOL * float(np.max(hi - lo))
    if np.max(np.abs(lo - box.lo)) > tol or np.max(np.abs(hi - box.hi)) > tol:
        s = 1 / UNIT_SCALE[spec.unit]

        def fmt(v):
            return "(" + ", ".join(f"{s * x:.6g}" for x in v) + ")"

        raise MeshFileError(f"mesh file {spec.path}: its bounding box is {fmt(lo)} .. {fmt(hi)} {spec.unit}, "
                            f"geometry.body is {fmt(box.lo)} .. {fmt(box.hi)} {spec.unit}: set geometry.body "
                            "to the mesh's bounding box")
    return body


def write_mesh_file(body: BodyMesh, path: str | Path, unit: str = "m", groups: dict[str, np.ndarray] | None = None) -> None:
    """Write ``body`` as a gmsh MSH 4.1 file of 27-node hexahedra (10-node tetrahedra on a tetrahedral
    mesh, their surface groups 6-node triangles), coordinates in ``unit``.

    The higher-order nodes are placed by the trilinear map of each cell's
    corners on a :class:`~skfem.MeshHex`, and are the mesh's own nodes on a
    curved :class:`~skfem.MeshHex2` (the geometry the mechanics uses either
    way).  Physical groups: ``body``
    (every cell) and one quadrilateral (9-node) surface group per entry of
    ``groups`` (facet indices of ``body.mesh``; default: ``clamp``, ``tip``,
    ``chamber`` if any and the electrodes of ``body.boundaries``).  Nodes
    keep their numbers: the corners first, in ``body.mesh.p``'s order, so that
    :func:`read_mesh_file` gives ``body.mesh`` back.
    """
    import meshio

    mesh = body.mesh
    if groups is None:
        names = ["clamp", "tip"] + (["chamber"] if "chamber" in body.boundaries else []) + body.electrode_names
        groups = {k: body.boundaries[k] for k in names}
    if is_tetrahedral(mesh):
        points, cells, faces = _tetra10_cells(mesh, groups, unit)
    else:
        points, cells, faces = _hexahedron27_cells(mesh, groups, unit)
    physical, entity = [np.ones(len(cells[0].data), dtype=int)], [np.ones(len(cells[0].data), dtype=int)]
    field_data = {"body": np.array([1, 3])}
    dim_tags = np.zeros((points.shape[0], 2), dtype=int)
    dim_tags[:] = (3, 1)
    for tag, (name, (kind, nodes, owned)) in enumerate(faces.items(), start=2):
        cells.append(meshio.CellBlock(kind, nodes))
        physical.append(np.full(len(nodes), tag))
        entity.append(np.full(len(nodes), tag))
        field_data[name] = np.array([tag, 2])
        dim_tags[owned] = (2, tag)  # each group's entity owns its faces' nodes that no other group's faces hold
    lost = [name for name, (tag, _) in field_data.items() if tag > 1 and not np.any(np.all(dim_tags == (2, tag), axis=1))]
    if lost:  # meshio gives an entity one physical group, and an entity lives on its own nodes
        raise ValueError(f"write_mesh_file: groups {lost} have no node that no other group's faces hold (a quadrilateral's "
                         "centre, a triangle's edge node), which a gmsh file needs to give each group its own entity; "
                         "such files are not written")
    out = meshio.Mesh(points, cells, point_data={"gmsh:dim_tags": dim_tags},
                      cell_data={"gmsh:physical": physical, "gmsh:geometrical": entity}, field_data=field_data)
    with atomic_path(Path(path), suffix=".msh") as tmp:  # never a half-written mesh where a finished one is expected
        meshio.write(str(tmp), out, file_format="gmsh", binary=False)


def _tetra10_cells(mesh: MeshTet, groups: dict[str, np.ndarray], unit: str):
    """Points, the tetra10 block and each group's (triangle6, nodes, nodes it owns) of a tetrahedral mesh.

    The nodes are the quadratic field's dofs (skfem numbers the corners first, in ``mesh.p``'s
    order, then one node per edge): the edges' midpoints on a :class:`~skfem.MeshTet`, the mesh's
    own nodes on a curved :class:`~skfem.MeshTet2`."""
    import meshio
    from skfem import Basis

    basis = Basis(mesh, ElementTetP2(), intorder=1)
    points = (mesh.doflocs if is_curved(mesh) else basis.doflocs).T / UNIT_SCALE[unit]
    tetra10 = basis.element_dofs.T.astype(np.int64)  # skfem's local order is meshio's
    faces = {}
    for name, facets in groups.items():
        c = mesh.facets[:, np.asarray(facets)].astype(np.int64)  # (3, n) corners
        # meshio's triangle6: corners, then the sides (0, 1), (1, 2), (2, 0)
        faces[name] = ("triangle6", np.column_stack([c.T, side_nodes(mesh, basis, c, ((0, 1), (1, 2), (2, 0)))]), None)
    _own_edge_nodes(faces, mesh.p.shape[1])
    return points, [meshio.CellBlock("tetra10", tetra10)], faces


def _own_edge_nodes(faces: dict, n_corners: int) -> None:
    """Give each group the edge nodes of its faces that no other group's faces hold (a split
    quadrilateral's diagonal, say), in place.  Only edge nodes: the writer numbers nodes entity by
    entity, and corners kept in the body's entity keep their order, so the file reads back as the
    same mesh."""
    count = np.bincount(np.concatenate([np.unique(f[1]) for f in faces.values()]))
    for name, (kind, nodes, _) in faces.items():
        mine = np.unique(nodes[:, 3:])
        faces[name] = (kind, nodes, mine[(count[mine] == 1) & (mine >= n_corners)])


def _hexahedron27_cells(mesh: MeshHex, groups: dict[str, np.ndarray], unit: str):
    """Points, the hexahedron27 block and each group's (quad9, nodes, nodes it owns) of a hexahedral mesh."""
    import meshio

    nc = mesh.t.shape[1]
    if is_curved(mesh):  # every node is the mesh's own: the field's dofs, corners first
        points = mesh.doflocs.T / UNIT_SCALE[unit]
        hex27 = mesh.dofs.element_dofs.T[:, _FROM_SKFEM27].astype(np.int64)
        corners = hex27[:, :8]
    else:
        X = mesh.p.T / UNIT_SCALE[unit]
        corners = np.empty((nc, 8), dtype=np.int64)
        corners[:, _TO_SKFEM] = mesh.t.T
        # higher-order nodes: one per edge, face and cell of the mesh, shared between cells
        edge_keys = np.sort(corners[:, np.array(_EDGES)], axis=2).reshape(-1, 2)
        face_keys = np.sort(corners[:, np.array(_FACES)], axis=2).reshape(-1, 4)
        ue, ie = np.unique(edge_keys, axis=0, return_inverse=True)
        uf, if_ = np.unique(face_keys, axis=0, return_inverse=True)
        n0, ne, nf = X.shape[0], ue.shape[0], uf.shape[0]
        points = np.vstack([X, X[ue].mean(axis=1), X[uf].mean(axis=1), X[corners].mean(axis=1)])
        hex27 = np.hstack([corners, n0 + ie.reshape(nc, 12), n0 + ne + if_.reshape(nc, 6),
                           (n0 + ne + nf + np.arange(nc))[:, None]])
    # the node of each edge (its two corners) and face (its four corners), sorted keys
    edge_index = dict(zip(map(tuple, np.sort(corners[:, np.array(_EDGES)], axis=2).reshape(-1, 2)), hex27[:, 8:20].ravel()))
    face_index = dict(zip(map(tuple, np.sort(corners[:, np.array(_FACES)], axis=2).reshape(-1, 4)), hex27[:, 20:26].ravel()))
    # a face's nodes in the quad9 order: its corners as a cell face lists them, edge midpoints, centre
    f_corners = np.sort(mesh.facets, axis=0).T
    faces = {}
    for name, facets in groups.items():
        quads = []
        for f in np.asarray(facets):
            c = _cycle(mesh.facets[:, f])
            mids = [edge_index[tuple(sorted((c[a], c[(a + 1) % 4])))] for a in range(4)]
            quads.append(list(c) + mids + [face_index[tuple(f_corners[f])]])
        quads = np.array(quads, dtype=np.int64).reshape(-1, 9)
        faces[name] = ("quad9", quads, quads[:, 8])  # each group's entity owns its faces' centre nodes
    return points, [meshio.CellBlock("hexahedron27", hex27)], faces


# ---------------------------------------------------------------------------- reading
def _read(path: Path, bad):
    """The meshio mesh of ``path``, after checking that it is a gmsh file of format 4.1."""
    import meshio

    if not path.exists():
        raise bad("it does not exist")
    if not path.is_file():
        raise bad("it is not a file")
    with open(path, "rb") as f:
        head = f.read(64).split()
    if len(head) < 2 or head[0] != b"$MeshFormat":
        raise bad("it is not a gmsh mesh file (no $MeshFormat header)")
    version = head[1].decode(errors="replace")
    if version != "4.1":
        raise bad(f"its format version is {version}, cfsgen reads 4.1 (gmsh: Mesh.MshFileVersion = 4.1, or -format msh41)")
    try:
        return meshio.read(str(path), file_format="gmsh")
    except Exception as err:  # meshio raises many kinds on a damaged file
        raise bad(f"it cannot be read as a gmsh MSH 4.1 file ({type(err).__name__}: {err})") from None


def _groups(m, bad) -> dict[str, list[int]]:
    """Each physical group's cell blocks that hold its elements: ``{name: [block, ...]}``, checked."""
    names = dict(m.field_data or {})
    for name, dim in GROUPS.items():
        if name not in names:
            have = ", ".join(sorted(names)) or "none"
            raise bad(f"it has no physical group {name!r} (the {'volume' if dim == 3 else 'surface'} group; "
                      f"its groups: {have})")
    numbers = sorted(int(_ELECTRODE.match(k).group(1)) for k in names if _ELECTRODE.match(k))
    if numbers != list(range(1, len(numbers) + 1)):
        gap = next(n for n in range(1, len(numbers) + 2) if n not in numbers)
        raise bad(f"electrode groups must be numbered electrode_1 .. electrode_N without gaps; electrode_{gap} "
                  f"is missing (the file has electrode_{', electrode_'.join(map(str, numbers))})")
    out = {}
    wanted = [*GROUPS, *(f"electrode_{n}" for n in numbers), *(["chamber"] if "chamber" in names else [])]
    sets = m.cell_sets or {}
    for name in wanted:
        dim = int(np.asarray(names[name]).ravel()[1])
        need = GROUPS.get(name, 2)
        if dim != need:
            raise bad(f"physical group {name!r} has dimension {dim}; it must be a {'volume (3)' if need == 3 else 'surface (2)'}")
        blocks = [b for b, idx in enumerate(sets.get(name, [])) if idx is not None and len(idx)]
        if not blocks:
            raise bad(f"physical group {name!r} is empty (it has no elements)")
        out[name] = blocks
    return out


def _volume_cells(m, blocks: list[int], bad) -> tuple[np.ndarray, _Kind]:
    """The ``body`` group's elements (n, 27) or (n, 10) in meshio's order, and their kind: 27-node
    hexahedra or 10-node tetrahedra, not both; other element kinds are refused."""
    kinds = {m.cells[b].type for b in blocks}
    for kind in sorted(kinds):
        if kind in _REFUSED_VOLUMES:
            raise bad(_REFUSED_VOLUMES[kind])
        if kind not in _KINDS:
            raise bad(f"its 'body' group holds {kind} elements; cfsgen needs 27-node hexahedra or 10-node tetrahedra")
    if len(kinds) > 1:
        raise bad("its 'body' group mixes hexahedra and tetrahedra; cfsgen needs one kind of element")
    return np.vstack([np.asarray(m.cells[b].data, dtype=np.int64) for b in blocks]), _KINDS[kinds.pop()]


def _where(X: np.ndarray, unit: str) -> str:
    return "(" + ", ".join(f"{x:.6g}" for x in X) + f") {unit}"


def _check_elements(X: np.ndarray, cells: np.ndarray, kind: _Kind, bad, unit: str) -> tuple[np.ndarray, bool]:
    """The corners (n, 8) or (n, 4) of ``cells`` after checking that no element is inverted or degenerate,
    and whether any is curved (higher-order nodes off the trilinear, or affine, map of its corners).

    The Jacobian checked is the quadratic map's of all the nodes (the straight map's on a
    straight-sided cell), at the nodes and at the full rule's points (3 x 3 x 3 Gauss on hexahedra,
    the 14 points of the degree-5 rule on tetrahedra)."""
    P = X[cells]  # (n, 27 or 10, 3)
    corners = P[:, :kind.corners]
    size = np.max(np.linalg.norm(corners[:, :, None] - corners[:, None], axis=3), axis=(1, 2))  # largest diagonal
    if np.any(size == 0):
        k = int(np.argmax(size == 0))
        raise bad(f"{np.count_nonzero(size == 0)} degenerate element(s) (all corners at one point), the first is "
                  f"{kind.name} {k + 1} of the 'body' group, at {_where(P[k, 0], unit)}")
    J = np.einsum("eai,qak->eqik", P, kind.gradients)  # dX/dxi of the quadratic map at the check points
    det = np.linalg.det(J) / size[:, None] ** 3
    tol = _REL_TOL
    inverted = np.any(det < -tol, axis=1)
    if inverted.any():
        k = int(np.argmax(inverted))
        raise bad(f"{np.count_nonzero(inverted)} inverted element(s) (negative Jacobian: nodes numbered the wrong way "
                  f"round or a folded cell), the first is {kind.name} {k + 1} of the 'body' group, centred at "
                  f"{_where(corners[k].mean(0), unit)}")
    flat = np.any(det <= tol, axis=1)
    if flat.any():
        k = int(np.argmax(flat))
        hint = ("; flat tetrahedra (slivers) come from the mesher: in gmsh try Mesh.Optimize = 1, "
                "Mesh.OptimizeNetgen = 1 or another Mesh.Algorithm3D" if kind is _TET else "")
        raise bad(f"{np.count_nonzero(flat)} degenerate element(s) (zero volume at a node: collapsed edges or faces), "
                  f"the first is {kind.name} {k + 1} of the 'body' group, centred at {_where(corners[k].mean(0), unit)}"
                  + hint)
    off = np.max(np.linalg.norm(P - np.einsum("qa,eai->eqi", kind.straight_map, corners), axis=2), axis=1) / size
    return cells[:, :kind.corners], bool(np.any(off > tol))


def _curved_mesh(X: np.ndarray, cells: np.ndarray, kind: _Kind, bad) -> MeshHex2 | MeshTet2:
    """The :class:`~skfem.MeshHex2` (or :class:`~skfem.MeshTet2`) of the 27-node hexahedra (10-node
    tetrahedra) ``cells`` (meshio's order) with nodes ``X`` (m).

    Its corners are numbered as the straight-sided path numbers them (the file's corner nodes in
    increasing order), its higher-order nodes by skfem's dofs; every cell's nodes are checked to
    be the file's (a higher-order node that two neighbouring cells do not share breaks that)."""
    used, t = np.unique(cells, return_inverse=True)
    t = t.reshape(cells.shape)
    if kind is _TET:  # meshio's tetra10 order is skfem's
        mesh = MeshTet2(np.ascontiguousarray(X[used].T), np.ascontiguousarray(t.T, dtype=np.int32))
    else:
        t = t[:, _TO_SKFEM27]
        mesh = MeshHex2(np.ascontiguousarray(X[used].T), np.ascontiguousarray(t.T, dtype=np.int32))
    if mesh.doflocs.shape[1] != used.size or not np.array_equal(mesh.doflocs[:, mesh.dofs.element_dofs], X[used][t].transpose(2, 1, 0)):
        raise bad(f"its {kind.plural} do not share their higher-order nodes (an edge or face with a node "
                  "for each of its elements): merge duplicate nodes in gmsh (Coherence Mesh) and write it again")
    return mesh


def _check_closed(mesh: MeshHex, boundary: np.ndarray, bad, unit: str) -> None:
    """The boundary is the closed surface of one glued body: no boundary faces at the same place
    (volumes meshed apart, their nodes not merged) and every boundary edge on exactly two boundary faces."""
    mid = mesh.p[:, mesh.facets[:, boundary]].mean(axis=1).T  # (nb, 3)
    scale = float(np.max(np.ptp(mesh.p, axis=1)))
    key = np.round(mid / (_REL_TOL * scale)).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    twins = counts[inverse.ravel()] > 1
    if twins.any():
        at = mid[np.argmax(twins)] / UNIT_SCALE[unit]
        raise bad(f"the body's boundary is not closed: {np.count_nonzero(twins)} boundary faces lie inside the body, "
                  f"in pairs at the same place (volumes meshed apart whose nodes are not merged, e.g. near "
                  f"{_where(at, unit)}); glue them in gmsh (BooleanFragments, or Coherence) and mesh again")
    edges = _facet_edges(mesh, boundary)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    if np.any(counts != 2):
        at = mesh.p[:, uniq[np.argmax(counts != 2)]].mean(axis=1) / UNIT_SCALE[unit]
        raise bad(f"the body's boundary is not a closed surface: {np.count_nonzero(counts != 2)} of its edges lie on "
                  "other than two boundary faces (bodies touching along an edge, or elements that do not share "
                  f"their faces' nodes, e.g. near {_where(at, unit)})")


def _facet_edges(mesh: MeshHex | MeshTet, facets: np.ndarray) -> np.ndarray:
    """The 4 (or 3) edges of each facet (4 n, 2), corners sorted."""
    out = []
    n = mesh.facets.shape[0]
    for f in np.asarray(facets):
        c = _cycle(mesh.facets[:, f])
        out += [sorted((c[a], c[(a + 1) % n])) for a in range(n)]
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _cycle(corners: np.ndarray) -> list[int]:
    """A facet's corner nodes in cyclic order: skfem keeps a hexahedron's as its reference
    facets list them, which are cycles (facets are built without sorting;
    tests/solvers/mechanics/test_meshfile.py checks it); a triangle's three are a cycle in any order."""
    return [int(v) for v in corners]


def _surface_facets(m, name: str, blocks: list[int], local: np.ndarray, facet_of: dict, kind: _Kind, bad) -> np.ndarray:
    """The facet indices (sorted, unique) of surface group ``name``'s quadrilaterals (triangles on a
    tetrahedral body)."""
    rows = []
    n = 4 if kind is _HEX else 3
    for b in blocks:
        face = m.cells[b].type
        if face not in kind.face_types:
            raise bad(f"physical group {name!r} holds {face} elements; its faces must be {kind.face_word} (faces of the "
                      f"body's {kind.plural})")
        rows.append(np.asarray(m.cells[b].data, dtype=np.int64)[:, :n])
    corners = np.vstack(rows)
    ids = local[corners]
    out = np.array([facet_of.get(tuple(sorted(r)), -1) if np.all(r >= 0) else -1 for r in ids], dtype=np.int64)
    missing = np.count_nonzero(out < 0)
    if missing:
        raise bad(f"physical group {name!r}: {missing} of its {out.size} faces are not faces of the body's "
                  f"{kind.plural}")
    return np.unique(out)


def _electrode_names(groups: dict) -> list[str]:
    return sorted((k for k in groups if _ELECTRODE.match(k)), key=lambda k: int(k.split("_")[1]))


def _check_disjoint(groups: dict[str, np.ndarray], bad) -> None:
    """No two electrodes share a face, and clamp and tip are apart."""
    names = _electrode_names(groups)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = np.intersect1d(groups[a], groups[b]).size
            if shared:
                raise bad(f"electrodes {a!r} and {b!r} overlap: they share {shared} faces")
    shared = np.intersect1d(groups["clamp"], groups["tip"]).size
    if shared:
        raise bad(f"groups 'clamp' and 'tip' share {shared} faces")


def _check_closed_surface(mesh: MeshHex, facets: np.ndarray, bad) -> None:
    """The chamber group is a closed surface (every edge on exactly two of its faces): the gas law needs its volume."""
    _, counts = np.unique(_facet_edges(mesh, facets), axis=0, return_counts=True)
    if np.any(counts != 2):
        raise bad(f"physical group 'chamber' is not a closed surface: {np.count_nonzero(counts != 2)} of its edges lie "
                  "on other than two of its faces (the chamber's volume, which the gas law needs, is not defined)")
