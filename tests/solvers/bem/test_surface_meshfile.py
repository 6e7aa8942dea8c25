"""The surface solver on a body from its mesh: patches from the quadratic field's facet dofs, oriented
out of the silicone, electrodes as whole electrode_<n> faces; the arm through a mesh file gives the
built-in arm's readouts."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from skfem import MeshHex, MeshHex2

from cfsgen.config import Bending, merge_tables, validate_scene
from cfsgen.scenes import actuator, arm
from cfsgen.solvers.bem.surface import SurfaceSolver
from cfsgen.solvers.bem.surface.geometry import evaluate
from cfsgen.solvers.bem.surface.panels import W_NONE
from cfsgen.solvers.bem.surface.patches import EDGES, body_patches, electrode_width, mechanics_patches
from cfsgen.solvers.bem.surface_levels import surface_settings
from cfsgen.solvers.core.fem import reference_field
from cfsgen.solvers.mechanics import Mechanics
from cfsgen.solvers.mechanics.mesh import BodyMesh, body_mesh
from cfsgen.solvers.mechanics.meshfile import write_mesh_file
from tests.conftest import arm_at

EPS_R = 3.0


def file_scene(path, unit="mm"):
    sc = arm()
    return validate_scene(merge_tables(sc.model_dump(mode="python"),
                                       {"electrodes": [], "geometry": {"mesh": {"path": str(path), "unit": unit}}}))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The arm's level-0 body, electrode edges on mesh lines, through a file in mm: its mechanics."""
    path = tmp_path_factory.mktemp("mesh") / "arm0.msh"
    write_mesh_file(body_mesh(arm_at(0), align_electrodes=True), path, "mm")
    return Mechanics(file_scene(path))


def centre_normals(p):
    """Patch centres and unit normals x_s x x_t at (1/2, 1/2)."""
    x, xs, xt = evaluate(p.nodes, np.full((len(p), 1), 0.5), np.full((len(p), 1), 0.5))
    n = np.cross(xs[:, 0], xt[:, 0])
    return x[:, 0], n / np.linalg.norm(n, axis=1, keepdims=True)


def flux_volume(p, origin):
    """(1/3) sum over the patches of the integral of (x - origin) . n dA: the enclosed volume when every
    patch faces outwards (a patch turned in changes it, by an amount that depends on ``origin``)."""
    g, w = np.polynomial.legendre.leggauss(4)
    g, w = 0.5 * (g + 1), 0.5 * w
    s, t = (a.reshape(1, -1) for a in np.meshgrid(g, g, indexing="ij"))
    x, xs, xt = evaluate(p.nodes, np.repeat(s, len(p), 0), np.repeat(t, len(p), 0))
    return float(np.einsum("nmk,nmk,m->", x - origin, np.cross(xs, xt), np.outer(w, w).ravel()) / 3)


def directed_edges(p):
    """Each patch edge as the mechanics nodes along it in the patch's sense (the 3 nodes of EDGES' sides)."""
    runs = ((0, 1, 2), (2, 5, 8), (8, 7, 6), (6, 3, 0))  # counter-clockwise in (s, t): the boundary's sense
    return [tuple(p.node_index[k, list(r)]) for k in range(len(p)) for r in runs]


# ------------------------------------------------------------------ orientation
def test_every_patch_faces_out_of_a_file_body(small):
    """On the arm through a file every patch's normal points out of the box, at its centre; the flux
    volume is the body's from two origins."""
    p = mechanics_patches(small.scene, small)
    x, n = centre_normals(p)
    lo, hi = np.array(small.scene.geometry.body.lo), np.array(small.scene.geometry.body.hi)
    on_hi, on_lo = np.abs(x - hi) < 1e-12, np.abs(x - lo) < 1e-12
    assert np.all(on_hi.sum(axis=1) + on_lo.sum(axis=1) == 1)  # each centre on one face of the box
    assert np.all(n[on_hi] > 1 - 1e-12) and np.all(n[on_lo] < -1 + 1e-12)
    V = small.field.volume
    for origin in (np.zeros(3), np.array([0.3, -0.2, 0.7])):
        assert flux_volume(p, origin) == pytest.approx(V, rel=1e-12)
    assert np.all(p.eps_behind == EPS_R) and np.all(p.eps_front == 1.0)


