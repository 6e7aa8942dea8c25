"""Kernel-level tests: numba vs numpy twins, tangents vs finite differences,
rigid-body invariance and the patch test, for every material law, on 27-node
hexahedra and 10-node tetrahedra."""

from __future__ import annotations

import numpy as np
import pytest
from skfem import MeshHex, MeshTet

from cfsgen.config import SVK, NeoHookean
from cfsgen.scenes import actuator
from cfsgen.solvers.core.fem import facet_field, reference_field
from cfsgen.solvers.mechanics.kernels import element_forces, element_forces_numpy, pressure_forces, pressure_forces_numpy
from cfsgen.solvers.mechanics.loads import rotation
from cfsgen.solvers.mechanics.materials import material_law

MATERIALS = {
    "svk": SVK(E=4.15e6, nu=0.022),
    "neo_hookean": NeoHookean(E=1e6, nu=0.3),
    "ogden": actuator().material,
}


def _distorted_mesh(n: int = 2, seed: int = 0) -> MeshHex:
    """A cube of n^3 hexahedra, 0.1 m wide, with interior vertices moved randomly.

    Distortion makes the element maps non-affine, so the tests exercise the
    full isoparametric machinery, not just a lucky regular grid."""
    x = np.linspace(0.0, 0.1, n + 1)
    m = MeshHex.init_tensor(x, x, x)
    p = m.p.copy()
    interior = np.all((p > 1e-9) & (p < 0.1 - 1e-9), axis=0)
    p[:, interior] += np.random.default_rng(seed).uniform(-0.15, 0.15, (3, interior.sum())) * 0.1 / n
    return MeshHex(p, m.t)


def _distorted_tets(n: int = 2, seed: int = 0) -> MeshTet:
    """The distorted cube split into six tetrahedra per hexahedron (straight-sided: affine cells)."""
    from cfsgen.solvers.mechanics.mesh import BodyMesh, tetrahedral_body

    return tetrahedral_body(BodyMesh(_distorted_mesh(n, seed), {})).mesh


@pytest.fixture(scope="module", params=["hex27", "tet10"])
def field(request):
    return reference_field(_distorted_mesh() if request.param == "hex27" else _distorted_tets())


def _random_u(fld, rng, scale=0.02):
    """A smooth-ish finite deformation: affine stretch/shear plus a random perturbation (m)."""
    H = np.array([[0.15, 0.05, -0.02], [0.03, -0.08, 0.04], [-0.05, 0.02, 0.1]])
    return (fld.X @ H.T).ravel() + scale * 1e-1 * rng.standard_normal(fld.n_dofs) * 0.1


@pytest.mark.parametrize("name", list(MATERIALS))
def test_element_kernel_matches_numpy_twin(field, rng, name):
    law, law_np, params = material_law(MATERIALS[name])
    u = _random_u(field, rng)
    got = element_forces(u, field.conn, field.dNdX, field.w, law, params, True)
    ref = element_forces_numpy(u, field.conn, field.dNdX, field.w, law_np, params, True)
    for a, b, what in zip(got, ref, ("forces", "tangent", "energy", "min J")):
        # same formulas in a different summation order: round-off level agreement
        assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max(), what


@pytest.mark.parametrize("name", list(MATERIALS))
def test_tangent_matches_finite_difference(field, rng, name):
    """dr/du against central differences of the residual on a whole distorted mesh.

    Central differences have error O(h^2 |r'''|) + O(eps |r| / h); with
    h = 1e-7 m on displacements of ~1e-2 m both are ~1e-8 relative, so 1e-6
    is a safe bound that still catches any missing term (those are O(1))."""
    law, _, params = material_law(MATERIALS[name])
    u = _random_u(field, rng)
    _, Ke, _, _ = element_forces(u, field.conn, field.dNdX, field.w, law, params, True)
    edofs = field.element_dofs()
    e = 3
    h = 1e-7
    n_loc = 3 * field.n_local
    K_fd = np.empty((n_loc, n_loc))
    for j in range(n_loc):
        du = np.zeros_like(u)
        du[edofs[e, j]] = h
        rp = element_forces(u + du, field.conn, field.dNdX, field.w, law, params, False)[0][e]
        rm = element_forces(u - du, field.conn, field.dNdX, field.w, law, params, False)[0][e]
        K_fd[:, j] = (rp - rm) / (2 * h)
    assert np.abs(K_fd - Ke[e]).max() <= 1e-6 * np.abs(K_fd).max()
    # hyperelastic tangents are symmetric
    assert np.abs(Ke[e] - Ke[e].T).max() <= 1e-12 * np.abs(Ke[e]).max()


