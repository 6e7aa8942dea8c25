"""Open-space capacitances of a deformed body by the boundary element method.

The independent check of the finite element solver's *deformed* frames: the
rest state's panels (:mod:`.panels`) are carried by the mechanics
displacement to the deformed surface, so the electrodes stretch and move
with it, and the same single-layer collocation as :mod:`.solver` runs on
them.  No air mesh, no air map, no outer boundary: the result is the
open-space value of the deformed body by construction.

Each deformed panel is made flat: its four displaced corners are projected
onto the plane through their mean with the normal of the diagonals' cross
product.  The integrals over a flat quadrilateral are exact
(:mod:`.polygon`), so the errors are the piecewise-constant charge (first
order in the smallest panel, as at rest) and the faceting of the curved
surface (second order in the panel size over the radius of curvature).
Both largely cancel in the ratio to the rest state on the same panels,
C_def / C_rest, which is what the finite element episodes report as their
calibrated readouts; ``cfs-bench deformed`` measures it.

Mirror symmetry is used only where the caller says the deformation has it
(a bend in a plane of symmetry); it is checked on the deformed panels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cfsgen.config import Scene
from cfsgen.solvers.bem.panels import Panels, PanelSettings, build_panels
from cfsgen.solvers.bem.fold import QUAD, folded_system, quad_rows
from cfsgen.solvers.bem.rectangle import FAR
from cfsgen.solvers.bem.solver import BemResult, maxwell_matrix
from cfsgen.solvers.bem.symmetry import characters, mirror_axes, panel_symmetry

log = logging.getLogger(__name__)

__all__ = ["QuadPanels", "rest_corners", "deformed_panels", "capacitances_bem"]

Displacement = Callable[[np.ndarray], np.ndarray]  # X (3, n) -> u (3, n), m


@dataclass
class QuadPanels:
    """Flat quadrilateral panels.

    Attributes
    ----------
    quads : (n, 4, 3) corners, m, counter-clockwise seen from the front (the
        side the normal points to).
    electrode, eps_behind, eps_front : as :class:`.panels.Panels`.
    """

    quads: np.ndarray
    electrode: np.ndarray
    eps_behind: np.ndarray
    eps_front: np.ndarray

    def __len__(self) -> int:
        return self.quads.shape[0]

    @property
    def centroids(self) -> np.ndarray:
        return self.quads.mean(axis=1)

    @property
    def normals(self) -> np.ndarray:
        return _diagonal_normals(self.quads)

    @property
    def areas(self) -> np.ndarray:
        q = self.quads
        a = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]) + np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0])
        return 0.5 * np.linalg.norm(a, axis=1)


def rest_corners(p: Panels) -> np.ndarray:
    """(n, 4, 3) corners of the axis-aligned rectangles ``p``, counter-clockwise about their normals."""
    n = len(p)
    k = p.axis
    ip, iq = (k + 1) % 3, (k + 2) % 3
    rows = np.arange(n)
    out = np.repeat(p.lo[:, None, :], 4, axis=1)
    # (p, q) of the corners in the right-handed frame (e_p, e_q, e_k): (lo, lo), (hi, lo), (hi, hi), (lo, hi)
    for c, (sp_, sq_) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        out[rows, c, ip] = np.where(sp_, p.hi[rows, ip], p.lo[rows, ip])
        out[rows, c, iq] = np.where(sq_, p.hi[rows, iq], p.lo[rows, iq])
    flip = p.sign < 0  # normal along -e_k: reverse the order
    out[flip] = out[flip][:, ::-1]
    return out


def _diagonal_normals(q: np.ndarray) -> np.ndarray:
    """(n, 3) unit normals of quadrilaterals ``q`` (n, 4, 3): the cross product of their diagonals."""
    n = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _flatten(q: np.ndarray) -> np.ndarray:
    """Project each quadrilateral's corners onto its mean plane (normal: :func:`_diagonal_normals`)."""
    c = q.mean(axis=1, keepdims=True)
    n = _diagonal_normals(q)
    return q - np.einsum("nc,nk->nck", np.einsum("nck,nk->nc", q - c, n), n)


def deformed_panels(p: Panels, displacement: Displacement | None) -> QuadPanels:
    """The rest panels ``p`` carried by ``displacement`` (None: the rest state) and made flat."""
    q = rest_corners(p)
    if displacement is not None:
        X = q.reshape(-1, 3).T
        q = q + np.asarray(displacement(X)).T.reshape(q.shape)
        q = _flatten(q)
    return QuadPanels(q, p.electrode.copy(), p.eps_behind.copy(), p.eps_front.copy())


def _check_symmetric(qp: QuadPanels, sym, axes, centre, tol: float) -> None:
    """Raise ValueError unless the deformed panels map onto each other under the mirrors."""
    cen = qp.centroids
    F = sym.fundamental
    for g, which in enumerate(characters(len(axes))[0]):  # the group's elements, in panel_symmetry's order
        img = cen[F].copy()
        for flag, a in zip(which, axes):
            if flag:
                img[:, a] = 2 * centre[a] - img[:, a]
        err = float(np.abs(img - cen[sym.perm[g]]).max())
        if err > tol:
            raise ValueError(f"the deformed panels are not symmetric about axes {axes} "
                             f"(mirror image {which} off by {err:.3g} m): solve without symmetry")


def capacitances_bem(
    scene: Scene,
    settings: PanelSettings,
    displacement: Displacement | None = None,
    axes: tuple[int, ...] = (),
    symmetry_tol: float = 1e-7,
    use_symmetry: bool = True,
) -> BemResult:
    """Open-space readouts (pF) of ``scene`` deformed by ``displacement`` (None: at rest).

    ``axes``: mirror planes through the rest body's centre that the
    deformation keeps (e.g. ``(0,)`` for a bend in the y-z plane); they must
    be mirror axes of the scene at rest, and the deformed panels are checked
    against them (``symmetry_tol``, m).  The panel grids carry the mirror
    lines of ``axes``; ``use_symmetry=False`` solves the full system on the
    same panels (for checking the split).
    """
    centre = scene.geometry.body.centre
    known = mirror_axes(scene)
    if any(a not in known for a in axes):
        raise ValueError(f"axes {axes}: the scene at rest is mirror-symmetric about {known} only")
    p = build_panels(scene, settings, {a: centre[a] for a in axes})
    sym = panel_symmetry(p, tuple(axes) if use_symmetry else (), centre)
    qp = deformed_panels(p, displacement)
    if axes and use_symmetry:
        _check_symmetric(qp, sym, tuple(axes), centre, symmetry_tol)
    F = sym.fundamental
    rows = quad_rows(qp.quads)
    cen, nrm = np.ascontiguousarray(qp.centroids[F]), np.ascontiguousarray(qp.normals[F])

    def assemble(perm, chi, row_kind, coef, e_rows):
        return folded_system(cen, nrm, rows, QUAD, perm, chi, row_kind, coef, e_rows, FAR)

    n_e = len(scene.electrodes)
    log.info("deformed BEM: %d panels, %d symmetry classes", len(qp), sym.order)
    K, timings = maxwell_matrix(qp, n_e, sym, assemble=assemble)
    pairs = scene.readout_pairs()
    C = np.array([-(K[j - 1, i - 1] + K[i - 1, j - 1]) / 2 for _, i, j in pairs])
    asym = max(abs(K[j - 1, i - 1] - K[i - 1, j - 1]) / abs(K[j - 1, i - 1]) for _, i, j in pairs)
    return BemResult(maxwell=K, C_pF=C * 1e12, asymmetry=float(asym), panels=len(qp), timings=timings)
