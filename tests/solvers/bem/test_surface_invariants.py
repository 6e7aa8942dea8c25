"""Invariants of the surface solver: reciprocity, rigid motions, scaling, a positive-definite Maxwell
matrix, and the documented failures on bad geometry."""

import numpy as np
import pytest

from cfsgen.solvers.bem.surface import SurfaceGeometryError, SurfaceSettings, SurfaceSystem
from cfsgen.solvers.bem.surface.patches import box_patches


def _slab(n=1):
    """A dielectric slab (eps_r 3, 1 x 1 x 0.3 m) with three electrodes on its top face."""
    p = box_patches((0, 0, 0), (1, 1, 0.3), n, eps_behind=3.0, eps_front=1.0, electrode=None)
    p.electrodes[5] = [(0, 0.1, 0.4, 0.2, 0.8), (1, 0.6, 0.9, 0.2, 0.8), (2, 0.1, 0.9, 0.85, 0.95)]
    return p


ST = SurfaceSettings(h_max=1.0, h_edge=0.1, h_body=0.3)


@pytest.fixture(scope="module")
def slab():
    sysm = SurfaceSystem(_slab(), ST)
    return sysm, sysm.solve()


def test_reciprocity_converges(slab):
    """Collocation is not Galerkin, so K is symmetric only up to the discretisation error.  Measured largest
    |K_ij - K_ji| / |K_ij| over four halvings: 4.57e-2, 1.81e-2, 7.77e-3, 3.15e-3 (176 / 414 / 816 / 1526
    panels; the strip 0.05 m from the other electrodes, coarser than that gap at first): order 1.3, 1.2,
    1.3.  Asserted over the first three: each halving divides it by more than 2 (order > 1), and the
    electrodes 0 and 1, mirror images, exactly reciprocal (1e-6)."""
    sysm, r = slab
    off = ~np.eye(3, dtype=bool)
    asym = []
    for k in range(3):
        K = r.K if k == 0 else SurfaceSystem(_slab(), ST.refined(k)).solve().K
        asym.append((np.abs(K - K.T)[off] / np.abs(K)[off]).max())
        assert abs(K[0, 1] - K[1, 0]) < 1e-6 * abs(K[0, 1])
    assert np.all(np.log2(np.array(asym[:-1]) / np.array(asym[1:])) > 1.0)
    assert asym[-1] < 1e-2


def test_maxwell_matrix_positive_definite(slab):
    _, r = slab
    K = 0.5 * (r.K + r.K.T)
    assert np.all(np.diag(K) > 0)
    assert np.all(K[~np.eye(3, dtype=bool)] < 0)
    assert np.all(np.linalg.eigvalsh(K) > 0)
    assert np.all(K.sum(axis=1) > 0)  # open space: some flux of each conductor goes to infinity


def test_rigid_motion_same_capacitances(slab):
    """The same panels rotated and moved: the same K to rounding (every quadrature choice is distance-based)."""
    sysm, r = slab
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    R = R @ np.array([[1, 0, 0], [0, np.cos(1.1), -np.sin(1.1)], [0, np.sin(1.1), np.cos(1.1)]])
    moved = sysm.patches.nodes @ R.T + np.array([0.3, -2.0, 5.0])
    r2 = sysm.solve(moved)
    assert np.allclose(r2.K, r.K, rtol=1e-10, atol=0)


def test_scaling():
    """Lengths times L: K times L (settings are relative to the length), to rounding."""
    L = 0.05
    p = _slab()
    r1 = SurfaceSystem(p, ST).solve()
    p2 = _slab()
    p2.nodes = p2.nodes * L
    r2 = SurfaceSystem(p2, ST, length=L).solve()
    assert np.allclose(r2.K, L * r1.K, rtol=1e-11, atol=0)


def test_self_contact_fails_the_frame(slab):
    """The top face pushed down onto the bottom face: SurfaceGeometryError with reason self_contact."""
    sysm, _ = slab
    nodes = sysm.patches.nodes.copy()
    nodes[..., 2] *= 1e-3  # every z squashed: top and bottom 0.3 mm apart, panels 0.1-0.3 m wide
    with pytest.raises(SurfaceGeometryError) as err:
        sysm.solve(nodes)
    assert err.value.reason == "self_contact"


def test_degenerate_panel_fails_the_frame(slab):
    """A patch whose middle nodes are pushed beyond its edge folds over: reason degenerate_panel."""
    sysm, _ = slab
    nodes = sysm.patches.nodes.copy()
    P = nodes[5].reshape(3, 3, 3)  # the top face, (t, s, xyz)
    P[:, 1, 0] = 1.3  # the s = 1/2 nodes beyond s = 1: x(s) turns back
    with pytest.raises(SurfaceGeometryError) as err:
        sysm.solve(nodes)
    assert err.value.reason == "degenerate_panel"


def test_kept_factorisation_gives_the_fresh_solution():
    """Frames corrected with a kept factorisation (KeptFactor) equal fresh LU solves within the solve tolerance.

    A slab bent step by step (x -> x + a x^2 e_z, a up to 0.3 /m: the top face's slope up to 0.6):
    the first frame is factorised, the next ones corrected (measured 5-8 steps).  K agrees with a
    fresh solve within 1e-9 of its largest entry (the residual stops at 1e-10 of the right-hand side;
    measured 4.5e-13 to 1.9e-12).
    """
    from cfsgen.solvers.bem.surface import KeptFactor

    sysm = SurfaceSystem(_slab(), ST)
    X = sysm.patches.nodes
    kept = KeptFactor()
    steps = []
    for a in (0.1, 0.15, 0.2, 0.25, 0.3):
        nodes = X.copy()
        nodes[..., 2] += a * X[..., 0] ** 2
        r = sysm.solve(nodes, kept=kept)
        fresh = sysm.solve(nodes)
        steps.append(r.iterations)
        assert np.abs(r.K - fresh.K).max() <= 1e-9 * np.abs(fresh.K).max()
    assert kept.factorisations == 1 and steps[0] == 0 and all(0 < s <= ST.max_corrections for s in steps[1:])


def test_the_same_bits_at_one_and_two_threads():
    """An episode's surface readouts do not depend on the thread count (the same data from any process).

    The assembly writes rows on threads (row by row the same arithmetic); the dense LU and the
    corrections run with BLAS held at one thread (cfsgen.solvers.core.blas), since OpenBLAS splits
    them by thread count: measured 5.3e-16 relative between one and two threads without that.
    """
    import numba
    from threadpoolctl import threadpool_limits

    from cfsgen.config import Bending, Discretisation
    from cfsgen.scenes import arm
    from cfsgen.solvers.bem.surface import SurfaceSolver
    from cfsgen.solvers.mechanics import Mechanics

    scene = arm().model_copy(update={"discretisation": Discretisation(level=0)})
    mech = Mechanics(scene)
    us = [r.u.copy() for r in mech.episode(Bending(vx=-0.6, vy=-4.0), frames=3) if r.frame > 0]
    out, before = [], numba.get_num_threads()
    try:
        for n in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            with threadpool_limits(n):
                numba.set_num_threads(n)
                solver = SurfaceSolver(scene, mech)
                out.append(np.array([solver.solve(u).K for u in us]))
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(out[0], out[1])
