"""The short version of every stress case: no case returns a number silently wrong.

The test checks the physics itself from the reactions, pressures and volumes
that the benchmark returns per frame (``CaseResult.frames``), with the applied
loads derived here from each case's load family, not read from the solver:

* equilibrium: the clamp's reaction balances the applied load.  Bending: the
  dead force F(t) = (vx t, vy t, 0); twist_bend: no force during the twist,
  then (vx (t - n), vy (t - n), 0) on the free plate; twist_elongate: the plate
  motion is prescribed, so the clamp balances the plate's reaction; inflation:
  a follower pressure on a closed chamber has no resultant, so the clamp
  reaction vanishes.  Relative to the largest force in play (the applied
  force, the reactions, the plate moment over the body's largest side, the
  gauge pressure on the chamber's largest face);
* the gas law p_abs V = p_atm (V0 + Q t), with V0 the chamber box's volume and
  Q = u pi r^2 dt from the inflation's own settings (docs/scenes.md).

A NaN anywhere fails (every comparison with NaN is false, and the values are
asserted finite), in the benchmark's own verdict too.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cfsgen.bench import stress
from cfsgen.config import Bending, Inflation, TwistBend, TwistElongate

# Equilibrium bound.  Newton stops at ||r|| <= 1e-9 of the load's scale, so the
# unbalanced force is of that order relative to the load.  Measured maxima over
# the short cases (relative, as defined above): 1.7e-9 (twist_180, whose scale
# is the plate moment over 1 m), 2.2e-10 (E_1kPa, E_1GPa), 1.4e-10
# (twist_180_elongate), 1.2e-10 (load_3x), 2.1e-11 (balloon), <= 3e-11 elsewhere.
# Bound 1e-8: 6x the largest; a missing or mis-signed term (a reaction of the
# wrong sign, a load counted twice, a pressure with a resultant) is O(1).
EQUILIBRIUM_BOUND = 1e-8
# Gas-law bound.  The solver takes the pressure from the gas law of the deformed
# volume, so the law holds to the round-off of p V and of V0 + Q t (measured
# 0.0 by the benchmark and <= 3.1e-16 here, where V0 and Q are recomputed from the
# geometry and the settings); 1e-12 leaves room for that round-off, and a wrong
# Q (another radius, interval or a frame offset of one) is >= 1e-3.
GAS_LAW_BOUND = 1e-12


def _applied_force(family, frame: int, plate_force) -> np.ndarray:
    """The resultant the case applies to the body in ``frame`` (N), from its load family."""
    if isinstance(family, Bending):
        return np.array([family.vx * frame, family.vy * frame, 0.0])
    if isinstance(family, TwistBend):
        k = max(frame - family.twist_frames, 0)
        return np.array([family.vx * k, family.vy * k, 0.0])
    if isinstance(family, TwistElongate):  # prescribed plate motion: its reaction is the applied force
        assert plate_force is not None and np.all(np.isfinite(plate_force))
        return np.asarray(plate_force, dtype=float)
    if isinstance(family, Inflation):
        return np.zeros(3)
    raise TypeError(type(family).__name__)


def _check_physics(case: stress.StressCase, r: stress.CaseResult) -> None:
    scene = case.scene()
    size = max(scene.geometry.body.size)
    ch = scene.geometry.chamber
    face = 0.0 if ch is None else max(ch.size[0] * ch.size[1], ch.size[1] * ch.size[2], ch.size[2] * ch.size[0])
    assert [f["frame"] for f in r.frames] == list(range(1, r.frames_requested + 1))
    for f in r.frames:
        clamp = np.asarray(f["clamp_force"], dtype=float)
        assert clamp.shape == (3,) and np.all(np.isfinite(clamp)), f
        applied = _applied_force(case.family, f["frame"], f["plate_force"])
        moment = 0.0 if f["plate_moment"] is None else np.linalg.norm(f["plate_moment"]) / size
        pressure = 0.0 if f["pressure"] is None else abs(f["pressure"]) * face
        scale = max(np.linalg.norm(applied), np.linalg.norm(clamp), moment, pressure)
        assert np.isfinite(scale) and scale > 0, f
        rel = np.linalg.norm(clamp + applied) / scale
        assert rel <= EQUILIBRIUM_BOUND, (case.name, f["frame"], rel)
    if isinstance(case.family, Inflation):
        inf = case.family
        V0 = float(np.prod(ch.size))  # the undeformed chamber box
        assert r.rest_chamber_volume == pytest.approx(V0, rel=1e-12)
        Q = inf.inflow_speed * math.pi * inf.inlet_radius**2 * inf.frame_interval  # m^3 per frame at p_atm
        for f in r.frames:
            p, V = f["pressure"], f["chamber_volume"]
            assert p is not None and V is not None and np.isfinite(p) and np.isfinite(V), f
            assert p > 0 and V > V0, f  # air was admitted: the chamber is pressurised and grows
            rel = abs((inf.p_atm + p) * V - inf.p_atm * (V0 + Q * f["frame"])) / (inf.p_atm * V)
            assert rel <= GAS_LAW_BOUND, (case.name, f["frame"], rel)
    else:
        assert all(f["pressure"] is None and f["chamber_volume"] is None for f in r.frames)


# the arm's cases beyond what the air grid's map of a box carries (tip forces past the sampled range,
# twists to 180 deg, with elongation) and the actuator's balloon (its surface default far past the
# chamber's linear range): the test suite asks their readouts too (the benchmark asks every case's)
READOUT_CASES = ("load_3x", "twist_180", "twist_180_elongate", "balloon")


@pytest.mark.parametrize("case", stress.CASES, ids=lambda c: c.name)
def test_stress_case_passes_checks_or_fails_cleanly(case):
    """A converged case must satisfy equilibrium and, with a chamber, the gas law
    (checked here from its data), keep det F > 0, and pass the benchmark's own
    checks (which add scaling invariance); a case built to fail must not
    converge and must say why.

    The issue accepts a clean, reported failure for any case, but every case
    that is expected to converge was measured to converge (BENCHMARKS,
    "Stress"), so here a failure of one of them is a regression, and the
    test says so with its reason."""
    r = stress.run_case(case, short=True, electrostatics=case.name in READOUT_CASES)
    if case.name in READOUT_CASES:
        # every frame the mechanics converges gets its readouts, with a sound Maxwell matrix
        assert r.es_pass and r.es_frames == r.es_asked == r.frames_converged, (r.es_reason, r)
        assert r.es_asymmetry is not None and r.es_asymmetry <= stress.ASYMMETRY_TOL
    if case.expect == "fail":
        assert not r.converged and r.reason, r
        return
    assert r.converged, f"{case.name} no longer converges: {r.reason}"
    _check_physics(case, r)
    assert r.min_J > 0
    assert r.checks_pass, r
    if case.name == "nu_049_3x30":
        # locking at nu = 0.49 is resolved by the 3 x 3 x 30 mesh (measured 0.46 %, BENCHMARKS.md)
        assert r.accuracy_pass, r


def _with_nan(monkeypatch, attribute: str) -> None:
    """Make every frame the mechanics returns carry NaN in ``attribute``."""
    real = stress.Mechanics.episode

    def episode(self, *a, **k):
        for rec in real(self, *a, **k):
            if rec.frame > 0 and rec.converged:
                v = getattr(rec, attribute)
                setattr(rec, attribute, np.full_like(v, np.nan) if isinstance(v, np.ndarray) else float("nan"))
            yield rec

    monkeypatch.setattr(stress.Mechanics, "episode", episode)


@pytest.mark.parametrize("case_name, attribute", [("mesh_very_coarse", "clamp_force"), ("balloon", "pressure"),
                                                  ("balloon", "chamber_volume")])
def test_a_nan_fails_the_checks(monkeypatch, case_name, attribute):
    """A NaN reaction, pressure or volume is a failed check in the benchmark and here, never a skipped one."""
    case = next(c for c in stress.CASES if c.name == case_name)
    case = replace(case, short_frames=1)
    _with_nan(monkeypatch, attribute)
    r = stress.run_case(case, short=True)
    assert r.converged  # the solve itself was fine: only the checked value is NaN
    assert not r.checks_pass and "CHECK FAILED" in r.outcome, r
    with pytest.raises(AssertionError):
        _check_physics(case, r)


def test_maxwell_check_rejects_unphysical_matrices():
    """stress.maxwell_ok accepts a conductor system's matrix and refuses each broken property."""
    K = np.array([[2.0, -0.5, -0.3], [-0.5, 1.8, -0.4], [-0.3, -0.4, 1.5]])
    assert stress.maxwell_ok(K)
    for i, j, v in [(0, 0, -1.0), (0, 1, 0.1), (1, 1, np.nan), (2, 2, 0.6)]:
        bad = K.copy()
        bad[i, j] = v
        assert not stress.maxwell_ok(bad), (i, j, v)
