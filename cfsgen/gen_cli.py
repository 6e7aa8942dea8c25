"""``cfs-gen``: generate a dataset of episodes, resumably, on local workers or a Dask cluster.

::

    cfs-gen --episodes 300                          # arm, bending, seed 0, into ./data
    cfs-gen --episodes 298 --family twist_bend --workers 2
    cfs-gen --episodes 300 --scheduler tcp://127.0.0.1:8786
    cfs-gen --episodes 4 --level 0 --frames 3 --no-capacitance --out /tmp/try

Every input is checked before any work starts: a bad value gives a message
and exit code 2 and leaves existing data as it was.  Exit code 1 means that
some episodes failed (they are listed, and recorded in the manifest;
``--retry-failed`` tries them again); 0 means everything is done.

``cfs-split BENDING.nc TWIST_BEND.nc --out DIR`` writes the two merged files
with their stored splits (force estimation and classification) to DIR.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any, NoReturn, Optional

import typer

from cfsgen.cli_errors import fail
from cfsgen.config import ES_LEVEL_NAMES, SURFACE_LEVEL_NAMES
from cfsgen.io import probe_writable

__all__ = ["gen_app", "split_app", "InputError", "check_inputs"]

log = logging.getLogger(__name__)

gen_app = typer.Typer(add_completion=False, help="Generate a dataset of simulated episodes (resumable).")
split_app = typer.Typer(add_completion=False, help="Store the paper's train/val/test splits with two merged datasets.")

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class InputError(ValueError):
    """An input of cfs-gen is invalid; the message says which and why."""


def _scene(scene: str, config: Path | None, level: int | None, es_level: str | None = None):
    """The scene of ``--scene`` (ignored with ``--config``) or ``--config`` at the given levels, resolved
    (:class:`cfsgen.resolve.Resolved`: the scene and its electrostatics settings, handed to the workers)."""
    from cfsgen.config import ConfigError
    from cfsgen.resolve import resolve_scene

    try:
        return resolve_scene(None if config is not None else scene, config, level=level, es_level=es_level)
    except ConfigError as err:
        raise InputError(str(err)) from None


def _check_writable(out: Path) -> None:
    """The output folder exists or can be made, and a file can be created in it."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    try:
        probe_writable(out)
    except OSError as err:
        raise InputError(f"--out: cannot write to {out}: {err.strerror or err}") from None


def _check_scheduler(address: str) -> None:
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs dask[distributed] installed") from None
    try:
        with Client(address, timeout="3s") as client:
            n = len(client.scheduler_info().get("workers", {}))
    except Exception as err:  # OSError, TimeoutError, ValueError for a malformed address
        raise InputError(f"--scheduler: cannot reach a Dask scheduler at {address!r}: {type(err).__name__}: {err}") from None
    if n == 0:
        log.warning("the scheduler at %s has no workers yet; tasks will wait for some", address)


def check_inputs(
    *,
    episodes: int,
    scene: str,
    family: str,
    seed: int,
    out: Path,
    workers: int,
    scheduler: str | None,
    level: int | None,
    config: Path | None,
    frames: int | None,
    ranges: Path | None,
    capacitance: bool,
    es_level: str | None = None,
    store_surface: bool = False,
    mechanics_from: Path | None = None,
):
    """Validate every input and build the batch config; raise :class:`InputError` on the first bad one.

    Nothing is written except a probe file in ``out`` (created and removed).
    """
    from cfsgen.config import FAMILIES, ConfigError
    from cfsgen.pipeline.batch import BatchConfig
    from cfsgen.pipeline.sampling import SamplingRanges, load_ranges

    if episodes <= 0:
        raise InputError(f"--episodes must be a positive number, got {episodes}")
    if workers <= 0:
        raise InputError(f"--workers must be a positive number, got {workers}")
    if seed < 0:
        raise InputError(f"--seed must be non-negative, got {seed}")
    if frames is not None and frames <= 0:
        raise InputError(f"--frames must be a positive number, got {frames}")
    if family not in FAMILIES:
        raise InputError(f"--family: unknown family {family!r}; known: {', '.join(FAMILIES)}")
    resolved = _scene(scene, config, level, es_level)
    sc = resolved.scene
    if family not in sc.families:
        raise InputError(f"--family: scene {sc.name!r} has no family {family!r}; it has {', '.join(sc.families)}")
    if capacitance and not sc.readout_pairs():
        raise InputError(f"layers: scene {sc.name!r} has no readouts (no electrodes); use --no-capacitance")
    if sc.geometry.mesh is not None:  # a body from a mesh file: read and checked before any work
        from cfsgen.solvers.mechanics.meshfile import scene_body_mesh

        try:
            scene_body_mesh(sc)
        except ConfigError as err:
            raise InputError(str(err)) from None
        if capacitance:
            from cfsgen.resolve import check_readout_level

            try:
                check_readout_level(sc)  # surface levels only
            except ConfigError as err:
                raise InputError(str(err)) from None
    try:
        rg = load_ranges(ranges) if ranges is not None else SamplingRanges()
        base = FAMILIES[family]()
        # every draw must be a valid load: check the ranges' ends against the family's fields
        rg.check(family, base if frames is None else base.model_copy(update={"frames": frames}),
                 source=f"sampling ranges in {ranges}" if ranges is not None else "sampling ranges")
    except ConfigError as err:
        raise InputError(str(err)) from None
    _check_writable(out)
    if scheduler is not None:
        _check_scheduler(scheduler)
    if mechanics_from is not None and not (mechanics_from / sc.name / family / "manifest.json").is_file():
        raise InputError(f"--mechanics-from: {mechanics_from} holds no run of {sc.name}/{family} "
                         f"({mechanics_from / sc.name / family / 'manifest.json'} is missing)")
    try:
        return BatchConfig(scene=sc, family=family, episodes=episodes, out=out, seed=seed, frames=frames,
                           capacitance=capacitance, ranges=rg, store_surface=store_surface, mechanics_from=mechanics_from,
                           electrostatics=resolved.es_level if capacitance else None)
    except ValueError as err:  # the batch's own checks (mechanics_from needs a surface level, ...)
        raise InputError(str(err)) from None


