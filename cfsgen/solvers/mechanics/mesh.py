"""Structured hexahedral meshes of a scene's body, with named boundaries.

The body is a box, optionally hollowed by one box chamber (the actuator).  The
mesh is a tensor grid whose lines pass through every breakpoint of the
geometry (faces, chamber walls and, when asked, electrode edges), so that the
clamp, the tip face, the chamber walls and every electrode are exact unions
of mesh facets.  Cells inside the chamber are removed.  A chamber body's
cells may be graded towards the chamber's faces, and so towards its inner
edges (``Discretisation.corner_grading``).

Meshes are skfem :class:`~skfem.MeshHex` objects (trilinear geometry, exact for
boxes); the solvers put quadratic (27-node) fields on them.  A body with curved
cells (a cylinder's O-grid, :mod:`.roundmesh`; a mesh file's curved cells) is a
:class:`~skfem.MeshHex2` in the same :class:`BodyMesh`, and the fields on it are
isoparametric (:mod:`cfsgen.solvers.core.fem`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from skfem import MeshHex

from cfsgen.config import Discretisation, Scene

log = logging.getLogger(__name__)

__all__ = ["axis_nodes", "body_mesh", "mechanics_cells", "tetrahedral_body", "BodyMesh"]

_TOL = 1e-9  # m; geometric coincidence tolerance (meshes here are >= 0.1 mm)


def axis_nodes(breaks: list[float], h: float) -> np.ndarray:
    """Nodes along one axis through all ``breaks``, no interval longer than ``h``.

    Parameters
    ----------
    breaks : coordinates that must be nodes, m (any order, duplicates allowed).
    h : largest allowed cell size, m.
    """
    b = np.unique(np.round(np.asarray(breaks, dtype=float), 12))
    pieces = [b[:1]]
    for a, c in zip(b[:-1], b[1:]):
        n = max(1, int(np.ceil((c - a) / h - 1e-9)))
        pieces.append(np.linspace(a, c, n + 1)[1:])
    return np.concatenate(pieces)


# (cells across the section, cells along the body) per level, solid bodies.
# Our choice, measured on the arm's three paper examples by cfs-bench
# mechanics (every recorded output against level 4; the figures:
# BENCHMARKS.md, "Mechanics"): one cell across the section (level 0) cannot
# warp under a large twist; two (level 1) miss the plate's reaction moment
# under twist, from the section's torsion and from the bending layer that
# twist_elongate's stretch draws in before each rigid end.  Level 2
# (3 x 3 x 15, the arm's default) is the cheapest mesh within 0.5 % on every
# output.
SOLID_LEVELS: tuple[tuple[int, int], ...] = ((1, 10), (2, 10), (3, 15), (3, 30), (4, 40), (6, 60))
# cells through each chamber wall per level, chamber bodies
WALL_LEVELS: tuple[int, ...] = (1, 2, 3, 4, 6, 8)


def mechanics_cells(scene: Scene, disc: Discretisation | None = None) -> dict[str, float]:
    """Cell-size targets of the mechanics mesh for a discretisation level (a cylinder: its O-grid's
    cells per quarter circle and from the core to the mantle, and the axial size target).

    Solid bodies (the arm): ``(cells_xy, cells_z)`` quadratic cells across
    the section and along the length from :data:`SOLID_LEVELS`; explicit
    ``cells_xy`` without ``cells_z`` gives ``cells_z = 10 cells_xy`` (aspect
    ratio 1).  Chamber bodies (the actuator): ``cells_xy`` cells through each
    3 mm wall from :data:`WALL_LEVELS`, and a matching in-plane size.  These
    presets are our choice; ``cfs-bench mechanics`` measures them.
    """
    disc = disc or scene.discretisation
    size = scene.geometry.body.size
    if scene.geometry.cylinder is not None:  # the O-grid's counts (cfsgen.solvers.mechanics.roundmesh)
        from cfsgen.solvers.mechanics.roundmesh import round_cells

        nq, nr, nz = round_cells(scene, disc)
        return {"cells_quarter": float(nq), "cells_radial": float(nr), "h_z": size[2] / nz}
    if scene.geometry.chamber is None:
        nxy, nz = SOLID_LEVELS[disc.level]
        if disc.cells_xy is not None:
            nxy, nz = disc.cells_xy, 10 * disc.cells_xy
        nz = disc.cells_z or nz
        return {"h_x": size[0] / nxy, "h_y": size[1] / nxy, "h_z": size[2] / nz}
    nxy = disc.cells_xy or WALL_LEVELS[disc.level]
    wall = min(
        min(c - b for b, c in zip(scene.geometry.body.lo, scene.geometry.chamber.lo)),
        min(b - c for b, c in zip(scene.geometry.body.hi, scene.geometry.chamber.hi)),
    )
    h_wall = wall / nxy
    h_plane = 4 * wall / nxy if disc.cells_z is None else size[2] / disc.cells_z
    return {"h_x": h_plane, "h_y": min(h_plane, size[1] / 2), "h_z": h_plane, "h_wall": h_wall}


@dataclass(frozen=True)
class BodyMesh:
    """A hexahedral body mesh (trilinear :class:`~skfem.MeshHex` or curved :class:`~skfem.MeshHex2`)
    and the facet sets of its named boundaries."""

    mesh: MeshHex  # or a MeshTet / MeshTet2 of a mesh file's tetrahedra
    boundaries: dict[str, np.ndarray]

    @property
    def electrode_names(self) -> list[str]:
        return sorted((k for k in self.boundaries if k.startswith("electrode_")), key=lambda k: int(k.split("_")[1]))


def _chamber_breaks(lo: float, hi: float, clo: float, chi: float, h_wall: float) -> list[float]:
    """Wall breakpoints: the walls get cells of size <= h_wall."""
    out = [lo, hi, clo, chi]
    for a, c in ((lo, clo), (chi, hi)):
        out += list(np.linspace(a, c, max(1, int(np.ceil((c - a) / h_wall - 1e-9))) + 1))
    return out


def _doubling(room: float, h_min: float, h_max: float) -> list[float]:
    """Cell sizes from ``min(h_min, h_max)``, doubling up to ``h_max``, while half a next cell fits in ``room``."""
    sizes, at, size = [], 0.0, min(h_min, h_max)
    while size < h_max and at + 1.5 * size <= room + _TOL:
        sizes.append(size)
        at += size
        size = min(2 * size, h_max)
    return sizes


def _equal_cells(length: float, h_max: float, neighbour: float) -> int:
    """How many equal cells fill ``length``: none above ``h_max`` nor above twice ``neighbour``."""
    return max(1, int(np.ceil(length / h_max - 1e-9)), int(np.ceil(length / (2 * neighbour) - 1e-9)))


def _graded_breaks(lo: float, hi: float, clo: float, chi: float, h_min: float, h_wall: float, h_span: float) -> list[float]:
    """Nodes of one axis through a chamber's walls and span, graded towards the chamber faces ``clo``, ``chi``.

    On both sides of each face, into the wall (cells up to ``h_wall``) and
    into the chamber's span (up to ``h_span``), the cells double from
    ``h_min``; the rest of each wall and the span's middle are split into
    equal cells no larger than those sizes and at most twice their graded
    neighbours, so that no two neighbouring cells differ by more than 2x.
    Why: the walls meet at the chamber's inner edges, re-entrant edges whose
    stresses are singular, and cells that do not shrink towards them in every
    direction converge slowly (BENCHMARKS.md, "Actuator mechanics: graded
    towards the chamber's edges").
    """
    out = [lo, clo, chi, hi]
    for face, outer in ((clo, lo), (chi, hi)):  # the walls, from the chamber face outwards
        sign = np.sign(outer - face)
        sizes = _doubling(abs(outer - face), h_min, h_wall)
        at = np.cumsum([0.0] + sizes)
        n = _equal_cells(abs(outer - face) - at[-1], h_wall, sizes[-1] if sizes else h_wall)
        out += [face + sign * a for a in at[1:]] + list(np.linspace(face + sign * at[-1], outer, n + 1)[1:-1])
    sizes = _doubling(0.5 * (chi - clo), h_min, h_span)  # the span, from both faces inwards
    at = np.cumsum([0.0] + sizes)
    out += [clo + a for a in at[1:]] + [chi - a for a in at[1:]]
    n = _equal_cells(chi - clo - 2 * at[-1], h_span, sizes[-1] if sizes else h_span)
    out += list(np.linspace(clo + at[-1], chi - at[-1], n + 1)[1:-1])
    return out


def body_mesh(scene: Scene, disc: Discretisation | None = None, align_electrodes: bool = False) -> BodyMesh:
    """The structured hexahedral mesh of ``scene``'s body.

    Parameters
    ----------
    scene : the scene.
    disc : resolution (defaults to ``scene.discretisation``).
    align_electrodes : put mesh lines on every electrode edge so that each
        electrode is a union of boundary facets (needed by electrostatics;
        mechanics does not need it).  Electrode facet sets are named
        ``electrode_<n>`` (1-based) either way, but only cover the electrode
        exactly when aligned.
    """
    g = scene.geometry
    if g.cylinder is not None:  # a cylinder's O-grid of curved cells, its electrodes always on facets
        from cfsgen.solvers.mechanics.roundmesh import round_body_mesh

        return round_body_mesh(scene, disc)
    lo, hi = g.body.lo, g.body.hi
    disc = disc or scene.discretisation
    h = mechanics_cells(scene, disc)
    breaks: list[list[float]] = [[lo[k], hi[k]] for k in range(3)]
    if g.chamber is not None:
        for k in range(3):
            if disc.corner_grading:
                h_span = h[("h_x", "h_y", "h_z")[k]]
                breaks[k] += _graded_breaks(lo[k], hi[k], g.chamber.lo[k], g.chamber.hi[k], h_span / 2**disc.corner_grading,
                                            h["h_wall"], h_span)
            else:
                breaks[k] += _chamber_breaks(lo[k], hi[k], g.chamber.lo[k], g.chamber.hi[k], h["h_wall"])
    if align_electrodes:
        for place in scene.electrode_placements():
            breaks[place.s_axis] += list(place.s)
            breaks[2] += list(place.z)
    axes = [axis_nodes(breaks[k], h[key]) for k, key in enumerate(("h_x", "h_y", "h_z"))]
    mesh = MeshHex.init_tensor(*axes)
    if g.chamber is not None:
        c = mesh.p[:, mesh.t].mean(axis=1)
        inside = np.all([(c[k] > g.chamber.lo[k]) & (c[k] < g.chamber.hi[k]) for k in range(3)], axis=0)
        mesh = mesh.remove_elements(np.nonzero(inside)[0])
    return BodyMesh(mesh=mesh, boundaries=_named_boundaries(mesh, scene))


def _named_boundaries(mesh: MeshHex, scene: Scene) -> dict[str, np.ndarray]:
    g = scene.geometry
    lo, hi = g.body.lo, g.body.hi
    bf = mesh.boundary_facets()
    mid = mesh.p[:, mesh.facets[:, bf]].mean(axis=1)  # (3, n_boundary_facets)
    out: dict[str, np.ndarray] = {}
    face_z = {"z-": lo[2], "z+": hi[2]}
    out["clamp"] = bf[np.abs(mid[2] - face_z[g.clamp]) < _TOL]
    out["tip"] = bf[np.abs(mid[2] - face_z[g.tip]) < _TOL]
    outer = np.zeros(bf.size, dtype=bool)
    for k in range(3):
        outer |= (np.abs(mid[k] - lo[k]) < _TOL) | (np.abs(mid[k] - hi[k]) < _TOL)
    out["outer"] = bf[outer]
    if g.chamber is not None:
        out["chamber"] = bf[~outer]
    for n, e in enumerate(scene.electrode_placements(), start=1):
        sel = (
            (np.abs(mid[e.normal_axis] - e.plane) < _TOL)
            & (mid[e.s_axis] > e.s[0]) & (mid[e.s_axis] < e.s[1])
            & (mid[2] > e.z[0]) & (mid[2] < e.z[1])
        )
        out[f"electrode_{n}"] = bf[sel]
    return out


def tetrahedral_body(body: BodyMesh) -> BodyMesh:
    """``body``'s straight-sided hexahedra split into six tetrahedra each, its named boundaries kept.

    The split is skfem's :meth:`~skfem.MeshHex.to_meshtet` (every hexahedron along its diagonal from
    corner 0, conforming on a structured mesh), each tetrahedron's corners ordered for a positive
    volume (the file check refuses inverted elements); each boundary quadrilateral becomes the two boundary
    triangles whose corners are among its own.  For the box arm meshed as tetrahedra (the check of
    the tetrahedral mechanics and surface against the hexahedral ones, tests and docs/meshes.md).
    """
    from cfsgen.solvers.core.fem import is_curved

    if not isinstance(body.mesh, MeshHex) or is_curved(body.mesh):
        raise ValueError("tetrahedral_body: needs a straight-sided hexahedral mesh (an skfem MeshHex)")
    from skfem import MeshTet

    split = body.mesh.to_meshtet()
    t = split.t.copy()
    P = split.p[:, t]  # (3, 4, n)
    vol = np.einsum("in,in->n", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0], axis=0))
    t[1:3, vol < 0] = t[2:0:-1, vol < 0]  # every tetrahedron positively oriented, as gmsh writes them
    tets = MeshTet(split.p, t)
    bf = tets.boundary_facets()
    key = {tuple(sorted(c)): f for f, c in zip(bf, tets.facets[:, bf].T.tolist())}
    quads = body.mesh.facets
    out = {}
    for name, facets in body.boundaries.items():
        found = []
        for q in np.asarray(facets):
            c = quads[:, q].tolist()
            found += [key[k] for k in (tuple(sorted(t)) for t in _triangles(c)) if k in key]
        if len(found) != 2 * len(facets):
            raise RuntimeError(f"tetrahedral_body: boundary {name!r}: {len(found)} triangles for {len(facets)} quadrilaterals")
        out[name] = np.sort(np.array(found, dtype=np.int64))
    return BodyMesh(mesh=tets, boundaries=out)


def _triangles(c: list[int]) -> list[list[int]]:
    """The four triangles of three corners each of a quadrilateral ``c`` (two of them are its split)."""
    return [[c[a] for a in range(4) if a != skip] for skip in range(4)]
