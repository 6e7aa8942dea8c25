"""Merge episode shards into one dataset per scene + family; store the splits with it.

The merged file is what training reads (see :mod:`cfsgen.datasets.torch_dataset`):
dims ``episode``, ``frame`` (and ``readout``, ``component`` where present),
every per-frame variable of the episodes with an ``episode`` dimension added,
an integer ``episode`` coordinate (the episode indices, ascending), the
sampled load parameters as ``load_<field>`` variables over ``episode``,
one shared ``capacitance_rest`` (the rest state is the same for every
episode of a scene), and attributes ``family``, ``scene``, ``config_hash``,
``scene_config``.  Splits are variables over ``episode``: ``split_force``
(bending) and ``split_classify`` (bending and twist_bend, drawn over their
union), with the labels ``"train"``, ``"val"``, ``"test"``.

Everything is validated on the way (:func:`merge_episodes`,
:func:`validate_merged`), and files are written compressed (NetCDF4, zlib)
through :func:`cfsgen.io.atomic_path`: a temporary file that is re-read and
then renamed into place.

Wall-clock timings (variables named ``*_time``) are the only values that
differ between two runs of the same configuration; :func:`without_timings`
drops them for comparisons.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from cfsgen.datasets.open import MERGED, SPLIT, DataFileError, open_data, read_merged, stamp
from cfsgen.datasets.shards import compressed_encoding
from cfsgen.datasets.split import (
    CLASSIFY_SIZES,
    DEFAULT_SPLIT_SEED,
    FORCE_SIZES,
    SPLITS,
    scaled_sizes,
    split_episodes,
    split_union,
)
from cfsgen.io import atomic_path, atomic_paths

log = logging.getLogger(__name__)

__all__ = [
    "MergeError",
    "SHARED_VARIABLES",
    "merge_episodes",
    "validate_merged",
    "write_merged",
    "read_merged",  # defined in cfsgen.datasets.open, beside the other readers
    "add_force_split",
    "store_splits",
    "without_timings",
]

#: Variables that describe the scene, not an episode: stored once, and all
#: episodes must agree on them.
SHARED_VARIABLES: tuple[str, ...] = ("capacitance_rest", "capacitance_rest_fem", "capacitance_rest_own")
#: Relative tolerance of the agreement of shared variables across episodes
#: (they come from the same computation, so in practice they agree exactly).
SHARED_RTOL = 1e-10
#: Attributes of a shard that describe only that episode or its file (not carried over;
#: the merged file gets its own kind, schema and producer when written).
_EPISODE_ATTRS = ("episode", "episode_key", "created", "load_config", "shard_schema",
                  "cfsgen_kind", "cfsgen_schema", "cfsgen_version", "cfsgen_commit")
#: Attributes that every episode of one merged dataset must share.
_COMMON_ATTRS = ("scene", "family", "config_hash", "scene_config", "level")
_LOAD_UNITS = {"vx": "N per frame", "vy": "N per frame", "theta_deg": "deg per frame", "d": "m per frame",
               "inflow_speed": "m/s", "axis": "1"}


class MergeError(ValueError):
    """Shards cannot be merged into one valid dataset; the message says why."""


def without_timings(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` without wall-clock timing variables (names ending in ``_time``)."""
    return ds.drop_vars([v for v in ds.data_vars if str(v).endswith("_time")])


