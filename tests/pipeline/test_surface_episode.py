"""Episodes with the surface boundary element electrostatics (levels ``surface``, ``surface-x2``, ``surface-x4``)."""

from __future__ import annotations

import numpy as np
import pytest

from cfsgen.config import ConfigError, Discretisation, config_hash
from cfsgen.pipeline.episode import run_episode
from cfsgen.pipeline.manifest import episode_key
from cfsgen.resolve import electrostatics_of, resolve_scene
from cfsgen.scenes import builtin_scene
from cfsgen.solvers.bem.surface import SurfaceSettings
from cfsgen.solvers.bem.surface_levels import settings_key, surface_settings


def arm_surface(level: str = "surface", anchor: str = "none"):
    sc = builtin_scene("arm")
    return sc.model_copy(update={"discretisation": Discretisation(level=0, electrostatics_level=level, rest_anchor=anchor)})


def test_surface_levels_resolve_to_halved_panels():
    base = surface_settings("surface")
    assert base == SurfaceSettings()
    for name, k in (("surface-x2", 1), ("surface-x4", 2)):
        s = surface_settings(name)
        assert (s.h_max, s.h_edge, s.h_body) == (base.h_max / 2**k, base.h_edge / 2**k, base.h_body / 2**k)
    assert isinstance(resolve_scene("arm", es_level="surface-x2").es_level, SurfaceSettings)
    with pytest.raises(ConfigError, match="--es-level.*known: .*surface-x4"):
        resolve_scene("arm", es_level="surface-x8")


def test_the_settings_enter_the_config_and_the_batch_key():
    from cfsgen.config import Bending

    a, b = arm_surface("surface"), arm_surface("surface-x2")
    assert config_hash(a) != config_hash(b)
    load = Bending(vx=-0.6, vy=-4.0)
    keys = {episode_key(sc, load, True) for sc in (a, b, arm_surface("surface").model_copy(
        update={"discretisation": Discretisation(level=0)}))}
    assert len(keys) == 3  # surface, surface-x2 and the air grid each get their own shards
    assert settings_key(electrostatics_of(a)).startswith("surface-")


def test_a_surface_episode_records_its_solver_and_its_own_rest_state():
    from cfsgen.config import Bending

    sc = arm_surface()
    ds = run_episode(sc, Bending(vx=-0.613, vy=-3.953, frames=1))
    assert ds.attrs["electrostatics_solver"] == "surface"
    assert ds.attrs["electrostatics_level"] == "surface"
    assert ds.attrs["electrostatics_settings"] == settings_key(SurfaceSettings())
    assert ds.attrs["rest_anchor"] == "none"
    C, C0 = ds.capacitance.values, ds.capacitance_rest.values
    assert C.shape == (1, 24) and np.all(C > 0) and np.all(C0 > 0)
    np.testing.assert_allclose(ds.calibrated.values, C / C0 - 1, rtol=1e-12, atol=1e-15)
    # no air: none of the air grid's records
    for name in ("min_jacobian_air", "air_map_variant", "capacitance_rest_fem"):
        assert name not in ds
    # frame 1 of the paper's bending moves the tip ~9 mm: every readout changes, by less than 1 %
    assert np.all(np.abs(ds.calibrated.values) < 1e-2) and np.any(np.abs(ds.calibrated.values) > 1e-6)


def test_the_arm_default_reports_its_readouts_on_the_extrapolated_rest():
    """The arm's default (surface-lean, rest_anchor "extrapolated"): C = C_rest,extrapolated (1 + c), c the level's own.

    The extrapolated rest of the arm is 0.47-1.87 % above the level's own (BENCHMARKS.md, "Surface
    boundary elements"): the default's own rest value reads low at first order in the panel size.
    """
    from cfsgen.config import Bending

    sc = builtin_scene("arm")
    assert (sc.discretisation.electrostatics_level, sc.discretisation.rest_anchor) == ("surface-lean", "extrapolated")
    ds = run_episode(sc, Bending(vx=-0.613, vy=-3.953, frames=2))
    assert ds.attrs["rest_anchor"] == "extrapolated" and ds.attrs["electrostatics_solver"] == "surface"
    own, rest = ds.capacitance_rest_own.values, ds.capacitance_rest.values
    excess = rest / own - 1
    assert np.all(excess > 0.004) and np.all(excess < 0.022), excess
    np.testing.assert_allclose(ds.capacitance.values, rest * (1 + ds.calibrated.values), rtol=1e-12)
    assert ds.electrostatics_corrections.values[0] == 0 and ds.electrostatics_corrections.values[1] > 0


def test_a_mesh_file_meshed_again_at_the_same_path_finds_no_old_rest_value(tmp_path):
    """The rest caches name a file body by its bytes, not only its path: a body meshed again (here at
    a finer level) at the same path gets new rest values; the same file keeps its names."""
    from cfsgen.config import merge_tables, validate_scene
    from cfsgen.pipeline.coupling import extrapolated_rest_path, surface_rest_path
    from cfsgen.scenes import arm
    from cfsgen.solvers.mechanics.mesh import body_mesh
    from cfsgen.solvers.mechanics.meshfile import write_mesh_file
    from tests.conftest import arm_at

    path = tmp_path / "body.msh"
    sc = validate_scene(merge_tables(arm().model_dump(mode="python"),
                                     {"electrodes": [], "geometry": {"mesh": {"path": str(path), "unit": "mm"}}}))
    names = []
    for level in (0, 0, 3):  # (levels 0 and 1 give the same electrode-aligned mesh)
        write_mesh_file(body_mesh(arm_at(level), align_electrodes=True), path, "mm")
        names.append((surface_rest_path(sc, SurfaceSettings()).name, extrapolated_rest_path(sc).name))
    assert names[0] == names[1] and names[2][0] != names[0][0] and names[2][1] != names[0][1], names
