"""``cfs-bench`` commands of the benchmarks that live in their own modules, and two maintenance commands.

Each command declares its options here (typer, with help texts), checks them
before any work (bad input: ``cfs-bench: error: ...`` naming the option, exit
status 2, :func:`cfsgen.cli_errors.fail`) and calls the benchmark's plain
function (``bench`` in :mod:`cfsgen.bench.reference`, ``.capacitance``,
``.order``, ``.throughput``, ``.consistency``, ``.deformed``, ``.airmap``),
which prints its table and writes its JSON as it always has.  ``anchors``
regenerates the shipped rest readouts (:mod:`cfsgen.pipeline.anchors`) and
``es-grid`` draws the electrostatic mesh (:mod:`cfsgen.plots.grid`).

:func:`register` adds them to ``cfs-bench`` (:data:`cfsgen.cli.bench_app`).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperCommand

from cfsgen.cli_errors import fail as _fail

__all__ = ["register"]

PROG = "cfs-bench"


def fail(message: str, code: int = 2):
    """``cfs-bench: error: MESSAGE`` on stderr, exit ``code``."""
    _fail(PROG, message, code)


class _KeepsArgs(TyperCommand):
    """A command that remembers the words it was given (recorded in its JSON as the command that made it)."""

    def parse_args(self, ctx, args):
        ctx.meta["cfsgen.bench_cli.args"] = list(args)
        return super().parse_args(ctx, args)


def _command_line(ctx: typer.Context, name: str) -> str:
    return " ".join([f"cfs-bench {name}", *ctx.meta.get("cfsgen.bench_cli.args", [])])


def _choice(option: str, value: str, choices) -> None:
    if value not in choices:
        fail(f"{option} {value!r}: expected one of {', '.join(choices)}")


def _ints(option: str, text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        fail(f"{option} {text!r}: expected comma-separated integers")


def _refinements(text: str) -> list[float]:
    """``--levels`` of ``cfs-bench surface``: refinements k (numbers, at least -1: coarser panels no
    longer resolve an electrode) or surface preset names, in the order given."""
    from cfsgen.solvers.bem.surface_levels import REFINEMENTS

    ks = []
    for v in text.split(","):
        v = v.strip()
        try:
            ks.append(float(REFINEMENTS[v]) if v in REFINEMENTS else float(v))
        except ValueError:
            fail(f"--levels {text!r}: expected refinements (numbers) or preset names ({', '.join(REFINEMENTS)})")
    if not ks or min(ks) < -1:
        fail(f"--levels: refinements are at least -1, got {text!r}")
    return ks


def _positive(option: str, value: Optional[int]) -> None:
    if value is not None and value < 1:
        fail(f"{option}: expected a positive integer, got {value}")


def bench_reference(
    scene: str = typer.Option("both", "--scene", help="arm, actuator or both."),
    fem_levels: str = typer.Option("h20-sparse,h20,h12.5,h7", "--fem-levels",
                                   help="Finite element levels to compare (comma-separated; empty: none)."),
    json: Optional[str] = typer.Option(None, "--json", help="Write the results to this JSON file."),
) -> None:
    """Open-space rest readouts by the boundary element method, and each FEM level's error against them."""
    _choice("--scene", scene, ("arm", "actuator", "both"))
    if json:
        d = os.path.dirname(os.path.abspath(json))
        if not os.access(d, os.W_OK):
            fail(f"--json: folder {d} is not writable")
    from cfsgen.bench import reference

    reference.bench(scene, [s for s in fem_levels.split(",") if s], json)


def _check_levels(scene: str, names: list[str]) -> None:
    """Every electrostatics level of ``--levels`` is one the scene can resolve (fail naming ``--levels``)."""
    from cfsgen.config import ConfigError
    from cfsgen.resolve import resolve_scene

    try:
        for name in names:
            resolve_scene(scene, es_level=name)
    except ConfigError as err:
        fail(str(err).replace("--es-level", "--levels", 1))