@pytest.mark.parametrize("name", list(MATERIALS))
def test_rigid_motion_gives_zero_stress(field, rng, name):
    """u = (R - I) X + c: no strain, so no internal force and no energy (objectivity)."""
    law, _, params = material_law(MATERIALS[name])
    R = rotation((0.3, -0.5, 0.8), 1.1)  # 63 degrees: far from linear
    u = (field.X @ (R - np.eye(3)).T + np.array([0.3, -0.2, 0.5])).ravel()
    re, Ke, energy, min_J = element_forces(u, field.conn, field.dNdX, field.w, law, params, True)
    scale = np.abs(Ke).max() * 0.1  # tangent x body size: the force a unit strain would give
    assert np.abs(re).max() <= 1e-12 * scale
    assert np.abs(energy).max() <= 1e-12 * scale * 0.1
    np.testing.assert_allclose(min_J, 1.0, atol=1e-12)


@pytest.mark.parametrize("name", list(MATERIALS))
def test_patch_test_homogeneous_large_strain(field, name):
    """Irons' patch test at finite strain on a distorted mesh.

    For an affine displacement (uniform F), the stress is uniform, so the
    assembled internal forces vanish at every interior node, and the force
    on each face equals P N A exactly.  Q2 (and P2) reproduce affine fields
    exactly; 3x3x3 Gauss integrates the (trilinear-map) geometry factors well
    enough that the residual is at round-off, and on the straight tetrahedra
    (affine maps) the degree-5 rule integrates the degree-1 shape gradients exactly.
    """
    law, law_np, params = material_law(MATERIALS[name])
    H = np.array([[0.25, 0.1, 0.0], [-0.05, -0.1, 0.08], [0.02, 0.0, 0.3]])
    u = (field.X @ H.T).ravel()
    re, _, _, _ = element_forces(u, field.conn, field.dNdX, field.w, law, params, False)
    f = np.zeros(field.n_dofs)
    np.add.at(f, field.element_dofs().ravel(), re.ravel())
    f = f.reshape(-1, 3)
    X = field.X
    interior = np.all((X > 1e-9) & (X < 0.1 - 1e-9), axis=1)
    _, S, _ = law_np((np.eye(3) + H)[None], params)
    P = (np.eye(3) + H) @ S[0]
    face_force = P @ np.array([1.0, 0.0, 0.0]) * 0.01  # face x = 0.1, area 0.01 m^2
    on_face = np.abs(X[:, 0] - 0.1) < 1e-9
    scale = np.abs(face_force).max()
    assert np.abs(f[interior]).max() <= 1e-10 * scale
    np.testing.assert_allclose(f[on_face].sum(axis=0), face_force, rtol=1e-10, atol=1e-12 * scale)