def test_patches_of_a_curved_body_and_of_chamber_walls_face_out_of_the_silicone():
    """A curved body (27 nodes with mid-nodes on circles: a quarter of a thick tube) and the actuator's
    hollow body: outward at every patch's centre, chamber walls into the chamber, flux volume = volume."""
    m = MeshHex.init_tensor(np.linspace(1.0, 1.5, 3), np.linspace(0, np.pi / 2, 5), np.linspace(0, 0.5, 2))
    q = MeshHex2.from_mesh(m)
    r, th, z = q.doflocs
    tube = MeshHex2(np.array([r * np.cos(th), r * np.sin(th), z]), q.t)
    field = reference_field(tube)
    outer = tube.boundary_facets()
    mid = tube.p[:, tube.facets[:, outer]].mean(axis=1)
    on_mantle = outer[np.abs(np.hypot(mid[0], mid[1]) - 1.5 * np.cos(np.pi / 16)) < 1e-3]  # corner midpoints
    body = SimpleNamespace(body=BodyMesh(tube, {"outer": outer, "electrode_1": on_mantle[:2]}), field=field)
    p = body_patches(body, EPS_R)
    x, n = centre_normals(p)
    rho = np.hypot(x[:, 0], x[:, 1])
    radial = np.stack([x[:, 0], x[:, 1], 0 * rho], axis=1) / rho[:, None]
    out = np.where(np.abs(rho - 1.5) < 1e-9, (n * radial).sum(1), 0) + np.where(np.abs(rho - 1.0) < 1e-9, -(n * radial).sum(1), 0)
    out += np.where(np.abs(x[:, 1]) < 1e-12, -n[:, 1], 0) + np.where(np.abs(x[:, 0]) < 1e-12, -n[:, 0], 0)
    out += np.where(np.abs(x[:, 2]) < 1e-12, -n[:, 2], 0) + np.where(np.abs(x[:, 2] - 0.5) < 1e-12, n[:, 2], 0)
    assert np.all(out > 1 - 1e-9), out.min()  # every centre on exactly one of the six sides, facing out
    mantle = np.abs(rho - 1.5) < 1e-9
    assert np.count_nonzero(mantle) == 4
    assert np.allclose(np.hypot(p.nodes[mantle, :, 0], p.nodes[mantle, :, 1]), 1.5, rtol=1e-14)  # curved: on the circle
    for origin in (np.zeros(3), np.array([0.4, 1.1, -0.3])):
        assert flux_volume(p, origin) == pytest.approx(field.volume, rel=1e-9)
    assert [len(r) for r in p.electrodes].count(1) == 2

    act = actuator()
    hollow = body_mesh(act.model_copy(update={"discretisation": act.discretisation.model_copy(update={"level": 0,
                                                                                                      "corner_grading": 0})}))
    field = reference_field(hollow.mesh)
    p = body_patches(SimpleNamespace(body=hollow, field=field), EPS_R)
    x, n = centre_normals(p)
    clo, chi = np.array(act.geometry.chamber.lo), np.array(act.geometry.chamber.hi)
    inside = np.all((x > clo - 1e-12) & (x < chi + 1e-12), axis=1)
    assert np.count_nonzero(inside) == hollow.boundaries["chamber"].size
    wall = np.abs(x[inside] - clo) < 1e-12, np.abs(x[inside] - chi) < 1e-12
    assert np.all(n[inside][wall[0]] > 1 - 1e-12) and np.all(n[inside][wall[1]] < -1 + 1e-12)  # into the chamber
    assert flux_volume(p, np.array([0.01, 0.02, 0.03])) == pytest.approx(field.volume, rel=1e-12)
    assert np.all(p.eps_behind == EPS_R) and np.all(p.eps_front == 1.0)  # chamber air in front of its walls


