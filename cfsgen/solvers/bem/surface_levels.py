"""The surface boundary element solver's presets: a level name -> :class:`SurfaceSettings`.

A scene names its electrostatics by ``discretisation.electrostatics_level``;
the finite element presets live in :mod:`cfsgen.solvers.electrostatics.levels`,
the surface ones here.  ``surface`` is the solver's default settings (our
choice, measured by ``cfs-bench surface``: BENCHMARKS.md, "Surface boundary
elements"); ``surface-x2`` and ``surface-x4`` halve every panel size once and
twice (the refinement sequence of the convergence checks and of the
extrapolated rest value); ``surface-lean`` makes every panel size sqrt(2)
times larger (half a refinement step back: the arm's default since
2026-12-23, whose calibrated readouts are as close to the converged ones as
``surface``'s at 0.6 times its time per frame; BENCHMARKS.md, "Surface
boundary elements", "The frontier").  The names are
declared in :data:`cfsgen.config.SURFACE_LEVEL_NAMES`, so that validating a
config needs no solver; this module checks that the two lists agree.
"""

from __future__ import annotations

from cfsgen.config import SURFACE_LEVEL_NAMES
from cfsgen.solvers.bem.surface import SurfaceSettings

__all__ = ["surface_settings", "is_surface_level", "settings_key", "REFINEMENTS", "SURFACE_VERSION"]

# bump when a change of the surface solver changes its numbers (invalidates shards and rest caches)
SURFACE_VERSION = "surface-2"

#: halvings of every panel size per preset (-0.5: every size times sqrt(2))
REFINEMENTS = {"surface-lean": -0.5, "surface": 0, "surface-x2": 1, "surface-x4": 2}
if tuple(REFINEMENTS) != SURFACE_LEVEL_NAMES:  # pragma: no cover - a slip in one of the two lists
    raise RuntimeError(f"surface presets {tuple(REFINEMENTS)} differ from cfsgen.config.SURFACE_LEVEL_NAMES {SURFACE_LEVEL_NAMES}")


def is_surface_level(name: str) -> bool:
    """Whether the electrostatics level ``name`` is one of the surface solver's."""
    return name in REFINEMENTS


def surface_settings(name: str) -> SurfaceSettings:
    """The settings of the surface preset ``name`` (ValueError naming the known ones otherwise)."""
    if name not in REFINEMENTS:
        raise ValueError(f"unknown surface level {name!r}; known: {', '.join(REFINEMENTS)}")
    return SurfaceSettings().refined(REFINEMENTS[name])


def settings_key(settings: SurfaceSettings) -> str:
    """What a dataset and the batch manifest record of the surface solver's settings (and its version)."""
    return f"{SURFACE_VERSION}:{settings.key()}"
