"""A body from a gmsh mesh file: the built-in arm through a file gives the built-in arm's mechanics,
and every kind of bad file is refused before any work, naming the file and the problem."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest
from skfem import MeshHex

from cfsgen.config import Bending, ConfigError, Discretisation, merge_tables, validate_scene
from cfsgen.scenes import arm, load_scene
from cfsgen.solvers.mechanics import Mechanics
from cfsgen.solvers.mechanics.mesh import BodyMesh, _named_boundaries, body_mesh, tetrahedral_body
from cfsgen.solvers.mechanics.meshfile import (
    HEX27_REFERENCE,
    TET10_REFERENCE,
    MeshFileError,
    read_mesh_file,
    scene_body_mesh,
    write_mesh_file,
)
from tests.conftest import arm_at, subprocess_env


def file_scene(path: Path, unit: str, base=None):
    """The arm (or ``base``) with its body from ``path``."""
    sc = base or arm()
    return validate_scene(merge_tables(sc.model_dump(mode="python"),
                                       {"electrodes": [], "geometry": {"mesh": {"path": str(path), "unit": unit}}}))


@pytest.fixture(scope="module")
def small():
    """The arm's level-0 body (1 x 1 x 10 cells, electrodes on facets)."""
    return body_mesh(arm_at(0), align_electrodes=True)


def refused(path: Path, unit: str = "m") -> str:
    with pytest.raises(MeshFileError) as err:
        read_mesh_file(path, unit)
    msg = str(err.value)
    assert msg.startswith(f"mesh file {path}: "), msg
    return msg


def write_cells(path: Path, points: np.ndarray, blocks: list[tuple[str, np.ndarray, str]], names: dict[str, int] | None = None,
                fmt: str = "gmsh"):
    """A gmsh file of ``blocks`` (meshio cell type, nodes, physical group); ``names``: extra groups (name: dim) without elements."""
    cells, phys, ent, dim_tags, field = [], [], [], np.tile([3, 1], (len(points), 1)), {}
    for entity, (kind, data, name) in enumerate(blocks, start=1):  # blocks of one name form one group (one tag)
        tag = int(field[name][0]) if name in field else len(field) + 1
        cells.append(meshio.CellBlock(kind, data))
        dim = 3 if kind.startswith(("hexa", "tetra")) else 2
        phys.append(np.full(len(data), tag))
        ent.append(np.full(len(data), entity))
        field[name] = np.array([tag, dim])
        dim_tags[data[:, -1]] = (dim, entity)
    for k, (name, dim) in enumerate((names or {}).items(), start=len(field) + 1):
        field[name] = np.array([k, dim])
    mesh = meshio.Mesh(points, cells, point_data={"gmsh:dim_tags": dim_tags},
                       cell_data={"gmsh:physical": phys, "gmsh:geometrical": ent}, field_data=field)
    meshio.write(str(path), mesh, file_format=fmt, binary=False)


def hex27_file(tmp_path: Path, body: BodyMesh) -> meshio.Mesh:
    path = tmp_path / "full.msh"
    write_mesh_file(body, path)
    return meshio.read(str(path))


def blocks_of(m: meshio.Mesh) -> list[tuple[str, np.ndarray, str]]:
    """The blocks of a file written by write_mesh_file with their group names."""
    name_of = {int(v[0]): k for k, v in m.field_data.items()}
    return [(b.type, b.data, name_of[int(t[0])]) for b, t in zip(m.cells, m.cell_data["gmsh:physical"])]


# ------------------------------------------------------------------ the arm through a file
def test_hex27_node_order_matches_the_trilinear_reference():
    """The 27 reference points: corners, edge midpoints, face centres, centre, all distinct."""
    assert HEX27_REFERENCE.shape == (27, 3)
    assert np.unique(HEX27_REFERENCE, axis=0).shape[0] == 27
    assert np.allclose(HEX27_REFERENCE[20:26].mean(axis=0), 0.5) and np.allclose(HEX27_REFERENCE[26], 0.5)


