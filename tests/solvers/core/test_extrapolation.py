"""The frames' extrapolation, shared by the mechanics' predictor and the surface solver's kept factorisation."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.solvers.core.extrapolation import extrapolate


def test_polynomials_up_to_the_degree_are_extrapolated_exactly():
    """Frames 0..3 of a cubic give frame 4 exactly at degree 3 (to rounding), not at degree 1 or 2;
    a shorter history uses the degree it allows, and one state is returned as a copy."""
    path = lambda t: np.array([0.1 * t**3 - t**2 + 2.0 * t, 1.0 + t])  # noqa: E731
    history = [path(t) for t in (3.0, 2.0, 1.0, 0.0)]  # newest first
    np.testing.assert_allclose(extrapolate(history, 3), path(4.0), rtol=1e-14, atol=1e-14)
    for degree in (1, 2):
        assert np.abs(extrapolate(history, degree) - path(4.0)).max() > 1e-3
    line = [np.array([2.0]), np.array([1.0])]
    assert extrapolate(line, 3)[0] == 3.0  # two states: the secant, whatever the degree asked
    one = [np.array([1.0, 2.0])]
    out = extrapolate(one, 3)
    assert np.array_equal(out, one[0]) and out is not one[0]
    with pytest.raises(ValueError, match="extrapolation degree 4"):
        extrapolate(history, 4)


def test_kept_factor_starts_from_the_cubic_through_its_frames():
    from cfsgen.solvers.bem.surface import KeptFactor

    kept = KeptFactor()
    for t in range(5):
        kept.keep(np.full((3, 2), float(t) ** 3))
    assert len(kept.history) == 4
    np.testing.assert_allclose(kept.start(), np.full((3, 2), 125.0), rtol=1e-13)
