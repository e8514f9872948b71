"""Path loss per band (docs/design.md 2.3), the float64 reference implementation.

All distances in metres, ``fc`` in GHz, heights above ground in metres, results in dB.

``uma`` bands (1.8 and 3.5 GHz):

* UAV height ``22.5 m < h <= 300 m``: 3GPP TR 36.777 Annex B, UMa-AV (Table B-2)

  - LoS:  ``PL = 28.0 + 22 log10(d3D) + 20 log10(fc)``
  - NLoS: ``PL = max(PL_LoS, -17.5 + (46 - 7 log10(h)) log10(d3D) + 20 log10(40 pi fc / 3))``,
    with ``h`` clamped to 100 m (the TR defines this NLoS formula only up to 100 m).

* ``1.5 m <= h <= 22.5 m`` (and below, with ``h = 1.5``): TR 38.901 UMa (Table 7.4.1-1), with
  ``d2D`` clamped to >= 10 m and ``d3D = sqrt(d2D^2 + dz^2)`` recomputed from it (``dz`` the true
  altitude difference, which over sloped terrain differs from ``hBS - hUT``),

  - LoS: ``PL1 = 28.0 + 22 log10(d3D) + 20 log10(fc)`` for ``d2D <= d'BP``, else
    ``PL2 = 28.0 + 40 log10(d3D) + 20 log10(fc) - 9 log10(d'BP^2 + (hBS - hUT)^2)``,
    ``d'BP = 4 h'BS h'UT fc 1e9 / c``, ``h' = h - 1 m``;
  - NLoS: ``max(PL_LoS, 13.54 + 39.08 log10(d3D) + 20 log10(fc) - 0.6 (hUT - 1.5))``.

``close_in`` bands (28 GHz): close-in free-space reference distance model (MacCartney, Rappaport et al.,
IEEE Trans. Commun. 2015): ``PL = 20 log10(4 pi fc 1e9 / c) + 10 n log10(d3D / 1 m)``, ``n`` = 2.1 (LoS)
or 3.4 (NLoS).

``log_distance`` bands (calibrated, :mod:`covpath.raytrace.calibrate`): the same family with fitted
intercepts, at every height: ``PL_LoS = PL0_LoS + 10 n_LoS log10(d3D)``, ``PL_NLoS = max(PL_LoS, PL0_NLoS
+ 10 n_NLoS log10(d3D))`` (``BandConfig.pl0_los_db``, ``n_los``, ``pl0_nlos_db``, ``n_nlos``). In the
log-distance family (``close_in`` included) NLoS is never stronger than LoS; with close_in's defaults
(equal intercepts, ``n_NLoS > n_LoS``) that bound never applies.

``d3D`` is clamped to >= 1 m everywhere. The LoS state comes from the horizon maps (:mod:`covpath.los`),
never from LoS-probability formulas. No shadow fading: maps are deterministic.

The models are a registry, :data:`MODELS`: a band names its model (``BandConfig.model`` accepts exactly
the registered names), the model says which band parameters it reads, its float64 reference here and its
kernel id in the SINR kernels (:mod:`covpath._kernels`), so no other module tests model names. A new
model is a reference function, a :class:`PropagationModel` in :data:`MODELS` and its regime in the
kernels (``_band_consts``/``sinr_tile``/``far_tile``), checked against the reference by
``tests/core/test_volume.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Band(Protocol):
    """What the path-loss models read of a band (:class:`covpath.bands.BandConfig` is one): named here,
    so that this module needs nothing of ``bands``, which needs its registry (:data:`MODELS`)."""

    model: str
    fc_ghz: float
    n_los: float
    n_nlos: float
    pl0_los_db: float | None
    pl0_nlos_db: float | None

C_LIGHT = 299_792_458.0
UMA_AV_MIN_H = 22.5
UMA_AV_NLOS_MAX_H = 100.0
UMA_MIN_H = 1.5


def _uma_av(d3: np.ndarray, h: np.ndarray, fc: float, los: np.ndarray) -> np.ndarray:
    pl_los = 28.0 + 22.0 * np.log10(d3) + 20.0 * np.log10(fc)
    hn = np.clip(h, UMA_MIN_H, UMA_AV_NLOS_MAX_H)  # only used where h > 22.5 m
    pl_nlos = -17.5 + (46.0 - 7.0 * np.log10(hn)) * np.log10(d3) + 20.0 * np.log10(40.0 * np.pi * fc / 3.0)
    return np.where(los, pl_los, np.maximum(pl_los, pl_nlos))


def _uma_38901(
    d2: np.ndarray, dz: np.ndarray, h: np.ndarray, h_bs: np.ndarray, fc: float, los: np.ndarray
) -> np.ndarray:
    h = np.maximum(h, UMA_MIN_H)
    d2 = np.maximum(d2, 10.0)
    d3 = np.maximum(np.sqrt(d2**2 + dz**2), 1.0)
    d_bp = 4.0 * (h_bs - 1.0) * (h - 1.0) * fc * 1e9 / C_LIGHT
    pl1 = 28.0 + 22.0 * np.log10(d3) + 20.0 * np.log10(fc)
    pl2 = 28.0 + 40.0 * np.log10(d3) + 20.0 * np.log10(fc) - 9.0 * np.log10(d_bp**2 + (h_bs - h) ** 2)
    pl_los = np.where(d2 <= d_bp, pl1, pl2)
    pl_nlos = 13.54 + 39.08 * np.log10(d3) + 20.0 * np.log10(fc) - 0.6 * (h - 1.5)
    return np.where(los, pl_los, np.maximum(pl_los, pl_nlos))


def _uma(band: Band, d2: np.ndarray, dz: np.ndarray, h: np.ndarray, hb: np.ndarray, los: np.ndarray,
         d3: np.ndarray) -> np.ndarray:
    aerial = _uma_av(d3, h, band.fc_ghz, los)
    ground = _uma_38901(d2, dz, h, hb, band.fc_ghz, los)
    return np.where(h > UMA_AV_MIN_H, aerial, ground)


def fspl_1m_db(fc_ghz: float) -> float:
    """Free-space path loss at 1 m, ``20 log10(4 pi fc / c)`` (dB)."""
    return 20.0 * float(np.log10(4.0 * np.pi * fc_ghz * 1e9 / C_LIGHT))


def intercepts_db(band: Band) -> tuple[float, float]:
    """LoS and NLoS intercepts ``PL0`` (dB at 1 m) of a log-distance-family band (NaN for ``uma``)."""
    if band.model == "close_in":
        return fspl_1m_db(band.fc_ghz), fspl_1m_db(band.fc_ghz)
    if band.model == "log_distance":
        return float(band.pl0_los_db), float(band.pl0_nlos_db)
    return float("nan"), float("nan")


def _log_distance(band: Band, d2: np.ndarray, dz: np.ndarray, h: np.ndarray, hb: np.ndarray,
                  los: np.ndarray, d3: np.ndarray) -> np.ndarray:
    a_los, a_nlos = intercepts_db(band)
    lg = np.log10(d3)
    pl_los = a_los + 10.0 * band.n_los * lg
    return np.where(los, pl_los, np.maximum(pl_los, a_nlos + 10.0 * band.n_nlos * lg))


@dataclass(frozen=True)
class PropagationModel:
    """A path-loss model: ``name`` (``BandConfig.model``), ``kernel_id`` (its code in the SINR kernels),
    ``params`` (the :class:`~covpath.bands.BandConfig` fields it reads), ``reference`` (float64
    ``(band, d2D, dz, h_ut, h_bs, los, d3D) -> dB``) and ``source``."""

    name: str
    kernel_id: int
    params: tuple[str, ...]
    reference: Callable[..., np.ndarray]
    source: str


MODELS: dict[str, PropagationModel] = {
    m.name: m
    for m in (
        PropagationModel("uma", 0, ("fc_ghz",), _uma,
                         "3GPP TR 36.777 Annex B UMa-AV above 22.5 m, TR 38.901 UMa below"),
        PropagationModel("close_in", 1, ("fc_ghz", "n_los", "n_nlos"), _log_distance,
                         "close-in free-space reference distance (MacCartney, Rappaport et al. 2015)"),
        PropagationModel("log_distance", 1, ("pl0_los_db", "n_los", "pl0_nlos_db", "n_nlos"), _log_distance,
                         "log-distance model fitted to ray-traced planes (covpath.raytrace.calibrate)"),
    )
}
"""The path-loss models by name. Kernel ids are :data:`covpath._kernels.MODEL_UMA` and ``MODEL_CLOSE_IN``
(the log-distance family, ``close_in`` and ``log_distance``)
(written as numbers so that the band models do not import numba; ``tests/core/test_propagation.py``
checks that they agree)."""


def path_loss_db(
    band: Band,
    d2d: np.ndarray | float,
    dz: np.ndarray | float,
    h_ut: np.ndarray | float,
    h_bs: np.ndarray | float,
    los: np.ndarray | bool,
) -> np.ndarray:
    """Path loss (dB) of ``band`` for links of horizontal length ``d2d`` and height difference ``dz``.

    Parameters
    ----------
    band : the band config (its ``model`` selects the formulas above).
    d2d : horizontal distance, m.
    dz : antenna altitude minus UAV altitude, m (``d3D = sqrt(d2d^2 + dz^2)``).
    h_ut : UAV height above the ground below it, m.
    h_bs : antenna height above the ground below it, m (used by the 38.901 breakpoint).
    los : line-of-sight state of each link.

    Examples
    --------
    >>> from covpath.bands import DEFAULT_BANDS
    >>> round(float(path_loss_db(DEFAULT_BANDS["lte1800"], 100.0, 0.0, 50.0, 25.0, True)), 3)
    77.105
    """
    d2 = np.asarray(d2d, dtype=np.float64)
    dzz = np.asarray(dz, dtype=np.float64)
    h = np.asarray(h_ut, dtype=np.float64)
    hb = np.asarray(h_bs, dtype=np.float64)
    ls = np.asarray(los, dtype=bool)
    d3 = np.maximum(np.sqrt(d2**2 + dzz**2), 1.0)
    return MODELS[band.model].reference(band, d2, dzz, h, hb, ls, d3)
