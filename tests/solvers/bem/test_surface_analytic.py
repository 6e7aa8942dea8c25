"""Closed-form capacitances for the surface solver, each with its observed convergence order.

Figures measured on 2026-12-23 (default quadrature); each assertion keeps
a margin on the measured value and says which.  Orders are
``log2(e_k / e_{k+1})`` for errors against the closed form (halving panel
and patch sizes), or from successive differences where there is none.
"""

import numpy as np
from scipy.special import ellipk, elliprf

from cfsgen.solvers.bem.surface import EPS0, SurfaceSettings, solve_patches
from cfsgen.solvers.bem.surface.patches import Patches, box_patches, disc_patches, plate_patches, sphere_patches


def _orders(errors):
    e = np.abs(np.asarray(errors))
    return np.log2(e[:-1] / e[1:])


def _cat(*ps):
    el = []
    for p in ps:
        el += p.electrodes
    return Patches(np.concatenate([p.nodes for p in ps]), np.concatenate([p.eps_behind for p in ps]),
                   np.concatenate([p.eps_front for p in ps]), el)


def test_sphere_4_pi_eps0_R():
    """Cubed sphere of 6 n^2 curved patches: measured errors -6.07e-3, -3.25e-4, -1.90e-5 (orders 4.2, 4.1):
    the biquadratic geometry and smooth charge converge fast.  Asserted: order > 3.5, finest within 5e-5."""
    R = 0.3
    err = []
    for n in (1, 2, 4):
        r = solve_patches(sphere_patches(R, n), SurfaceSettings(h_max=2 * R / n, h_edge=10, h_body=10))
        err.append(r.K[0, 0] / (4 * np.pi * EPS0 * R) - 1)
    assert np.all(_orders(err) > 3.5)
    assert abs(err[-1]) < 5e-5


def test_unit_cube():
    """C / (4 pi eps0 a) = 0.66067815409957 (Helsing and Perfekt 2013).  One flat patch per face, panels
    graded towards the 12 edges (folds).  Measured errors -6.55e-3, -2.75e-3, -1.12e-3, -4.54e-4 at
    216 / 384 / 864 / 2400 panels: orders 1.25, 1.29, 1.31 in the panel size (the charge at a cube's edge
    grows like r^-1/3, unweighted here).  Asserted: every order > 1.1, finest within 6e-4."""
    ref = 0.66067815409957
    p = box_patches((0, 0, 0), (1, 1, 1), 1)
    err = []
    for k in range(4):
        r = solve_patches(p, SurfaceSettings(h_max=0.5, h_edge=1, h_body=0.2).refined(k))
        err.append(r.K[0, 0] / (4 * np.pi * EPS0) / ref - 1)
    assert np.all(_orders(err) > 1.1)
    assert abs(err[-1]) < 6e-4


def test_thin_disc_8_eps0_R_edge_weights():
    """Zero-thickness disc, 8 eps0 R: the rim's r^-1/2 charge.  With the weighted edge basis, measured
    errors -7.71e-4, -2.08e-4, -8.89e-5 (144 / 416 / 1504 panels; orders 1.89, 1.23); without it -9.96e-3,
    -6.81e-3, -2.84e-3 (orders 0.55, 1.26), 13-33x larger on the same panels.  Asserted: weighted orders
    > 1.0, finest within 1.3e-4, and the weights at least 8x better at every level."""
    err, plain = [], []
    for k in (1, 2, 3):
        st = SurfaceSettings(h_max=0.5, h_edge=0.2, h_body=1).refined(k)
        err.append(solve_patches(disc_patches(1.0, 2**k), st).K[0, 0] / (8 * EPS0) - 1)
        st0 = SurfaceSettings(h_max=0.5, h_edge=0.2, h_body=1, edge_weights=False).refined(k)
        plain.append(solve_patches(disc_patches(1.0, 2**k), st0).K[0, 0] / (8 * EPS0) - 1)
    assert np.all(_orders(err) > 1.0)
    assert abs(err[-1]) < 1.3e-4
    assert np.all(np.abs(plain) > 8 * np.abs(err))


def test_disc_stretched_into_an_ellipse():
    """A deformed frame with a closed form: the disc's patch nodes stretched by s = 2 along x make an
    elliptic disc of semi-axes 2R and R, C = 4 pi eps0 a / K(m), m = 1 - (b/a)^2 (K the complete
    elliptic integral of the first kind; a = b gives 8 eps0 R).  The panels and their edge weights are
    the rest disc's, carried by the stretch (as a frame carries an electrode).  Measured (2026-12-24):
    errors -7.73e-4, -2.06e-4, -8.89e-5 (orders 1.9, 1.2, as at rest) and the calibrated readout
    C / C_rest - 1 within 7.8e-7, 2.6e-6, 2.2e-7 of the exact 0.456791: the stretch adds no error of its
    own.  Asserted: orders > 1.0, finest within 1.3e-4 (the disc's bounds) and c within 5e-6 at every
    level (144 .. 1504 panels), at least 15x below the rest error it cancels."""
    s = 2.0
    exact = 4 * np.pi * EPS0 * s / ellipk(1 - 1 / s**2)
    err, dc = [], []
    for k in (1, 2, 3):
        p = disc_patches(1.0, 2**k)
        st = SurfaceSettings(h_max=0.5, h_edge=0.2, h_body=1).refined(k)
        X = p.nodes.copy()
        X[..., 0] *= s
        K, K0 = solve_patches(p, st, nodes=X).K[0, 0], solve_patches(p, st).K[0, 0]
        err.append(K / exact - 1)
        dc.append(K / K0 - exact / (8 * EPS0))
    assert np.all(_orders(err) > 1.0)
    assert abs(err[-1]) < 1.3e-4
    assert np.all(np.abs(dc) < 5e-6)


