"""Paper-style figures of an episode dataset (PNG).

* readouts over frames for all pairs, one panel per layer (paper Figs. 5-8);
* four selected pairs (the largest responses);
* the deformed body with its electrodes at a few frames.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from cfsgen.config import validate_scene
from cfsgen.io import save_png

__all__ = ["plot_episode", "plot_readouts", "plot_selected", "plot_deformed", "electrode_outlines"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(ds: xr.Dataset, r: int) -> str:
    return f"C{int(ds.electrode_i[r])},{int(ds.electrode_j[r])}"


def plot_readouts(ds: xr.Dataset, path: Path) -> Path:
    """Calibrated readouts of every pair over frames, one panel per layer."""
    plt = _plt()
    layers = np.unique(ds.layer.values)
    fig, axes = plt.subplots(1, len(layers), figsize=(4.2 * len(layers), 3.6), sharey=True, squeeze=False)
    t = ds.frame.values
    for ax, k in zip(axes[0], layers):
        for r in np.nonzero(ds.layer.values == k)[0]:
            ax.plot(t, 100 * ds.calibrated.values[:, r], marker=".", ms=3, label=_label(ds, r))
        ax.set_title(f"layer {k}")
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    axes[0, 0].set_ylabel("calibrated readout (C - C_rest)/C_rest (%)")
    fig.suptitle(f"{ds.attrs['scene']} / {ds.attrs['family']}: calibrated readouts")
    fig.tight_layout()
    return save_png(fig, path, dpi=120)


def plot_selected(ds: xr.Dataset, path: Path, n: int = 4) -> Path:
    """The ``n`` readouts with the largest range of response."""
    plt = _plt()
    c = ds.calibrated.values
    pick = np.argsort(np.ptp(c, axis=0))[::-1][:n]
    fig, axes = plt.subplots(2, 2, figsize=(8, 6), sharex=True)
    for ax, r in zip(axes.ravel(), sorted(pick)):
        ax.plot(ds.frame.values, 100 * c[:, r], "o-", ms=3)
        ax.set_title(f"{_label(ds, r)} (layer {int(ds.layer[r])})")
        ax.grid(alpha=0.3)
        ax.set_ylabel("calibrated (%)")
    for ax in axes[-1]:
        ax.set_xlabel("frame")
    fig.suptitle(f"{ds.attrs['scene']} / {ds.attrs['family']}: four selected readouts")
    fig.tight_layout()
    return save_png(fig, path, dpi=120)


def plot_deformed(ds: xr.Dataset, path: Path, frames: list[int] | None = None) -> Path:
    """The deformed body (grey) and its electrodes (coloured) at a few frames."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from cfsgen.solvers.mechanics import Mechanics

    if "node_displacement" not in ds:
        raise ValueError("dataset has no node_displacement (run cfs-sim, which stores it)")
    plt = _plt()
    scene = validate_scene(json.loads(ds.attrs["scene_config"]), "dataset attributes")
    mech = Mechanics(scene)
    mesh = mech.body.mesh
    n_frames = ds.sizes["frame"]
    frames = frames or sorted({0, n_frames // 3, 2 * n_frames // 3, n_frames})
    outer = mech.body.boundaries["outer"]
    quads = mesh.facets[:, outer].T  # vertex numbers (skfem: Q2 nodes start with the vertices)
    # electrodes as sampled rectangles on their faces; a body from a mesh file has its electrodes as face
    # groups instead, drawn as the outlines of those faces (the corners of their patches: 4, or a triangle's 3)
    elec_pts = electrode_outlines(scene)
    elec_faces = [] if scene.electrodes else _electrode_faces(scene, mech)
    fig = plt.figure(figsize=(4.0 * len(frames), 5.0))
    colors = plt.get_cmap("tab10")
    lim_lo, lim_hi = None, None
    axes = []
    for n, t in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), n + 1, projection="3d")
        axes.append(ax)
        u = np.zeros((mech.field.n_nodes, 3)) if t == 0 else 1e-3 * ds.node_displacement.values[t - 1]
        x = 1e3 * (mech.field.X + u)
        ax.add_collection3d(Poly3DCollection(x[quads], facecolor=(0.8, 0.8, 0.8, 0.25), edgecolor=(0.3, 0.3, 0.3, 0.4), linewidths=0.3))
        for k, P in enumerate(elec_pts):
            d = mech.displacement_at(u.ravel(), P)
            xe = 1e3 * (P + d)
            layer = next(i for i, L in enumerate(scene.layers) if k + 1 in L) if scene.layers else 0
            ax.plot(*xe, color=colors(layer % 10), lw=1.5)
        for e, corners in elec_faces:
            layer = next((i for i, L in enumerate(scene.layers) if e + 1 in L), 0)
            ax.plot(*x[np.r_[corners, corners[0]]].T, color=colors(layer % 10), lw=1.5)
        lo, hi = x.min(axis=0), x.max(axis=0)
        lim_lo = lo if lim_lo is None else np.minimum(lim_lo, lo)
        lim_hi = hi if lim_hi is None else np.maximum(lim_hi, hi)
        ax.set_title(f"frame {t}")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
    span = (lim_hi - lim_lo).max() / 2
    mid = (lim_hi + lim_lo) / 2
    for ax in axes:
        ax.set_xlim(mid[0] - span, mid[0] + span)
        ax.set_ylim(mid[1] - span, mid[1] + span)
        ax.set_zlim(mid[2] - span, mid[2] + span)
        ax.set_box_aspect((1, 1, 1))
    fig.suptitle(f"{ds.attrs['scene']} / {ds.attrs['family']}: deformed body, electrodes coloured by layer")
    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def _electrode_faces(scene, mech) -> list[tuple[int, np.ndarray]]:
    """Per electrode face of a body from a mesh file: (electrode, 0-based; its corner nodes in cyclic order:
    a quadrilateral's 4, a triangle's 3)."""
    from cfsgen.solvers.bem.surface.patches import mechanics_patches

    patches = mechanics_patches(scene, mech)
    corners = patches.corner_nodes()
    out = []
    for k, rects in enumerate(patches.electrodes):
        for e, *_ in rects:  # a file's electrode covers whole faces
            out.append((int(e), corners[k]))
    return out