def test_skfem_facets_are_cycles(small):
    """The writer and the closedness checks take a facet's corners as a cycle: consecutive corners share an edge."""
    m = small.mesh
    edges = set(map(tuple, np.sort(m.edges, axis=0).T))
    assert all(tuple(sorted((f[a], f[(a + 1) % 4]))) in edges for f in m.facets.T for a in range(4))


def test_arm_written_and_read_back_is_the_same_mesh(tmp_path, small):
    path = tmp_path / "arm.msh"
    write_mesh_file(small, path, "mm")
    back = read_mesh_file(path, "mm")
    assert np.array_equal(back.mesh.t, small.mesh.t) and np.array_equal(back.mesh.facets, small.mesh.facets)
    assert np.max(np.abs(back.mesh.p - small.mesh.p)) < 1e-15
    assert list(back.boundaries) == list(small.boundaries)
    for name, facets in small.boundaries.items():
        assert np.array_equal(back.boundaries[name], facets), name
    assert len(back.electrode_names) == 16


def test_arm_from_a_file_bends_as_the_builtin_arm(tmp_path):
    """The paper's bending example, 3 frames at the default mechanics level (3 x 3 x 15 cells):
    the same mesh through a file in m gives the same tip bit for bit; in mm, within rounding."""
    sc = arm()
    load = Bending(frames=3)
    ref = np.array([f.tip_displacement for f in Mechanics(sc).episode(load)])
    body = body_mesh(sc)
    for unit in ("m", "mm"):
        path = tmp_path / f"arm-{unit}.msh"
        write_mesh_file(body, path, unit)
        mech = Mechanics(file_scene(path, unit))
        assert mech.n_dofs == 4557
        tip = np.array([f.tip_displacement for f in mech.episode(load)])
        assert np.abs(ref[-1]).max() > 0.1  # m: the tip moved
        if unit == "m":
            assert np.array_equal(tip, ref)
        else:
            assert np.max(np.abs(tip - ref)) < 1e-12 * np.max(np.abs(ref))


def test_mesh_path_is_relative_to_the_toml_file(tmp_path, small):
    (tmp_path / "m").mkdir()
    write_mesh_file(small, tmp_path / "m" / "arm.msh", "m")
    cfg = tmp_path / "m" / "arm.toml"
    cfg.write_text('base = "arm"\nelectrodes = []\n[geometry.mesh]\npath = "arm.msh"\nunit = "m"\n')
    sc = load_scene(cfg)
    assert Path(sc.geometry.mesh.path) == tmp_path / "m" / "arm.msh"
    assert len(scene_body_mesh(sc).electrode_names) == 16


# ------------------------------------------------------------------ bad files
def test_missing_length_unit_is_a_config_error(tmp_path):
    cfg = tmp_path / "arm.toml"
    cfg.write_text('base = "arm"\nelectrodes = []\n[geometry.mesh]\npath = "arm.msh"\n')
    with pytest.raises(ConfigError, match=r"geometry.mesh.unit: mesh file .*arm.msh: the length unit of its coordinates is missing"):
        load_scene(cfg)
    with pytest.raises(ConfigError, match="geometry.mesh.unit: Input should be 'm' or 'mm'"):
        file_scene(tmp_path / "arm.msh", "cm")


def test_box_scenes_dump_and_hash_as_before_mesh_files():
    """No ``mesh`` key for a box body, so that config hashes (caches, datasets, shipped anchors) are unchanged."""
    from cfsgen.config import config_hash
    from cfsgen.scenes import actuator

    assert "mesh" not in arm().model_dump(mode="json")["geometry"]
    # the pins tests/test_config.py has (the scenes' surface electrostatics defaults moved both)
    assert (config_hash(arm()), config_hash(actuator())) == ("1a0e3dde58b35ff1", "f55cea5d7726ccfd")
    assert "cylinder" not in arm().model_dump(mode="json")["geometry"]
    sc = file_scene(Path("a.msh"), "mm")
    assert sc.model_dump(mode="json")["geometry"]["mesh"] == {"path": "a.msh", "unit": "mm"}
    assert validate_scene(sc.model_dump(mode="python")) == sc