@pytest.mark.parametrize("cells", ["hex27", "tet10"])
def test_pressure_kernel_matches_twin_and_finite_difference(rng, cells):
    """Follower-pressure area vectors g, their tangent and the enclosed volume."""
    sc = actuator()
    from cfsgen.solvers.mechanics.mesh import body_mesh, tetrahedral_body
    from cfsgen.config import Discretisation

    bm = body_mesh(sc, Discretisation(level=0))
    if cells == "tet10":
        bm = tetrahedral_body(bm)
    fld = reference_field(bm.mesh)
    ch = facet_field(bm.mesh, bm.boundaries["chamber"])
    args = (ch.conn, ch.N, ch.dNdX, ch.normal, ch.w)
    x = fld.X.ravel() + 1e-3 * rng.standard_normal(fld.n_dofs)
    g, H, vol = pressure_forces(x, *args, True)
    g2, H2, vol2 = pressure_forces_numpy(x, *args, True)
    np.testing.assert_allclose(g, g2, rtol=0, atol=1e-13 * np.abs(g).max())
    np.testing.assert_allclose(H, H2, rtol=0, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(vol, vol2, rtol=0, atol=1e-13 * np.abs(vol).max())
    # rest volume of the chamber: 54 x 14 x 124 mm^3 exactly (box, exact quadrature)
    _, _, v0 = pressure_forces(fld.X.ravel().copy(), *args, False)
    assert -v0.sum() == pytest.approx(54e-3 * 14e-3 * 124e-3, rel=1e-12)
    # g is the gradient of the enclosed volume: V(x + h d) - V(x - h d) = 2 h g . d
    d = rng.standard_normal(fld.n_dofs)
    h = 1e-7
    _, _, vp = pressure_forces(x + h * d, *args, False)
    _, _, vm = pressure_forces(x - h * d, *args, False)
    gfull = np.zeros(fld.n_dofs)
    np.add.at(gfull, (3 * ch.conn[:, :, None] + np.arange(3)).ravel(), g.ravel())
    assert (vp.sum() - vm.sum()) / (2 * h) == pytest.approx(gfull @ d, rel=1e-6)
    # H = dg/dx on one facet, by central differences
    f0 = 5
    ed = (3 * ch.conn[f0][:, None] + np.arange(3)).ravel()
    for j in (0, 3 * ch.conn.shape[1] // 2, 3 * ch.conn.shape[1] - 1):
        dx = np.zeros_like(x)
        dx[ed[j]] = h
        gp = pressure_forces(x + dx, *args, False)[0][f0]
        gm = pressure_forces(x - dx, *args, False)[0][f0]
        np.testing.assert_allclose((gp - gm) / (2 * h), H[f0][:, j], rtol=0, atol=1e-6 * np.abs(H[f0]).max())


# ------------------------------------------------------------ energy positivity
def _strain_set(rng):
    """Non-rigid deformation gradients: rotated stretches (up to +-50 %), shears, dilatations."""
    from tests.solvers.mechanics.test_ogden import F_SET, _rotation

    out = [F for F in F_SET if np.abs(F.T @ F - np.eye(3)).max() > 1e-6]
    for _ in range(20):
        R, Q = _rotation(rng), _rotation(rng)
        out.append(R @ Q @ np.diag(rng.uniform(0.5, 1.5, 3)) @ Q.T)
    out += [np.eye(3) + np.array([[0, g, 0], [0, 0, 0], [0, 0, 0]]) for g in (1e-3, 0.5, 2.0)]  # simple shear
    out += [s * np.eye(3) for s in (0.8, 1.001, 1.3)]
    return out


@pytest.mark.parametrize("name", list(MATERIALS))
def test_energy_positive_away_from_rigid_motions(name):
    """W(F) > 0 for every non-rigid F, W(R) = 0 for rotations (to round-off).

    Positivity is checked against the small-strain scale: W >= 0.05 of
    mu |E|^2 (SVK: W >= mu |E|^2 exactly).  Measured minimum ratio over this
    set: 1.00 SVK, 0.21 neo-Hookean, 0.34 Ogden (at 50 % compression).  The
    smallest strain in the set (the near-identity members of F_SET, |E| ~ 1e-6)
    gives W ~ 3e-12 mu, still 1000x above the round-off of W (~1e-15 mu at
    bulk / mu ~ 25), so a law with a spurious zero-energy mode (a missing
    shear or bulk term) fails."""
    law, law_np, params = material_law(MATERIALS[name])
    mat = MATERIALS[name]
    mu = mat.shear_modulus if hasattr(mat, "shear_modulus") else mat.E / (2 * (1 + mat.nu))
    rng = np.random.default_rng(11)
    Fs = np.array(_strain_set(rng))
    W, _, _ = law_np(Fs, params)
    E = 0.5 * (np.swapaxes(Fs, 1, 2) @ Fs - np.eye(3))
    quad = mu * np.einsum("nij,nij->n", E, E)
    ratio = W / quad
    assert np.all(W > 0.0), W
    assert ratio.min() >= 0.05, ratio.min()
    Rs = np.array([rotation(rng.standard_normal(3), a) for a in (1e-3, 0.7, 2.0, np.pi)])
    Wr, Sr, _ = law_np(Rs, params)
    assert np.abs(Wr).max() <= 1e-12 * mu
    assert np.abs(Sr).max() <= 1e-12 * mu


@pytest.mark.parametrize("name", list(MATERIALS))
def test_element_forces_carry_no_moment(field, rng, name):
    """Sum_a x_a x f_a = 0 per cell at any deformed state: the moment balance of
    the internal forces, which holds iff the Cauchy stress F S F^T / J is
    symmetric (S symmetric, and f paired with the current positions x = X + u).

    At u of ~2 % of the cell the forces are ~1e-2 of |Ke| h; round-off in the
    sum is ~1e-16 of |x||f|.  Bound 1e-10 of sum |x||f| per cell; a moment
    arm taken at X instead of x would leave ~|u| |f| (~1e-2 of that)."""
    law, _, params = material_law(MATERIALS[name])
    u = _random_u(field, rng)
    re, _, _, _ = element_forces(u, field.conn, field.dNdX, field.w, law, params, False)
    x = (field.X + u.reshape(-1, 3))[field.conn]  # (nel, n_a, 3)
    f = re.reshape(-1, field.n_local, 3)
    M = np.cross(x, f).sum(axis=1)
    scale = (np.linalg.norm(x, axis=2) * np.linalg.norm(f, axis=2)).sum(axis=1)
    assert np.all(np.linalg.norm(M, axis=1) <= 1e-10 * scale)
    # and the reference positions do not balance it (the check sees the moment arm)
    M0 = np.cross(field.X[field.conn], f).sum(axis=1)
    assert np.linalg.norm(M0, axis=1).max() > 1e-6 * scale.max()


def test_closed_form_determinant_matches_numpy(rng):
    """tensor3.det (Sarrus) against LAPACK's, on general, near-singular and inverted matrices."""
    from cfsgen.solvers.core.tensor3 import det

    mats = [np.eye(3) + 0.5 * rng.normal(size=(3, 3)) for _ in range(200)]
    mats.append(np.diag([1.0, 1.0, 1e-12]))  # near-singular
    mats.append(np.diag([1.0, 1.0, -1.0]) @ rotation(np.array([0.3, -0.2, 0.9]), 1.1))  # inverted: det -1
    for F in mats:
        ref = np.linalg.det(F)
        # both are rounding-level approximations of one product of three O(1) factors
        assert abs(det(F) - ref) <= 1e-14 * max(1.0, np.abs(F).max() ** 3)
