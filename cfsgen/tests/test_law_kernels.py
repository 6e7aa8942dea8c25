"""The disk-cached per-law kernels compute exactly what the generic kernel does."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.solvers.fem import reference_field
from cfsgen.solvers.kernels import element_forces
from cfsgen.solvers.law_kernels import element_forces_for
from cfsgen.solvers.materials import material_law, volumetric_split
from cfsgen.tests.test_kernels import MATERIALS, _distorted_mesh, _random_u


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
    """Same compiled loop with the law fixed as a global instead of passed as an
    argument: forces, tangents, energies and min det F must agree bit for bit."""
    fld = reference_field(_distorted_mesh())
    u = _random_u(fld, np.random.default_rng(3))
    kern = element_forces_for(law.kernel)
    assert kern is not None, name
    a = kern(u, fld.conn, fld.dNdX, fld.w, law.params, True)
    b = element_forces(u, fld.conn, fld.dNdX, fld.w, law.kernel, law.params, True)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_unknown_law_has_no_specialisation():
    assert element_forces_for(lambda F, params, S, D: 0.0) is None