def test_config_electrodes_and_mesh_electrodes_exclude_each_other(tmp_path):
    data = merge_tables(arm().model_dump(mode="python"), {"geometry": {"mesh": {"path": "a.msh", "unit": "m"}}})
    with pytest.raises(ConfigError, match="electrodes: a body from a mesh file takes its electrodes from the file"):
        validate_scene(data)


def test_missing_file_and_other_formats(tmp_path, small):
    assert "it does not exist" in refused(tmp_path / "none.msh")
    (tmp_path / "text.msh").write_text("hello\n")
    assert "not a gmsh mesh file" in refused(tmp_path / "text.msh")
    m = hex27_file(tmp_path, small)
    write_cells(tmp_path / "old.msh", m.points, blocks_of(m), fmt="gmsh22")
    assert "format version is 2.2, cfsgen reads 4.1" in refused(tmp_path / "old.msh")


@pytest.mark.parametrize("group", ["body", "clamp", "tip"])
def test_missing_group(tmp_path, small, group):
    m = hex27_file(tmp_path, small)
    write_cells(tmp_path / "bad.msh", m.points, [b for b in blocks_of(m) if b[2] != group])
    assert f"it has no physical group {group!r}" in refused(tmp_path / "bad.msh")


def test_empty_group(tmp_path, small):
    m = hex27_file(tmp_path, small)
    write_cells(tmp_path / "bad.msh", m.points, [b for b in blocks_of(m) if b[2] != "tip"], names={"tip": 2})
    assert "physical group 'tip' is empty" in refused(tmp_path / "bad.msh")


def test_group_of_the_wrong_dimension(tmp_path, small):
    m = hex27_file(tmp_path, small)
    blocks = [b for b in blocks_of(m) if b[2] != "clamp"]
    write_cells(tmp_path / "bad.msh", m.points, blocks + [("hexahedron27", blocks[0][1][:1], "clamp")])
    assert "physical group 'clamp' has dimension 3; it must be a surface (2)" in refused(tmp_path / "bad.msh")


def test_electrodes_numbered_with_a_gap(tmp_path, small):
    m = hex27_file(tmp_path, small)
    write_cells(tmp_path / "bad.msh", m.points, [b for b in blocks_of(m) if b[2] != "electrode_3"])
    assert "electrode_3 is missing" in refused(tmp_path / "bad.msh")


def test_electrode_not_on_the_boundary(tmp_path, small):
    inner = np.setdiff1d(np.arange(small.mesh.facets.shape[1]), small.mesh.boundary_facets())[:2]
    write_mesh_file(small, tmp_path / "bad.msh", groups={**_groups(small), "electrode_2": inner})
    msg = refused(tmp_path / "bad.msh")
    assert "electrode group 'electrode_2' is not on the body's boundary: 2 of its 2 faces lie inside the body" in msg


def test_overlapping_electrodes(tmp_path, small):
    g = _groups(small)
    g["electrode_2"] = np.union1d(g["electrode_2"], g["electrode_1"][:1])
    write_mesh_file(small, tmp_path / "bad.msh", groups=g)
    assert "electrodes 'electrode_1' and 'electrode_2' overlap: they share 1 faces" in refused(tmp_path / "bad.msh")


def _groups(body: BodyMesh) -> dict[str, np.ndarray]:
    return {k: v for k, v in body.boundaries.items() if k != "outer"}


def _mirrored(body: BodyMesh, cell: int) -> BodyMesh:
    """``body`` with one cell's corners numbered the wrong way round (mirrored in its first axis)."""
    ref = MeshHex().doflocs.T
    perm = [int(np.nonzero((ref == [1 - d[0], d[1], d[2]]).all(axis=1))[0][0]) for d in ref]
    t = body.mesh.t.copy()
    t[:, cell] = t[perm, cell]
    mesh = MeshHex(body.mesh.p, t)
    return BodyMesh(mesh=mesh, boundaries=_named_boundaries(mesh, arm_at(0)))


