"""The disk-cached per-law kernels compute exactly what the generic kernel does."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.solvers.core.fem import reference_field
from cfsgen.solvers.mechanics.kernels import element_forces
from cfsgen.solvers.mechanics.law_kernels import element_forces_for
from cfsgen.solvers.mechanics.materials import material_law, volumetric_split
from tests.solvers.mechanics.test_kernels import MATERIALS, _distorted_mesh, _random_u


def _laws():
    out = []
    for name, mat in MATERIALS.items():
        out.append((name, material_law(mat)))
        split = volumetric_split(mat)
        if split is not None:
            out += [(f"{name}-iso", split[0]), (f"{name}-vol", split[1])]
    return out


@pytest.mark.parametrize("name,law", _laws(), ids=[n for n, _ in _laws()])
def test_specialised_kernel_equals_generic(name, law):
    """Same loop with the law fixed as a global instead of passed as an
    argument: forces, tangents, energies and min det F must agree to rounding.

    Not bit for bit: the two are separate compilations, and at numba's
    default optimisation level the specialised one evaluates the kernel's
    written-out 3 x 3 products (det F, P = F S) with a different rounding in
    a few cells (one unit in the last place of det F in 3 of 8 cells here;
    with NUMBA_OPT=0 both agree bit for bit with the same arithmetic done in
    Python floats).  A few units in the last place of each array's largest
    entry bound that; a wrong specialisation (another law, a lost term)
    differs by far more.
    """
    fld = reference_field(_distorted_mesh())
    u = _random_u(fld, np.random.default_rng(3))
    kern = element_forces_for(law.kernel)
    assert kern is not None, name
    a = kern(u, fld.conn, fld.dNdX, fld.w, law.params, True)
    b = element_forces(u, fld.conn, fld.dNdX, fld.w, law.kernel, law.params, True)
    for x, y in zip(a, b):
        scale = np.abs(y[np.isfinite(y)]).max(initial=0.0)
        np.testing.assert_allclose(x, y, rtol=0.0, atol=8 * np.finfo(float).eps * scale)


@pytest.mark.parametrize("name,law", _laws(), ids=[n for n, _ in _laws()])
def test_residual_alone_skips_only_the_tangent(name, law):
    """A point law asked for no tangent returns the same energy and stress as one asked
    for it (the same arithmetic, in the same order) and leaves D as it found it; the cell
    kernel then gives the same forces and energies with and without the tangent."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        F = np.eye(3) + 0.2 * rng.standard_normal((3, 3))
        if np.linalg.det(F) <= 0.1:
            continue
        S1, D1 = np.empty((3, 3)), np.empty((3, 3, 3, 3))
        S0, D0 = np.empty((3, 3)), np.full((3, 3, 3, 3), 7.0)
        W1 = law.kernel(F, law.params, S1, D1, True)
        W0 = law.kernel(F, law.params, S0, D0, False)
        assert W0 == W1 and np.array_equal(S0, S1) and np.all(D0 == 7.0)
    fld = reference_field(_distorted_mesh())
    u = _random_u(fld, np.random.default_rng(3))
    kern = element_forces_for(law.kernel)
    with_tangent = kern(u, fld.conn, fld.dNdX, fld.w, law.params, True)
    alone = kern(u, fld.conn, fld.dNdX, fld.w, law.params, False)
    for i in (0, 2, 3):  # forces, energies, min det F
        assert np.array_equal(with_tangent[i], alone[i])


def test_unknown_law_has_no_specialisation():
    assert element_forces_for(lambda F, params, S, D, tangent: 0.0) is None


def test_tangent_cells_run_with_single_threaded_blas(monkeypatch):
    """The tangent's per-cell BLAS product runs inside the cell threads, so BLAS itself must be on one
    thread there (a threaded BLAS woke its pool once per cell: the arm's mechanics ran 10x slower at two
    threads than at one).  Checked where the cells run; the caller's counts are restored after."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from cfsgen.solvers.core import cellwise
    from cfsgen.solvers.mechanics import kernels

    seen = []
    real_fill = cellwise.fill

    def spy(kernel, args, n, outputs):
        seen.append([lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"])
        return real_fill(kernel, args, n, outputs)

    monkeypatch.setattr(kernels.cellwise, "fill", spy)
    law = _laws()[0][1]
    fld = reference_field(_distorted_mesh())
    u = _random_u(fld, np.random.default_rng(4))
    kern = element_forces_for(law.kernel)
    with threadpool_limits(limits=2, user_api="blas"):
        kern(u, fld.conn, fld.dNdX, fld.w, law.params, True)
        after = [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
    assert seen and seen[-1] and all(n == 1 for n in seen[-1])
    assert after and all(n == 2 for n in after)
