"""The surface boundary element solve: settings, the per-scene solver, a frame's result.

Formulation (as the flat-panel solver :mod:`cfsgen.solvers.bem.solver`): the
potential is the single layer of the *total* surface charge ``s = sigma /
eps0`` (V/m), so open space is exact.  Collocation at each panel's centre
(u, v) = (1/2, 1/2):

* electrode panel: ``sum_j S_ij c_j = V_i`` (the electrode's potential);
* bare dielectric panel (``e_b`` behind, ``e_f`` in front): no free charge,
  ``e_f E_n^+ = e_b E_n^-`` with ``E_n^+- = E_pv +- s / 2``, i.e.
  ``c_i b_i(x_i) - kappa_i sum_j D_ij c_j = 0``, ``kappa = 2 (e_b - e_f) / (e_b + e_f)``.

Free charge of electrode e: the sum over its panels of
``eps0 ((e_f - e_b) E_pv + (e_f + e_b) s / 2)`` integrated; the second term
exactly (``c_j`` times the panel's weighted area), the first as
``E_pv(x_j) / b_j(x_j)`` times that area (the normal field taken
proportional to the panel's density, which at an edge is the r^-1/2 law).
``K[:, e]``: the free charges with electrode e at 1 V; readouts
``C_ij = -(K_ij + K_ji) / 2``.  Dense LU (LAPACK via scipy, BLAS-3) for all
excitations at once.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import scipy.linalg as sla
from scipy.spatial import cKDTree

from cfsgen.solvers.core import cellwise
from cfsgen.solvers.core.extrapolation import extrapolate
from cfsgen.solvers.core.blas import single_threaded_blas
from cfsgen.solvers.bem.surface.geometry import SurfaceGeometryError
from cfsgen.solvers.bem.surface.kernels import assemble_rows, near_trees, panel_points_rows, tree_size
from cfsgen.solvers.bem.surface.mirror import REL_TOL, Mirrors, find_mirrors, group
from cfsgen.solvers.bem.surface.panels import Panels, build_panels
from cfsgen.solvers.bem.surface.patches import EDGES, Patches, electrode_width, mechanics_patches, sheet_gap
from cfsgen.solvers.bem.surface.quadrature import duffy_rule, gauss_square, weight_at, param_map
from cfsgen.solvers.bem.surface.triangles import collapsed_area_element

__all__ = ["EPS0", "KeptFactor", "SurfaceSettings", "SurfaceResult", "SurfaceSystem", "SurfaceSolver", "solve_patches"]

EPS0 = 8.8541878128e-12  # F/m


@dataclass(frozen=True)
class SurfaceSettings:
    """Panel and quadrature parameters (every default is OUR choice; ``cfsgen.bench.surface`` measures them).

    Sizes are relative to ``length`` (m): the smallest electrode width of a
    scene (:meth:`SurfaceSolver`), or 1 for the test bodies.

    Attributes
    ----------
    h_max : largest panel side / length.
    h_edge : panel width across an electrode edge next to it / length.
    h_body : panel width across a body edge (fold) next to it / length.
    h_sheet : largest panel side / the distance to the nearest other sheet of the surface (a wall's
        other face, a gap's far side: :func:`.patches.sheet_gap`), or None: no such bound.
    growth : panel width across a feature at most ``growth`` times its distance from it.
    edge_weights : r^-1/2 weighted basis on electrode panels along their edges.
    q_far, far_ratio : far rule q x q Gauss where distance > far_ratio * panel diameter.
    q_far2, far2_ratio : the coarser far rule beyond far2_ratio diameters (None: off).
    q_near, near_ratio, max_depth : recursive near rule (pieces at > near_ratio of their size).
    tree_levels : levels of that subdivision computed once per panel and frame (the rest per point);
        the rule is the same at any value, only its cost changes.
    n_radial, n_angular : Duffy self rule per triangle.
    solve_rtol, max_corrections : a frame's solve after the first of an episode corrects the previous
        frame's charges with a kept LU factorisation (:class:`KeptFactor`) until every excitation's
        residual is below ``solve_rtol`` of its right-hand side; a fresh factorisation when that takes
        more than ``max_corrections`` steps or a step contracts the residual by less than half.
    """

    h_max: float = 1.5  # measured on the arm at rest (BENCHMARKS.md, "Surface boundary elements"): 3.0
    h_edge: float = 0.25  # read layer 2 1.2 % low against the finest level, 1.5 0.8 % for 15 % more panels
    h_body: float = 1.0
    # Our choice, measured on the actuator's 3 mm walls (BENCHMARKS.md, "Surface boundary elements", the
    # actuator, and "The actuator's reference at 100k panels"): panels up to two wall thicknesses wide
    # bring `surface`'s c about three times closer to the converged solution than no bound, the nearest
    # to it of the settings that cost no more; no effect where the other sheet is further than
    # h_max / h_sheet (the arms, 100 mm across: the same panels)
    h_sheet: float | None = 2.0
    growth: float = 1.0
    edge_weights: bool = True
    # The rules below are set by their error against a much finer set (5 x 5 far Gauss beyond 4
    # diameters, 6 x 6 near pieces at 2.5 sizes, 16 x 32 Duffy): on the arm's bending example these
    # move the readouts by 2e-5 at rest and c by 2e-5 of the largest |c| (BENCHMARKS.md, "Surface
    # boundary elements"), fifty times below the discretisation's own error; finer rules cost time
    # and change nothing a user can see.
    q_far: int = 3
    far_ratio: float = 2.5
    q_far2: int = 2
    far2_ratio: float | None = 5.0
    q_near: int = 3
    near_ratio: float = 1.5
    max_depth: int = 10
    tree_levels: int = 2  # near pieces shared by every point per frame: speed only (the same rule)
    solve_rtol: float = 1e-8  # the kept factorisation's corrections stop at this residual (C within ~1e-9)
    max_corrections: int = 12
    n_radial: int = 6  # on the square piece round the point (elongated panels' ends have the near rule)
    n_angular: int = 12

    def refined(self, k: float) -> "SurfaceSettings":
        """These settings with every panel size halved ``k`` times (a refinement sequence; k = -0.5:
        every size times sqrt(2))."""
        f = 0.5**k
        return replace(self, h_max=self.h_max * f, h_edge=self.h_edge * f, h_body=self.h_body * f,
                       h_sheet=None if self.h_sheet is None else self.h_sheet * f)

    def key(self) -> str:
        """A short stable string naming these settings (caches, datasets).

        A setting that is None (off) is left out, so that adding an optional one keeps the keys of
        every earlier setting (and the caches and datasets that carry them)."""
        blob = ",".join(f"{k}={v}" for k, v in sorted(asdict(self).items()) if v is not None)
        return "surface-" + hashlib.sha256(blob.encode()).hexdigest()[:12]


@dataclass
class SurfaceResult:
    """One frame's surface solve.

    Attributes
    ----------
    K : (n_e, n_e) Maxwell capacitance matrix, F (column e: free charges with electrode e at 1 V).
    C : readouts, F: ``-(K_ij + K_ji) / 2`` for the scene's ``readout_pairs()`` (layer-major, the
        order of the finite element solver's ``CapacitanceResult.C``); empty for bare patches.
    asymmetry : largest ``|K_ij - K_ji| / |K_ij|`` over the readouts (collocation is not Galerkin:
        a measure of the discretisation error).
    panels : number of panels (unknowns).
    iterations : corrections with a kept factorisation (0: a fresh LU; with mirror planes, the most of
        any class).
    mirrors : mirror planes the solve used (:mod:`.mirror`; 0: the full system).
    timings : s, "geometry", "assembly", "solve", "total".
    points : (n, 3) panel centres (collocation points) on the deformed surface, m.
    charge : (n, n_e) free + polarisation charge of each panel per excitation, C (total charge
        s eps0 times the weighted area), for VTK output.
    electrode : (n,) electrode of each panel or -1.
    """

    K: np.ndarray
    C: np.ndarray
    asymmetry: float
    panels: int
    iterations: int = 0
    mirrors: int = 0
    timings: dict = field(default_factory=dict)
    points: np.ndarray | None = None
    charge: np.ndarray | None = None
    electrode: np.ndarray | None = None


@dataclass
class KeptFactor:
    """The LU factorisation of one frame's system, kept to correct the next frames' solves.

    A frame's system differs from a recent one's by the deformation between them, so the
    kept factorisation of the recent one inverts it approximately: the corrections
    ``x += LU^-1 (b - A x)``, started from the last frames' charges extrapolated, contract the
    residual by about 10x a step even 40 frames from the factorised one (BENCHMARKS.md,
    "Surface boundary elements"), each step two BLAS-3 products instead of a factorisation.
    One per episode (:class:`SurfaceSolver`), so that its frames' numbers depend on that
    episode alone.
    """

    lu: tuple | None = None
    history: list = field(default_factory=list)  # the last frames' charges, newest first (at most 4)
    factorisations: int = 0
    # with mirror planes (:mod:`.mirror`), one kept factorisation per (planes, class), counted in the total above
    parts: dict = field(default_factory=dict)

    def start(self) -> np.ndarray:
        """The first guess: the cubic through the last four frames' charges (frames are even load
        steps; :mod:`cfsgen.solvers.core.extrapolation`).  Measured on the arm's paper examples:
        2.49 and 2.95 corrections per frame (bending, twist_bend) against 3.49 and 3.00 from the
        secant (BENCHMARKS.md, "Surface boundary elements")."""
        return extrapolate(self.history, 3)

    def keep(self, x: np.ndarray) -> None:
        self.history = [x, *self.history[:3]]


def _corrected(A: np.ndarray, rhs: np.ndarray, kept: KeptFactor, rtol: float, max_steps: int):
    """Solution of ``A x = rhs`` by corrections with ``kept``'s factorisation, and the steps; None if too slow."""
    x = kept.start()
    norm_b = np.linalg.norm(rhs, axis=0)
    # a column without right-hand side (an electrode with no part in a mirror class) is measured against
    # the largest (every column has one in the full system: unchanged there)
    norm_b = np.where(norm_b > 0, norm_b, norm_b.max())
    last = np.inf
    for step in range(max_steps + 1):
        r = rhs - A @ x
        res = float(np.max(np.linalg.norm(r, axis=0) / norm_b))
        if res <= rtol:
            return x, step
        if not np.isfinite(res) or res > 0.5 * last or step == max_steps:
            return None, step
        last = res
        x += sla.lu_solve(kept.lu, r, check_finite=False)
    return None, max_steps