def test_inverted_element(tmp_path, small):
    write_mesh_file(_mirrored(small, 4), tmp_path / "bad.msh")
    msg = refused(tmp_path / "bad.msh")
    assert "1 inverted element(s) (negative Jacobian" in msg and "hexahedron 5 of the 'body' group" in msg


def test_degenerate_element(tmp_path, small):
    p = small.mesh.p.copy()
    tip_corner = int(np.argmin(p[2] + 1e-3 * p[0] + 1e-3 * p[1]))  # a corner of the tip face, only in the last cell
    column = np.nonzero((p[0] == p[0, tip_corner]) & (p[1] == p[1, tip_corner]))[0]
    p[2, tip_corner] = np.sort(p[2, column])[1]  # onto its neighbour along the body: that cell's edge collapses
    mesh = MeshHex(p, small.mesh.t)
    write_mesh_file(BodyMesh(mesh=mesh, boundaries=small.boundaries), tmp_path / "bad.msh")
    assert "1 degenerate element(s) (zero volume at a node" in refused(tmp_path / "bad.msh")


def test_curved_element_is_carried_not_flattened(tmp_path, small):
    """A cell whose centre node is 3 mm off the straight-sided cell's centre is read as curved
    (all 27 nodes, quadratic geometry): the node is where the file puts it, and the bubble that
    moving the centre node adds to the map leaves the cell's volume as it was (the centre node's
    shape function integrates its divergence to zero), while straight cells stay trilinear."""
    from skfem import MeshHex2

    from cfsgen.solvers.core.fem import reference_field

    m = hex27_file(tmp_path, small)
    pts = m.points.copy()
    node = m.cells[0].data[3, 26]
    pts[node] += (0.003, 0.0, 0.0)  # the centre node of one 30 mm wide cell, 3 mm off
    write_cells(tmp_path / "curved.msh", pts, blocks_of(m))
    body = read_mesh_file(tmp_path / "curved.msh", "m")
    assert isinstance(body.mesh, MeshHex2)
    assert np.min(np.linalg.norm(body.mesh.doflocs.T - pts[node], axis=1)) == 0.0
    assert np.array_equal(body.mesh.t, small.mesh.t)
    for name, facets in small.boundaries.items():
        assert np.array_equal(body.boundaries[name], facets), name
    assert reference_field(body.mesh).volume == pytest.approx(0.1 * 0.1 * 1.0, rel=1e-13)
    assert type(read_mesh_file(tmp_path / "full.msh", "m").mesh) is MeshHex  # straight cells: trilinear, as before


def test_curved_element_folded_by_its_nodes_is_inverted(tmp_path, small):
    """An edge's mid-node moved along the edge past its quarter point folds the quadratic map at the
    edge's end (its Jacobian changes sign there): refused as inverted, as a misnumbered cell is."""
    m = hex27_file(tmp_path, small)
    pts = m.points.copy()
    cell = m.cells[0].data[3]
    a, b = pts[cell[0]], pts[cell[1]]
    pts[cell[8]] = a + 0.2 * (b - a)  # the mid-node of edge (0, 1) at a fifth of it: J < 0 near corner 0
    write_cells(tmp_path / "bad.msh", pts, blocks_of(m))
    assert "2 inverted element(s) (negative Jacobian" in refused(tmp_path / "bad.msh")  # both cells on that edge


def test_linear_and_incomplete_hexahedra(tmp_path, small):
    m = hex27_file(tmp_path, small)
    for kind, n in (("hexahedron", 8), ("hexahedron20", 20)):
        blocks = [(kind, b[1][:, :n], "body") if b[2] == "body" else b for b in blocks_of(m)]
        write_cells(tmp_path / f"{kind}.msh", m.points, blocks)
        msg = refused(tmp_path / f"{kind}.msh")
        assert f"{n} nodes" in msg
        assert "-order 2" in msg and "Mesh.ElementOrder = 2" in msg and "Mesh.SecondOrderIncomplete = 0" in msg


@pytest.fixture(scope="module")
def small_tets(small):
    """The arm's level-0 body split into six tetrahedra per hexahedron."""
    return tetrahedral_body(small)


