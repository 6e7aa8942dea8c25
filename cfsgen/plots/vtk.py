"""The deformed body per frame as VTU files (meshio), for stepping through in ParaView.

Each frame's file holds the body's hexahedra (or tetrahedra) at their deformed vertex
positions with the displacement (m) as point data, and the electrodes as
polylines (cell data ``electrode``, 1-based) on the deformed surface (the
built-in scenes' electrode rectangles; a body from a mesh file has none).  A
``.pvd`` collection indexes the frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cfsgen.config import Scene

__all__ = ["write_vtk_series", "vtk_hex_order"]


def write_vtk_series(scene: Scene, fields: list[tuple[int, np.ndarray]], folder: str | Path, potentials=None) -> list[Path]:
    """Write ``folder/frame_XXXX.vtu`` for every (frame, u) and ``folder/episode.pvd``.

    Parameters
    ----------
    scene : the scene (its discretisation must be the one ``u`` was computed on).
    fields : (frame number, mechanics displacement (n_dofs,), m) pairs.
    folder : output folder (created).
    potentials : optional {frame: (points (n, 3) m, cells (m, 8) hex vertex numbers, phi (n,) V)}
        of one excitation, written as ``frame_XXXX_potential.vtu``.
    """
    import meshio

    from cfsgen.io import atomic_path
    from cfsgen.plots.figures import electrode_outlines
    from cfsgen.solvers.core.fem import is_tetrahedral
    from cfsgen.solvers.mechanics import Mechanics

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mech = Mechanics(scene)
    mesh = mech.body.mesh
    nv = mesh.nvertices
    outlines = electrode_outlines(scene)
    # the cells by their corners: VTK's linear tetrahedron takes skfem's corner order as it is
    cells = ("tetra", mesh.t.T) if is_tetrahedral(mesh) else ("hexahedron", mesh.t.T[:, vtk_hex_order(mesh)])
    written = []
    for frame, u in fields:
        U = u.reshape(-1, 3)[:nv]  # skfem's Q2 numbering starts with the mesh vertices
        pts = mesh.p.T + U
        line_pts, line_cells, line_ids = [], [], []
        off = nv
        for k, P in enumerate(outlines, start=1):
            xe = (P + mech.displacement_at(u, P)).T
            line_pts.append(xe)
            m = xe.shape[0]
            line_cells.append(np.stack([np.arange(m - 1), np.arange(1, m)], axis=1) + off)
            line_ids.append(np.full(m - 1, k))
            off += m
        all_pts = np.vstack([pts, *line_pts])
        disp = np.vstack([U, np.zeros((all_pts.shape[0] - nv, 3))])
        blocks, ids = [cells], [np.zeros(mesh.nelements, dtype=int)]
        if line_cells:  # a body from a mesh file has no electrode rectangles to outline
            blocks.append(("line", np.vstack(line_cells)))
            ids.append(np.concatenate(line_ids))
        out = meshio.Mesh(all_pts, blocks, point_data={"displacement": disp}, cell_data={"electrode": ids})
        target = folder / f"frame_{frame:04d}.vtu"
        with atomic_path(target, suffix=".vtu") as tmp:
            meshio.write(tmp, out, file_format="vtu")
        written.append(target)
        if potentials and frame in potentials:
            p, cells, phi = potentials[frame]
            pot = meshio.Mesh(p, [("hexahedron", cells)], point_data={"potential": phi})
            target = folder / f"frame_{frame:04d}_potential.vtu"
            with atomic_path(target, suffix=".vtu") as tmp:
                meshio.write(tmp, pot, file_format="vtu")
            written.append(target)
    pvd = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "<Collection>"]
    pvd += [f'<DataSet timestep="{f}" file="frame_{f:04d}.vtu"/>' for f, _ in fields]
    pvd += ["</Collection>", "</VTKFile>"]
    from cfsgen.io import atomic_write_text

    atomic_write_text(folder / "episode.pvd", "\n".join(pvd) + "\n")
    return written


def vtk_hex_order(mesh) -> np.ndarray:
    """Permutation of skfem's local hexahedron vertices into VTK's order.

    VTK wants the bottom face counter-clockwise, then the top face
    (000, 100, 110, 010, 001, 101, 111, 011 in local x, y, z).  The
    structured meshes here order every cell alike, so the first cell's
    vertex positions give the permutation.
    """
    c = mesh.p[:, mesh.t[:, 0]].T
    bits = (c - c.min(axis=0) > 0.5 * (c.max(axis=0) - c.min(axis=0))).astype(int)
    code = {tuple(b): i for i, b in enumerate(bits)}
    vtk = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    return np.array([code[v] for v in vtk])
