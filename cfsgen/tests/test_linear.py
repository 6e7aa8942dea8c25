"""The sparse factorizers Newton uses: agreement, reuse of the analysis, stale solves."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from cfsgen.solvers import linear

pytest.importorskip("pypardiso")


def _matrix(n: int = 400, seed: int = 0, shift: float = 0.0) -> sp.csr_matrix:
    """A sparse non-symmetric, well-conditioned matrix with a fixed pattern (values vary with seed)."""
    rng = np.random.default_rng(seed)
    lap = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    A = sp.kron(sp.eye(2), lap, format="csr")  # two decoupled blocks: a pattern with structure
    A = A + sp.diags(rng.uniform(0.5, 1.5, 2 * n)) + sp.diags(rng.uniform(-0.2, 0.2, 2 * n - 1), 1)
    A = A + shift * sp.eye(2 * n)
    return sp.csr_matrix(A)


def test_pardiso_matches_superlu_and_reuses_its_analysis():
    fac = linear.PardisoFactorizer()
    b = np.random.default_rng(1).normal(size=800)
    xs = []
    for seed in range(3):  # same pattern, new values: one analysis
        A = _matrix(seed=seed)
        x = fac(A)(b)
        ref = linear.splu_factorize(A)(b)
        # both are direct solves of a matrix with condition number ~10:
        # they agree to a few ulps times the condition number
        assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)
        xs.append(x)
        if seed == 0:
            first = fac._pardiso
    assert fac._pardiso is first
    assert not np.allclose(xs[0], xs[1])  # the values did change


def test_pardiso_new_pattern_is_analysed_afresh():
    fac = linear.PardisoFactorizer()
    fac(_matrix(n=400))
    first = fac._pardiso
    A = _matrix(n=300)
    b = np.ones(600)
    x = fac(A)(b)
    assert fac._pardiso is not first
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b)


def test_pardiso_earlier_solve_stays_valid_after_a_later_factorisation():
    """Newton may keep a tangent's solve while a trial point factorises another matrix."""
    fac = linear.PardisoFactorizer()
    A1, A2 = _matrix(seed=0), _matrix(seed=0, shift=1.0)
    s1 = fac(A1)
    s2 = fac(A2)
    b = np.linspace(0.0, 1.0, 800)
    for _ in range(2):  # alternate: each call must use its own matrix
        assert np.linalg.norm(A1 @ s1(b) - b) <= 1e-12 * np.linalg.norm(b)
        assert np.linalg.norm(A2 @ s2(b) - b) <= 1e-12 * np.linalg.norm(b)


def test_pardiso_solves_several_right_hand_sides():
    A = _matrix(seed=2)
    B = np.random.default_rng(3).normal(size=(800, 3))
    X = linear.PardisoFactorizer()(A)(B)
    assert X.shape == B.shape
    assert np.linalg.norm(A @ X - B) <= 1e-12 * np.linalg.norm(B)