def test_tet10_node_order_is_skfems_and_meshios():
    """meshio's tetra10 order (corners, then the edges (0,1) (1,2) (0,2) (0,3) (1,3) (2,3)) is skfem's ElementTetP2's."""
    from skfem import ElementTetP2

    assert np.allclose(TET10_REFERENCE, ElementTetP2().doflocs)
    assert np.allclose(TET10_REFERENCE[8], [0.5, 0.0, 0.5]) and np.allclose(TET10_REFERENCE[9], [0.0, 0.5, 0.5])


def test_tetrahedral_arm_written_and_read_back_is_the_same_mesh(tmp_path, small, small_tets):
    """Six positively oriented tetrahedra per hexahedron, two triangles per boundary quadrilateral, and
    the file gives the same tetrahedra, nodes and groups back."""
    t = small_tets
    assert t.mesh.t.shape[1] == 6 * small.mesh.t.shape[1]
    P = t.mesh.p[:, t.mesh.t]
    vol = np.einsum("in,in->n", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0], axis=0)) / 6
    assert np.all(vol > 0) and vol.sum() == pytest.approx(np.prod(arm().geometry.body.size), rel=1e-12)
    for name, facets in small.boundaries.items():
        assert t.boundaries[name].size == 2 * facets.size, name
    path = tmp_path / "arm-tets.msh"
    write_mesh_file(t, path, "mm")
    assert {b.type for b in meshio.read(str(path)).cells} == {"tetra10", "triangle6"}
    back = read_mesh_file(path, "mm")
    assert type(back.mesh).__name__ == "MeshTet1"  # straight-sided: the affine map of the corners
    assert np.array_equal(back.mesh.t, t.mesh.t) and np.max(np.abs(back.mesh.p - t.mesh.p)) < 1e-15
    assert list(back.boundaries) == list(t.boundaries)
    for name, facets in t.boundaries.items():
        assert np.array_equal(back.boundaries[name], facets), name


def test_curved_tetrahedra_are_carried(tmp_path, small_tets):
    """A tetrahedron whose edge node is moved off its edge's middle is read as curved (a MeshTet2 of all
    10 nodes at the file's positions)."""
    path = tmp_path / "straight.msh"
    write_mesh_file(small_tets, path)
    m = meshio.read(str(path))
    tets = m.cells_dict["tetra10"]
    inner = next(k for k in range(len(tets)) if np.all(np.abs(m.points[tets[k], :2]) < 0.05 - 1e-9))
    node = tets[inner, 4]
    m.points[node] += np.array([0.0, 0.0, 1e-3])  # 1 mm along the body, inside the cell
    write_cells(tmp_path / "curved.msh", m.points, blocks_of(m))
    back = read_mesh_file(tmp_path / "curved.msh", "m")
    assert type(back.mesh).__name__ == "MeshTet2"
    straight = read_mesh_file(path, "m")
    assert all(np.array_equal(back.boundaries[k], v) for k, v in straight.boundaries.items())  # the same faces
    assert np.min(np.linalg.norm(back.mesh.doflocs.T - m.points[node], axis=1)) < 1e-15  # where the file puts it


def test_linear_and_mixed_tetrahedra(tmp_path, small, small_tets):
    path = tmp_path / "tets.msh"
    write_mesh_file(small_tets, path)
    m = meshio.read(str(path))
    blocks = [("tetra", b[1][:, :4], "body") if b[2] == "body" else b for b in blocks_of(m)]
    write_cells(tmp_path / "tetra.msh", m.points, blocks)
    msg = refused(tmp_path / "tetra.msh")
    assert "linear (4 nodes)" in msg and "10-node tetrahedra" in msg and "-order 2" in msg
    # a body of tetrahedra with quadrilateral groups: the groups are not its faces
    h = hex27_file(tmp_path, small)
    quads = [b for b in blocks_of(h) if b[2] != "body"]
    write_cells(tmp_path / "quads.msh", np.vstack([m.points, h.points]),
                [b for b in blocks_of(m) if b[2] == "body"] + [(k, d + len(m.points), n) for k, d, n in quads])
    msg = refused(tmp_path / "quads.msh")
    assert "holds quad9 elements; its faces must be triangles (faces of the body's tetrahedra)" in msg
    # hexahedra and tetrahedra in one body
    hexes = [(k, d + len(m.points), "body") for k, d, n in blocks_of(h) if n == "body"]
    write_cells(tmp_path / "mixed.msh", np.vstack([m.points, h.points]), blocks_of(m)[:1] + hexes + blocks_of(m)[1:])
    assert "mixes hexahedra and tetrahedra" in refused(tmp_path / "mixed.msh")


