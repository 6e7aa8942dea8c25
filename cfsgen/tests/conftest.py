"""Shared fixtures: small scenes and prepared mechanics objects (built once per session)."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import Discretisation
from cfsgen.scenes import arm


@pytest.fixture(autouse=True)
def _thread_counts_preserved():
    """Tests that invoke cfs-bench or cfs-sim in-process run their configure(); the counts it sets
    would otherwise carry into later tests (cfsgen.threads.preserved)."""
    from cfsgen.threads import preserved

    with preserved():
        yield


@pytest.fixture(scope="session")
def arm_scene():
    return arm()


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(20261214)


def arm_at(level: int = 0, **disc):
    """The built-in arm at a discretisation level (or explicit cell counts)."""
    return arm().model_copy(update={"discretisation": Discretisation(level=level, **disc)})