def electrode_outlines(scene, n: int = 12) -> list[np.ndarray]:
    """Per electrode, points (3, 4 n) along its boundary on its face, m (slightly inside the body)."""
    out = []
    for e in scene.electrode_placements():
        s = np.concatenate([np.linspace(e.s[0], e.s[1], n), np.full(n, e.s[1]), np.linspace(e.s[1], e.s[0], n), np.full(n, e.s[0])])
        z = np.concatenate([np.full(n, e.z[0]), np.linspace(e.z[0], e.z[1], n), np.full(n, e.z[1]), np.linspace(e.z[1], e.z[0], n)])
        P = np.zeros((3, s.size))
        P[e.normal_axis] = e.plane - e.sign * 1e-9
        P[e.s_axis] = s
        P[2] = z
        out.append(P)
    return out


def plot_episode(path: str | Path, out: str | Path | None = None) -> list[Path]:
    """All figures of one episode file; returns the PNG paths.

    The file is checked first (:func:`cfsgen.datasets.open.open_data`): one
    episode with readouts or node displacements to draw.  The output folder
    is made only then; if drawing fails, the figures written so far and the
    folder (when this call made it) are removed again.

    Raises
    ------
    DataFileError
        if the file is unreadable, not one episode, or holds nothing to draw.
    """
    from cfsgen.datasets.open import EPISODE, DataFileError, open_data

    path = Path(path)
    who = "cfs-plot"
    ds = open_data(path, [EPISODE], who=who)
    if "calibrated" not in ds and "node_displacement" not in ds:
        raise DataFileError(path, "holds neither readouts (calibrated) nor node displacements", who,
                            "an episode with something to draw",
                            "write the episode with cfs-sim, without --mechanics-only to get readouts")
    if "node_displacement" in ds and "scene_config" not in ds.attrs:
        raise DataFileError(path, "has node displacements but no scene_config attribute", who,
                            "the scene that produced the episode")
    if "calibrated" in ds:
        for name in ("layer", "electrode_i", "electrode_j"):
            if name not in ds.coords:
                raise DataFileError(path, f"has readouts without the coordinate {name!r}", who,
                                    "readouts with their layer and electrodes")
    out = Path(out) if out is not None else path.with_suffix("")
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    written: list[Path] = []
    try:
        if "calibrated" in ds:
            written.append(plot_readouts(ds, out / f"{stem}-readouts.png"))
            written.append(plot_selected(ds, out / f"{stem}-selected.png"))
        if "node_displacement" in ds:
            written.append(plot_deformed(ds, out / f"{stem}-deformed.png"))
    except BaseException:
        for p in written:
            p.unlink(missing_ok=True)
        if made:
            try:
                out.rmdir()
            except OSError:
                pass  # something else was put there meanwhile: leave it
        raise
    return written