def test_inverted_tetrahedron(tmp_path, small_tets):
    path = tmp_path / "tets.msh"
    write_mesh_file(small_tets, path)
    m = meshio.read(str(path))
    blocks = blocks_of(m)
    kind, tets, name = blocks[0]
    tets = tets.copy()
    tets[6, [1, 2]] = tets[6, [2, 1]]  # two corners swapped, and their edges' nodes with them
    tets[6, [4, 6, 8, 9]] = tets[6, [6, 4, 9, 8]]
    write_cells(tmp_path / "bad.msh", m.points, [(kind, tets, name)] + blocks[1:])
    msg = refused(tmp_path / "bad.msh")
    assert "1 inverted element(s) (negative Jacobian" in msg and "tetrahedron 7 of the 'body' group" in msg


def test_tetrahedral_arm_bends_as_the_builtin_arm(tmp_path):
    """The paper's bending example, 3 frames: the arm's level-1 mesh with lines through the electrode
    edges (144 hexahedra), split into 864 tetrahedra (4,851 dofs), against the built-in arm's
    default hexahedra (3 x 3 x 15, 4,557 dofs).  Different meshes and elements: their tips differ by
    their discretisation errors.  Measured on the 40-frame episode: these tetrahedra 0.019-0.032 % of
    |tip| from the built-in arm, 0.029-0.054 % from hexahedra at level 4 (19,683 dofs), the built-in
    arm itself 0.023 % from level 4 at frame 40 (BENCHMARKS.md, "Any soft body: tetrahedra");
    the bound 0.1 % is twice the larger error."""
    sc = arm()
    load = Bending(frames=3)
    ref = np.array([f.tip_displacement for f in Mechanics(sc).episode(load)])
    path = tmp_path / "arm-tets.msh"
    write_mesh_file(tetrahedral_body(body_mesh(arm_at(1), align_electrodes=True)), path, "mm")
    mech = Mechanics(file_scene(path, "mm"))
    assert mech.field.n_local == 10 and mech.n_dofs == 4851
    tip = np.array([f.tip_displacement for f in mech.episode(load)])
    assert np.abs(ref[-1]).max() > 0.1  # m: the tip moved
    err = np.linalg.norm(tip[1:] - ref[1:], axis=1) / np.linalg.norm(ref[1:], axis=1)  # frame 0 is the rest
    assert err.max() < 1e-3, err
    assert err.max() > 1e-7  # different elements: not the same numbers


def test_boundary_not_closed(tmp_path, small):
    """Two halves meshed apart, their nodes at the joint not merged: a crack of boundary faces inside the body."""
    m = small.mesh
    lower = m.p[2, m.t].mean(axis=0) < -0.5  # cells below the joint z = -0.5 m
    joint = np.nonzero(np.abs(m.p[2] + 0.5) < 1e-12)[0]
    twin = np.arange(m.p.shape[1])
    twin[joint] = m.p.shape[1] + np.arange(joint.size)
    t = m.t.copy()
    t[:, lower] = twin[t[:, lower]]
    cracked = MeshHex(np.hstack([m.p, m.p[:, joint]]), t)
    write_mesh_file(BodyMesh(mesh=cracked, boundaries=_named_boundaries(cracked, arm_at(0))), tmp_path / "bad.msh")
    msg = refused(tmp_path / "bad.msh")
    at_joint = np.count_nonzero(np.all(np.abs(m.p[2, m.facets] + 0.5) < 1e-12, axis=0))  # the section's faces
    assert at_joint == 9
    assert f"the body's boundary is not closed: {2 * at_joint} boundary faces lie inside the body" in msg
    assert "near (-0.0325, -0.0325, -0.5) m" in msg


