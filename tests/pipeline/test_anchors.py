"""The shipped rest readouts (cfsgen/anchors.json): still found, used without a cache, and what the solvers compute."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.pipeline import anchors
from cfsgen.solvers.electrostatics import resolve_level, rest_capacitances


@pytest.mark.parametrize("case", anchors.SHIPPED_CASES, ids=lambda c: "-".join(map(str, c)))
def test_every_shipped_case_is_found(case):
    """A solver or scene change that alters a key leaves its entry unused: regenerate (cfs-bench anchors)."""
    r = anchors.shipped_scene(*case)
    sc, names = r.scene, anchors.cache_names(r.scene, r.es_level)
    own = "fem" if "fem" in names else "surface"
    assert anchors.shipped(names[own]) is not None, f"{case}: no shipped {own} rest readouts under {names[own]}"
    anchor = sc.discretisation.rest_anchor
    if anchor != "none":
        assert anchors.shipped(names[anchor]) is not None, f"{case}: no shipped {anchor} rest readouts under {names[anchor]}"
        assert anchors.shipped(names[anchor]).shape == (len(sc.readout_pairs()),)
    assert anchors.shipped(names[own]).shape == (len(sc.readout_pairs()),)


@pytest.fixture(scope="module")
def arm_fe():
    """The arm on the air grid's default level at mechanics level 0: a shipped finite element case."""
    return anchors.shipped_scene("arm", 0, "h20-sparse-coarsened", "bem").scene


def test_fresh_cache_uses_shipped_values_and_writes_nothing(tmp_path, arm_fe):
    C = rest_capacitances(arm_fe, resolve_level(arm_fe), directory=tmp_path)
    np.testing.assert_array_equal(C, anchors.shipped(anchors.cache_names(arm_fe, resolve_level(arm_fe))["fem"]))
    assert list(tmp_path.iterdir()) == []


def test_fresh_cache_uses_shipped_surface_rest(tmp_path, monkeypatch, arm_scene):
    """The arm's default (surface, extrapolated rest): both rest values come from the shipped table."""
    from cfsgen.pipeline.coupling import FrameCapacitance
    from cfsgen.solvers.mechanics import Mechanics

    monkeypatch.setenv("CFSGEN_CACHE", str(tmp_path))
    cap = FrameCapacitance(arm_scene, Mechanics(arm_scene))
    names = anchors.cache_names(arm_scene, cap.es_level)
    np.testing.assert_array_equal(cap.C_rest, anchors.shipped(names["surface"]))
    np.testing.assert_array_equal(cap.C_open, anchors.shipped(names["extrapolated"]))
    assert not any(p.suffix == ".h5" for p in tmp_path.rglob("*"))


def test_fresh_cache_uses_shipped_surface_rest_of_the_actuator(tmp_path, monkeypatch):
    """The actuator's default (surface, extrapolated rest): its three refinements' rest solves (25,096
    panels at the finest: minutes and about 10 GB) are never run on a fresh machine; the table has them."""
    from cfsgen.pipeline.coupling import FrameCapacitance
    from cfsgen.scenes import actuator
    from cfsgen.solvers.mechanics import Mechanics

    monkeypatch.setenv("CFSGEN_CACHE", str(tmp_path))
    sc = actuator()
    cap = FrameCapacitance(sc, Mechanics(sc))
    assert cap.kind == "surface" and sc.discretisation.rest_anchor == "extrapolated"
    names = anchors.cache_names(sc, cap.es_level)
    np.testing.assert_array_equal(cap.C_rest, anchors.shipped(names["surface"]))
    np.testing.assert_array_equal(cap.C_open, anchors.shipped(names["extrapolated"]))
    assert not any(p.suffix == ".h5" for p in tmp_path.rglob("*"))


def test_shipped_fem_rest_state_recomputed(arm_fe):
    """One rest solve of the arm's default level against its shipped value.

    The shipped values were computed with 2 threads; another thread count
    changes the factorisation's summation order, which moves C by rounding
    only (~1e-13 relative for this 19.6k-unknown system): 1e-9 leaves room
    for that and catches any real change (a level or solver change moves C
    by 1e-4 or more).
    """
    C = rest_capacitances(arm_fe, resolve_level(arm_fe), use_cache=False)
    ref = anchors.shipped(anchors.cache_names(arm_fe, resolve_level(arm_fe))["fem"])
    np.testing.assert_allclose(C, ref, rtol=1e-9)


@pytest.mark.slow
def test_shipped_open_space_rest_recomputed():
    """The flat-panel boundary element anchor of the actuator (two dense solves, minutes)."""
    from cfsgen.solvers.bem.api import open_space_rest

    r = anchors.shipped_scene("actuator", None, "h20-sparse-coarsened", "bem")  # the air grid's anchor
    C = open_space_rest(r.scene, use_cache=False)
    np.testing.assert_allclose(C, anchors.shipped(anchors.cache_names(r.scene, r.es_level)["bem"]), rtol=1e-9)


@pytest.mark.slow
def test_shipped_extrapolated_rest_recomputed(arm_scene):
    """The arm's extrapolated surface rest (three refinements, 10,688 panels at the finest: about 15 s at two
    threads, 1 GB) against its shipped value; rounding only (1e-9, as the FEM's)."""
    from cfsgen.pipeline.coupling import extrapolated_rest
    from cfsgen.solvers.mechanics import Mechanics

    C, rec = extrapolated_rest(arm_scene, Mechanics(arm_scene), use_cache=False)
    names = anchors.cache_names(arm_scene, anchors.shipped_scene("arm", None, None).es_level)
    np.testing.assert_allclose(C, anchors.shipped(names["extrapolated"]), rtol=1e-9)
    assert rec["fell_back"] == 0
