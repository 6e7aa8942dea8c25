"""Figures of the perception tasks as PNG (like the paper's Figs. 9-11).

Functions take plain arrays and a path; matplotlib is imported here only
(the ``plot`` extra) with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cfsgen.io import save_png

__all__ = ["force_error_figure", "force_episodes_figure", "classify_episodes_figure", "history_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def force_error_figure(true: np.ndarray, pred: np.ndarray, path: str | Path) -> Path:
    """Predicted vs true Fx and Fy (top) and the absolute error of each over the
    true (Fx, Fy) plane (bottom, paper Fig. 9); forces (N, 2) in N."""
    plt = _plt()
    err = np.abs(pred - true)
    fig, axes = plt.subplots(2, 2, figsize=(11, 9), layout="constrained")
    lim = float(np.max(np.abs(np.concatenate([true, pred])))) * 1.05 or 1.0
    for k, name in enumerate(("x", "y")):
        ax = axes[0, k]
        ax.scatter(true[:, k], pred[:, k], s=4, alpha=0.5)
        ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax.set(xlabel=f"true $f_{name}$ (N)", ylabel=f"predicted $f_{name}$ (N)", xlim=(-lim, lim), ylim=(-lim, lim))
        ax.set_aspect("equal")
        ax.set_title(f"$f_{name}$: MAE {err[:, k].mean():.3f} N")
        ax = axes[1, k]
        sc = ax.scatter(true[:, 0], true[:, 1], c=err[:, k], s=5, cmap="viridis")
        fig.colorbar(sc, ax=ax, label=f"$|\\hat f_{name} - f_{name}|$ (N)")
        ax.set(xlabel="true $f_x$ (N)", ylabel="true $f_y$ (N)", xlim=(-lim, lim), ylim=(-lim, lim))
        ax.set_aspect("equal")
        ax.set_title(f"{'ab'[k]}: absolute error of $f_{name}$")
    fig.suptitle("Force estimation on the test split")
    return save_png(fig, path)


def force_episodes_figure(
    episode: np.ndarray,
    frame: np.ndarray,
    true: np.ndarray,
    pred: np.ndarray,
    episodes: Sequence[int],
    path: str | Path,
) -> Path:
    """True (red dotted) and estimated (blue) force over frames for a few
    episodes (paper Fig. 10); forces (n, 2) in N."""
    plt = _plt()
    fig, axes = plt.subplots(2, len(episodes), figsize=(5 * len(episodes), 6), squeeze=False, sharex=True, layout="constrained")
    for j, ep in enumerate(episodes):
        sel = episode == ep
        order = np.argsort(frame[sel])
        t = frame[sel][order]
        for k, name in enumerate(("x", "y")):
            ax = axes[k, j]
            ax.plot(t, true[sel][order, k], "r:", lw=2, label="ground truth")
            ax.plot(t, pred[sel][order, k], "b-", lw=1.5, label="estimate")
            ax.set(ylabel=f"$f_{name}$ (N)")
            if k == 0:
                ax.set_title(f"test episode {ep}")
        axes[1, j].set_xlabel("frame")
    axes[0, 0].legend()
    return save_png(fig, path)


def classify_episodes_figure(
    episode: np.ndarray,
    frame: np.ndarray,
    family: np.ndarray,
    readouts: np.ndarray,
    prob: np.ndarray,
    episodes: Sequence[tuple[str, int]],
    path: str | Path,
) -> Path:
    """Readouts (middle row of paper Fig. 11) and predicted probability of
    twist_bend (bottom row) over frames for a few (family, episode) pairs."""
    plt = _plt()
    fig, axes = plt.subplots(2, len(episodes), figsize=(5 * len(episodes), 6), squeeze=False, sharex=True, layout="constrained")
    for j, (fam, ep) in enumerate(episodes):
        sel = (episode == ep) & (family == fam)
        order = np.argsort(frame[sel])
        t = frame[sel][order]
        axes[0, j].plot(t, readouts[sel][order], lw=0.8)
        axes[0, j].set(title=f"test episode {ep} ({fam})", ylabel="calibrated readout c")
        axes[1, j].plot(t, prob[sel][order], "k.-")
        axes[1, j].axhline(0.5, color="grey", ls="--", lw=0.8)
        axes[1, j].set(ylim=(-0.05, 1.05), xlabel="frame", ylabel="P(twist_bend)")
    return save_png(fig, path)


def history_figure(epoch: np.ndarray, train_loss: np.ndarray, val_loss: np.ndarray, best_epoch: int, path: str | Path) -> Path:
    """Training and validation loss over epochs, the kept epoch marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    ax.semilogy(epoch, train_loss, label="train")
    ax.semilogy(epoch, val_loss, label="validation")
    ax.axvline(best_epoch, color="k", ls=":", lw=0.8, label=f"kept (epoch {best_epoch})")
    ax.set(xlabel="epoch", ylabel="loss")
    ax.legend()
    return save_png(fig, path)
