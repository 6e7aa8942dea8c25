"""The 3 x 3 helpers of the point kernels against numpy."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.solvers.core.tensor3 import cofactor, det, eigh_sym3

EPS = np.finfo(float).eps


def _rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.diag(r))


def _cases():
    """Symmetric matrices: random ones of many scales, and the repeated or nearly repeated
    eigenvalues of the Ogden law's common states (rest, uniaxial, biaxial)."""
    rng = np.random.default_rng(7)
    out = []
    for scale in (1e-8, 1.0, 1e8):
        for _ in range(40):
            a = rng.standard_normal((3, 3))
            out.append(scale * (a + a.T))
    for c in ((1.0, 1.0, 1.0), (1.0, 1.0, 2.0), (0.5, 2.0, 2.0), (1.0, 1.0 + 1e-12, 1.0 + 2e-12), (1e-6, 1.0, 1e6)):
        out.append(np.diag(c))
        for _ in range(5):
            q = _rotation(rng)
            out.append(q @ np.diag(c) @ q.T)
    out.append(np.array([[1.0, 1e-300, 0.0], [1e-300, 1.0, 0.0], [0.0, 0.0, 3.0]]))  # subnormal-scale coupling
    return out


@pytest.mark.parametrize("A", _cases())
def test_eigh_sym3_matches_numpy(A):
    """Eigenvalues ascending and equal to LAPACK's within a few rounding units of ||A||
    (the backward-stable bound both methods have); eigenvectors orthonormal and
    reconstructing A to the same bound, also inside repeated eigenspaces where the
    vectors themselves are not unique."""
    c, N = eigh_sym3(A)
    ref = np.linalg.eigvalsh(A)
    norm = np.linalg.norm(A, 2)
    assert np.all(np.diff(c) >= 0.0)
    assert np.abs(c - ref).max() <= 16 * EPS * norm
    assert np.abs(N.T @ N - np.eye(3)).max() <= 16 * EPS
    assert np.abs(N @ np.diag(c) @ N.T - A).max() <= 16 * EPS * norm


def test_eigh_sym3_reads_the_upper_triangle_and_keeps_its_input():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((3, 3))
    sym = np.triu(a) + np.triu(a, 1).T
    before = a.copy()
    c, N = eigh_sym3(a)
    assert np.array_equal(a, before)
    assert np.abs(c - np.linalg.eigvalsh(sym)).max() <= 16 * EPS * np.linalg.norm(sym, 2)


def test_det_and_cofactor_match_numpy():
    rng = np.random.default_rng(5)
    for _ in range(20):
        F = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
        assert det(F) == pytest.approx(np.linalg.det(F), rel=1e-13)
        np.testing.assert_allclose(cofactor(F), np.linalg.det(F) * np.linalg.inv(F).T, rtol=1e-12, atol=1e-13)
