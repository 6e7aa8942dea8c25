"""Typed, frozen configuration models: a scene is data, solvers are functions of it.

Every physical value is in SI units (m, N, Pa, rad unless a field name ends in
``_deg``).  Models are frozen pydantic models: a variant of a scene is a copy with
one field changed (``scene.model_copy(update=...)`` or :func:`replace`), and a
scene hashes to a stable digest (:func:`config_hash`) that datasets and caches
record.  Validation happens here, at the edge, before any work starts; every
error names the offending field.

Modules: :mod:`.scene` (geometry, materials, electrodes, discretisation, the
scene), :mod:`.loads` (episode families), :mod:`.base` (the error type, the
rules for TOML files and ``--set`` values, error messages).  This package is
the bottom layer (docs/layers.md): it imports nothing else of cfsgen.
"""

from cfsgen.config.base import (
    ConfigError,
    format_validation_error,
    merge_tables,
    parse_assignments,
    parse_value,
    read_toml,
)
from cfsgen.config.loads import FAMILIES, Bending, Inflation, Load, TwistBend, TwistElongate, validate_load
from cfsgen.config.scene import (
    ES_LEVEL_NAMES,
    SURFACE_LEVEL_NAMES,
    FORMER_LEVEL_NAMES,
    RETIRED_LEVEL_NAMES,
    SVK,
    Box,
    Cylinder,
    Discretisation,
    Electrode,
    ElectrodePlacement,
    Geometry,
    Material,
    MeshFile,
    NeoHookean,
    Ogden,
    RoundElectrode,
    Scene,
    check_level_name,
    config_hash,
    describe_mechanics,
    validate_scene,
)

__all__ = [
    "Box", "MeshFile", "Cylinder", "RoundElectrode", "Geometry", "SVK", "NeoHookean", "Ogden", "Material", "Electrode", "ElectrodePlacement", "Discretisation",
    "Scene", "Bending", "TwistBend", "TwistElongate", "Inflation", "Load", "FAMILIES",
    "ConfigError", "config_hash", "validate_scene", "validate_load", "read_toml", "merge_tables",
    "parse_value", "parse_assignments", "format_validation_error", "check_level_name", "ES_LEVEL_NAMES", "SURFACE_LEVEL_NAMES",
    "FORMER_LEVEL_NAMES",
    "RETIRED_LEVEL_NAMES",
]