def _load_variables(configs: list[dict]) -> dict[str, tuple]:
    """Per-episode variables of the load parameters (numbers and 3-vectors)."""
    out: dict[str, tuple] = {}
    for name in configs[0]:
        if name == "family":
            continue
        vals = [c[name] for c in configs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out[f"load_{name}"] = (("episode",), np.asarray(vals), {"units": _LOAD_UNITS.get(name, "1"),
                                                                    "long_name": f"load parameter {name} of the episode"})
        elif all(isinstance(v, (list, tuple)) and len(v) == 3 for v in vals):
            out[f"load_{name}"] = (("episode", "component"), np.asarray(vals, dtype=float),
                                   {"units": _LOAD_UNITS.get(name, "1"), "long_name": f"load parameter {name} of the episode"})
    return out


def merge_episodes(episodes: Sequence[xr.Dataset], attrs: Mapping | None = None) -> xr.Dataset:
    """Stack episode datasets (shards) along a new ``episode`` dimension.

    Parameters
    ----------
    episodes : episode datasets, each with attributes ``episode`` (index) and
        the common attributes (``scene``, ``family``, ``config_hash``, ...).
    attrs : extra attributes of the merged dataset (seed, sampling ranges, ...).

    Raises
    ------
    MergeError
        if there is nothing to merge, the episodes disagree on scene, family,
        configuration, schema, coordinates or shared variables, an episode
        index repeats, or a value is not finite.
    """
    if not episodes:
        raise MergeError("no episodes to merge")
    order = sorted(range(len(episodes)), key=lambda k: int(episodes[k].attrs["episode"]))
    eps = [episodes[k] for k in order]
    index = np.array([int(e.attrs["episode"]) for e in eps], dtype=np.int64)
    dup = np.unique(index[1:][index[1:] == index[:-1]])
    if dup.size:
        raise MergeError(f"duplicate episodes {dup.tolist()}")
    first = eps[0]
    for name in _COMMON_ATTRS:
        if name not in first.attrs:
            continue
        bad = [int(e.attrs["episode"]) for e in eps if e.attrs.get(name) != first.attrs[name]]
        if bad:
            raise MergeError(f"episodes {bad[:10]} differ from episode {index[0]} in attribute {name!r}")
    schema = {v: first[v].dims for v in first.data_vars}
    for e in eps[1:]:
        other = {v: e[v].dims for v in e.data_vars}
        if other != schema:
            raise MergeError(
                f"episode {e.attrs['episode']} has variables {sorted(other.items())}, "
                f"episode {index[0]} has {sorted(schema.items())}"
            )
        for c in first.coords:
            if c not in e.coords or not np.array_equal(first[c].values, e[c].values):
                raise MergeError(f"episode {e.attrs['episode']} differs in coordinate {c!r}")
    shared = [v for v in SHARED_VARIABLES if v in schema]
    for v in shared:
        ref = first[v].values
        for e in eps[1:]:
            if not np.allclose(e[v].values, ref, rtol=SHARED_RTOL, atol=0.0):
                raise MergeError(f"episode {e.attrs['episode']} has a different {v!r} from episode {index[0]}")
    for e in eps[1:]:  # every variable keeps its attributes, so they must be the same in every shard
        for v in [*schema, *first.coords]:
            if not _same_attrs(e[v].attrs, first[v].attrs):
                raise MergeError(f"episode {e.attrs['episode']} has attributes {e[v].attrs} on {v!r}, "
                                 f"episode {index[0]} has {first[v].attrs}")
    per_episode = [v for v in schema if v not in shared]
    parts = []
    for e in eps:
        part = e[per_episode]
        part.attrs = {}  # episode attributes are not the merged dataset's
        parts.append(part)
    # "override": variables take the attributes of the first episode (equal in all, checked above)
    stacked = xr.concat(parts, dim="episode", data_vars="all", coords="minimal",
                        compat="identical", join="exact", combine_attrs="override")
    ds = stacked.assign_coords(episode=("episode", index, {"units": "1", "long_name": "episode index"}))
    for v in shared:
        ds[v] = first[v]
    loads = [json.loads(e.attrs["load_config"]) for e in eps] if "load_config" in first.attrs else []
    if loads:
        for name, var in _load_variables(loads).items():
            ds[name] = var
        ds["load_config"] = (("episode",), np.array([e.attrs["load_config"] for e in eps]),
                             {"long_name": "load configuration of the episode (JSON)"})
    ds.attrs = {k: v for k, v in first.attrs.items() if k not in _EPISODE_ATTRS and not k.startswith("load_")}
    ds.attrs["n_episodes"] = int(index.size)
    # which cfsgen wrote the shards (a resumed run may mix versions); the merged file's own producer is stamped on writing
    made_by = sorted({" ".join(str(e.attrs[a]) for a in ("cfsgen_version", "cfsgen_commit") if a in e.attrs) for e in eps} - {""})
    if made_by:
        ds.attrs["episodes_written_by"] = json.dumps(made_by)
    ds.attrs.update(dict(attrs or {}))
    validate_merged(ds)
    return ds


def _same_attrs(a: Mapping, b: Mapping) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def validate_merged(ds: xr.Dataset) -> None:
    """Check the merged-file contract that training relies on.

    Raises
    ------
    MergeError
        naming the first violation.
    """
    if "episode" not in ds.dims or "frame" not in ds.dims:
        raise MergeError(f"dims {dict(ds.sizes)} lack episode or frame")
    ep = ds["episode"].values
    if not np.issubdtype(ep.dtype, np.integer):
        raise MergeError(f"episode coordinate has dtype {ep.dtype}, expected integer")
    if np.unique(ep).size != ep.size:
        raise MergeError("duplicate episodes")
    if "family" not in ds.attrs:
        raise MergeError("missing attribute 'family'")
    for name, var in ds.data_vars.items():
        if np.issubdtype(var.dtype, np.floating) and not np.all(np.isfinite(var.values)):
            raise MergeError(f"variable {name!r} has non-finite values")
        if str(name).startswith("split_"):
            labels = set(np.asarray(var.values).astype(str))
            if var.dims != ("episode",) or not labels <= set(SPLITS):
                raise MergeError(f"{name} must be over episode with labels in {SPLITS}, got {sorted(labels)}")
    for v in SHARED_VARIABLES:
        if v in ds and "episode" in ds[v].dims:
            raise MergeError(f"{v} must be shared, not per episode")


def _write(ds: xr.Dataset, tmp: Path, kind: str) -> None:
    """Write ``ds`` to ``tmp`` stamped with ``kind`` (merged, or split for cfs-split's files).

    The stamp adds the schema version and the producing cfsgen.
    """
    ds = stamp(ds, kind)
    ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=compressed_encoding(ds, checksum=False))


