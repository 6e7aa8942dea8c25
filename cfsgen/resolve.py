"""From what a user typed to a validated scene at resolved levels: the one resolution of scene and level.

Every command-line face (``cfs-sim``, ``cfs-gen``, ``cfs-bench``, the
workflow) hands its scene name or TOML file, its ``--level``, ``--es-level``
and ``--set`` values to :func:`resolve_scene` and gets a :class:`Resolved`
back: the :class:`~cfsgen.config.Scene` with its discretisation set, and the
electrostatics level object the solvers take
(:class:`~cfsgen.solvers.electrostatics.levels.EsLevel`).  :func:`resolve_load`
does the same for a load family and its ``--set`` parameters.  Errors are
:class:`~cfsgen.config.ConfigError` with a message naming the option or
field; nothing here does any work or writes anything.

This module sits between the faces and the solvers (docs/layers.md): it
needs the scene catalogue and the electrostatics presets, which the config
layer below must not import.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from pydantic import ValidationError

from cfsgen.config import (
    FAMILIES,
    SURFACE_LEVEL_NAMES,
    ConfigError,
    Discretisation,
    Scene,
    merge_tables,
    parse_assignments,
    validate_load,
    validate_scene,
)
from cfsgen.scenes import BUILTIN, builtin_scene, load_scene
from cfsgen.solvers.bem.surface import SurfaceSettings
from cfsgen.solvers.bem.surface_levels import is_surface_level, surface_settings
from cfsgen.solvers.electrostatics.levels import EsLevel, resolve_level

__all__ = ["Resolved", "resolve_scene", "resolve_load", "scene_from", "electrostatics_of", "check_readout_level"]


@dataclass(frozen=True)
class Resolved:
    """A validated scene and the electrostatics settings of its ``discretisation.electrostatics_level``:
    an :class:`EsLevel` (finite elements on the air grid) or :class:`SurfaceSettings` (boundary elements
    on the body's surface)."""

    scene: Scene
    es_level: EsLevel | SurfaceSettings


def electrostatics_of(sc: Scene) -> EsLevel | SurfaceSettings:
    """The settings object of ``sc``'s electrostatics preset: the one place a preset name becomes one."""
    name = sc.discretisation.electrostatics_level
    if is_surface_level(name):
        return surface_settings(name)
    return resolve_level(sc)


def check_readout_level(sc: Scene) -> None:
    """Raise :class:`ConfigError` where ``sc``'s electrostatics level cannot give its readouts: the air
    grid is built round a box, so a body from a mesh file or a round body needs a surface level."""
    name = sc.discretisation.electrostatics_level
    if sc.geometry.cylinder is not None and not is_surface_level(name):
        raise ConfigError(f"discretisation.electrostatics_level: {name!r} is an air-grid level, and the air grid "
                          f"cannot follow a round body (scene {sc.name!r}); use a surface level (--es-level "
                          f"{_surface_names()})")
    if sc.geometry.mesh is not None and not is_surface_level(name):
        raise ConfigError(f"discretisation.electrostatics_level: {name!r} is an air-grid level, and the air grid "
                          f"cannot follow a body from a mesh file ({sc.geometry.mesh.path}); use a surface level "
                          f"(--es-level {_surface_names()}, or electrostatics_level = \"surface\" "
                          "under [discretisation] in the config)")


def _surface_names() -> str:
    """The surface presets for a message: "a, b, c or d"."""
    return ", ".join(SURFACE_LEVEL_NAMES[:-1]) + " or " + SURFACE_LEVEL_NAMES[-1]


def scene_from(scene: str | None = None, config: str | Path | None = None) -> Scene:
    """The built-in scene ``scene``, or the scene of the TOML file ``config``.

    With both, ``scene`` must be the file's scene name (a command naming one
    scene and reading another would be a slip of the user's).
    """
    if config is not None:
        sc = load_scene(config)
        if scene is not None and sc.name != scene:
            raise ConfigError(f"scene: {scene!r} does not match the scene of --config {config}, {sc.name!r}")
        return sc
    if scene is None:
        raise ConfigError("scene: name a built-in scene or give a --config file")
    if scene not in BUILTIN:
        raise ConfigError(f"scene: unknown scene {scene!r}; built-in scenes: {', '.join(sorted(BUILTIN))}")
    return builtin_scene(scene)


def _with_levels(sc: Scene, level: int | None, es_level: str | None) -> Scene:
    """``sc`` at mechanics ``level`` and electrostatics preset ``es_level`` (``None``: the scene's)."""
    disc = sc.discretisation.model_dump()
    for option, field, value in (("--level", "level", level), ("--es-level", "electrostatics_level", es_level)):
        if value is None:
            continue
        try:
            Discretisation.model_validate({**disc, field: value})
        except ValidationError as err:
            msg = err.errors()[0]["msg"].removeprefix("Value error, ")
            raise ConfigError(f"{option}: {value} is not a valid level ({msg})") from None
        disc[field] = value
    return sc.model_copy(update={"discretisation": Discretisation.model_validate(disc)})


def resolve_scene(
    scene: str | None = None,
    config: str | Path | None = None,
    *,
    level: int | None = None,
    es_level: str | None = None,
    overrides: Iterable[str] = (),
) -> Resolved:
    """The scene of ``scene`` / ``config`` (see :func:`scene_from`) at the given levels, resolved.

    Parameters
    ----------
    scene : a built-in scene's name, or the name the ``config`` file must have (``None``: any).
    config : a scene TOML file (``base = "arm"`` plus overrides, or a whole scene).
    level : mechanics level (``None``: the scene's).
    es_level : electrostatics preset name (``None``: the scene's).
    overrides : ``key=value`` strings on the scene's fields, dotted for sub-tables
        (``discretisation.rest_anchor=none``), parsed by :func:`cfsgen.config.parse_assignments`.

    Raises
    ------
    ConfigError
        naming the option or field of the first bad value.
    """
    sc = scene_from(scene, config)
    extra = parse_assignments(overrides)
    if extra:
        sc = validate_scene(merge_tables(sc.model_dump(mode="python"), extra), "--set options")
    if level is not None or es_level is not None:
        sc = _with_levels(sc, level, es_level)
    return Resolved(scene=sc, es_level=electrostatics_of(sc))


def resolve_load(scene: Scene, family: str, params: Iterable[str] = (), frames: int | None = None):
    """The load config of ``family`` (the paper's example as defaults) with ``key=value`` overrides."""
    if family not in FAMILIES:
        raise ConfigError(f"family: unknown family {family!r}; known: {', '.join(FAMILIES)}")
    if family not in scene.families:
        raise ConfigError(f"family: scene {scene.name!r} supports {', '.join(scene.families)}, not {family!r}")
    params = list(params)
    data = parse_assignments(params)
    if "family" in data:  # the FAMILY argument, checked against the scene above
        bad = next(p for p in params if p.partition("=")[0].strip() == "family")
        raise ConfigError(f"--set {bad!r}: family is the FAMILY argument, not a load parameter")
    data["family"] = family
    if frames is not None:
        data["frames"] = frames
    return validate_load(data, source="--set options")
