"""Calibration of a band's path loss against ray-traced planes (docs/raytrace.md).

The model family is :mod:`covpath.propagation`'s ``log_distance``, at every height:

    PL_LoS  = PL0_LoS + 10 n_LoS log10(d3D)                                   (dB, d3D in m)
    PL_NLoS = max(PL_LoS, PL0_NLoS + 10 n_NLoS log10(d3D))

with covpath's own LoS state (the 1 m horizon) choosing the branch. The four parameters ``theta =
(PL0_LoS, n_LoS, PL0_NLoS, n_NLoS)`` minimise the mean absolute error of the SINR and of the strongest
cell's power (dB; SINR alone does not fix the level: shifting every path loss by the same amount moves
it only through the noise)

    J(theta) = mean_c | SINR_cov(c; theta) - SINR_rt(c) | + mean_c | P_best,cov(c; theta) - P_best,rt(c) |

over the valid cells ``c`` of the fit heights, where both sides come from per-cell powers on the same
plane cells (:mod:`covpath.raytrace.planes`; covpath's the linear mean over the cell's sample points).
Start: least-squares lines through the ray-traced path loss of the links some ray reached, LoS and NLoS
apart (against the mean of log10 d3D over the cell's samples; the intercept refitted for the slope
clipped to its bounds); then Nelder-Mead on ``J`` (scipy), bounded to ``1 <= n <= 6`` and ``0 <= PL0 <=
200`` dB; the result says whether it converged and which parameters it left on a bound.
Over more than :data:`MAX_FIT_LINKS` link samples (cells x plane cells x heights x samples) the fit
takes every ``k``-th plane cell; the held-out check always takes all of them.
The fit evaluates the model from precomputed link terms (log10 d3D, LoS, tx power + antenna gain);
the held-out check goes through the reference path loss (:func:`covpath.propagation.path_loss_db`), so
the two agree or the check shows it.

A calibrated band keeps its id and radio fields; its model becomes ``log_distance`` with the fitted
parameters, so the calibrated map is a new map spec (another id) that the same kernels build.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from covpath.bands import BandConfig
from covpath.city import City
from covpath.errors import InvalidInput
from covpath.raytrace.compare import metrics
from covpath.raytrace.planes import RaytracedPlanes, model_links, model_powers_dbm
from covpath.volume import MapSpec, noise_mw, sinr_of

_LN10 = float(np.log(10.0))
MAX_FIT_LINKS = 30_000_000
"""Link samples the fit holds (about 300 MB); larger areas fit on a regular subset of the plane cells."""
BOUNDS = ((0.0, 200.0), (1.0, 6.0), (0.0, 200.0), (1.0, 6.0))
"""Bounds of ``(PL0_LoS, n_LoS, PL0_NLoS, n_NLoS)``."""


@dataclass(frozen=True)
class _Terms:
    """Link terms of the valid cells of the fit heights: ``(K, n, S)`` arrays, and the target SINR (n,)."""

    lg: np.ndarray  # log10 d3D
    los: np.ndarray
    base: np.ndarray  # tx power + antenna gain, dBm
    target: np.ndarray  # ray-traced SINR, dB
    best: np.ndarray  # ray-traced strongest-cell power, dBm
    rt_pl: np.ndarray  # (K, n) ray-traced path loss (dB) from the base at the samples' mean; inf: unreached
    lg_mean: np.ndarray  # (K, n)
    los_c: np.ndarray  # (K, n) LoS at the centre


def _terms(city: City, spec: MapSpec, planes: RaytracedPlanes, heights: tuple[float, ...],
           samples: int) -> _Terms:
    band = spec.band(planes.band.id)
    rt_dbm = planes.power_dbm()
    s_rt, _ = sinr_of(rt_dbm, planes.band, axis=1)
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("lg", "los", "base", "target", "best", "rt_pl", "lg_mean", "los_c")}
    idx = [planes.settings.heights.index(h) for h in heights]
    g = planes.grid
    n_links = len(planes.cell_ids) * g.ny * g.nx * len(heights) * samples * samples
    stride = max(1, -(-n_links // MAX_FIT_LINKS))  # every stride-th plane cell (row-major) on large areas
    take = (np.arange(g.ny * g.nx).reshape(g.ny, g.nx) % stride) == 0
    for h, sl, links, los_c in model_links(city, spec, band, planes.grid, tuple(planes.settings.heights[i]
                                                                                 for i in idx), samples):
        hp = idx[h]
        ok = planes.valid[hp][sl] & np.isfinite(s_rt[hp][sl]) & take[sl]
        lg = np.log10(links.d3)[:, ok].astype(np.float32)
        base = links.base_dbm[:, ok]
        parts["lg"].append(lg)
        parts["los"].append(links.los[:, ok])
        parts["base"].append(base.astype(np.float32))
        parts["target"].append(s_rt[hp][sl][ok])
        parts["best"].append(rt_dbm[hp][:, sl].max(axis=0)[ok])
        with np.errstate(invalid="ignore"):
            parts["rt_pl"].append(base.mean(axis=-1) - rt_dbm[hp][:, sl][:, ok])
        parts["lg_mean"].append(lg.mean(axis=-1))
        parts["los_c"].append(los_c[:, ok])
    cat = {k: np.concatenate(v, axis=0 if k in ("target", "best") else 1) for k, v in parts.items()}
    if cat["target"].size == 0:
        raise InvalidInput("no valid ray-traced cell at the fit heights", "fit")
    return _Terms(**cat)


def _sinr(theta: np.ndarray, t: _Terms, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """SINR (dB) and strongest-cell power (dBm) of the fit cells under ``theta``."""
    a_l, n_l, a_n, n_n = (float(v) for v in theta)
    pl_l = a_l + 10.0 * n_l * t.lg
    pl = np.where(t.los, pl_l, np.maximum(pl_l, a_n + 10.0 * n_n * t.lg))
    p = np.exp((t.base - pl) * (_LN10 / 10.0)).mean(axis=-1, dtype=np.float64)
    best = p.max(axis=0)
    return 10.0 * np.log10(best / (p.sum(axis=0) - best + noise)), 10.0 * np.log10(best)


def _start(t: _Terms) -> np.ndarray:
    out = []
    branches = ((BOUNDS[0], BOUNDS[1], t.los_c), (BOUNDS[2], BOUNDS[3], ~t.los_c))
    for (a_lo, a_hi), (n_lo, n_hi), sel in branches:
        ok = sel & np.isfinite(t.rt_pl)
        if ok.sum() < 10:
            out += [40.0, 2.0] if sel is t.los_c else [40.0, 3.0]
            continue
        x = t.lg_mean[ok].astype(np.float64)
        y = t.rt_pl[ok]
        (slope, _), *_ = np.linalg.lstsq(np.stack((x, np.ones_like(x)), axis=1), y, rcond=None)
        n = float(np.clip(slope / 10.0, n_lo, n_hi))
        out += [float(np.clip(np.mean(y - 10.0 * n * x), a_lo, a_hi)), n]  # the intercept for that slope
    return np.array(out)


def calibrated_band(band: BandConfig, theta: np.ndarray) -> BandConfig:
    """``band`` with the ``log_distance`` model and parameters ``theta``."""
    a_l, n_l, a_n, n_n = (round(float(v), 4) for v in theta)
    return BandConfig.model_validate({**band.model_dump(exclude={"pl0_los_db", "pl0_nlos_db"}),
                                      "model": "log_distance", "pl0_los_db": a_l, "n_los": n_l,
                                      "pl0_nlos_db": a_n, "n_nlos": n_n})


def calibrate(city: City, spec: MapSpec, planes: RaytracedPlanes, fit: tuple[float, ...],
              test: tuple[float, ...], samples: int = 3) -> dict[str, Any]:
    """Fit the band of ``planes`` on heights ``fit`` and check it on ``test`` (module docstring).

    Returns ``{"band": calibrated BandConfig, "spec": the calibrated MapSpec, "start", "theta",
    "objective_db", "evaluations", "converged", "message", "at_bounds" (parameters the fit left on a
    bound), "fit_rows", "test_rows", "test_rows_before"}`` (rows as
    :func:`covpath.raytrace.compare.metrics`, under the calibrated and the map's own model)."""
    have = planes.settings.heights
    if set(fit) & set(test):
        raise InvalidInput(f"heights {sorted(set(fit) & set(test))} are in both the fit and the test", "test")
    for name, hs in (("fit", fit), ("test", test)):
        missing = [h for h in hs if h not in have]
        if not hs or missing:
            raise InvalidInput(f"heights {missing or hs} have no ray-traced plane; the planes are at "
                               f"{list(have)}",
                               name)
    band = spec.band(planes.band.id)
    t = _terms(city, spec, planes, fit, samples)
    noise = noise_mw(band)
    start = _start(t)

    def objective(theta: np.ndarray) -> float:
        sinr, best = _sinr(theta, t, noise)
        return float(np.mean(np.abs(sinr - t.target)) + np.mean(np.abs(best - t.best)))

    res = minimize(objective, start, method="Nelder-Mead", bounds=BOUNDS,
                   options={"xatol": 1e-3, "fatol": 1e-4, "maxfev": 1000})
    names = ("pl0_los_db", "n_los", "pl0_nlos_db", "n_nlos")
    at_bounds = [n for n, v, (lo, hi) in zip(names, res.x, BOUNDS, strict=True)
                 if min(v - lo, hi - v) < 1e-3 * (hi - lo)]
    cal = calibrated_band(band, res.x)
    cal_spec = spec.model_copy(update={"bands": tuple(cal if b.id == band.id else b for b in spec.bands)})
    cal_spec = MapSpec.model_validate(cal_spec.model_dump())
    both = tuple(sorted(set(fit) | set(test)))
    pm_cal, lm = model_powers_dbm(city, cal_spec, cal, planes.grid, both, samples)
    pm_own, lm_test = model_powers_dbm(city, spec, band, planes.grid, test, samples)  # held-out only
    sub = _subset(planes, both)
    return {
        "band": cal, "spec": cal_spec, "start": [float(v) for v in start], "theta": [float(v) for v in res.x],
        "objective_db": float(res.fun), "evaluations": int(res.nfev), "converged": bool(res.success),
        "message": str(res.message), "at_bounds": at_bounds,
        "fit_rows": metrics(sub, pm_cal, lm, cal, fit), "test_rows": metrics(sub, pm_cal, lm, cal, test),
        "test_rows_before": metrics(_subset(planes, test), pm_own, lm_test, band),
    }


def _subset(planes: RaytracedPlanes, heights: tuple[float, ...]) -> RaytracedPlanes:
    idx = [planes.settings.heights.index(h) for h in heights]
    return RaytracedPlanes(
        band=planes.band, settings=planes.settings.model_copy(update={"heights": heights}), grid=planes.grid,
        cell_ids=planes.cell_ids, tx_dbm=planes.tx_dbm, path_gain=planes.path_gain[idx], los=planes.los[idx],
        valid=planes.valid[idx], info=planes.info)
