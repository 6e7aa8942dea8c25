"""Measurement noise on the raw capacitance, for sim-to-real studies.

A noisy measurement of readout r in frame t of an episode is::

    C_meas = C + p_r + e,      e ~ N(0, std^2) independently per frame and readout,
    p_r ~ N(offset, offset_spread^2) drawn once per readout (a fixed parasitic),

with capacitances in fF here.  Calibrated readouts are then recomputed from the
noisy raw values (paper Eq. 5), ``c = (C_meas - C_ref) / C_ref``, where the rest
reference ``C_ref`` is either

* ``"measured"`` (default): the device measured at rest, ``C_rest + p_r``; we
  assume many rest frames are averaged so the reference itself is noise free,
  and the parasitic only rescales the signal; or
* ``"model"``: the simulated ``C_rest``, so the parasitic stays as a bias.

Everything is seeded.  The noise of an episode is drawn from a generator keyed
by (seed, family, episode id) over all of its frames, so it does not depend on
which episodes or frames are loaded together: training and evaluating a split
always see the same realisation for the same seed.  The parasitic offsets are
keyed by the seed only (one device).
"""

from __future__ import annotations

import logging
import zlib
from typing import Literal

import numpy as np
import xarray as xr
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["MeasurementNoise", "noisy_calibrated", "parasitic_offsets", "capacitance_scale_fF"]

log = logging.getLogger(__name__)

_UNIT_TO_FF = {"F": 1e15, "pF": 1e3, "fF": 1.0}
_OFFSET_STREAM = 0x0FF5E7  # separates the offsets' stream from the episodes' streams


class MeasurementNoise(BaseModel):
    """Additive Gaussian noise and a fixed parasitic offset on raw capacitance.

    Attributes
    ----------
    std_fF
        Standard deviation of the per-frame Gaussian noise, fF.
    offset_fF
        Mean parasitic offset added to every readout, fF.
    offset_spread_fF
        Standard deviation of the parasitic offset across readouts, fF.
    reference
        Rest reference of the calibration: ``"measured"`` or ``"model"``.
    seed
        Seed of all draws.
    """

    # allow_inf_nan=False: a NaN or infinite noise parameter is refused naming the field
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    std_fF: float = Field(default=0.0, ge=0.0)
    offset_fF: float = 0.0
    offset_spread_fF: float = Field(default=0.0, ge=0.0)
    reference: Literal["measured", "model"] = "measured"
    seed: int = 0

    @property
    def is_zero(self) -> bool:
        """True if the measurement is noise free (then the stored ``calibrated`` is used)."""
        return self.std_fF == 0.0 and self.offset_fF == 0.0 and self.offset_spread_fF == 0.0


def capacitance_scale_fF(da: xr.DataArray) -> float:
    """Factor converting ``da`` (``units`` attribute F, pF or fF; pF if absent) to fF."""
    unit = str(da.attrs.get("units", "pF"))
    if unit not in _UNIT_TO_FF:
        raise ValueError(f"unsupported capacitance unit {unit!r}; expected one of {sorted(_UNIT_TO_FF)}")
    return _UNIT_TO_FF[unit]


def parasitic_offsets(noise: MeasurementNoise, n_readout: int) -> np.ndarray:
    """Fixed parasitic offset of each readout, fF, shape (n_readout,)."""
    rng = np.random.default_rng(np.random.SeedSequence([noise.seed, _OFFSET_STREAM]))
    return noise.offset_fF + noise.offset_spread_fF * rng.standard_normal(n_readout)


def _family_key(family: str) -> int:
    return zlib.crc32(family.encode())


def noisy_calibrated(ds: xr.Dataset, noise: MeasurementNoise | None) -> np.ndarray:
    """Calibrated readouts (episode, frame, readout) under measurement noise.

    With ``noise`` None or zero the stored ``calibrated`` values are returned
    unchanged; otherwise they are recomputed from ``capacitance`` and
    ``capacitance_rest`` with noise added (see the module docstring).

    Parameters
    ----------
    ds
        Merged dataset with ``capacitance`` (episode, frame, readout) and
        ``capacitance_rest`` (readout), in F, pF or fF (``units`` attribute).
    noise
        Noise model.

    Returns
    -------
    numpy.ndarray, shape (episode, frame, readout)
        Dimensionless calibrated readouts.
    """
    if noise is None or noise.is_zero:
        return ds["calibrated"].transpose("episode", "frame", "readout").values
    cap = ds["capacitance"].transpose("episode", "frame", "readout")
    rest = ds["capacitance_rest"]
    c_ff = cap.values.astype(np.float64) * capacitance_scale_fF(cap)
    rest_ff = rest.values.astype(np.float64) * capacitance_scale_fF(rest)
    n_ep, n_fr, n_r = c_ff.shape
    offsets = parasitic_offsets(noise, n_r)
    fam = _family_key(str(ds.attrs.get("family", "")))
    episodes = ds["episode"].values
    meas = c_ff + offsets
    if noise.std_fF > 0:
        for k, ep in enumerate(episodes):
            rng = np.random.default_rng(np.random.SeedSequence([noise.seed, fam, int(ep)]))
            meas[k] += noise.std_fF * rng.standard_normal((n_fr, n_r))
    ref = rest_ff + offsets if noise.reference == "measured" else rest_ff
    log.debug("noise %s applied to %d episodes", noise, n_ep)
    return (meas - ref) / ref
