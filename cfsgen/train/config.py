"""Training configuration: the paper's recipes as frozen, validated data.

:func:`force_config` and :func:`classify_config` return the paper's settings
(Section IV-C); a variant is a copy with fields changed
(``cfg.model_copy(update={"epochs": 20})``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from cfsgen.datasets.split import CLASSIFY_SIZES, DEFAULT_SPLIT_SEED, FORCE_SIZES
from cfsgen.train.noise import MeasurementNoise

__all__ = ["TrainConfig", "force_config", "classify_config"]


class TrainConfig(BaseModel):
    """Everything that determines a training run besides the data.

    Attributes
    ----------
    task
        ``"force"`` (regression of (Fx, Fy) in N) or ``"classify"``
        (bending 0 vs twist_bend 1).
    hidden
        Hidden width of the MLP.
    epochs, batch_size
        Training length and mini-batch size.
    lr
        Initial learning rate of Adam.
    lr_step_epochs, lr_decay
        The learning rate is divided by ``lr_decay`` every ``lr_step_epochs``
        epochs (``StepLR`` with ``gamma = 1 / lr_decay``).
    clip, clip_mode
        Gradient clipping threshold.  ``"norm"`` (default, our reading of the
        paper's "clipped with the threshold of 0.5"): the global L2 norm of all
        parameter gradients is scaled down to at most ``clip``
        (``clip_grad_norm_``); ``"value"``: each gradient entry is clamped to
        [-clip, clip].
    seed
        Seed of the weight initialisation and of the batch order.
    frames
        Inclusive (first, last) frame numbers used, or None for all.
    split_var
        Dataset variable holding the stored split.
    split_sizes, split_seed
        Reference split sizes (scaled to the number of episodes) and seed, used
        only when the dataset has no stored split.
    noise
        Measurement noise applied to the inputs of every split.
    threads
        CPU threads torch uses while training (restored afterwards).  One is
        fastest for this tiny network, and results can depend on the thread
        count, so it is part of the configuration.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    task: Literal["force", "classify"]
    hidden: int = Field(default=128, gt=0)
    epochs: int = Field(default=200, gt=0)
    batch_size: int = Field(default=256, gt=0)
    lr: float = Field(gt=0)
    lr_step_epochs: int = Field(default=15, gt=0)
    lr_decay: float = Field(default=1.2, gt=0)
    clip: float | None = Field(default=0.5, gt=0)
    clip_mode: Literal["norm", "value"] = "norm"
    seed: int = 0
    frames: tuple[int, int] | None = None
    split_var: str
    split_sizes: tuple[int, int, int]
    split_seed: int = DEFAULT_SPLIT_SEED
    noise: MeasurementNoise = MeasurementNoise()
    threads: int = Field(default=1, gt=0)


def force_config(**update) -> TrainConfig:
    """The paper's force estimator: lr 5e-4, all 40 frames, split 172/74/54."""
    base = dict(task="force", lr=5e-4, frames=None, split_var="split_force", split_sizes=FORCE_SIZES)
    return TrainConfig(**{**base, **update})


def classify_config(**update) -> TrainConfig:
    """The paper's classifier: lr 1e-4, frames 15..40, split 343/147/108."""
    base = dict(
        task="classify", lr=1e-4, frames=(15, 40), split_var="split_classify", split_sizes=CLASSIFY_SIZES
    )
    return TrainConfig(**{**base, **update})