class _Bar:
    """tqdm progress bar: episodes done / failed, and tqdm's estimate of the time left."""

    def __init__(self, desc: str, disable: bool):
        self.desc, self.disable = desc, disable
        self.bar: Any = None
        self.done = self.failed = self.skipped = 0

    def start(self, to_run: int, skipped: int, failed_before: int) -> None:
        from tqdm import tqdm

        self.skipped = skipped
        self.failed = 0
        self.bar = tqdm(total=to_run, desc=self.desc, unit="ep", disable=self.disable, dynamic_ncols=True)
        self._postfix()
        if (skipped or failed_before) and not self.disable:
            self.bar.write(f"{skipped} episode(s) already done, {failed_before} recorded as failed (not retried)")

    def _postfix(self) -> None:
        self.bar.set_postfix_str(f"done={self.done} failed={self.failed} skipped={self.skipped}")

    def result(self, res) -> None:
        if res.state == "done":
            self.done += 1
        else:
            self.failed += 1
        self._postfix()
        self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _fail(msg: str) -> NoReturn:
    fail("cfs-gen", msg, EXIT_BAD_INPUT)


@gen_app.command()
def generate(
    episodes: Annotated[int, typer.Option("--episodes", "-n", help="Number of episodes (indices 0..N-1).")],
    scene: Annotated[str, typer.Option(help="Built-in scene: arm | actuator (ignored with --config).")] = "arm",
    family: Annotated[str, typer.Option(help="Load family: bending | twist_bend | twist_elongate | inflation.")] = "bending",
    seed: Annotated[int, typer.Option(help="Dataset seed; episode i's load depends only on (seed, family, i).")] = 0,
    out: Annotated[Path, typer.Option(help="Output folder (shards, manifest, merged file).")] = Path("data"),
    workers: Annotated[int, typer.Option(help="Local worker processes (joblib/loky).")] = 1,
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (overrides --workers).")] = None,
    level: Annotated[Optional[int], typer.Option(help="Discretisation level 0..5 (default: the scene's).")] = None,
    es_level: Annotated[Optional[str], typer.Option("--es-level", help="Electrostatics level (default: the scene's; surface-lean for the arm, surface for the actuator): the body-surface boundary elements' " + ", ".join(SURFACE_LEVEL_NAMES) + ", or the air grid's " + ", ".join(ES_LEVEL_NAMES) + " (coarse to fine).")] = None,
    config: Annotated[Optional[Path], typer.Option(help="Scene config TOML (e.g. base = \"arm\" plus overrides).")] = None,
    frames: Annotated[Optional[int], typer.Option(help="Frames per episode (default: the family's, 40 for the arm).")] = None,
    ranges: Annotated[Optional[Path], typer.Option(help="Sampling ranges TOML, a table per family, e.g. bending: vx = [-2.0, 2.0].")] = None,
    capacitance: Annotated[bool, typer.Option("--capacitance/--no-capacitance", help="Solve capacitances (the dataset's inputs).")] = True,
    store_surface: Annotated[bool, typer.Option("--store-surface", help="Keep each episode's deformed surface in its shard (stored mechanics: other layouts' readouts without the mechanics).")] = False,
    mechanics_from: Annotated[Optional[Path], typer.Option("--mechanics-from", help="Output folder of a --store-surface run of the same body, family, seed and episodes: compute only this scene's layout's readouts from its stored surfaces (surface levels).")] = None,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="Run again the episodes recorded as failed.")] = False,
    merge: Annotated[bool, typer.Option("--merge/--no-merge", help="Write the merged dataset at the end.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; warnings only.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log every decision.")] = False,
) -> None:
    """Simulate EPISODES episodes of a scene and family, one shard each, then merge them."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        cfg = check_inputs(episodes=episodes, scene=scene, family=family, seed=seed, out=out, workers=workers,
                           scheduler=scheduler, level=level, config=config, frames=frames, ranges=ranges,
                           capacitance=capacitance, es_level=es_level, store_surface=store_surface,
                           mechanics_from=mechanics_from)
    except InputError as err:
        _fail(str(err))
    from tqdm.contrib.logging import logging_redirect_tqdm

    from cfsgen.datasets.merge import MergeError
    from cfsgen.datasets.shards import ShardError
    from cfsgen.pipeline.batch import BatchError, run_batch
    from cfsgen.pipeline.manifest import LockedError

    where = scheduler or f"{workers} local worker(s)"
    if not quiet:
        typer.echo(f"{cfg.scene.name}/{cfg.family}: {cfg.episodes} episodes, seed {cfg.seed}, "
                   + (f"mesh file {Path(cfg.scene.geometry.mesh.path).name}" if cfg.scene.geometry.mesh is not None
                      else f"level {cfg.scene.discretisation.level}")
                   + (f", electrostatics {cfg.scene.discretisation.electrostatics_level}" if cfg.capacitance else "")
                   + f", on {where} -> {cfg.folder}", err=True)
    bar = _Bar(f"{cfg.scene.name}/{cfg.family}", disable=quiet)
    try:
        with logging_redirect_tqdm():
            summary = run_batch(cfg, workers=workers, scheduler=scheduler, retry_failed=retry_failed, merge=merge,
                                progress=bar)
    except LockedError as err:
        _fail(str(err))
    except (BatchError, ShardError, MergeError) as err:
        typer.echo(f"cfs-gen: {err}", err=True)
        raise typer.Exit(EXIT_FAILED)
    except KeyboardInterrupt:
        typer.echo("cfs-gen: interrupted; rerun the same command to resume", err=True)
        raise typer.Exit(130)
    fps = summary.frames_per_second
    typer.echo(
        f"{summary.episodes} episodes: {summary.done} computed, {summary.skipped} already done, "
        f"{len(summary.failed)} failed; {summary.frames_computed} frames in {summary.wall_s:.1f} s ({fps:.2f} frames/s)"
    )
    if summary.merged is not None:
        typer.echo(f"merged dataset: {summary.merged}")
    if summary.failed:
        for i, reason in sorted(summary.failed.items())[:20]:
            typer.echo(f"  episode {i} failed: {reason}", err=True)
        if len(summary.failed) > 20:
            typer.echo(f"  ... and {len(summary.failed) - 20} more (see {cfg.manifest_path})", err=True)
        typer.echo("rerun with --retry-failed to try the failed episodes again", err=True)
        raise typer.Exit(EXIT_FAILED)


@split_app.command()
def split(
    bending: Annotated[Path, typer.Argument(help="Merged bending dataset.", exists=True, dir_okay=False)],
    twist_bend: Annotated[Path, typer.Argument(help="Merged twist_bend dataset.", exists=True, dir_okay=False)],
    out: Annotated[Path, typer.Option(help="Folder for the two files with their splits.")] = Path("data/splits"),
    seed: Annotated[int, typer.Option(help="Seed of the splits.")] = 0,
) -> None:
    """Write bending.nc (split_force, split_classify) and twist_bend.nc (split_classify) to OUT."""
    from cfsgen.datasets.merge import MergeError, store_splits
    from cfsgen.datasets.open import DataFileError

    try:  # both files are checked (cfsgen.datasets.open) before anything is written
        paths = store_splits(bending, twist_bend, out, seed=seed)
    except (DataFileError, MergeError, OSError) as err:
        fail("cfs-split", str(err), EXIT_BAD_INPUT)
    for p in paths:
        typer.echo(str(p))


if __name__ == "__main__":  # python -m cfsgen.gen_cli
    from cfsgen.threads import prepare_environment

    prepare_environment()  # numpy is loaded by now: the OpenBLAS wait default applies to the workers only
    gen_app()
