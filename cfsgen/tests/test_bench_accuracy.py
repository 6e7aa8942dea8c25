"""The accuracy benchmark's estimate of its reference's own error (no solves: synthetic results)."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.bench.accuracy import TARGETS, reference_error_estimate


def _res(levels, calibrated):
    rows = [{"level": lv, "calibrated": c} for lv, c in zip(levels, calibrated)]
    return {"scene": "arm", "electrostatics": rows}


def test_first_order_estimate_of_the_reference_error():
    """medium (7 mm) and fine (5 mm): the error of fine is 5 / (7 - 5) = 2.5 times their difference,
    relative to each readout's range (which includes the rest state, c = 0)."""
    fine = np.array([[0.010, 1.0e-4], [0.020, 2.0e-4]])
    medium = fine + np.array([[0.0, 0.0], [1.0e-4, 4.0e-6]])
    est = reference_error_estimate(_res(["medium", "fine"], [medium.tolist(), fine.tolist()]))
    assert est["from"] == ["medium", "fine"] and est["h_m"] == [0.007, 0.005]
    np.testing.assert_allclose(est["per_readout"], [2.5 * 1e-4 / 0.02, 2.5 * 4e-6 / 2e-4])
    assert est["readouts_above_target"] == 1  # 1.25 % and 5 % against the 2 % target
    assert est["worst"] == pytest.approx(0.05)
    assert TARGETS["calibrated"] == 0.02


def test_no_estimate_without_two_cell_sizes():
    c = [[0.01]]
    assert reference_error_estimate(_res(["fast", "draft"], [c, c])) is None  # both h = 20 mm
    assert reference_error_estimate(_res(["fine"], [c])) is None