def test_bodies_touching_along_an_edge(tmp_path):
    """Two cubes of tetrahedra that share only an edge: the boundary is not a closed surface (4 faces on
    that edge), and the message says where."""
    x = np.array([0.0, 1.0, 2.0])
    p = np.array([[a, b, c] for c in (0.0, 1.0) for b in x for a in x]).T  # a 3 x 3 x 2 grid of points
    node = {tuple(v): k for k, v in enumerate(p.T)}
    cube = lambda o: [node[(o[0] + i, o[1] + j, o[2] + k)] for (i, j, k) in
                      ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))]
    hexes = MeshHex(p, np.array([cube((0, 0, 0)), cube((1, 1, 0))]).T).remove_unused_nodes()
    body = tetrahedral_body(BodyMesh(mesh=hexes, boundaries={}))
    bf = body.mesh.boundary_facets()
    z = body.mesh.p[2, body.mesh.facets[:, bf]].mean(axis=0)
    write_mesh_file(body, tmp_path / "bad.msh", groups={"clamp": bf[z < 1e-9], "tip": bf[z > 1 - 1e-9]})
    msg = refused(tmp_path / "bad.msh")
    assert "the body's boundary is not a closed surface: 1 of its edges lie on other than two boundary faces" in msg
    assert "near (1, 1, " in msg


def test_chamber_that_is_not_closed(tmp_path, small):
    g = _groups(small)
    g["chamber"] = g.pop("electrode_16")  # an open patch of the outer surface
    write_mesh_file(small, tmp_path / "bad.msh", groups=g)
    assert "physical group 'chamber' is not a closed surface" in refused(tmp_path / "bad.msh")


def _actuator_file_scene(path):
    from cfsgen.scenes import actuator

    sc = actuator().model_copy(update={"discretisation": Discretisation(level=0, corner_grading=0)})
    return sc, validate_scene(merge_tables(sc.model_dump(mode="python"), {
        "electrodes": [], "layers": [], "geometry": {"chamber": None, "mesh": {"path": str(path), "unit": "mm"}}}))


def test_actuator_from_a_file_inflates_as_the_builtin_actuator(tmp_path):
    """Inflation on a body from a file (its 'chamber' group pressurised by the gas law): the actuator's
    level-0 mesh through a file gives the built-in actuator's pressure and volume bit for bit; split
    into tetrahedra (same 9,234 dofs) it inflates too, stiffer: the nearly incompressible rubber
    (nu = 0.49) locks fully integrated tetrahedra.  Measured at frames 4 and 8 of 8 (BENCHMARKS.md,
    "Any soft body: tetrahedra"): volume within 0.034 %, pressure 27 % and 29 % high (8 % on the
    level-1 mesh, where the hexahedra themselves move 5 %)."""
    from cfsgen.config import Inflation

    body = body_mesh(_actuator_file_scene(tmp_path / "a.msh")[0])
    load = Inflation(frames=8)

    def run(sc):
        return np.array([(f.pressure, f.chamber_volume) for f in Mechanics(sc).episode(load) if f.frame in (4, 8)])

    for kind, b in (("hex", body), ("tet", tetrahedral_body(body))):
        path = tmp_path / f"actuator-{kind}.msh"
        write_mesh_file(b, path, "mm", groups={k: b.boundaries[k] for k in ("clamp", "tip", "chamber")})
        builtin, from_file = _actuator_file_scene(path)
        got = run(from_file)
        if kind == "hex":
            ref = run(builtin)
            assert np.array_equal(got, ref)
        else:
            assert np.all(np.abs(got[:, 1] / ref[:, 1] - 1) < 5e-4)
            assert np.all((got[:, 0] > ref[:, 0]) & (got[:, 0] < 1.35 * ref[:, 0]))