# ------------------------------------------------------------------ electrodes and the closed surface
def test_electrodes_are_the_files_faces(small):
    """electrode_<n>'s faces carry electrode n - 1 whole, no other face carries any; they cover the arm's
    rectangle n exactly (area 30 x 105 mm^2), and the length scale is its width, 30 mm."""
    p = mechanics_patches(small.scene, small)
    bf = small.body.mesh.boundary_facets()
    row = {int(f): k for k, f in enumerate(bf)}
    carried = np.zeros(len(p), dtype=int)
    x, _ = centre_normals(p)
    g, w = np.polynomial.legendre.leggauss(3)
    g, w = 0.5 * (g + 1), 0.5 * w
    s, t = (a.reshape(1, -1) for a in np.meshgrid(g, g, indexing="ij"))
    for n, place in enumerate(arm().electrode_placements(), start=1):
        ks = [row[int(f)] for f in small.body.boundaries[f"electrode_{n}"]]
        assert all(p.electrodes[k] == [(n - 1, 0.0, 1.0, 0.0, 1.0)] for k in ks)
        carried[ks] += 1
        assert np.all((x[ks] >= np.array(place.lo) - 1e-12) & (x[ks] <= np.array(place.hi) + 1e-12))
        _, xs, xt = evaluate(p.nodes[ks], np.repeat(s, len(ks), 0), np.repeat(t, len(ks), 0))
        area = np.einsum("nm,m->", np.linalg.norm(np.cross(xs, xt), axis=-1), np.outer(w, w).ravel())
        assert area == pytest.approx(0.030 * 0.105, rel=1e-12)
    assert np.all(carried[[k for k in range(len(p)) if p.electrodes[k]]] == 1)
    assert sum(map(len, p.electrodes)) == sum(small.body.boundaries[f"electrode_{n}"].size for n in range(1, 17))
    assert electrode_width(p) == pytest.approx(0.030, rel=1e-12)
    solver = SurfaceSolver(small.scene, small, surface_settings("surface"))
    assert solver.system.length == pytest.approx(0.030, rel=1e-12) and solver.system.n_electrodes == 16


def test_the_surface_is_closed_and_consistently_oriented(small):
    """Every patch edge is shared with exactly one other patch, which runs along it the other way
    (outward normals on both sides), and the neighbour table says the same."""
    p = mechanics_patches(small.scene, small)
    edges = directed_edges(p)
    assert len(set(edges)) == len(edges)  # no directed edge twice
    have = set(edges)
    assert all(e[::-1] in have for e in edges)  # each once more, the other way round
    nb = p.neighbour
    assert nb.min() >= 0
    for k in range(len(p)):
        for e in range(4):
            assert k in nb[nb[k, e]]
    # the box's 12 edges are folds, flat joins are not
    x, n = centre_normals(p)
    for k in range(len(p)):
        for e in range(4):
            assert p.fold[k, e] == (n[k] @ n[nb[k, e]] < 0.5)


def test_same_patches_panels_and_readouts_as_the_box_path_on_that_mesh(small):
    """The arm's rectangles on the file's mesh (box path) and the file's faces (this path): the same
    nodes in the same order, the same electrodes, the same rest readouts bit for bit."""
    p_file, p_box = mechanics_patches(small.scene, small), mechanics_patches(arm(), small)
    assert np.array_equal(p_file.node_index, p_box.node_index) and p_file.electrodes == p_box.electrodes
    st = surface_settings("surface")
    r_file, r_box = SurfaceSolver(small.scene, small, st).solve(None), SurfaceSolver(arm(), small, st).solve(None)
    assert np.array_equal(r_file.K, r_box.K) and r_file.panels == r_box.panels


def test_bare_faces_are_refined_towards_an_electrode_face_edge(small):
    """An electrode face next to a bare face: the bare face's panels along their shared edge are at most
    h_edge wide across it (before the panel builder looked across patch edges: the whole face, 36 mm
    on the level-2 arm against h_edge 7.5 mm), the electrode face's carry the r^-1/2 weight there."""
    solver = SurfaceSolver(small.scene, small, surface_settings("surface"))
    h_edge = solver.settings.h_edge * solver.system.length
    assert refined_electrode_sides(solver.patches, solver.system.panels, h_edge) >= 2 * 16 * 4  # each electrode's four sides, from both faces


