"""``cfs-design``: which electrode layout senses best (the layout study of :mod:`cfsgen.pipeline.design`).

The layouts come from a TOML file, one ``[[layout]]`` table each::

    [[layout]]
    name = "paper"        # a folder name
    layers = 4            # layers along the body
    per_layer = 4         # electrodes per layer (round the faces +x, +y, -x, -y)
    width_mm = 30
    height_mm = 105

``cfs-design LAYOUTS.toml --episodes 100 --seeds 3 --noise-fF 0,1 --out study``
runs the mechanics once per episode, each layout's readouts from the stored
surfaces, and trains and tests both models per layout, noise level and seed;
``study/layout_study.md`` ranks the layouts per noise level.  A rerun resumes
(and trains only what it has not trained).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from cfsgen.cli_errors import fail

design_app = typer.Typer(add_completion=False, help=__doc__.split("\n\n")[0], pretty_exceptions_enable=False)
PROG = "cfs-design"


def read_layouts(path: Path):
    """The layouts of the TOML file ``path`` (ValueError naming the file, table and field)."""
    import tomllib

    from pydantic import ValidationError

    from cfsgen.config.layout import Layout

    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ValueError(f"{path}: not a readable TOML file ({err})") from None
    tables = data.get("layout")
    if not isinstance(tables, list) or not tables:
        raise ValueError(f"{path}: no [[layout]] tables")
    out = []
    for k, t in enumerate(tables):
        try:
            out.append(Layout.model_validate(t))
        except ValidationError as err:
            e = err.errors()[0]
            field = ".".join(str(x) for x in e["loc"]) or "layout"
            raise ValueError(f"{path}: layout {k + 1} ({t.get('name', '?')}): {field}: {e['msg']}") from None
    return out


@design_app.command()
def design(
    layouts: Annotated[Path, typer.Argument(help="TOML file of [[layout]] tables (name, layers, per_layer, width_mm, height_mm).")],
    episodes: Annotated[int, typer.Option("--episodes", "-n", help="Episodes per family.")] = 100,
    seeds: Annotated[int, typer.Option(help="Training seeds per layout (the spread of the metrics).")] = 3,
    noise_ff: Annotated[str, typer.Option("--noise-fF", help="rms measurement noise levels of the readouts, fF, "
                                           "comma-separated (0: none; '0,1' trains and ranks both).")] = "0",
    frames: Annotated[Optional[int], typer.Option(help="Frames per episode (default: the family's).")] = None,
    epochs: Annotated[Optional[int], typer.Option(help="Training epochs (default: the paper's).")] = None,
    scene: Annotated[str, typer.Option(help="Built-in box scene.")] = "arm",
    config: Annotated[Optional[Path], typer.Option(help="Scene config TOML instead of --scene.")] = None,
    level: Annotated[Optional[int], typer.Option(help="Mechanics discretisation level.")] = None,
    es_level: Annotated[str, typer.Option(help="Surface electrostatics level: surface-lean, surface, surface-x2, surface-x4.")] = "surface",
    seed: Annotated[int, typer.Option(help="Sampling seed of the episodes.")] = 0,
    rest_anchor: Annotated[str, typer.Option(help="The layouts' rest anchor: none (default: the models standardise "
                                             "each readout, so without noise an anchor cannot change them), "
                                             "extrapolated, bem, or scene (the scene's own).")] = "none",
    out: Annotated[Path, typer.Option(help="Study folder.")] = Path("study"),
    workers: Annotated[int, typer.Option(help="Local worker processes.")] = 1,
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address (instead of local workers).")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
) -> None:
    """Run the layout study and print its ranking."""
    from cfsgen.config import ConfigError
    from cfsgen.config.layout import apply_layout
    from cfsgen.pipeline.design import REST_ANCHORS, StudySettings, layout_study, study_table
    from cfsgen.resolve import resolve_scene
    from cfsgen.config import SURFACE_LEVEL_NAMES
    from cfsgen.solvers.bem.surface_levels import is_surface_level

    # every input checked before any work
    if not is_surface_level(es_level):
        fail(PROG, f"--es-level: {es_level!r} is not a surface level ({', '.join(SURFACE_LEVEL_NAMES)}): the layouts "
                   "reuse the stored surfaces")
    if workers < 1:
        fail(PROG, f"--workers: expected a positive integer, got {workers}")
    try:
        lays = read_layouts(layouts)
        base = resolve_scene(None if config is not None else scene, config, level=level, es_level=es_level).scene
        for ly in lays:
            apply_layout(base, ly)
        try:
            noise_levels = tuple(float(v) for v in noise_ff.split(","))
        except ValueError:
            raise ValueError(f"--noise-fF: comma-separated numbers (rms, fF), got {noise_ff!r}") from None
        if rest_anchor not in (*REST_ANCHORS, "scene"):
            raise ValueError(f"--rest-anchor: {', '.join(REST_ANCHORS)} or scene, got {rest_anchor!r}")
        settings = StudySettings(episodes=episodes, frames=frames, seeds=seeds, noise_fF=noise_levels, epochs=epochs,
                                 seed=seed, rest_anchor=None if rest_anchor == "scene" else rest_anchor)
    except (ConfigError, ValueError) as err:
        msg = str(err)
        for field, flag in (("noise_fF:", "--noise-fF:"), ("seeds:", "--seeds:"), ("episodes:", "--episodes:")):
            if msg.startswith(field):  # the settings name their field; on the command line it is the flag
                msg = flag + msg[len(field):]
        fail(PROG, msg)
    from cfsgen.gen_cli import _Bar

    bar = _Bar("cfs-design", quiet)
    rows = layout_study(base, lays, settings, out, workers=workers, scheduler=scheduler, progress=bar)
    typer.echo(study_table(rows))
    typer.echo(f"wrote {out / 'layout_study.md'}, .csv, .json, .png")


if __name__ == "__main__":  # python -m cfsgen.design_cli
    design_app()