def test_corner_grading_is_for_the_builtin_mesh_only(tmp_path):
    """A file body is meshed as its file says: a TOML over the actuator drops the base's grading
    (as it drops the base's box chamber), and one that asks for grading on a file body is refused,
    naming the field, instead of being ignored without a word."""
    body = body_mesh(_actuator_file_scene(tmp_path / "unused.msh")[0])
    write_mesh_file(body, tmp_path / "act.msh", "mm", groups={k: body.boundaries[k] for k in ("clamp", "tip", "chamber")})
    cfg = tmp_path / "act.toml"
    cfg.write_text('base = "actuator"\nelectrodes = []\nlayers = []\n[geometry.mesh]\npath = "act.msh"\nunit = "mm"\n')
    sc = load_scene(cfg)
    assert sc.discretisation.corner_grading == 0 and sc.geometry.chamber is None
    cfg.write_text(cfg.read_text() + "[discretisation]\ncorner_grading = 2\n")
    with pytest.raises(ConfigError, match="discretisation.corner_grading: grades the built-in box mesh"):
        load_scene(cfg)


def test_inflation_needs_a_chamber_group(tmp_path, small):
    path = tmp_path / "arm.msh"
    write_mesh_file(small, path)
    sc = validate_scene(merge_tables(file_scene(path, "m").model_dump(mode="python"),
                                     {"families": ["bending", "inflation"]}))
    with pytest.raises(MeshFileError, match="families include 'inflation', and the file has no 'chamber' group"):
        scene_body_mesh(sc)
    with pytest.raises(ConfigError, match="'inflation' needs geometry.chamber"):  # a box without a chamber
        validate_scene(merge_tables(arm().model_dump(mode="python"), {"families": ["bending", "inflation"]}))


def test_scene_checks_layers_and_bounding_box(tmp_path, small):
    g = {k: v for k, v in _groups(small).items() if k in ("clamp", "tip") or int(k.split("_")[-1]) <= 8}
    path = tmp_path / "eight.msh"
    write_mesh_file(small, path, "mm", groups=g)
    with pytest.raises(MeshFileError, match=r"layers\[2\] names electrode 9, and the file has electrode_1 .. electrode_8"):
        scene_body_mesh(file_scene(path, "mm"))
    write_mesh_file(small, path, "m")
    with pytest.raises(MeshFileError, match=r"its bounding box is \(-0.05, -0.05, -1\) .. \(0.05, 0.05, 0\) mm, "
                       r"geometry.body is \(-50, -50, -1000\) .. \(50, 50, 0\) mm"):
        scene_body_mesh(file_scene(path, "mm"))  # a file in m read as mm


def test_cfs_sim_refuses_a_bad_mesh_before_work(tmp_path, small):
    """Exit 2, one line naming the file and the problem, nothing written; a good file's readouts need a surface level."""
    g = _groups(small)
    g["electrode_2"] = np.union1d(g["electrode_2"], g["electrode_1"][:1])
    write_mesh_file(small, tmp_path / "bad.msh", groups=g)
    cfg = tmp_path / "arm.toml"
    cfg.write_text('base = "arm"\nelectrodes = []\n[geometry.mesh]\npath = "bad.msh"\nunit = "m"\n')
    out = tmp_path / "never.nc"

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "cfsgen.sim_main", "arm", "bending", "--config", str(cfg), "--out",
                               str(out), "-q", *extra], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                              env=subprocess_env())

    r = run("--mechanics-only")
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"cfs-sim: error: mesh file {tmp_path / 'bad.msh'}: electrodes 'electrode_1' and 'electrode_2' overlap: they share 1 faces"
    assert not out.exists()
    write_mesh_file(small, tmp_path / "bad.msh")
    r = run("--es-level", "h20-sparse-coarsened")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("cfs-sim: error: discretisation.electrostatics_level: 'h20-sparse-coarsened' is an "
                               "air-grid level, and the air grid cannot follow a body from a mesh file"), r.stderr
    assert "--es-level surface" in r.stderr and not out.exists()