class SurfaceSystem:
    """Panels on patches and their reference-only data; :meth:`solve` for given deformed nodes.

    ``mirrors``: solve a frame whose surface is symmetric in some of the panels' mirror planes
    (:mod:`.mirror`) by their classes, on one fundamental domain (the same readouts to rounding, 2^m
    times less assembly); False: always the full system.  ``panels``: these panels instead of
    building them from the settings (a fundamental domain's).
    """

    def __init__(self, patches: Patches, settings: SurfaceSettings, length: float = 1.0, n_electrodes: int | None = None,
                 mirrors: bool = True, panels: Panels | None = None):
        self.patches = patches
        self.settings = st = settings
        self.length = float(length)
        if panels is None:
            h_max = st.h_max * length
            if st.h_sheet is not None:  # panels no wider than h_sheet times the gap to the nearest other sheet
                h_max = np.minimum(h_max, st.h_sheet * sheet_gap(patches, h_max / st.h_sheet))
            panels = build_panels(patches, h_max, st.h_edge * length, st.h_body * length, st.growth, st.edge_weights)
        self.panels: Panels = panels
        p = self.panels
        self.n_electrodes = patches.n_electrodes if n_electrodes is None else n_electrodes
        self.far_rule = gauss_square(st.q_far)
        self.far2_rule = gauss_square(st.q_far2)
        self.near_rule = gauss_square(st.q_near)
        self.self_rule = duffy_rule(st.n_radial, st.n_angular)
        on = p.electrode >= 0
        # density of each panel's basis at its own collocation point (1 unless weighted)
        self.b_self = (weight_at(param_map(0.5, p.kind[:, 0]), p.kind[:, 0])
                       * weight_at(param_map(0.5, p.kind[:, 1]), p.kind[:, 1]))
        self.kappa = np.where(on, 0.0, 2 * (p.eps_behind - p.eps_front) / (p.eps_behind + p.eps_front))
        self.rhs = (p.electrode[:, None] == np.arange(self.n_electrodes)[None, :]).astype(float)
        self._apex = _collapsed_corners(patches, p)
        self._ref_geometry = None
        self._ref_geometry = g = self.geometry(patches.nodes)
        X = patches.nodes.reshape(-1, 3)
        self._mirror_tol = REL_TOL * float(np.linalg.norm(X.max(axis=0) - X.min(axis=0)))
        self.mirrors = find_mirrors(p, g["centre"], g["diam"], g["area_w"], self.b_self, patches.nodes) if mirrors else ()
        self._halves: dict = {}  # planes' axes -> (Mirrors, the system of their fundamental panels)

    def __len__(self) -> int:
        return len(self.panels)

    # ------------------------------------------------------------------ geometry
    def geometry(self, patch_nodes: np.ndarray, contact: bool = True) -> dict:
        """Per-panel geometry on patches with nodes ``patch_nodes`` (n_patches, 9, 3), m; checked.

        Raises :class:`SurfaceGeometryError` for a degenerate panel or (``contact``) a self-touching
        surface; a fundamental domain's caller checks contact over all its images instead.
        """
        p = self.panels
        nodes = np.ascontiguousarray(patch_nodes[p.patch])
        # 3 x 3 check points (Gauss points of the far rule when q_far = 3) and the centre
        fp, fw = self.far_rule
        f2p, f2w = self.far2_rule
        corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
        (xf, nf, jf), (xm, nm, jm), (xk, nk, jk), (x2, _, j2) = self._points(nodes, (fp, np.array([[0.5, 0.5]]), corners, f2p))
        centre = xm[:, 0]
        normal = nm[:, 0]
        # degenerate: the area element collapses, or the normal turns over within the panel
        cos_f, cos_k = np.einsum("nk,nmk->nm", normal, nf), np.einsum("nk,nmk->nm", normal, nk)
        if self._apex is not None:
            # A corner on a collapsed edge (a triangle's apex) has area element 0 at rest and a normal 0 / 0,
            # so it cannot enter the comparison with the rest's smallest area element: that would fire at
            # rest, and a NaN cosine would hide a turned normal.  It is checked instead by the triangle's own
            # area element there (the zero of the collapse divided out, .triangles.collapsed_area_element):
            # its size against the rest's, pointwise with the same 1e-6, and its direction (the surface's
            # normal at the apex) against the centre's.  Panels off collapsed edges (every hex27 panel) have
            # no such corner and keep the check as it was, bit for bit.
            i, c = self._apex[0], self._apex[1]
            jk, cos_k = jk.copy(), cos_k.copy()
            jk[i, c], cos_k[i, c] = np.inf, 1.0
            g_apex = collapsed_area_element(patch_nodes[p.patch[i]], *self._apex[2:])
            apex_area = np.linalg.norm(g_apex, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                apex_cos = np.einsum("nk,nk->n", normal[i], g_apex) / apex_area
        jmin = np.minimum(jf.min(axis=1), jk.min(axis=1))
        area_w = (jf * fw[None]).sum(axis=1)
        turn = np.minimum(cos_f.min(axis=1), cos_k.min(axis=1))
        if self._ref_geometry is not None:
            shrunk = jmin <= 1e-6 * self._ref_geometry["jmin"]
            ratio = jmin / self._ref_geometry["jmin"]
            if self._apex is not None:
                np.minimum.at(turn, i, np.nan_to_num(apex_cos, nan=-1.0))  # a vanished apex normal turns
                np.minimum.at(ratio, i, apex_area / self._ref_geometry["apex_area"])
                shrunk[i[apex_area <= 1e-6 * self._ref_geometry["apex_area"]]] = True
            bad = np.flatnonzero(shrunk | (turn < 0.0))
            if bad.size:
                k = int(bad[0])
                raise SurfaceGeometryError(
                    "degenerate_panel", f"{bad.size} panel(s) degenerate, first {k} of patch {int(p.patch[k])} at "
                    f"{centre[k].round(5).tolist()} m (area ratio {ratio[k]:.3g}, normal cosine {turn[k]:.3g})")
        diam = np.max(np.linalg.norm(xk - centre[:, None, :], axis=-1), axis=1) * 2.0
        g = {"far2_x": np.ascontiguousarray(x2), "far2_w": np.ascontiguousarray(j2 * f2w[None]),
             "nodes": nodes, "centre": centre, "normal": normal, "diam": diam, "area_w": area_w,
             "far_x": np.ascontiguousarray(xf), "far_w": np.ascontiguousarray(jf * fw[None]), "jmin": jmin}
        if self._apex is not None:
            g["apex_area"] = apex_area
        # every entry starts from the farthest rule, its points flat (point g of panel j at g n + j)
        x, w = (g["far2_x"], g["far2_w"]) if self.settings.far2_ratio is not None else (g["far_x"], g["far_w"])
        g["farthest"] = np.ascontiguousarray(np.concatenate([x.transpose(2, 1, 0), w.T[None]]).reshape(4, -1))
        g.update(self._trees(nodes))
        if self._ref_geometry is not None and contact:
            self._check_contact(g)
        return g

    def _points(self, nodes: np.ndarray, rules: tuple) -> list:
        """(x, unit normal, jw) of every panel at each rule's points (:func:`.quadrature.panel_points`, by numba)."""
        p = self.panels
        uv = np.ascontiguousarray(np.concatenate(rules))
        x = np.empty((len(p), len(uv), 3))
        J = np.empty_like(x)
        cellwise.fill(panel_points_rows, (nodes, p.box, p.kind, uv), len(p), (x, J))
        a = np.linalg.norm(J, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):  # 0 / 0 at a triangle's apex (see geometry)
            nrm = J / a[..., None]
        out, k = [], 0
        for r in rules:
            out.append((x[:, k:k + len(r)], nrm[:, k:k + len(r)], a[:, k:k + len(r)]))
            k += len(r)
        return out

    def _trees(self, nodes: np.ndarray) -> dict:
        """The near trees of every panel (:func:`.kernels.near_trees`) on panel nodes ``nodes``."""
        p = self.panels
        n, levels = len(p), int(self.settings.tree_levels)
        T = tree_size(levels)
        gp, gw = self.near_rule
        t = {"tbox": np.zeros((n, T, 4)), "tc": np.zeros((n, T, 3)), "tsize": np.zeros((n, T)),
             "tchild": -np.ones((n, T, 4), dtype=np.int64), "tx": np.zeros((n, T, gw.size, 3)),
             "tw": np.zeros((n, T, gw.size))}
        cellwise.fill(near_trees, (nodes, p.box, p.kind, gp, gw, levels), n,
                      (t["tbox"], t["tc"], t["tsize"], t["tchild"], t["tx"], t["tw"]))
        return t

    def _check_contact(self, g: dict) -> None:
        """Raise if two panels come within a quarter of the smaller's size and 10x closer than at rest.

        Neighbouring panels keep their distance under any deformation that does not degenerate them (that
        is :meth:`geometry`'s other check), so a tenfold approach means two parts of the surface met.
        """
        ref = self._ref_geometry
        tree = cKDTree(g["centre"])
        r = 0.5 * float(np.median(g["diam"]))
        pairs = tree.query_pairs(r, output_type="ndarray")
        if pairs.size == 0:
            return
        i, j = pairs[:, 0], pairs[:, 1]
        d_def = np.linalg.norm(g["centre"][i] - g["centre"][j], axis=1)
        d_ref = np.linalg.norm(ref["centre"][i] - ref["centre"][j], axis=1)
        size = np.minimum(g["diam"][i], g["diam"][j])
        hit = (d_def < 0.1 * d_ref) & (d_def < 0.25 * size)
        if hit.any():
            k = int(np.flatnonzero(hit)[0])
            raise SurfaceGeometryError(
                "self_contact", f"{int(hit.sum())} panel pair(s) touch, first {int(i[k])} and {int(j[k])} at "
                f"{g['centre'][i[k]].round(5).tolist()} m ({d_def[k]:.3g} m apart, {d_ref[k]:.3g} m at rest)")

    # ------------------------------------------------------------------ assembly and solve
    def assembly_args(self, g: dict, system: bool = False) -> tuple:
        """The inputs of :func:`.kernels.assemble_rows` for geometry ``g`` (before the row range).

        ``system``: rows of the collocation system (each dielectric panel's row its interface
        condition) and the electrode panels' rows of D; else S and D.
        """
        st = self.settings
        gp, gw = self.near_rule
        dp, dw = self.self_rule
        n = len(self)
        if system:
            on = self.panels.electrode >= 0
            mix, d_row = ~on, np.where(on, np.cumsum(on) - 1, -1)
        else:
            mix, d_row = np.zeros(n, bool), np.arange(n)
        return (g["centre"], g["normal"], g["nodes"], self.panels.box, self.panels.kind, g["centre"], g["diam"],
                g["farthest"], g["far_x"], g["far_w"], g["tbox"], g["tc"], g["tsize"], g["tchild"], g["tx"], g["tw"],
                gp, gw, dp, dw, float(st.far_ratio), float(st.far2_ratio) if st.far2_ratio is not None else np.inf,
                float(st.near_ratio), int(st.max_depth), mix, self.kappa, self.b_self, d_row.astype(np.int64), True, 0)

    def assemble(self, g: dict) -> tuple[np.ndarray, np.ndarray]:
        """S and D (numba, row ranges on threads) for geometry ``g``."""
        n = len(self)
        S = np.empty((n, n))
        D = np.empty((n, n))
        cellwise.fill(assemble_rows, self.assembly_args(g), n, (S, D))
        return S, D

    def assemble_system(self, g: dict) -> tuple[np.ndarray, np.ndarray]:
        """The collocation system A (module notes of :mod:`.solve`) and the electrode panels' rows of D."""
        n = len(self)
        A = np.empty((n, n))
        D_on = np.empty((int(np.count_nonzero(self.panels.electrode >= 0)), n))
        cellwise.fill(assemble_rows, self.assembly_args(g, system=True), n, (A, D_on))
        return A, D_on

    def _linear_solve(self, A: np.ndarray, rhs: np.ndarray, kept: KeptFactor | None) -> tuple[np.ndarray, int, int]:
        """Charges of every excitation, the corrections taken and the factorisations made (0 or 1):
        from ``kept`` if it can, else a fresh LU."""
        c, steps, fresh = None, 0, 0
        if kept is not None and kept.lu is not None:
            c, steps = _corrected(A, rhs, kept, self.settings.solve_rtol, self.settings.max_corrections)
        if c is None:  # LU, all excitations (BLAS-3)
            lu = sla.lu_factor(A, overwrite_a=True, check_finite=False)
            c = sla.lu_solve(lu, rhs, check_finite=False)
            steps, fresh = 0, 1
            if kept is not None:
                kept.lu = lu
                kept.factorisations += 1
        if kept is not None:
            kept.keep(c)
        return c, steps, fresh

    def _half(self, nodes: np.ndarray) -> tuple | None:
        """(Mirrors, fundamental system) of the mirror planes in which patch nodes ``nodes`` are symmetric, or None."""
        held = tuple(m for m in self.mirrors if m.holds(nodes, self._mirror_tol))
        if not held:
            return None
        axes = tuple(m.axis for m in held)
        if axes not in self._halves:
            G = group(held, self._ref_geometry["centre"])
            half = SurfaceSystem(self.patches, self.settings, self.length, self.n_electrodes, mirrors=False,
                                 panels=self.panels.take(G.fundamental))
            self._halves[axes] = (G, half)
        return self._halves[axes]

    def _maxwell(self, c: np.ndarray, E: np.ndarray, area_w: np.ndarray) -> np.ndarray:
        """Maxwell matrix (n_e, n_e), F, from every panel's charges ``c`` (n, n_e), the normal field at the
        electrode panels' points ``E`` (n_on, n_e) and the panels' weighted areas ``area_w`` (n,)."""
        p = self.panels
        jj = np.flatnonzero(p.electrode >= 0)
        eb, ef = p.eps_behind[jj], p.eps_front[jj]
        aw = area_w[jj]
        free = EPS0 * aw[:, None] * ((ef - eb)[:, None] * E / self.b_self[jj, None] + 0.5 * (ef + eb)[:, None] * c[jj])
        K = np.zeros((self.n_electrodes, self.n_electrodes))
        np.add.at(K, p.electrode[jj], free)
        return K

    def solve(self, patch_nodes: np.ndarray | None = None, pairs=None, kept: KeptFactor | None = None) -> SurfaceResult:
        """Maxwell matrix of the surface with deformed ``patch_nodes`` (None: the reference).

        ``kept``: a factorisation to correct from (and to update); None: a fresh LU, kept nowhere.
        A surface symmetric in some mirror planes of the panels is solved by their classes (:mod:`.mirror`).
        """
        t0 = time.perf_counter()
        half = self._half(self.patches.nodes if patch_nodes is None else patch_nodes) if self.mirrors else None
        if half is not None:
            return self._solve_mirrored(*half, patch_nodes, pairs, kept, t0)
        g = self._ref_geometry if patch_nodes is None else self.geometry(patch_nodes)
        t1 = time.perf_counter()
        A, D_on = self.assemble_system(g)
        t2 = time.perf_counter()
        with single_threaded_blas():  # the same bits at any thread count (core.blas)
            c, steps, _ = self._linear_solve(A, self.rhs, kept)
            E = D_on @ c  # normal field at the electrode panels' points
        K = self._maxwell(c, E, g["area_w"])
        t3 = time.perf_counter()
        return self._result(K, pairs, steps, 0, (t0, t1, t2, t3), g["centre"], EPS0 * g["area_w"][:, None] * c)

    def _solve_mirrored(self, G: Mirrors, half: "SurfaceSystem", patch_nodes, pairs, kept, t0) -> SurfaceResult:
        """:meth:`solve` by the classes of the mirror group ``G``, on its fundamental panels (``half``)."""
        n, nf = len(self), len(half)
        g = half._ref_geometry if patch_nodes is None else half.geometry(patch_nodes, contact=False)
        centre = np.empty((n, 3))
        for k in range(G.order):
            centre[G.perm[k]] = G.apply(k, g["centre"])
        if patch_nodes is not None:  # contact across a plane too: every panel, the images included
            self._check_contact({"centre": centre, "diam": G.spread(g["diam"], n)})
        t1 = time.perf_counter()
        # rows of each group element: the fundamental panels seen from the element's images of the points
        args = list(half.assembly_args(g, system=True))
        on_f = np.flatnonzero(half.panels.electrode >= 0)
        A = np.empty((G.order, nf, nf))
        D = np.empty((G.order, on_f.size, nf))
        for k in range(G.order):
            args[0] = np.ascontiguousarray(G.apply(k, g["centre"]))
            args[1] = np.ascontiguousarray(G.apply(k, g["normal"], vector=True))
            args[-2] = k == 0  # self_on
            cellwise.fill(assemble_rows, tuple(args), nf, (A[k], D[k]))
        t2 = time.perf_counter()
        b = G.split(self.rhs)
        x = np.zeros((G.order, nf, self.n_electrodes))
        E = np.zeros_like(x)
        steps = 0
        with single_threaded_blas():
            for c in range(G.order):
                if not b[c].any():  # no electrode has a part in this class: no charge in it
                    continue
                Ac = np.einsum("g,gij->ij", G.chi[c], A)
                part = None if kept is None else kept.parts.setdefault((G.axes, c), KeptFactor())
                x[c], s, fresh = half._linear_solve(Ac, b[c], part)
                steps = max(steps, s)
                if kept is not None:
                    kept.factorisations += fresh
                E[c, on_f] = np.einsum("g,gij->ij", G.chi[c], D) @ x[c]
        c_full = G.join(x, n)
        E_full = G.join(E, n)[self.panels.electrode >= 0]
        area_w = G.spread(g["area_w"], n)
        K = self._maxwell(c_full, E_full, area_w)
        t3 = time.perf_counter()
        return self._result(K, pairs, steps, len(G.mirrors), (t0, t1, t2, t3), centre, EPS0 * area_w[:, None] * c_full)

    def _result(self, K, pairs, steps, mirrors, t, points, charge) -> SurfaceResult:
        t0, t1, t2, t3 = t
        if pairs:
            C = np.array([-(K[j - 1, i - 1] + K[i - 1, j - 1]) / 2 for _, i, j in pairs])
            asym = max(abs(K[j - 1, i - 1] - K[i - 1, j - 1]) / abs(K[j - 1, i - 1]) for _, i, j in pairs)
        else:
            C, asym = np.zeros(0), 0.0
        return SurfaceResult(K=K, C=C, asymmetry=float(asym), panels=len(self.panels), iterations=steps, mirrors=mirrors,
                             timings={"geometry": t1 - t0, "assembly": t2 - t1, "solve": t3 - t2, "total": t3 - t0},
                             points=points, charge=charge, electrode=self.panels.electrode.copy())


def _collapsed_corners(patches: Patches, panels: Panels) -> tuple | None:
    """The panel corners on collapsed patch edges (a triangle's apex), or None where there is none.

    Returns ``(panel, corner, s, t, d, c)``: arrays over those corners; ``corner`` numbers the
    unit-square corners (0, 0), (1, 0), (1, 1), (0, 1) of :meth:`SurfaceSystem.geometry`, (s, t) is
    the corner in its patch's parameters, on the edge ``s = c`` (d = 0) or ``t = c`` (d = 1).
    """
    if not patches.collapsed.any():
        return None
    box = panels.box
    S, T = box[:, [0, 1, 1, 0]], box[:, [2, 2, 3, 3]]  # the corners' parameters (every weight map keeps 0 and 1)
    d = np.full(S.shape, -1, dtype=np.int64)
    c = np.zeros(S.shape)
    for e, (de, ce, _) in reversed(list(enumerate(EDGES))):  # the first collapsed edge through a corner wins
        on = patches.collapsed[panels.patch, e][:, None] & (np.abs((S if de == 0 else T) - ce) < 1e-12)
        d[on], c[on] = de, ce
    i, k = np.nonzero(d >= 0)
    return i, k, S[i, k], T[i, k], d[i, k], c[i, k]


def solve_patches(patches: Patches, settings: SurfaceSettings, length: float = 1.0, nodes: np.ndarray | None = None) -> SurfaceResult:
    """One solve of bare patches (test bodies): their Maxwell matrix, no readouts."""
    return SurfaceSystem(patches, settings, length).solve(nodes)


class SurfaceSolver:
    """The surface boundary element solver of one scene, for every frame.

    Parameters
    ----------
    scene : :class:`cfsgen.config.Scene`.
    mechanics : the scene's :class:`cfsgen.solvers.mechanics.Mechanics` (its hex27 boundary faces
        become the patches; a frame's ``FrameResult.u`` moves them).
    settings : :class:`SurfaceSettings` (default: ours); sizes relative to the smallest electrode width.
    mirrors : split frames symmetric in the panels' mirror planes by their classes (:mod:`.mirror`: the
        same readouts to rounding, less time); False: always the full system.
    """

    def __init__(self, scene, mechanics, settings: SurfaceSettings | None = None, mirrors: bool = True):
        self.scene = scene
        self.settings = settings or SurfaceSettings()
        self.patches = mechanics_patches(scene, mechanics)
        places = scene.electrode_placements()  # none on a body whose electrodes are its mesh's faces
        width = (min(min(pl.s[1] - pl.s[0], pl.z[1] - pl.z[0]) for pl in places) if places
                 else electrode_width(self.patches))
        self.system = SurfaceSystem(self.patches, self.settings, width, n_electrodes=len(places) or self.patches.n_electrodes,
                                    mirrors=mirrors)
        self.pairs = tuple(scene.readout_pairs())
        self._X = self.patches.nodes
        self.kept = KeptFactor()  # the frames' factorisation (the rest solve keeps none)

    @property
    def n_panels(self) -> int:
        return len(self.system)

    def deformed_nodes(self, u: np.ndarray | None) -> np.ndarray | None:
        """Patch nodes (n_patches, 9, 3) moved by the mechanics' nodal displacement ``u`` (n_dofs,), m.

        A triangle's patch nodes are a fixed combination of its 6 mechanics nodes
        (``Patches.node_weights``), so they move by the same combination of their displacements.
        """
        if u is None:
            return None
        U = np.asarray(u, float).reshape(-1, 3)
        if self.patches.node_weights is None:
            return self._X + U[self.patches.node_index]
        return self._X + np.einsum("ak,nkd->nad", self.patches.node_weights, U[self.patches.node_index])

    def solve(self, u: np.ndarray | None = None) -> SurfaceResult:
        """Maxwell matrix and readouts of the body displaced by ``u`` (None or zeros: rest).

        Successive deformed frames share one :class:`KeptFactor` (a solver per episode: the
        episode's frames in order give the same numbers wherever they run).  The rest solve
        uses a fresh factorisation and keeps none, so a cached rest changes nothing.

        Raises :class:`SurfaceGeometryError` (``reason`` "degenerate_panel" or "self_contact")
        where the deformed surface cannot carry the solve.
        """
        if u is None or not np.any(u):
            return self.system.solve(None, self.pairs)
        return self.system.solve(self.deformed_nodes(u), self.pairs, self.kept)
