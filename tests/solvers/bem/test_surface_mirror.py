"""Mirror planes of the surface solver (:mod:`cfsgen.solvers.bem.surface.mirror`): found where the panels
have them, used only where a frame keeps them, and the same readouts as the full system to rounding.

Tolerance of the comparisons: the mirrored solve adds the same integrals in another order and
factorises other matrices, so the two agree to rounding amplified by the collocation system's
condition number; measured 4e-16 to 5e-14 of the largest |K| (cube, slab, actuator, arm); asserted 1e-10,
three orders above, far below anything a discretisation or solve tolerance (1e-8) allows.
"""

import numpy as np
import pytest

from cfsgen.solvers.bem.surface import SurfaceGeometryError, SurfaceSettings, SurfaceSystem
from cfsgen.solvers.bem.surface.mirror import group
from cfsgen.solvers.bem.surface.patches import Patches, box_patches

RTOL = 1e-10  # of the largest |K| (module notes)
ST = SurfaceSettings(h_max=1.0, h_edge=0.1, h_body=0.3)


def _slab():
    """Slab 1 x 1 x 0.3 m (eps_r 3) with electrodes 0 and 1 mirror images in x = 1/2, electrode 2 its own."""
    p = box_patches((0, 0, 0), (1, 1, 0.3), 1, eps_behind=3.0, eps_front=1.0, electrode=None)
    p.electrodes[5] = [(0, 0.1, 0.4, 0.2, 0.8), (1, 0.6, 0.9, 0.2, 0.8), (2, 0.1, 0.9, 0.85, 0.95)]
    return p


def _close(a, b):
    return np.abs(a - b).max() <= RTOL * np.abs(b).max()


@pytest.fixture(scope="module")
def slab():
    return SurfaceSystem(_slab(), ST), SurfaceSystem(_slab(), ST, mirrors=False)


def test_the_slab_has_its_x_plane_only(slab):
    mirrored, full = slab
    assert [(m.axis, m.plane) for m in mirrored.mirrors] == [(0, 0.5)]
    assert full.mirrors == ()
    m = mirrored.mirrors[0]
    assert np.all(m.panel[m.panel] == np.arange(len(mirrored)))  # an involution
    assert np.all(m.patch[m.patch] == np.arange(len(mirrored.patches)))


def test_classes_split_and_join_back():
    p = _slab()
    sysm = SurfaceSystem(p, ST)
    G = group(sysm.mirrors, sysm._ref_geometry["centre"])
    v = np.random.default_rng(0).normal(size=(len(sysm), 3))
    assert np.allclose(G.join(G.split(v), len(sysm)), v, rtol=0, atol=1e-15)
    assert G.order == 2 and G.fundamental.size * 2 == len(sysm)


def test_rest_and_a_symmetric_bend_as_the_full_system(slab):
    mirrored, full = slab
    r, f = mirrored.solve(), full.solve()
    assert r.mirrors == 1 and f.mirrors == 0
    assert _close(r.K, f.K)
    assert np.allclose(r.points, f.points, rtol=0, atol=1e-15)
    assert np.abs(r.charge - f.charge).max() <= RTOL * np.abs(f.charge).max()
    X = mirrored.patches.nodes
    nodes = X.copy()
    nodes[..., 2] += 0.3 * (X[..., 0] - 0.5) ** 2  # bent, still symmetric in x = 1/2
    r, f = mirrored.solve(nodes), full.solve(nodes)
    assert r.mirrors == 1 and _close(r.K, f.K)
    assert abs(r.K[0, 0] - r.K[1, 1]) <= RTOL * abs(r.K[0, 0])  # electrodes 0 and 1 mirror images


def test_a_frame_that_breaks_the_symmetry_takes_the_full_system(slab):
    mirrored, full = slab
    X = mirrored.patches.nodes
    nodes = X.copy()
    nodes[..., 2] += 0.3 * X[..., 0] ** 2
    r, f = mirrored.solve(nodes), full.solve(nodes)
    assert r.mirrors == 0
    assert np.array_equal(r.K, f.K)  # the same path, bit for bit


def test_kept_factorisations_per_class_give_the_fresh_solution():
    """Symmetric frames corrected with each class's kept factorisation equal fresh full solves within the
    solve tolerance (as ``test_kept_factorisation_gives_the_fresh_solution`` for the full system)."""
    from cfsgen.solvers.bem.surface import KeptFactor

    sysm, full = SurfaceSystem(_slab(), ST), SurfaceSystem(_slab(), ST, mirrors=False)
    X = sysm.patches.nodes
    kept = KeptFactor()
    steps = []
    for a in (0.1, 0.15, 0.2, 0.25, 0.3):
        nodes = X.copy()
        nodes[..., 2] += a * (X[..., 0] - 0.5) ** 2
        r = sysm.solve(nodes, kept=kept)
        steps.append(r.iterations)
        assert r.mirrors == 1
        fresh = full.solve(nodes)
        assert np.abs(r.K - fresh.K).max() <= 1e-9 * np.abs(fresh.K).max()
    assert kept.factorisations == 2 and len(kept.parts) == 2  # the two classes, each factorised once
    assert steps[0] == 0 and all(0 < s <= ST.max_corrections for s in steps[1:])


