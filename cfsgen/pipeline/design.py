"""The layout study: which electrode layout senses best, with the mechanics run once.

:func:`layout_study` takes a body (a scene), load families, a number of
episodes and a list of :class:`~cfsgen.config.layout.Layout`:

1. runs every episode's mechanics once and stores its deformed surface
   (a batch with ``store_surface``, no electrostatics: ``OUT/mechanics``);
2. per layout, computes that layout's readouts from the stored surfaces
   with the surface boundary elements (a batch with ``mechanics_from``:
   ``OUT/layouts/<name>``), merges and splits them by episode as the paper's
   datasets are split;
3. per layout, noise level and seed, trains the force estimator (bending)
   and the deformation classifier (bending against twist_bend), each under
   the measurement noise of a capacitance-to-digital converter at that level
   (``noise_fF``, rms; 0 is none), and tests them;
4. reports each layout's test metrics per noise level as mean and 95 %
   confidence interval over the seeds (Student's t), ranked within the noise
   level, beside the mechanics' time per episode and that layout's
   electrostatics time per frame: ``layout_study.csv``, ``layout_study.md``
   and ``layout_study.png``.

Every step resumes: the simulations are resumable batches (a rerun does only
what is missing) on the same workers or Dask scheduler as ``cfs-gen``, and a
training whose run folder holds a finished run of the same training
configuration on the same data (the values of its split files) is read back,
not repeated, so a study rerun with another noise level trains only that
level, and one with other episodes or electrodes trains everything again.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfsgen.config import Discretisation, Scene
from cfsgen.config.layout import Layout, apply_layout

__all__ = ["StudySettings", "layout_study", "study_table", "confidence_interval"]

log = logging.getLogger(__name__)


#: the rest anchors a study may give its layouts: the values of ``discretisation.rest_anchor``
REST_ANCHORS: tuple[str, ...] = typing.get_args(Discretisation.model_fields["rest_anchor"].annotation)


@dataclass(frozen=True)
class StudySettings:
    """What a layout study runs besides its layouts (every default is our choice).

    episodes : episodes per family; frames : frames per episode (None: the family's);
    seeds : training seeds per layout; noise_fF : rms measurement noise levels, fF (0: none),
    each trained and reported (a single number is one level);
    families : the force family first, then the family it is told apart from;
    epochs : training epochs (None: the paper's); seed : the sampling seed of the episodes;
    rest_anchor : the layouts' ``discretisation.rest_anchor`` (None: the base scene's).

    ``rest_anchor`` is ``"none"`` by default (our choice): an anchor multiplies each readout by
    a constant, which the models' standardisation of every input removes, so it cannot change
    a model trained without noise (under noise it changes the signal-to-noise ratio by the
    anchor's correction, about 1 %). Yet a new layout's extrapolated anchor costs three rest solves up
    to the x4 panels: 463 s and 14.8 GB per process for 20 mm electrodes (measured), more than
    its 8,000 frames, and for 6 electrodes per layer beyond the memory of a laptop.
    """

    episodes: int = 100
    frames: int | None = None
    seeds: int = 3
    noise_fF: tuple[float, ...] = (0.0,)
    families: tuple[str, str] = ("bending", "twist_bend")
    epochs: int | None = None
    seed: int = 0
    rest_anchor: str | None = "none"

    def __post_init__(self):
        for name, v, lo in (("episodes", self.episodes, 3), ("seeds", self.seeds, 2)):
            if v < lo:
                raise ValueError(f"{name}: at least {lo}, got {v} (a split by episode and a spread over seeds need them)")
        levels = self.noise_fF if isinstance(self.noise_fF, (tuple, list)) else (self.noise_fF,)
        try:
            levels = tuple(float(v) for v in levels)
        except (TypeError, ValueError):
            raise ValueError(f"noise_fF: numbers (rms, fF), got {self.noise_fF!r}") from None
        levels = tuple(v + 0.0 for v in levels)  # -0.0 is 0.0
        if not levels or not all(v >= 0 and math.isfinite(v) for v in levels):
            raise ValueError(f"noise_fF: one or more finite rms >= 0 fF, got {self.noise_fF!r}")
        if len({f"{v:g}" for v in levels}) != len(levels):  # each level has its own runs folder
            raise ValueError(f"noise_fF: levels must differ in their first 6 significant digits, got {self.noise_fF!r}")
        object.__setattr__(self, "noise_fF", levels)
        if self.rest_anchor is not None and self.rest_anchor not in REST_ANCHORS:
            raise ValueError(f"rest_anchor: one of {', '.join(REST_ANCHORS)} or None, got {self.rest_anchor!r}")


def confidence_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the two-sided Student's t interval of the mean of ``values``."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return float(x.mean()), float("nan")
    half = stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


def _mechanics_batches(base: Scene, st: StudySettings, out: Path):
    from cfsgen.pipeline.batch import BatchConfig

    return [BatchConfig(scene=base, family=f, episodes=st.episodes, out=out / "mechanics", seed=st.seed,
                        frames=st.frames, capacitance=False, store_surface=True) for f in st.families]


def _layout_batches(base: Scene, layout: Layout, st: StudySettings, out: Path):
    from cfsgen.pipeline.batch import BatchConfig

    scene = apply_layout(base, layout)
    if st.rest_anchor is not None:
        d = scene.discretisation.model_copy(update={"rest_anchor": st.rest_anchor})
        scene = scene.model_copy(update={"discretisation": d})
    return [BatchConfig(scene=scene, family=f, episodes=st.episodes, out=out / "layouts" / layout.name, seed=st.seed,
                        frames=st.frames, mechanics_from=out / "mechanics") for f in st.families]


def layout_study(base: Scene, layouts: Sequence[Layout], settings: StudySettings, out: str | Path, *,
                 workers: int = 1, scheduler: str | None = None, progress=None) -> list[dict]:
    """Run the study (see the module's docstring); returns one row per layout and writes the report.

    ``base`` must name a surface electrostatics level (``discretisation.electrostatics_level``);
    every layout is checked (:func:`apply_layout`) before any work starts.
    """
    from cfsgen.datasets.merge import store_splits
    from cfsgen.io import atomic_write_text, write_json
    from cfsgen.pipeline.batch import BatchError, run_batch

    out = Path(out)
    names = [ly.name for ly in layouts]
    if len(set(names)) != len(names):
        raise ValueError(f"layouts: names must differ, got {names}")
    if not layouts:
        raise ValueError("layouts: none given")
    plans = {ly.name: _layout_batches(base, ly, settings, out) for ly in layouts}  # every layout fits, or nothing runs
    mech = _mechanics_batches(base, settings, out)
    for cfg in mech:
        s = run_batch(cfg, workers=workers, scheduler=scheduler, progress=progress)
        if not s.ok:
            raise BatchError(f"mechanics of {cfg.family}: {len(s.failed)} episode(s) failed: {s.failed}")
    mech_s = {cfg.family: _episode_wall_s(cfg) for cfg in mech}
    rows = []
    for ly in layouts:
        merged = []
        for cfg in plans[ly.name]:
            s = run_batch(cfg, workers=workers, scheduler=scheduler, progress=progress)
            if not s.ok:
                raise BatchError(f"layout {ly.name}, {cfg.family}: {len(s.failed)} episode(s) failed: {s.failed}")
            merged.append(cfg.merged_path)
        split_b, split_t = store_splits(merged[0], merged[1], out / "layouts" / ly.name / "splits")
        es_s = _electrostatics_s(merged)
        for noise in settings.noise_fF:
            row = {"layout": ly.name, **ly.model_dump(exclude={"name"}), "readouts": ly.readouts,
                   "mechanics_s_per_episode": float(np.mean(list(mech_s.values()))),
                   "electrostatics_s_per_frame": es_s, "noise_fF": noise}
            row.update(_train_seeds(split_b, split_t, settings, noise, runs_folder(out, ly.name, noise)))
            rows.append(row)
            log.info("layout %s: %s", ly.name, row)
    rows.sort(key=lambda r: (r["noise_fF"], r["force_mae_mean"], -r["accuracy_mean"]))
    for noise in settings.noise_fF:
        for rank, r in enumerate((r for r in rows if r["noise_fF"] == noise), start=1):
            r["rank"] = rank
    write_json({"rows": rows, "settings": settings.__dict__ | {"families": list(settings.families),
                                                               "noise_fF": list(settings.noise_fF)},
                "layouts": [ly.model_dump() for ly in layouts], "scene": base.model_dump(mode="json")},
               out / "layout_study.json", strict=True)
    atomic_write_text(out / "layout_study.csv", _csv(rows))
    atomic_write_text(out / "layout_study.md", study_table(rows) + "\n")
    _figure(rows, out / "layout_study.png")
    return rows


def _episode_wall_s(cfg) -> float:
    """Mean wall time of an episode of a finished batch (from its manifest), s."""
    from cfsgen.pipeline.manifest import Manifest

    m = Manifest.load(cfg.manifest_path)
    walls = [e.wall_s for e in m.episodes.values() if e.state == "done" and e.wall_s]
    return float(np.mean(walls)) if walls else float("nan")


def _electrostatics_s(paths) -> float:
    import xarray as xr

    times = []
    for p in paths:
        with xr.open_dataset(p) as ds:
            times.append(np.asarray(ds["electrostatics_time"].values).ravel())
    return float(np.median(np.concatenate(times)))


def runs_folder(out: Path, layout: str, noise_fF: float) -> Path:
    """Where a layout's trained runs at one noise level live: ``OUT/layouts/<layout>/runs/noise<X>fF``."""
    return Path(out) / "layouts" / layout / "runs" / f"noise{noise_fF:g}fF"


#: written last into a study's run folder: the training configuration and the data it was trained on
RUN_MARKER = "study_run.json"


def data_digest(paths: Sequence[Path]) -> str:
    """A digest of the contents of merged split files (every variable's name, dimensions and values).

    A digest of the values, not the file bytes: a rerun that writes the same splits again gives
    the same digest, a changed readout, episode count or split gives another.
    """
    import hashlib

    import xarray as xr

    h = hashlib.sha256()
    for p in paths:
        with xr.open_dataset(p) as ds:
            for name in sorted(map(str, ds.variables)):
                v = ds[name]
                h.update(f"{name}{v.dims}{v.dtype}".encode())
                vals = np.asarray(v.values)
                h.update(vals.tobytes() if vals.dtype.kind in "biuf" else str(vals.tolist()).encode())
    return h.hexdigest()[:16]


def _finished_metrics(folder: Path, key: dict) -> dict | None:
    """The stored metrics of ``folder`` if it holds a finished run of exactly ``key``, else None.

    ``key`` is the training configuration and the data digest; :data:`RUN_MARKER` holds the
    finished run's and is written after every file of the run (and removed before a run is
    written again), so a run killed part way is never read back.
    """
    try:
        marker = json.loads((folder / RUN_MARKER).read_text())
        metrics = json.loads((folder / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(marker, dict) or not isinstance(metrics, dict) or not isinstance(metrics.get("test"), dict):
        return None
    return metrics if marker == key else None


def _train_seeds(bending: Path, twist: Path, st: StudySettings, noise_fF: float, runs: Path) -> dict:
    """Test metrics of both models over ``st.seeds`` training seeds at one noise level.

    Mean and 95 % interval half-width of each metric; a seed already trained with the same
    configuration on the same data (a resumed study) is read back from its run folder.
    """
    from cfsgen.train.config import classify_config, force_config
    from cfsgen.train.noise import MeasurementNoise
    from cfsgen.train.run import save_run, train_task

    noise = MeasurementNoise(std_fF=noise_fF)
    extra = {} if st.epochs is None else {"epochs": st.epochs}
    # the paper's classifier reads frames 15..40; an episode shorter than that gives it every frame
    classify_frames = {} if st.frames is None or st.frames >= 40 else {"frames": None}
    from cfsgen.io import write_json

    digest = {"force": data_digest([bending]), "classify": data_digest([bending, twist])}
    mae, acc, auc = [], [], []
    for seed in range(st.seeds):
        tests = {}
        for task, cfg, data in (("force", force_config(seed=seed, noise=noise, **extra), [bending]),
                                ("classify", classify_config(seed=seed, noise=noise, **extra, **classify_frames),
                                 [bending, twist])):
            folder = runs / f"{task}_seed{seed}"
            key = {"train": cfg.model_dump(mode="json"), "data": digest[task]}
            metrics = _finished_metrics(folder, key)
            if metrics is None:
                (folder / RUN_MARKER).unlink(missing_ok=True)  # the folder is about to hold another run
                run = train_task(data, cfg)
                save_run(run, folder, make_figures=False)
                write_json(key, folder / RUN_MARKER, strict=True)
                metrics = run.metrics
            # a stored NaN (an undefined AUC: one class in a tiny test split) reads back as null
            tests[task] = {k: float("nan") if v is None else v for k, v in metrics["test"].items()}
        mae.append(tests["force"]["mae"])
        acc.append(tests["classify"]["accuracy"])
        auc.append(tests["classify"]["roc_auc"])
    out = {}
    for name, vals in (("force_mae", mae), ("accuracy", acc), ("roc_auc", auc)):
        m, h = confidence_interval(vals)
        out |= {f"{name}_mean": m, f"{name}_ci95": h, f"{name}_seeds": [float(v) for v in vals]}
    return out


def study_table(rows: Sequence[dict]) -> str:
    """The study as a Markdown table: per noise level, best layout first (mean +- 95 % interval over the seeds)."""
    lines = ["| noise (fF rms) | rank | layout | layers x electrodes | electrode (mm) | readouts | force MAE (N) "
             "| accuracy (%) | ROC AUC | electrostatics (s/frame) | mechanics (s/episode) |",
             "|---:|---:|---|---|---|---:|---|---|---|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['noise_fF']:g} | {r['rank']} | {r['layout']} | {r['layers']} x {r['per_layer']} | {r['width_mm']:g} x {r['height_mm']:g} "
            f"| {r['readouts']} | {r['force_mae_mean']:.3f} +- {r['force_mae_ci95']:.3f} "
            f"| {100 * r['accuracy_mean']:.2f} +- {100 * r['accuracy_ci95']:.2f} | {r['roc_auc_mean']:.4f} +- {r['roc_auc_ci95']:.4f} "
            f"| {r['electrostatics_s_per_frame']:.2f} | {r['mechanics_s_per_episode']:.1f} |")
    return "\n".join(lines)


def _csv(rows: Sequence[dict]) -> str:
    keys = [k for k in rows[0] if not k.endswith("_seeds")]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys + [k for k in rows[0] if k.endswith("_seeds")])
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()})
    return buf.getvalue()


def _figure(rows: Sequence[dict], path: Path) -> None:
    """Force MAE and accuracy per layout with their 95 % intervals, a bar per noise level (a PNG, atomic).

    Layouts are in the order of the first noise level's ranking.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # plotting is an extra
        log.warning("matplotlib is not installed: no %s", path)
        return
    from cfsgen.io import save_png

    levels = sorted({r["noise_fF"] for r in rows})
    names = [r["layout"] for r in rows if r["noise_fF"] == levels[0]]
    by = {(r["layout"], r["noise_fF"]): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    x = np.arange(len(names))
    width = 0.8 / len(levels)
    for k, noise in enumerate(levels):
        sel = [by[(n, noise)] for n in names]
        dx = (k - (len(levels) - 1) / 2) * width
        label = "no noise" if noise == 0 else f"{noise:g} fF rms"
        axes[0].bar(x + dx, [r["force_mae_mean"] for r in sel], width, yerr=[r["force_mae_ci95"] for r in sel],
                    capsize=3, label=label)
        axes[1].bar(x + dx, [100 * r["accuracy_mean"] for r in sel], width,
                    yerr=[100 * r["accuracy_ci95"] for r in sel], capsize=3, label=label)
    axes[0].set_ylabel("force MAE (N)")
    axes[1].set_ylabel("classification accuracy (%)")
    # accuracies sit in a few percent near the top: show that band, not 0-100 %
    low = min(100 * (r["accuracy_mean"] - np.nan_to_num(r["accuracy_ci95"])) for r in rows)
    axes[1].set_ylim(max(0.0, 5 * math.floor(low / 5) - 5 if low > 10 else 0.0), 100.0)
    for ax in axes:
        ax.set_xticks(x, names, rotation=30, ha="right")
    if len(levels) > 1:
        axes[0].legend(fontsize=8)
    fig.suptitle("layouts, best first (mean and 95 % interval over training seeds)")
    save_png(fig, path)