def refined_electrode_sides(p, pan, h_edge: float) -> int:
    """How many patch edges between an electrode and another face there are; asserting that on both
    sides the panels along each are at most ``h_edge`` (m) wide across it, and that the electrode's
    panels there carry the r^-1/2 weight towards it.  Collapsed edges (a triangle's apex) are no edges."""
    L = p.lengths()
    seen = 0
    for k in range(len(p)):
        for e, (d, c, _) in enumerate(EDGES):
            if p.collapsed[k, e]:
                continue
            mine, theirs = {r[0] for r in p.electrodes[k]}, {r[0] for r in p.electrodes[p.neighbour[k, e]]}
            if mine == theirs:
                continue
            sel = np.flatnonzero(pan.patch == k)
            lo, hi = pan.box[sel, 2 * d], pan.box[sel, 2 * d + 1]
            touch = (np.abs(lo - c) < 1e-9) | (np.abs(hi - c) < 1e-9)
            assert np.max((hi - lo)[touch]) * L[k, d] <= h_edge * (1 + 1e-9)
            if mine:
                assert np.all(pan.kind[sel[touch], d] != W_NONE)
            seen += 1
    return seen


# ------------------------------------------------------------------ the done-when check
def test_arm_from_a_file_gives_the_builtin_arms_readouts(tmp_path):
    """The paper's bending example at frames 20 and 40 (in two load steps), level 'surface': the
    built-in arm (3 x 3 x 15 cells, electrodes as rectangles inside 33 mm faces) against the arm through
    a mesh file (5 x 5 x 21 cells through the electrode edges, electrodes as faces).

    On the file's own mesh the rectangles and the faces give the same readouts bit for bit, so what
    differs is the mechanics mesh and the patches it gives.  Measured (and the same at frames 10, 20,
    40 of the 40-frame episode): rest readouts 0.196 % apart, calibrated c 0.28 % of the largest |c|,
    0.61 fF on the small opposite pairs.  The surface level's own error, against 'surface-x4': rest
    0.90 % (built-in), 0.74 % (file); c 0.13 %, 0.02 % of the largest |c|.  At 'surface-x4' the two
    bodies' rest readouts agree within 0.016 % and c within 0.18 %: what stays is the mechanics mesh
    (the built-in arm's own level 2 against level 3: 0.21 %).  Bounds: 1.5x the measured."""
    sc = arm()
    path = tmp_path / "arm.msh"
    write_mesh_file(body_mesh(sc, align_electrodes=True), path, "mm")
    fsc = file_scene(path)
    load = Bending(vx=20 * -0.613, vy=20 * -3.953, frames=2)  # 20 frames of the paper's rates per step
    st = surface_settings("surface")

    def readouts(scene, mech, frames):
        solver = SurfaceSolver(scene, mech, st)
        return np.array([solver.solve(None).C] + [solver.solve(f.u).C for f in frames])

    m_a, m_b = Mechanics(sc), Mechanics(fsc)
    assert m_b.n_dofs == 15609
    f_a, f_b = list(m_a.episode(load)), list(m_b.episode(load))
    A, B = readouts(sc, m_a, f_a), readouts(fsc, m_b, f_b)
    assert np.array_equal(B, readouts(sc, m_b, f_b))  # the arm's rectangles on the file's mesh
    assert np.max(np.abs(B[0] / A[0] - 1)) < 0.003
    cA, cB = A[1:] / A[0] - 1, B[1:] / B[0] - 1
    assert np.abs(cA).max() > 0.09  # the body bent: c up to about 0.1
    assert np.max(np.abs(cB - cA)) < 0.004 * np.abs(cA).max()
    assert np.max(np.abs((B[1:] - B[0]) - (A[1:] - A[0]))) < 0.9e-15  # F


