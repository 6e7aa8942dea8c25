"""Command-line faces of cfsgen: ``cfs-sim``, ``cfs-bench``, ``cfs-plot``.

``cfs-gen`` lives in :mod:`cfsgen.gen_cli` and ``cfs-train`` in
:mod:`cfsgen.train.cli`.  Every command validates its input before any work
starts and exits with status 2 and a message naming the bad field
(``PROG: error: MESSAGE``, :mod:`cfsgen.cli_errors`).  The benchmarks that
live in their own modules get their commands from :mod:`cfsgen.bench_cli`.
"""

from __future__ import annotations

import json
import logging
import statistics
import sys
import time
from pathlib import Path
from typing import NoReturn, Optional

import typer

from cfsgen.cli_errors import fail as fail_as
from cfsgen.config import ES_LEVEL_NAMES, SURFACE_LEVEL_NAMES, ConfigError, describe_mechanics
from cfsgen.bench_cli import register as register_bench_commands
from cfsgen.io import write_json

log = logging.getLogger("cfsgen")

THREADS_HELP = "Threads of every numerical library (MKL, numba, OpenBLAS); default $CFSGEN_THREADS, else every core that other work leaves free."

sim_app = typer.Typer(add_completion=False, help="Simulate one episode of a scene: mechanics, then capacitances, per frame.")
bench_app = typer.Typer(add_completion=False, help="Benchmarks: run time against error. They print tables and write JSON. "
                        "(anchors and es-grid regenerate the shipped rest readouts and the picture of the electrostatic mesh.)",
                        context_settings={"help_option_names": ["-h", "--help"]})  # -h as the benchmarks' argparse had it


@bench_app.callback()
def _bench_threads(threads: Optional[int] = typer.Option(None, "--threads", help=THREADS_HELP)) -> None:
    """Every benchmark runs with the thread counts cfs-sim would use (cfs-gen's workers: one each)."""
    from cfsgen.threads import configure

    try:
        resolve_threads(threads)  # a bad value fails here, before any work
    except ConfigError as err:
        fail(str(err))
    configure(threads)


def fail(msg: str, code: int = 2, prog: str = "cfs-bench") -> NoReturn:
    """``PROG: error: MSG`` on stderr, exit ``code`` (:func:`cfsgen.cli_errors.fail`); ``cfs-bench``'s unless told."""
    fail_as(prog, msg, code)


def sim_fail(msg: str, code: int = 2) -> NoReturn:
    """``cfs-sim: error: MSG`` on stderr, exit ``code``."""
    fail_as("cfs-sim", msg, code)


def check_es_levels(scene: str, option: str, names) -> None:
    """Every name of ``names`` is an electrostatics preset for the built-in ``scene``, else exit 2 naming ``option``."""
    from cfsgen.resolve import resolve_scene

    try:
        for name in names:
            resolve_scene(scene, es_level=name)
    except ConfigError as err:
        fail(str(err).replace("--es-level", option, 1))


def resolve_threads(threads: Optional[int]) -> int:
    """The thread count of ``--threads`` / ``$CFSGEN_THREADS`` / all cores, or :class:`ConfigError`."""
    from cfsgen.threads import resolve

    try:
        return resolve(threads)
    except ValueError as err:
        raise ConfigError(str(err)) from None