def bench_capacitance(
    json: Optional[str] = typer.Option(None, "--json", help="Write the results to this JSON file."),
    levels: str = typer.Option("h12.5,h7,h5,h3.5", "--levels", help="Arm levels, coarse to fine (comma-separated)."),
    actuator_levels: str = typer.Option("h12.5,h7,h5", "--actuator-levels", help="Actuator levels, coarse to fine (comma-separated)."),
    quick: bool = typer.Option(False, "--quick", help="Skip the truncation study."),
    graded: str = typer.Option("", "--graded", help="Also the arm on geometrically graded reference levels with these base "
                               "cell sizes (mm), e.g. 20,16,12.5 (about 0.5 M dofs each)."),
) -> None:
    """Rest readouts per electrostatics level, truncation costs, time per frame."""
    from cfsgen.bench import capacitance

    capacitance.bench(json, levels, actuator_levels, quick, graded)


def bench_order(
    scene: str = typer.Option("section", "--scene", help="section (one layer of the arm: the same edges, a quarter of "
                              "the unknowns) or arm."),
    runs: Optional[str] = typer.Option(None, "--runs", help="Comma-separated family:h_mm:order[:e] (family preset|radical, "
                                       "order 1|2, e: with the edge functions); default: the study's eight runs."),
    json: Optional[str] = typer.Option(None, "--json", help="Write the results to this JSON file."),
) -> None:
    """Convergence order and cost of element order and grading at rest, against the open-space value."""
    from cfsgen.bench import order
    from cfsgen.io import probe_writable

    _choice("--scene", scene, ("section", "arm"))
    try:
        parsed = order.parse_runs(order.DEFAULT_RUNS if runs is None else runs)
    except ValueError as err:
        fail(str(err))
    if json:
        try:
            probe_writable(os.path.dirname(os.path.abspath(json)))
        except OSError as err:
            fail(f"--json: {err}")
    order.bench(parsed, scene, json)