def test_confocal_ellipsoids_in_a_dielectric_shell():
    """A deformed frame through a curved interface, closed form: a conducting ellipsoid of semi-axes
    (1, 0.8, 0.6) in a confocal shell of eps_r = 3 (semi-axes squared plus 1.5), open space outside:
    1/C = ((I(0) - I(lambda)) / eps_r + I(lambda)) / (8 pi eps0), I(lambda) = 2 R_F(a^2 + lambda, ...)
    (Carlson's integral; concentric spheres are its special case).  The patches are the sphere-in-shell
    test's (a = 1, b = 2), each surface's nodes scaled along the axes.  Measured (2026-12-24): errors
    +4.08e-4, +9.57e-5, +1.37e-5 (120 .. 1920 panels; orders 2.1, 2.8) and the calibrated readout against
    the spheres' within 2.0e-5, 1.8e-6, 1.3e-7 of the exact -0.235757.  Asserted: orders > 1.8, finest
    within 3e-5, c within 1e-6 at the finest and falling."""
    er, a, b = 3.0, 1.0, 2.0
    ax1 = np.array([1.0, 0.8, 0.6])
    ax2 = np.sqrt(ax1**2 + 1.5)
    I = lambda ax: 2 * elliprf(*(ax**2))
    exact = 8 * np.pi * EPS0 / ((I(ax1) - I(ax2)) / er + I(ax2))
    exact_rest = 4 * np.pi * EPS0 / ((1 / a - 1 / b) / er + 1 / b)
    err, dc = [], []
    for n in (2, 4, 8):
        p = _cat(sphere_patches(a, n, eps_behind=er, eps_front=er),
                 sphere_patches(b, n, eps_behind=er, eps_front=1.0, electrode=None))
        m = len(p.nodes) // 2
        X = p.nodes.copy()
        X[:m] *= ax1 / a
        X[m:] *= ax2 / b
        st = SurfaceSettings(h_max=2 / n, h_edge=10, h_body=10)
        K, K0 = solve_patches(p, st, nodes=X).K[0, 0], solve_patches(p, st).K[0, 0]
        err.append(K / exact - 1)
        dc.append(K / K0 - exact / exact_rest)
    assert np.all(_orders(err) > 1.8)
    assert abs(err[-1]) < 3e-5
    assert abs(dc[-1]) < 1e-6 and np.all(np.diff(np.abs(dc)) < 0)


def test_sphere_in_dielectric_shell():
    """Conductor radius a in a shell of eps_r to radius b: C = 4 pi eps0 / ((1/a - 1/b)/eps_r + 1/b).
    The shell's outer surface is a bare interface (polarisation charge only).  a = 1, b = 2, eps_r = 3:
    measured errors -1.33e-3, +3.76e-4, +9.64e-5 (30 / 120 / 480 panels; order 1.96 over the last pair,
    the first pair changes sign).  Asserted: last order > 1.7, finest within 1.5e-4."""
    a, b, er = 1.0, 2.0, 3.0
    exact = 4 * np.pi * EPS0 / ((1 / a - 1 / b) / er + 1 / b)
    err = []
    for n in (1, 2, 4):
        p = _cat(sphere_patches(a, n, eps_behind=er, eps_front=er),
                 sphere_patches(b, n, eps_behind=er, eps_front=1.0, electrode=None))
        err.append(solve_patches(p, SurfaceSettings(h_max=2 / n, h_edge=10, h_body=10)).K[0, 0] / exact - 1)
    assert _orders(err)[-1] > 1.7
    assert abs(err[-1]) < 1.5e-4


def test_electrodes_between_two_half_spaces():
    """Coplanar electrodes on the plane between eps1 and eps2: K = (eps1 + eps2)/2 K_vacuum, to rounding
    (the plane carries no polarisation charge; the solver gets it from its interface terms).  The vacuum
    mutual capacitance of two unit squares 0.5 apart converges: measured C / eps0 = 1.29166, 1.29530,
    1.29715, 1.29800 m (72 / 128 / 288 / 800 panels), successive changes 3.6e-3, 1.8e-3, 8.5e-4:
    observed order 0.98, 1.12 (the electrodes' corners, where the charge is more singular than the
    r^-1/2 the edge panels carry).  Asserted: ratio to 1e-12; orders > 0.8; last change < 1e-3 m."""
    rects = [(0, 1, 0, 1), (1.5, 2.5, 0, 1)]
    C = []
    for k in range(4):
        st = SurfaceSettings(h_max=0.5, h_edge=0.2, h_body=10).refined(k)
        K0 = solve_patches(plate_patches(rects), st).K
        K1 = solve_patches(plate_patches(rects, eps_behind=3.0, eps_front=1.0), st).K
        assert np.allclose(K1, 2.0 * K0, rtol=1e-12, atol=0)
        C.append(-K0[0, 1] / EPS0)
    d = np.diff(C)
    assert np.all(_orders(d) > 0.8)
    assert abs(d[-1]) < 1e-3
