"""Bad configurations are rejected at the edge, naming the field, before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cfsgen.config import FORMER_LEVEL_NAMES, ConfigError, validate_load, validate_scene
from cfsgen.scenes import actuator, arm, load_scene


def _arm_data() -> dict:
    return arm().model_dump(mode="json")


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d["material"].update(E=0.0), "material.svk.E"),
        (lambda d: d["material"].update(E=-4e6), "material.svk.E"),
        (lambda d: d["material"].update(nu=0.5), "material.svk.nu"),
        (lambda d: d["material"].update(nu=-1.0), "material.svk.nu"),
        (lambda d: d["electrodes"][0].update(s=[0.03, 0.07]), "electrodes[0].s"),
        (lambda d: d["electrodes"][3].update(z=[-1.05, -0.9]), "electrodes[3].z"),
        (lambda d: d["electrodes"].__setitem__(4, dict(d["electrodes"][0], z=[-0.2, -0.1])), "electrodes[4] overlaps electrodes[0]"),
        (lambda d: d.update(families=["bending", "swimming"]), "unknown family 'swimming'"),
        (lambda d: d["geometry"]["body"].update(hi=[0.05, 0.05, -2.0]), "geometry.body"),
        # readouts need layers of >= 2 electrodes; cell counts are bounded
        (lambda d: d.update(layers=[]), "layers: the scene has electrodes but no layer"),
        (lambda d: d.update(layers=[[1, 2, 3, 4], []]), "layers[1] has 0 electrode(s)"),
        (lambda d: d.update(layers=[[1, 2, 3, 4], [5]]), "layers[1] has 1 electrode(s)"),
        (lambda d: d["discretisation"].update(cells_xy=100000), "discretisation.cells_xy"),
        (lambda d: d["discretisation"].update(cells_z=100000), "discretisation.cells_z"),
    ],
)
def test_bad_scene_values_name_the_field(mutate, field):
    data = _arm_data()
    mutate(data)
    with pytest.raises(ConfigError) as err:
        validate_scene(data, "test")
    assert field in str(err.value)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"family": "bending", "frames": -3}, "frames"),
        ({"family": "bending", "frames": 0}, "frames"),
        ({"family": "twist_bend", "axis": (0, 0, 0)}, "axis"),
        ({"family": "levitation"}, "family"),
        ({"family": "inflation", "inflow_speed": -1.0}, "inflow_speed"),
    ],
)
def test_bad_load_values_name_the_field(data, field):
    with pytest.raises(ConfigError) as err:
        validate_load(data)
    assert field in str(err.value)


def test_builtin_scenes_are_valid_and_hash_stably():
    from cfsgen.config import config_hash

    # the digest is of the values: the scene rebuilt from its own plain data (as a
    # resumed run rebuilds it) hashes the same, and one changed value moves it
    rebuilt = validate_scene(arm().model_dump(mode="json"), "test")
    assert config_hash(rebuilt) == config_hash(arm())
    stiffer = arm().model_copy(update={"material": arm().material.model_copy(update={"E": 4.16e6})})
    assert config_hash(stiffer) != config_hash(arm())
    assert config_hash(arm()) != config_hash(actuator())
    # pinned: stored shards, manifests and the rest-state cache are keyed by these
    # digests, so a renamed field or a changed default marks every one of them stale.
    # Change them only on purpose, together with the change that moves them.
    # (the electrostatics presets' rename moved both once: BENCHMARKS.md, "Level names";
    # the field Discretisation.corner_grading moved both again, and the actuator's
    # graded default with it: BENCHMARKS.md, "Actuator mechanics: graded towards the
    # chamber's edges"; the arm's move to the surface electrostatics with its extrapolated rest
    # moved the arm's, and its move to the level surface-lean again: BENCHMARKS.md, "Surface
    # boundary elements"; the actuator's move to the surface level `surface` moved the actuator's,
    # BENCHMARKS.md, "Surface boundary elements", the actuator)
    assert config_hash(arm()) == "1a0e3dde58b35ff1"  # mechanics level 2, surface-lean, rest extrapolated
    assert config_hash(actuator()) == "f55cea5d7726ccfd"  # level 0 graded in 3 halvings, surface, rest extrapolated
    assert len(arm().readout_pairs()) == 24 and len(actuator().readout_pairs()) == 12
    assert arm().readout_pairs()[:6] == [(1, 1, 2), (1, 1, 3), (1, 1, 4), (1, 2, 3), (1, 2, 4), (1, 3, 4)]
    # the actuator's Ogden model is nearly incompressible, as docs/scenes.md asks
    assert actuator().material.poisson_ratio == pytest.approx(0.49)


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize(
    "scene, mutate, field",
    [
        (arm, lambda d: d["material"].update(E=INF), "material.svk.E"),
        (arm, lambda d: d["material"].update(nu=NAN), "material.svk.nu"),
        (arm, lambda d: d["material"].update(density=INF), "material.svk.density"),
        (arm, lambda d: d["material"].update(eps_r=INF), "material.svk.eps_r"),
        (arm, lambda d: d["geometry"]["body"].update(lo=[-0.05, -0.05, -INF]), "geometry.body.lo.2"),
        (actuator, lambda d: d["material"].update(mu=[NAN]), "material.ogden.mu.0"),
        (actuator, lambda d: d["material"].update(bulk=INF), "material.ogden.bulk"),
    ],
)
def test_nan_and_inf_scene_values_are_refused(scene, mutate, field):
    data = scene().model_dump(mode="python")
    mutate(data)
    with pytest.raises(ConfigError) as err:
        validate_scene(data, "test")
    assert field in str(err.value) and "finite" in str(err.value)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"family": "bending", "vx": NAN}, "vx"),
        ({"family": "bending", "vy": INF}, "vy"),
        ({"family": "bending", "vx": "1e400"}, "vx"),  # overflows to inf
        ({"family": "twist_bend", "theta_deg": NAN}, "theta_deg"),
        ({"family": "twist_bend", "axis": (NAN, 0.0, 1.0)}, "axis.0"),
        ({"family": "twist_elongate", "d": NAN}, "d"),
        ({"family": "inflation", "inflow_speed": INF}, "inflow_speed"),
    ],
)
def test_nan_and_inf_load_values_are_refused(data, field):
    with pytest.raises(ConfigError) as err:
        validate_load(data)
    assert f"{field}: Input should be a finite number" in str(err.value)


def test_nan_in_a_toml_file_is_refused(tmp_path: Path):
    p = tmp_path / "nan.toml"
    p.write_text('base = "arm"\n[material]\nmodel = "svk"\nE = nan\nnu = 0.3\n')
    with pytest.raises(ConfigError, match="material.svk.E: Input should be a finite number"):
        load_scene(p)


@pytest.mark.parametrize("name", ["../x", "", ".", "..", "a/b", "arm x", "/abs"])
def test_scene_name_must_be_a_plain_folder_name(name):
    data = _arm_data()
    data["name"] = name
    with pytest.raises(ConfigError) as err:
        validate_scene(data, "test")
    assert "name" in str(err.value)


def test_scene_name_plain_names_are_kept():
    data = _arm_data()
    data["name"] = "arm-v2.1_soft"
    assert validate_scene(data, "test").name == "arm-v2.1_soft"


def test_inflation_needs_a_chamber(tmp_path: Path):
    """A scene may list inflation only if it has a chamber to pressurise (else it failed after meshing)."""
    p = tmp_path / "inflatable_arm.toml"
    p.write_text('base = "arm"\nfamilies = ["bending", "inflation"]\n')
    with pytest.raises(ConfigError, match="families: 'inflation' needs geometry.chamber"):
        load_scene(p)
    assert "inflation" in actuator().families and actuator().geometry.chamber is not None


def test_selective_reduced_integration_flag(tmp_path: Path):
    """On by default (our choice, see cfsgen/solvers/mechanics/solver.py), switchable
    from a TOML file, part of the scene's hash (it changes the actuator's
    results), and a strict bool: a 1 or "yes" is rejected naming the field."""
    from cfsgen.config import Discretisation, config_hash

    assert Discretisation().selective_reduced_integration is True
    p = tmp_path / "full.toml"
    p.write_text('base = "actuator"\n[discretisation]\nselective_reduced_integration = false\n')
    sc = load_scene(p)
    assert sc.discretisation.selective_reduced_integration is False
    assert config_hash(sc) != config_hash(actuator())
    for bad in (1, "yes", "full"):
        data = actuator().model_dump(mode="json")
        data["discretisation"]["selective_reduced_integration"] = bad
        with pytest.raises(ConfigError) as err:
            validate_scene(data, "test")
        assert "discretisation.selective_reduced_integration" in str(err.value)


def test_electrostatics_level_names(tmp_path: Path):
    """The model's default is "h20-sparse-coarsened" (our choice; the arm sets "surface-lean"); an unknown name, the retired alias
    "default" or a name of before the rename ("lean", "medium", ...) is rejected naming the field,
    and the message says what to use."""
    from cfsgen.config import Discretisation

    assert Discretisation().electrostatics_level == "h20-sparse-coarsened"
    assert arm().discretisation.electrostatics_level == "surface-lean" and arm().discretisation.rest_anchor == "extrapolated"
    cases = [("default", "the former default is 'h12.5'"), ("ultra", "known: h20-sparse-coarsened, h20-sparse, h20")]
    cases += [(old, f"the same level is now {new!r}") for old, new in FORMER_LEVEL_NAMES.items()]
    for bad, text in cases:
        p = tmp_path / f"{bad}.toml"
        p.write_text(f'base = "arm"\n[discretisation]\nelectrostatics_level = "{bad}"\n')
        with pytest.raises(ConfigError) as err:
            load_scene(p)
        assert "discretisation.electrostatics_level" in str(err.value) and text in str(err.value)


def test_toml_override_of_a_builtin_scene(tmp_path: Path):
    p = tmp_path / "soft.toml"
    p.write_text('base = "arm"\n[material]\nmodel = "svk"\nE = 2.0e6\nnu = 0.3\n')
    sc = load_scene(p)
    assert sc.material.E == 2.0e6 and sc.material.nu == 0.3 and len(sc.electrodes) == 16


def _cfs_sim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cfsgen.sim_main", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "toml, field",
    [
        ('base = "arm"\n[material]\nmodel = "svk"\nE = -1.0\nnu = 0.3\n', "material.svk.E"),
        ('base = "arm"\n[material]\nmodel = "svk"\nE = 1e6\nnu = 0.7\n', "material.svk.nu"),
        ('base = "arm"\nfamilies = ["bending", "warp"]\n', "families"),
        ('base = "arm"\n[material\n', "not valid TOML"),
        ('base = "octopus"\n', "base"),
    ],
)
def test_cli_rejects_bad_config_before_work(tmp_path: Path, toml: str, field: str):
    """Exit code 2, a message naming the field, and no output file written."""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "never.nc"
    r = _cfs_sim("arm", "bending", "--config", str(cfg), "--out", str(out), "-q", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert field in r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "args, text",
    [
        (("arm", "bending", "--frames", "-1"), "frames"),
        (("arm", "flapping"), "unknown family"),
        (("arm", "inflation"), "supports"),
        (("robot", "bending"), "unknown scene"),
        (("arm", "bending", "--set", "vx=fast"), "vx"),
        (("arm", "bending", "--set", "vx=nan"), "vx: Input should be a finite number"),
        (("arm", "bending", "--set", "vy=inf"), "vy: Input should be a finite number"),
        (("arm", "twist_bend", "--set", "axis=nan,0,1"), "axis.0"),
        # the FAMILY argument is checked against the scene; --set must not replace it
        (("actuator", "inflation", "--set", "family=bending"), "family is the FAMILY argument"),
        (("arm", "bending", "--set", "family=inflation"), "family is the FAMILY argument"),
    ],
)
def test_cli_rejects_bad_arguments(tmp_path: Path, args, text):
    r = _cfs_sim(*args, "-q", cwd=tmp_path)
    assert r.returncode == 2
    assert text in r.stderr
    assert not list(tmp_path.glob("*.nc"))


def test_cli_scene_must_match_the_config(tmp_path: Path):
    """cfs-sim SCENE --config FILE: SCENE must be the file's scene, built-in name or not."""
    cfg = tmp_path / "arm-soft.toml"
    cfg.write_text('base = "arm"\n[material]\nmodel = "svk"\nE = 2e6\nnu = 0.3\n')
    r = _cfs_sim("actuator", "bending", "--config", str(cfg), "-q", cwd=tmp_path)
    assert r.returncode == 2
    assert "scene: 'actuator' does not match" in r.stderr and "'arm'" in r.stderr
    assert not list(tmp_path.glob("*.nc"))


def test_cli_refuses_capacitances_of_a_scene_without_readouts(tmp_path: Path):
    """A mechanics-only scene (no electrodes, no layers) validates, but asking it for capacitances is refused."""
    cfg = tmp_path / "bare.toml"
    cfg.write_text('base = "arm"\nelectrodes = []\nlayers = []\n')
    assert load_scene(cfg).readout_pairs() == []
    r = _cfs_sim("arm", "bending", "--config", str(cfg), "-q", cwd=tmp_path)
    assert r.returncode == 2 and "has no readouts" in r.stderr and "--mechanics-only" in r.stderr
    assert not list(tmp_path.glob("*.nc"))


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_cli_rejects_unwritable_vtk_before_work(tmp_path: Path, where: str):
    """--vtk DIR is probed like --out, before the episode runs (it failed after it)."""
    f = tmp_path / "a_file"
    f.write_text("x")
    vtk = f if where == "file" else f / "vtk"
    out = tmp_path / "never.nc"
    r = _cfs_sim("arm", "bending", "--frames", "1", "--out", str(out), "--vtk", str(vtk), "-q", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "--vtk" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and f.read_text() == "x"