def test_the_cube_in_three_planes():
    """A conducting cube: three mirror planes, eight classes (seven without charge), the full system's K."""
    p = box_patches((0, 0, 0), (1, 1, 1), 2)
    st = SurfaceSettings(h_max=0.25, h_edge=10, h_body=0.1)
    r = SurfaceSystem(p, st).solve()
    f = SurfaceSystem(p, st, mirrors=False).solve()
    assert r.mirrors == 3 and _close(r.K, f.K)


def test_contact_across_a_plane_fails_the_frame():
    """Two boxes, mirror images in x = 1/2, moved towards each other until they touch at the plane: each
    half alone is fine, so only the check over every panel (images included) can see it."""
    a = box_patches((0, 0, 0), (0.4, 1, 0.3), 1, electrode=0)
    b = box_patches((0.6, 0, 0), (1, 1, 0.3), 1, electrode=1)
    p = Patches(np.concatenate([a.nodes, b.nodes]), np.concatenate([a.eps_behind, b.eps_behind]),
                np.concatenate([a.eps_front, b.eps_front]), a.electrodes + b.electrodes)
    sysm = SurfaceSystem(p, SurfaceSettings(h_max=0.3, h_edge=0.1, h_body=0.1))
    assert [m.axis for m in sysm.mirrors] == [0, 1, 2]  # two conductors, mirror images in x, each symmetric in y, z
    nodes = p.nodes.copy()
    shift = np.where(nodes[..., 0] < 0.5, 0.0999, -0.0999)
    nodes[..., 0] += shift
    with pytest.raises(SurfaceGeometryError) as err:
        sysm.solve(nodes)
    assert err.value.reason == "self_contact"
    with pytest.raises(SurfaceGeometryError):
        SurfaceSystem(p, SurfaceSettings(h_max=0.3, h_edge=0.1, h_body=0.1), mirrors=False).solve(nodes)


def test_the_actuator_inflated_in_its_x_plane():
    """The actuator (mechanics level 0) at rest and inflated: its x plane found and kept by the mechanics
    in every frame, the readouts those of the full system."""
    from cfsgen.config import Discretisation, Inflation
    from cfsgen.scenes import builtin_scene
    from cfsgen.solvers.bem.surface import SurfaceSolver
    from cfsgen.solvers.mechanics import Mechanics

    sc = builtin_scene("actuator")
    sc = sc.model_copy(update={"discretisation": Discretisation(level=0, electrostatics_level="surface")})
    mech = Mechanics(sc)
    frames = [rec for rec in mech.episode(Inflation(frames=2)) if rec.frame > 0]
    mirrored, full = SurfaceSolver(sc, mech), SurfaceSolver(sc, mech, mirrors=False)
    assert 0 in [m.axis for m in mirrored.system.mirrors]
    for u in (None, frames[-1].u):
        r, f = mirrored.solve(u), full.solve(u)
        assert r.mirrors >= 1 and f.mirrors == 0
        assert _close(r.K, f.K) and np.abs(r.C - f.C).max() <= RTOL * np.abs(f.C).max()


def test_a_patch_and_its_reversed_image_are_split_alike():
    """A patch and its mirror image with the s parameter reversed take the same cuts.

    The two patches are the actuator's 460 and 468 (11 x 6 mm, an electrode corner on each) with
    electrode-edge panels 0.25 mm wide: a square piece needing both cuts used to be cut first across
    whichever side its rounding made wider, and the two panel sets differed by one panel.
    """
    from cfsgen.solvers.bem.surface.panels import _split

    L = (0.011, 0.006)
    # their features as the patches give them (the image's 1 - c differs from 1 - 0.86... in the last bit)
    c, c_image, t = 0.8636363636363636, 0.13636363636363638, 0.41666666666666674
    feats = [(0, c, t, 1.0, "E", 3), (1, t, 0.0, c, "E", 3)]
    image = [(0, c_image, t, 1.0, "E", 2), (1, t, c_image, 1.0, "E", 2)]
    leaves, leaves_image = [], []
    for f, out in ((feats, leaves), (image, leaves_image)):
        _split((0.0, 1.0, 0.0, 1.0), L, f, 0.006, 0.00025, 0.016, 1.0, out)
    reversed_back = sorted((round(1 - s1, 12), round(1 - s0, 12), round(t0, 12), round(t1, 12))
                           for s0, s1, t0, t1 in leaves_image)
    assert len(leaves) == len(leaves_image)
    assert sorted(tuple(round(x, 12) for x in b) for b in leaves) == reversed_back


def test_the_actuator_with_fine_electrode_edges_keeps_its_planes():
    """Electrode-edge panels of 0.25 mm (the converged reference's) keep the actuator's x and z planes."""
    from dataclasses import replace

    from cfsgen.scenes import builtin_scene
    from cfsgen.solvers.bem.surface import SurfaceSolver
    from cfsgen.solvers.mechanics import Mechanics

    sc = builtin_scene("actuator")
    solver = SurfaceSolver(sc, Mechanics(sc), replace(SurfaceSettings(), h_edge=0.015625))
    assert [m.axis for m in solver.system.mirrors] == [0, 2]