def _read_back(kind: str):
    """The read-back check of a written file of ``kind``: it must open as one and pass :func:`validate_merged`."""
    return lambda tmp: validate_merged(open_data(tmp, [kind], who="the merged-file writer"))


def write_merged(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Validate and write a merged dataset atomically (compressed NetCDF4), read back before it is published."""
    validate_merged(ds)  # before anything is written
    with atomic_path(path, check=_read_back(MERGED)) as tmp:
        _write(ds, tmp, MERGED)
    return Path(path)


def add_force_split(ds: xr.Dataset, seed: int = DEFAULT_SPLIT_SEED, sizes: Sequence[int] = FORCE_SIZES) -> xr.Dataset:
    """``ds`` with ``split_force`` (episode): the paper's sizes scaled to the episode count."""
    n = ds.sizes["episode"]
    sz = scaled_sizes(n, sizes)
    out = ds.copy()
    out["split_force"] = ("episode", split_episodes(n, sz, seed).astype(object),
                          {"long_name": "force-estimation split of the episode", "sizes": list(sz), "seed": int(seed)})
    return out


def store_splits(
    bending: str | os.PathLike,
    twist_bend: str | os.PathLike,
    out_dir: str | os.PathLike,
    seed: int = DEFAULT_SPLIT_SEED,
    force_sizes: Sequence[int] = FORCE_SIZES,
    classify_sizes: Sequence[int] = CLASSIFY_SIZES,
) -> tuple[Path, Path]:
    """Write the two merged files with their stored splits to ``out_dir``.

    ``split_force`` is drawn over the bending episodes, ``split_classify`` over
    the union bending + twist_bend (bending first), both seeded by ``seed``,
    with the paper's sizes scaled to the episode counts (exactly the paper's
    for 300 and 300 + 298 episodes).

    Returns
    -------
    The paths of the bending and twist_bend files written.
    """
    who = "cfs-split"
    b, t = read_merged(bending, who, families=("bending",)), read_merged(twist_bend, who, families=("twist_bend",))
    if b.attrs.get("scene") != t.attrs.get("scene"):
        raise DataFileError(twist_bend, f"is of the scene {t.attrs.get('scene')!r}, {bending} of {b.attrs.get('scene')!r}",
                            who, "a bending and a twist_bend dataset of one scene")
    b = add_force_split(b.drop_vars("split_force", errors="ignore"), seed, force_sizes)
    counts = [b.sizes["episode"], t.sizes["episode"]]
    sz = scaled_sizes(sum(counts), classify_sizes)
    lb, lt = split_union(counts, sz, seed)
    attrs = {"long_name": "classification split of the episode", "sizes": list(sz), "seed": int(seed),
             "over": "bending + twist_bend episodes, bending first"}
    b["split_classify"] = ("episode", lb.astype(object), attrs)
    t = t.copy()
    t["split_classify"] = ("episode", lt.astype(object), attrs)
    out = Path(out_dir)
    # The two files belong together (split_classify is one draw over both), so
    # both are written and read back as temporaries before either is renamed
    # into place: a failure while writing leaves both earlier files as they
    # were.  What remains is the short window between the two renames (a
    # crash there leaves a new bending.nc beside the earlier twist_bend.nc);
    # it cannot be closed with two files and plain renames.
    targets = (out / "bending.nc", out / "twist_bend.nc")
    validate_merged(b)
    validate_merged(t)
    with atomic_paths(targets, check=_read_back(SPLIT)) as temporaries:
        for ds, tmp in zip((b, t), temporaries):
            _write(ds, tmp, SPLIT)
    return targets