def bench_throughput(
    ctx: typer.Context,
    scene: str = typer.Option("arm", "--scene", help="Built-in scene."),
    level: Optional[int] = typer.Option(None, "--level", help="Mechanics level (default: the scene's)."),
    es_level: Optional[str] = typer.Option(None, "--es-level", help="Electrostatics level (default: the scene's)."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Frames per episode (default 40, the paper's)."),
    episodes_per_worker: int = typer.Option(2, "--episodes-per-worker", help="Episodes per worker of each batch."),
    workers: str = typer.Option("1,2", "--workers", help="Comma-separated worker counts."),
    families: str = typer.Option("bending,twist_bend", "--families", help="Comma-separated load families."),
    no_capacitance: bool = typer.Option(False, "--no-capacitance", help="Mechanics only."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed of the measured batches."),
    out: Path = typer.Option(Path("bench-results/throughput.json"), "--out", help="Where to write the results."),
    from_run: Optional[list[Path]] = typer.Option(
        None, "--from-run", metavar="DIR...", help="Report finished cfs-gen runs (folders holding manifest.json) instead "
        "of measuring; one or more folders, e.g. --from-run data/arm/bending data/arm/twist_bend."),
    more_runs: Optional[list[Path]] = typer.Argument(None, hidden=True, metavar="DIR"),
) -> None:
    """Frames per second of cfs-gen with 1 and 2 workers; projected time of the paper's datasets."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from cfsgen.bench import throughput

    command = _command_line(ctx, "throughput")
    if more_runs and not from_run:
        fail(f"unexpected argument {str(more_runs[0])!r} (folders follow --from-run)")
    if from_run:
        dirs = [*from_run, *(more_runs or [])]
        for d in dirs:
            if not (d / "manifest.json").is_file():
                fail(f"--from-run: {d} holds no manifest.json (expected a cfs-gen run folder such as data/arm/bending)")
        from cfsgen.datasets.open import DataFileError

        try:  # every shard checked before anything is written
            runs = [throughput.recorded_run(d) for d in dirs]
        except (DataFileError, ValueError) as err:  # a shard that is not an episode; a run with nothing done
            fail(str(err))
        throughput.report_runs(runs, out, command)
        return

    from cfsgen.config import ConfigError
    from cfsgen.resolve import resolve_scene

    try:  # before any work
        sc = resolve_scene(scene, level=level, es_level=es_level).scene
    except ConfigError as err:
        fail(str(err))
    ws = _ints("--workers", workers)
    throughput.bench(sc, scene, frames, episodes_per_worker, ws, families.split(","), not no_capacitance, seed, out, command)


def bench_consistency(
    ctx: typer.Context,
    scene: str = typer.Option("arm", "--scene", help="arm or actuator."),
    family: Optional[str] = typer.Option(None, "--family", help="Load family (default: bending; inflation for the actuator)."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Frames per episode (default: the family's)."),
    rounds: int = typer.Option(3, "--rounds", help="Rounds of the three variants, run alternately."),
    level: Optional[int] = typer.Option(None, "--level", help="Mechanics level (default: the scene's)."),
    es_level: Optional[str] = typer.Option(None, "--es-level", help="Electrostatics level (default: the scene's)."),
    json: Path = typer.Option(Path("bench-consistency.json"), "--json", help="Where to write the results."),
) -> None:
    """The same episode timed as cfs-sim runs it (coupled), mechanics-only and as a standalone benchmark, side by side."""
    from cfsgen.bench import consistency
    from cfsgen.bench.accuracy import example_load

    _choice("--scene", scene, ("arm", "actuator"))
    _positive("--rounds", rounds)
    _positive("--frames", frames)
    try:  # before any work
        sc = consistency.scene_at(scene, level, es_level)
    except ValueError as err:
        fail(str(err))
    try:
        example_load(sc, family)
    except ValueError as err:
        fail(f"--family: {err}")
    consistency.bench(sc, family, frames, rounds, json, _command_line(ctx, "consistency"))


def bench_deformed(
    frames: Optional[str] = typer.Option(None, "--frames", help="Frames to compare, comma-separated (default: 10,20,40; inflation: 5,10,20)."),
    family: str = typer.Option("bending", "--family", help="bending: the arm bent in the y-z plane (mirror-symmetric); "
                               "twist_bend: the arm's paper example; inflation: the actuator's paper example."),
    vy: float = typer.Option(-4.0, "--vy", help="Tip force rate along y, N per frame (bending only; the other families are "
                             "the paper's examples)."),
    fem_levels: str = typer.Option("h20-sparse-coarsened,h20-sparse,h20", "--fem-levels",
                                   help="Finite element levels to compare: preset names, or radical-<h>mm (radical grading at "
                                        "every edge, cfs-bench order) and radical-<h>mm-c (its far shells coarsened)."),
    panels: Optional[list[str]] = typer.Option(None, "--panels", metavar="H:SMALLEST:GROWTH",
                                               help="BEM panel set H:SMALLEST:GROWTH (m), coarse to fine; repeatable "
                                                    "(default: the family's sets)."),
    other_shells: bool = typer.Option(False, "--other-shells", help="Also run each FEM level with the other air-shell sequence "
                                      "(refined <-> legacy), to measure what the level's choice of shells costs."),
    json: str = typer.Option("bench-deformed.json", "--json", help="Where to write the results."),
    rescore: Optional[str] = typer.Option(None, "--rescore", metavar="FILE", help="Print the table of a stored result (its "
                                          "JSON), with the target columns recomputed; no solves."),
) -> None:
    """Deformed frames: the finite element readouts against the boundary element method on the deformed body."""
    from cfsgen.bench import deformed

    _choice("--family", family, ("bending", "twist_bend", "inflation"))
    try:
        sets = [deformed.parse_panels(p) for p in panels or []]
    except ValueError as err:
        fail(str(err))
    if rescore:
        try:
            deformed.rescore(rescore)
        except ValueError as err:
            fail(str(err))
        return
    fr = _ints("--frames", frames) if frames else list(deformed.DEFAULT_FRAMES[family])
    if any(f < 1 for f in fr):
        fail("--frames: frames start at 1")
    from cfsgen.config import Inflation, check_level_name
    from cfsgen.solvers.electrostatics.levels import study_level

    if family == "inflation" and max(fr) > Inflation().frames:
        fail(f"--frames: the inflation has {Inflation().frames} frames")
    levels = [v for v in fem_levels.split(",") if v]
    for v in levels:
        try:
            if study_level(v) is None:
                check_level_name(v)
        except ValueError as err:
            fail(f"--fem-levels: {err}")
    deformed.bench(fr, vy, levels, sets or None, family, other_shells, json)


def bench_airmap(
    scene: str = typer.Option("arm", "--scene", help="actuator or arm."),
    levels: str = typer.Option("h20-sparse,h20,h12.5,h7", "--levels", help="Electrostatics levels, comma-separated."),
    json: Optional[str] = typer.Option(None, "--json", help="Write the results to this JSON file."),
) -> None:
    """Smallest air det F of the capacitance solver's air map on the arm's paper episodes, per level."""
    from cfsgen.bench import airmap

    _choice("--scene", scene, sorted(airmap.FAMILIES))
    names = levels.split(",")
    _check_levels(scene, names)  # before any work
    airmap.bench(names, scene, json)


def bench_anchors(
    reuse: bool = typer.Option(False, "--reuse", help="Keep the shipped entries whose names are unchanged "
                               "(a name holds every setting its value depends on)."),
) -> None:
    """Recompute the shipped rest readouts of every shipped case (no cache) and write cfsgen/anchors.json."""
    from cfsgen.pipeline import anchors

    anchors.regenerate(reuse=reuse)


def bench_es_grid(
    scene: str = typer.Option("arm", "--scene", help="Built-in scene."),
    levels: str = typer.Option("h20-sparse,h20-sparse-coarsened", "--levels", help="Electrostatics levels, one panel each (comma-separated)."),
    z: float = typer.Option(-0.5, "--z", help="Height of the cut, m."),
    extent: float = typer.Option(0.45, "--extent", help="Half width of the picture, m."),
    out: Path = typer.Option(Path("es-grid.png"), "--out", help="The PNG file to write."),
) -> None:
    """Cross-sections of the electrostatic mesh per level (PNG), e.g. docs/es-grid.png."""
    from cfsgen.plots import grid

    names = levels.split(",")
    _check_levels(scene, names)  # before any work
    grid.draw(scene, names, z, extent, out)


def bench_surface(
    scene: str = typer.Option("arm", "--scene", help="A built-in scene: arm, actuator or round_arm."),
    family: Optional[str] = typer.Option(None, "--family", help="Load family (default: bending for the arm, inflation for the actuator)."),
    frames: Optional[str] = typer.Option(None, "--frames", help="Frames, comma-separated (default: the paper's examples: 10,20,40; twist_bend 13,26,40; inflation 10,20)."),
    levels: str = typer.Option("-0.5,0,1,2", "--levels", help="Refinements k of the 'surface' panels (each halves every panel size; -0.5: every size times sqrt(2), 'surface-lean'), or preset names, comma-separated."),
    mech_levels: Optional[str] = typer.Option(None, "--mech-levels", help="Instead: the scene's surface level at these mechanics levels, comma-separated (the last is the reference)."),
    h_sheet: Optional[str] = typer.Option(None, "--h-sheet", help="Panels at most this many times the gap to the nearest other sheet of the surface (a wall's other face) at refinement 0, or 'none' (default: the solver's, 2)."),
    mirrors: bool = typer.Option(False, "--mirrors", help="Instead: the scene's surface level over its example episode in order, with and without its mirror planes, alternated twice (time per frame, readouts' difference)."),
    h_edge: Optional[float] = typer.Option(None, "--h-edge", help="Electrode-edge panel width (relative to the smallest electrode width) at every level, not refined with the other sizes (default: refined with them)."),
    extrapolate: Optional[float] = typer.Option(None, "--extrapolate", help="Also extrapolate c from the last two levels at this order (observed, e.g. 1) and measure every level and flat set against it."),
    classwise_from: Optional[float] = typer.Option(None, "--classwise-from", help="Solve the levels from this refinement on one mirror class at a time, in single precision with GMRES (panel sets beyond a dense double matrix; default: none)."),
    flat: Optional[list[str]] = typer.Option(None, "--flat", metavar="H:SMALLEST:GROWTH", help="Flat-panel cross-check of the last frame and its rest state: panel set H:SMALLEST:GROWTH (m, as cfs-bench deformed's --panels); repeatable, a sequence."),
    flat_axes: Optional[str] = typer.Option(None, "--flat-axes", help="Mirror planes the flat-panel solves may use, axes comma-separated (0 = x; the inflation keeps 0,1)."),
    json: str = typer.Option("bench-surface.json", "--json", help="Where to write the results."),
) -> None:
    """Surface boundary elements: readouts at a refinement sequence on the paper's example frames, their convergence and time per frame."""
    from cfsgen.bench import surface
    from cfsgen.io import write_json
    from cfsgen.scenes import BUILTIN

    _choice("--scene", scene, sorted(BUILTIN))
    ks = _refinements(levels)
    fr = tuple(_ints("--frames", frames)) if frames else None
    if fr is not None and min(fr) < 1:
        fail(f"--frames: frames start at 1, got {frames!r}")
    if mirrors:
        res = surface.mirror_pairs(scene, family)
        typer.echo(surface.mirror_table(res))
        write_json(res, json)
        typer.echo(f"wrote {json}")
        return
    if mech_levels is not None:
        ms = _ints("--mech-levels", mech_levels)
        if not ms or min(ms) < 0:
            fail(f"--mech-levels: mechanics levels are non-negative integers, got {mech_levels!r}")
        res = surface.mechanics_levels(scene, family, tuple(ms), fr)
        typer.echo(surface.mechanics_table(res))
        write_json(res, json)
        typer.echo(f"wrote {json}")
        return
    if h_edge is not None and not (0 < h_edge < float("inf")):
        fail(f"--h-edge: a positive number, got {h_edge!r}")
    if extrapolate is not None and not (0 < extrapolate <= 4):
        fail(f"--extrapolate: an order in (0, 4], got {extrapolate!r}")
    if extrapolate is not None and len(ks) < 2:
        fail("--extrapolate: needs at least two --levels")
    if classwise_from is not None and not any(k >= classwise_from for k in ks):
        fail(f"--classwise-from {classwise_from:g}: no level of --levels {levels!r} is at or above it")
    flat_sets = None
    if flat:
        from cfsgen.bench.deformed import parse_panels

        try:
            flat_sets = [dict(zip(("h", "smallest", "growth"), parse_panels(p, "--flat"))) for p in flat]
        except ValueError as err:
            fail(str(err))
    axes = ()
    if flat_axes is not None:
        from cfsgen.scenes import builtin_scene
        from cfsgen.solvers.bem.symmetry import mirror_axes

        axes = tuple(_ints("--flat-axes", flat_axes))
        known = mirror_axes(builtin_scene(scene))
        if any(a not in known for a in axes):
            fail(f"--flat-axes {flat_axes!r}: the scene at rest is mirror-symmetric about axes {known} only")
    settings = None
    if h_sheet is not None:
        from cfsgen.solvers.bem.surface import SurfaceSettings

        try:
            hs = None if h_sheet.strip().lower() == "none" else float(h_sheet)
        except ValueError:
            hs = -1.0
        if hs is not None and not (hs > 0 and hs < float("inf")):
            fail(f"--h-sheet: a positive number or 'none', got {h_sheet!r}")
        settings = SurfaceSettings(h_sheet=hs)
    res = surface.run(scene, family, fr, levels=tuple(ks), settings=settings, h_edge=h_edge, extrapolate=extrapolate,
                      flat=flat_sets, flat_axes=axes, classwise_from=classwise_from)
    typer.echo(surface.table(res))
    write_json(res, json)
    typer.echo(f"wrote {json}")


def register(app: typer.Typer) -> None:
    """Add the commands of this module to ``app`` (``cfs-bench``)."""
    app.command("capacitance")(bench_capacitance)
    app.command("reference")(bench_reference)
    app.command("order")(bench_order)
    app.command("deformed")(bench_deformed)
    app.command("throughput", cls=_KeepsArgs)(bench_throughput)
    app.command("consistency", cls=_KeepsArgs)(bench_consistency)
    app.command("airmap")(bench_airmap)
    app.command("anchors")(bench_anchors)
    app.command("es-grid")(bench_es_grid)
    app.command("surface")(bench_surface)