@sim_app.command()
def sim(
    scene: str = typer.Argument(..., help="Scene: 'arm' or 'actuator' (or the name in --config)."),
    family: str = typer.Argument(..., help="Episode family: bending, twist_bend, twist_elongate (arm); inflation (actuator)."),
    set_: list[str] = typer.Option([], "--set", help="Load parameter override key=value, e.g. --set vx=-1.2 --set axis=0,0,-1."),
    level: Optional[int] = typer.Option(None, "--level", help="Mechanics discretisation level (0 = coarsest)."),
    es_level: Optional[str] = typer.Option(None, "--es-level", help="Electrostatics level (default: the scene's; surface-lean for the arm, surface for the actuator): the body-surface boundary elements' " + ", ".join(SURFACE_LEVEL_NAMES) + ", or the air grid's " + ", ".join(ES_LEVEL_NAMES) + " (coarse to fine)."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Number of frames (default: the family's)."),
    out: Optional[Path] = typer.Option(None, "--out", help="NetCDF file to write (default: SCENE-FAMILY.nc)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Scene config TOML (see README)."),
    vtk: Optional[Path] = typer.Option(
        None, "--vtk", help="Also write per frame the deformed body with its electrodes and the potential of one excitation as VTU files (ParaView: episode.pvd)."
    ),
    mechanics_only: bool = typer.Option(False, "--mechanics-only", help="Skip the capacitance solves."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    threads: Optional[int] = typer.Option(None, "--threads", help=THREADS_HELP),
) -> None:
    """Run one episode and write it as an xarray/NetCDF file."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        from cfsgen.resolve import resolve_load, resolve_scene

        resolved = resolve_scene(scene, config, level=level, es_level=es_level)  # resolved once, handed to the solvers
        sc = resolved.scene
        ld = resolve_load(sc, family, set_, frames)
        resolve_threads(threads)  # a bad value fails here, before any work
        if sc.geometry.mesh is not None:  # a body from a mesh file: read and checked before any work
            from cfsgen.solvers.mechanics.meshfile import scene_body_mesh

            scene_body_mesh(sc)
    except ConfigError as err:
        sim_fail(str(err))
    if not mechanics_only:
        from cfsgen.resolve import check_readout_level

        try:
            check_readout_level(sc)  # a body from a mesh file or a round body: surface levels only
        except ConfigError as err:
            sim_fail(str(err))
    if not mechanics_only and not sc.readout_pairs():
        sim_fail(f"layers: scene {sc.name!r} has no readouts (no electrodes); use --mechanics-only")
    out = out or Path(f"{sc.name}-{ld.family}.nc")
    _check_outputs(out, vtk)

    from tqdm import tqdm

    from cfsgen.datasets.shards import write_episode
    from cfsgen.pipeline.episode import EpisodeFailed, run_episode
    from cfsgen.threads import configure, describe

    configure(threads)  # the default: the cores other work leaves free
    from cfsgen.solvers.electrostatics.levels import EsLevel

    if not mechanics_only and isinstance(resolved.es_level, EsLevel):  # after configure(), which would count it as other work
        from cfsgen.warmup import start as start_warmup

        start_warmup()  # a cold first run: the air grid's kernels compile in a second process

    bar = tqdm(total=ld.frames + 1, desc=f"{sc.name}/{ld.family}", unit="frame", disable=quiet, file=sys.stderr)
    fields = []
    potentials = {}

    def on_frame(rec):
        bar.update(1)
        bar.set_postfix(newton=rec.iterations, minJ=f"{rec.min_J:.3f}")
        if vtk is not None and rec.u is not None:
            fields.append((rec.frame, rec.u.copy()))
            if rec.potential is not None:
                potentials[rec.frame] = rec.potential

    t0 = time.perf_counter()
    try:
        ds = run_episode(
            sc, ld, capacitance=not mechanics_only, on_frame=on_frame, keep_fields=vtk is not None, store_displacement=True,
            electrostatics=resolved.es_level,
        )
    except EpisodeFailed as err:
        bar.close()
        sim_fail(str(err), code=1)
    bar.close()
    wall = time.perf_counter() - t0
    write_episode(ds, out)
    if vtk is not None:
        from cfsgen.plots.vtk import write_vtk_series

        write_vtk_series(sc, fields, vtk, potentials=potentials)
    typer.echo(summary_table(ds, wall))
    typer.echo(f"  threads: {describe()}")
    typer.echo(f"wrote {out}")


def _check_outputs(out: Path, vtk: Optional[Path]) -> None:
    """``--out`` and ``--vtk`` can be written, before any work (else exit 2)."""
    from cfsgen.io import probe_writable

    if out.exists() and out.is_dir():
        sim_fail(f"--out {out} is a directory")
    try:
        probe_writable(out.parent)
    except OSError as err:
        sim_fail(f"--out {out}: cannot write there ({err.strerror})")
    if vtk is not None:
        if vtk.exists() and not vtk.is_dir():
            sim_fail(f"--vtk {vtk} exists and is not a folder")
        try:
            probe_writable(vtk)
        except OSError as err:
            sim_fail(f"--vtk {vtk}: cannot write there ({err.strerror})")


def _mechanics_mesh(ds) -> str:
    """How the summary names the mechanics mesh: its level, or the mesh file (where the level is not used)."""
    mesh = (json.loads(ds.attrs.get("scene_config", "{}")).get("geometry") or {}).get("mesh")
    if mesh:
        return f"mesh file {Path(mesh['path']).name}"
    return describe_mechanics(ds.attrs["level"], ds.attrs.get("corner_grading", 0))


def summary_table(ds, wall: float) -> str:
    """A short text summary of an episode dataset."""
    n = ds.sizes["frame"]
    mech_ms = 1e3 * statistics.median(ds["mechanics_time"].values.tolist())
    lines = [
        f"episode {ds.attrs['scene']}/{ds.attrs['family']}: {n} frames in {wall:.1f} s "
        f"(mechanics {_mechanics_mesh(ds)}, {ds.attrs['mechanics_dofs']} dofs)",
        f"  Newton steps per frame: mean {ds['newton_iterations'].mean().item():.2f}, max {ds['newton_iterations'].max().item()};"
        f" factorisations per frame: mean {ds['factorisations'].mean().item():.2f};"
        f" frames that needed sub-steps: {int((ds['substeps'] > 1).sum())}; smallest det F {ds['min_jacobian'].min().item():.3f}",
    ]
    if "capacitance" in ds:
        es_ms = 1e3 * statistics.median(ds["electrostatics_time"].values.tolist())
        lines.append(
            f"  median time per frame: mechanics {mech_ms:.1f} ms, electrostatics {es_ms:.1f} ms, coupled {mech_ms + es_ms:.1f} ms"
            f" (electrostatics level {ds.attrs.get('electrostatics_level')}, {ds.attrs.get('electrostatics_dofs')}"
            + (f" dofs; smallest air det F {ds['min_jacobian_air'].min().item():.3f})" if "min_jacobian_air" in ds else " panels)")
        )
        last = ds["calibrated"].isel(frame=-1).values
        lines.append(f"  calibrated readouts at the last frame: min {last.min():+.4f}, max {last.max():+.4f}")
    else:
        lines.append(f"  median time per frame: mechanics {mech_ms:.1f} ms")
    if "tip_displacement" in ds:
        d = ds["tip_displacement"].isel(frame=-1).values
        lines.append(f"  tip-centroid displacement at the last frame: ({d[0]:.1f}, {d[1]:.1f}, {d[2]:.1f}) mm")
    if "pressure" in ds:
        lines.append(f"  chamber gauge pressure at the last frame: {ds['pressure'].isel(frame=-1).item():.1f} Pa")
    return "\n".join(lines)


@bench_app.command("mechanics")
def bench_mechanics(
    levels: str = typer.Option(
        "0,1,2,3", help="Comma-separated mechanics levels (2) or cell counts across x along (3x10), uniform, or graded "
        "towards a chamber's edges with a suffix gN (actuator: 0g3, the default); the last is the reference."
    ),
    scene: str = typer.Option("arm", help="arm (bending, twist_bend, twist_elongate) or actuator (inflation)."),
    es_level: Optional[str] = typer.Option(None, "--es-level", help="Electrostatics level of the calibrated readouts (default: the scene's own); 'none' skips them."),
    family: list[str] = typer.Option([], "--family", help="Run only these examples (repeatable; default: all of the scene's)."),
    frames: Optional[int] = typer.Option(None, "--frames", min=1, help="Only the first frames of every example (default: all)."),
    json_out: Path = typer.Option(Path("bench-mechanics.json"), "--json", help="Where to write the results."),
    solver: Optional[str] = typer.Option(None, help="Linear solver: pardiso or splu (default: pardiso if available)."),
    reuse: Optional[Path] = typer.Option(
        None, "--reuse", help="An earlier --json result: its rows of the same mesh and episode are taken instead of solved again."
    ),
) -> None:
    """Every recorded output of the scene's paper examples at several mechanics levels, against the last."""
    from cfsgen.bench import mechanics as bm
    from cfsgen.scenes import builtin_scene

    if scene not in bm.EXAMPLES:
        fail(f"--scene {scene!r}: expected one of {', '.join(bm.EXAMPLES)}")
    bad = [f for f in family if f not in bm.EXAMPLES[scene]]
    if bad:
        fail(f"--family {bad[0]!r}: scene {scene} has the examples {', '.join(bm.EXAMPLES[scene])}")
    try:
        bm.parse_candidates(levels, builtin_scene(scene))
    except ValueError as err:
        fail(f"--levels {err}")
    if es_level is None:
        es_level = builtin_scene(scene).discretisation.electrostatics_level
    es = None if es_level == "none" else es_level
    check_es_levels(scene, "--es-level", [es] if es is not None else [])
    prev = None
    if reuse is not None:
        import json

        try:
            prev = json.loads(reuse.read_text())
        except (OSError, ValueError) as err:
            fail(f"--reuse {reuse}: cannot read it as JSON ({err})")
    logging.getLogger("cfsgen").setLevel(logging.ERROR)
    res = bm.run(scene, levels, es_level=es, examples=tuple(family) or None, factorize=solver, frames=frames, reuse=prev)
    typer.echo(bm.format_table(res))
    write_json(res, json_out)
    typer.echo(f"wrote {json_out}")


@bench_app.command("stress")
def bench_stress(
    short: bool = typer.Option(False, "--short", help="A few frames per case (what the test suite runs)."),
    case: list[str] = typer.Option([], "--case", help="Run only these cases (repeatable)."),
    json_out: Path = typer.Option(Path("bench-stress.json"), "--json", help="Where to write the results."),
) -> None:
    """Episodes far outside the defaults: converge with passing checks, or fail cleanly with a reason."""
    from cfsgen.bench import stress

    known = {c.name for c in stress.CASES}
    bad = [c for c in case if c not in known]
    if bad:
        fail(f"--case {bad[0]!r}: unknown; known cases: {sorted(known)}")
    logging.getLogger("cfsgen").setLevel(logging.ERROR)
    res = stress.run(short=short, names=case or None)
    typer.echo(stress.format_table(res))
    write_json(res, json_out)
    typer.echo(f"wrote {json_out}")


@bench_app.command("accuracy")
def bench_accuracy(
    scene: str = typer.Option("arm", help="arm or actuator"),
    mech_levels: str = typer.Option("0,1,2,3", help="Mechanics levels; the last is the reference."),
    es_levels: str = typer.Option("h20-sparse-coarsened,h20-sparse,h20,h12.5,h7,h5",
                                  help="Electrostatics levels; the last is the reference (h5 needs about 20 GB of memory "
                                       "and h7 about 11 GB: BENCHMARKS.md, 'The c error budget, both parts')."),
    json_out: Path = typer.Option(Path("bench-accuracy.json"), "--json"),
    png: Path = typer.Option(Path("bench-accuracy.png"), "--png"),
    family: Optional[str] = typer.Option(None, "--family", help="The paper example to run (default: bending; inflation for the actuator)."),
) -> None:
    """Time per frame against error for every level; marks the fastest level within the targets."""
    from cfsgen.bench import accuracy

    if scene not in ("arm", "actuator"):
        fail(f"--scene {scene!r}: expected arm or actuator")
    try:
        ml = tuple(int(v) for v in mech_levels.split(","))
    except ValueError:
        fail(f"--mech-levels {mech_levels!r}: expected comma-separated integers")
    check_es_levels(scene, "--es-levels", es_levels.split(","))
    logging.getLogger("cfsgen").setLevel(logging.ERROR)
    from cfsgen.scenes import builtin_scene

    try:  # before any work
        accuracy.example_load(builtin_scene(scene), family)
    except ValueError as err:
        fail(f"--family: {err}")
    res = accuracy.run(scene, ml, tuple(es_levels.split(",")), family=family)
    typer.echo(accuracy.format_table(res))
    write_json(res, json_out)
    accuracy.plot(res, png)
    typer.echo(f"wrote {json_out} and {png}")


@bench_app.command("skip")
def bench_skip(
    es_level: Optional[str] = typer.Option(None, "--es-level", help="Electrostatics level used for the comparisons (default: the default level)."),
    json_out: Path = typer.Option(Path("bench-skip.json"), "--json"),
    part: str = typer.Option("all", "--part", help="all, solver (the solver's skips on the arm) or flow (the actuator's lumped gas)."),
    frames: Optional[str] = typer.Option(None, "--frames", help="Frames of the flow part's bound and table, comma-separated (default: every frame)."),
    flow_frames: Optional[str] = typer.Option(None, "--flow-frames", help="Frames that get a Navier-Stokes solve of the chamber air (default: every frame of --frames)."),
    ref_es_level: str = typer.Option("h7", "--ref-es-level", help="Electrostatics level of the reference for the discretisation error."),
) -> None:
    """What each skip saves and costs, side by side on the same episode; for the actuator's
    lumped gas, the flow's effect on every output against its discretisation error, per frame."""
    from cfsgen.bench import flowskip, skip

    if part not in ("all", "solver", "flow"):
        fail(f"--part {part!r}: expected all, solver or flow")
    n = 20  # the actuator's default inflation

    def parse(opt: str, text: str) -> list[int]:
        try:
            vals = [int(v) for v in text.split(",")]
        except ValueError:
            fail(f"{opt} {text!r}: expected comma-separated integers")
        bad = [v for v in vals if not 1 <= v <= n]
        if bad:
            fail(f"{opt}: frames {bad} outside 1..{n}")
        return vals

    fr = None if frames is None else parse("--frames", frames)
    ff = None if flow_frames is None else parse("--flow-frames", flow_frames)
    check_es_levels("arm", "--es-level", [es_level] if es_level is not None else [])
    check_es_levels("actuator", "--ref-es-level", [ref_es_level])
    logging.getLogger("cfsgen").setLevel(logging.ERROR)
    out = {}
    if part in ("all", "solver"):
        res = skip.run(es_level)
        typer.echo(skip.format_table(res))
        out["solver"] = res
    if part in ("all", "flow"):
        res = flowskip.run(frames=fr, flow_frames=ff, ref_es_level=ref_es_level)
        typer.echo(flowskip.format_table(res))
        out["flow"] = res
    write_json(out, json_out)
    typer.echo(f"wrote {json_out}")


register_bench_commands(bench_app)  # capacitance, reference, order, deformed, throughput, consistency, airmap, anchors, es-grid
