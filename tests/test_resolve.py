"""One resolution of scene and level (cfsgen.resolve), one rule for --set values, the preset table."""

from __future__ import annotations

from pathlib import Path

import pytest

from cfsgen.config import ES_LEVEL_NAMES, ConfigError, config_hash, parse_assignments, parse_value
from cfsgen.resolve import resolve_load, resolve_scene
from cfsgen.scenes import actuator, arm
from cfsgen.solvers.electrostatics import capacitances
from cfsgen.solvers.electrostatics.levels import PRESETS, EsLevel, resolve_level


@pytest.mark.parametrize(
    "text, value",
    [("1.5", 1.5), ("-3", -3), ("true", True), ("h20-sparse", "h20-sparse"), ("0,0,-1", [0, 0, -1]), ("[1, 2]", [1, 2]),
     ("/tmp/a,b", "/tmp/a,b"), ('"a b"', "a b"), ("1e3", 1000.0)],
)
def test_set_values_follow_one_rule(text, value):
    assert parse_value(text) == value


def test_set_dotted_keys_and_bad_items():
    assert parse_assignments(["a=1", "t.b=x", "t.c=2"]) == {"a": 1, "t": {"b": "x", "c": 2}}
    for bad in ("novalue", "=3"):
        with pytest.raises(ConfigError, match="expected key=value"):
            parse_assignments([bad])


def test_resolved_scene_carries_its_level_object():
    from cfsgen.solvers.bem.surface import SurfaceSettings
    from cfsgen.solvers.bem.surface_levels import surface_settings

    r = resolve_scene("arm")
    assert r.scene == arm() and config_hash(r.scene) == config_hash(arm())
    # the arm's default, surface-lean: every panel size of the default settings times sqrt(2)
    assert isinstance(r.es_level, SurfaceSettings) and r.es_level == surface_settings("surface-lean") == SurfaceSettings().refined(-0.5)
    r = resolve_scene("arm", es_level="h20-sparse-coarsened")
    assert isinstance(r.es_level, EsLevel) and r.es_level == resolve_level(r.scene, "h20-sparse-coarsened")
    r = resolve_scene("actuator", level=1, es_level="h20-sparse")
    assert r.scene.discretisation.level == 1 and r.scene.discretisation.electrostatics_level == "h20-sparse"
    assert r.es_level == resolve_level(actuator(), "h20-sparse") and r.es_level.name == "h20-sparse"


def test_scene_overrides_are_validated(tmp_path: Path):
    r = resolve_scene("arm", overrides=["discretisation.rest_anchor=none", "material.E=2e6"])
    assert r.scene.discretisation.rest_anchor == "none" and r.scene.material.E == 2e6
    with pytest.raises(ConfigError, match="material.svk.E"):
        resolve_scene("arm", overrides=["material.E=-1"])


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"scene": "octopus"}, "unknown scene 'octopus'"),
        ({"scene": "arm", "level": 9}, "--level: 9 is not a valid level"),
        ({"scene": "arm", "es_level": "default"}, "--es-level: default is not a valid level"),
        ({"scene": "arm", "es_level": "ultra"}, "known: h20-sparse-coarsened, h20-sparse"),
        ({}, "name a built-in scene"),
    ],
)
def test_bad_scene_input_names_the_option(kwargs, text):
    with pytest.raises(ConfigError, match=text):
        resolve_scene(**kwargs)


def test_config_file_must_match_the_scene_name(tmp_path: Path):
    p = tmp_path / "soft.toml"
    p.write_text('base = "arm"\nname = "soft"\n')
    assert resolve_scene(None, p).scene.name == "soft"
    with pytest.raises(ConfigError, match="does not match"):
        resolve_scene("arm", p)
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_scene(None, tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="is not a file"):
        resolve_scene(None, tmp_path)


def test_load_resolution():
    ld = resolve_load(arm(), "twist_bend", ["axis=0,0,-1", "vx=-1.2"], frames=3)
    assert ld.axis == (0.0, 0.0, -1.0) and ld.vx == -1.2 and ld.frames == 3
    with pytest.raises(ConfigError, match="family is the FAMILY argument"):
        resolve_load(arm(), "bending", ["family=inflation"])
    with pytest.raises(ConfigError, match="supports"):
        resolve_load(arm(), "inflation")


def test_preset_table_has_the_config_names():
    assert tuple(PRESETS) == ES_LEVEL_NAMES


def test_solvers_take_only_resolved_levels():
    """Integer levels indexed the name tuple (changing meaning when a name was added): refused, as are names below resolve_level."""
    with pytest.raises(TypeError, match="name a preset"):
        resolve_level(arm(), 2)
    with pytest.raises(TypeError, match="expected an EsLevel"):
        capacitances(arm(), None, "h20-sparse-coarsened")