# ------------------------------------------------------------------ the commands
def test_commands_compute_readouts_on_a_file_body_at_a_surface_level_only(tmp_path):
    """cfs-gen and cfs-sim refuse an air-grid level on a body from a file before any work (exit 2,
    naming the field); cfs-sim at 'surface' writes the episode's readouts."""
    import xarray as xr
    from typer.testing import CliRunner

    from cfsgen.cli import sim_app
    from cfsgen.gen_cli import gen_app

    write_mesh_file(body_mesh(arm_at(0), align_electrodes=True), tmp_path / "arm0.msh", "mm")
    cfg = tmp_path / "arm0.toml"
    cfg.write_text('base = "arm"\nname = "arm0"\nelectrodes = []\n[geometry.mesh]\npath = "arm0.msh"\nunit = "mm"\n'
                   '[discretisation]\nrest_anchor = "none"\n')  # the solver's own rest readouts (one rest solve)
    runner = CliRunner()
    out = tmp_path / "gen"
    res = runner.invoke(gen_app, ["--config", str(cfg), "--episodes", "1", "--frames", "1", "--es-level", "h20",
                                  "--out", str(out), "--quiet"])
    assert res.exit_code == 2 and "discretisation.electrostatics_level: 'h20' is an air-grid level" in res.output
    assert not (out / "arm0").exists()
    nc = tmp_path / "arm0.nc"
    res = runner.invoke(sim_app, ["arm0", "bending", "--config", str(cfg), "--frames", "1", "--es-level", "h20",
                                  "--out", str(nc), "-q"])
    assert res.exit_code == 2 and "--es-level surface" in res.output and not nc.exists()
    res = runner.invoke(sim_app, ["arm0", "bending", "--config", str(cfg), "--frames", "1", "--es-level", "surface",
                                  "--set", "vx=-24.5", "--set", "vy=-158.1", "--out", str(nc), "-q", "--threads", "1"])
    assert res.exit_code == 0, res.output
    with xr.open_dataset(nc) as ds:
        C, C_rest = ds["capacitance"].values, ds["capacitance_rest"].values
    assert C.shape[-1] == 24 and np.all(np.isfinite(C)) and np.all(C > 0)
    assert np.abs(C[-1] / C_rest - 1).max() > 0.02  # the paper's frame-40 load moved the readouts


@pytest.mark.slow
def test_arm_as_tetrahedra_gives_the_builtin_arms_readouts(tmp_path):
    """The check above with the file's hexahedra split into tetrahedra (3,150 of them on the same
    15,609 dofs: the split adds no node), level 'surface', the paper's bending at frames 20 and 40.

    Measured: against the built-in arm, rest readouts 0.390 % apart and c 0.341 % of the largest |c|
    (the file's hexahedra: 0.196 %, 0.281 %); against the file's hexahedra, 0.277 % and 0.290 %,
    falling to 0.155 % and 0.094 % at 'surface-x2', so what differs is the surface level's error on
    triangles (their own change from 'surface' to 'surface-x2': rest 0.643 %, c 0.216 %; the
    hexahedra's 0.528 %, 0.017 %) and the mechanics mesh (BENCHMARKS.md, "Any soft body:
    tetrahedra").  Bounds: 1.5x the measured."""
    from cfsgen.solvers.mechanics.mesh import tetrahedral_body

    sc = arm()
    path = tmp_path / "arm-tets.msh"
    write_mesh_file(tetrahedral_body(body_mesh(sc, align_electrodes=True)), path, "mm")
    fsc = file_scene(path)
    load = Bending(vx=20 * -0.613, vy=20 * -3.953, frames=2)
    st = surface_settings("surface")

    def readouts(scene, mech):
        solver = SurfaceSolver(scene, mech, st)
        return np.array([solver.solve(None).C] + [solver.solve(f.u).C for f in list(mech.episode(load))[1:]])

    m_b = Mechanics(fsc)
    assert m_b.n_dofs == 15609 and m_b.field.n_local == 10
    A, B = readouts(sc, Mechanics(sc)), readouts(fsc, m_b)
    assert np.max(np.abs(B[0] / A[0] - 1)) < 0.0059
    cA, cB = A[1:] / A[0] - 1, B[1:] / B[0] - 1
    assert np.abs(cA).max() > 0.09
    assert np.max(np.abs(cB - cA)) < 0.0051 * np.abs(cA).max()
