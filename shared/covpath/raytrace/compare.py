"""covpath's model against ray-traced planes, on the same cells (docs/raytrace.md).

Per plane height, over the valid cells (:mod:`covpath.raytrace.planes`) that some ray reached (those no
ray reached are counted apart: their ray-traced SINR is undefined), differences are ray tracer minus
covpath (``None`` where nothing is left to compare):

* strongest-cell power: ``max_k P_k`` (dBm), median and standard deviation of the difference;
* SINR: median, standard deviation and median absolute value of the difference;
* outage share (SINR <= -6 dB, docs/design.md 2.7) of each side, in %;
* serving cell: share of cells where both pick the same cell, in %;
* LoS: share of (cell, valid plane cell) pairs where the mesh's exact line of sight at the cell centre agrees
  with covpath's horizon LoS (the DSM at 1 m), in %;
* per-link path loss, LoS and NLoS links (covpath's state) that some ray reached: median difference of
  the received power, in dB.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from covpath.bands import BandConfig
from covpath.city import City
from covpath.metrics import OUTAGE_DB
from covpath.raytrace.planes import RaytracedPlanes, model_powers_dbm
from covpath.volume import MapSpec, sinr_of

COLUMNS = (
    ("height_m", "height (m AGL)", "{:g}"),
    ("cells", "cells compared", "{:d}"),
    ("unreached_cells", "cells no ray reached", "{:d}"),
    ("power_median_db", "strongest-cell power, median diff (dB)", "{:+.2f}"),
    ("power_std_db", "std (dB)", "{:.2f}"),
    ("sinr_median_db", "SINR, median diff (dB)", "{:+.2f}"),
    ("sinr_std_db", "std (dB)", "{:.2f}"),
    ("sinr_median_abs_db", "median abs diff (dB)", "{:.2f}"),
    ("outage_rt_pct", "outage, ray tracer (%)", "{:.2f}"),
    ("outage_model_pct", "outage, covpath (%)", "{:.2f}"),
    ("same_serving_pct", "same serving cell (%)", "{:.1f}"),
    ("los_agree_pct", "LoS agreement (%)", "{:.2f}"),
    ("los_link_median_db", "LoS links, median diff (dB)", "{:+.2f}"),
    ("nlos_link_median_db", "NLoS links, median diff (dB)", "{:+.2f}"),
)
"""The comparison table's columns: key, header, format."""


def _median(x: np.ndarray) -> float | None:
    return float(np.median(x)) if x.size else None


def _std(x: np.ndarray) -> float | None:
    return float(np.std(x)) if x.size else None


def metrics(planes: RaytracedPlanes, model_dbm: np.ndarray, model_los: np.ndarray, band: BandConfig,
            heights: tuple[float, ...] | None = None) -> list[dict[str, Any]]:
    """One row per plane height (or per height in ``heights``): see the module docstring.

    ``model_dbm``, ``model_los``: covpath's ``(H, K, ny, nx)`` per-cell powers and centre LoS on the
    same planes (:func:`~covpath.raytrace.planes.model_powers_dbm`) under the band config ``band``."""
    rt_dbm = planes.power_dbm()
    s_rt, v_rt = sinr_of(rt_dbm, planes.band, axis=1)
    s_m, v_m = sinr_of(model_dbm, band, axis=1)
    rows = []
    for h, hh in enumerate(planes.settings.heights):
        if heights is not None and hh not in heights:
            continue
        valid = planes.valid[h]
        ok = valid & np.isfinite(rt_dbm[h].max(axis=0))  # some ray reached the cell
        dp = (rt_dbm[h].max(axis=0) - model_dbm[h].max(axis=0))[ok]
        ds = (s_rt[h] - s_m[h])[ok]
        link_ok = ok[None] & np.isfinite(rt_dbm[h])
        dl = rt_dbm[h] - model_dbm[h]
        rows.append({
            "height_m": float(hh), "cells": int(ok.sum()), "unreached_cells": int((valid & ~ok).sum()),
            "power_median_db": _median(dp), "power_std_db": _std(dp),
            "sinr_median_db": _median(ds), "sinr_std_db": _std(ds), "sinr_median_abs_db": _median(np.abs(ds)),
            "outage_rt_pct": 100.0 * float(np.mean(s_rt[h][ok] <= OUTAGE_DB)) if ok.any() else None,
            "outage_model_pct": 100.0 * float(np.mean(s_m[h][ok] <= OUTAGE_DB)) if ok.any() else None,
            "same_serving_pct": 100.0 * float(np.mean(v_rt[h][ok] == v_m[h][ok])) if ok.any() else None,
            "los_agree_pct": 100.0 * float(np.mean((planes.los[h] == model_los[h])[:, valid])),
            "los_link_median_db": _median(dl[link_ok & model_los[h]]),
            "nlos_link_median_db": _median(dl[link_ok & ~model_los[h]]),
        })
    return rows


def compare(city: City, spec: MapSpec, planes: RaytracedPlanes, samples: int = 3) -> dict[str, Any]:
    """covpath under the map's model of ``planes.band`` against the planes: ``{"rows": metrics, "sinr_rt",
    "sinr_model", "valid"}`` (the last three ``(H, ny, nx)``, for figures)."""
    band = spec.band(planes.band.id)
    pm, lm = model_powers_dbm(city, spec, band, planes.grid, planes.settings.heights, samples)
    s_m, _ = sinr_of(pm, band, axis=1)
    s_rt, _ = planes.sinr()
    return {"rows": metrics(planes, pm, lm, band), "sinr_rt": s_rt, "sinr_model": s_m, "valid": planes.valid,
            "model": band.model}


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table, one column per height (the issue's layout)."""
    out = ["| | " + " | ".join(f"{r['height_m']:g} m" for r in rows) + " |",
           "|---|" + "---|" * len(rows)]
    for key, head, fmt in COLUMNS[1:]:
        cells = ("-" if r[key] is None else fmt.format(r[key]) for r in rows)
        out.append(f"| {head} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def figure(result: dict[str, Any], path: str, title: str) -> None:
    """SINR difference maps (ray tracer minus covpath) and both SINR CDFs per height (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    n = len(rows)
    fig, ax = plt.subplots(2, n, figsize=(4.2 * n, 7.6), squeeze=False)
    for h, r in enumerate(rows):
        ok = result["valid"][h]
        d = np.where(ok, result["sinr_rt"][h] - result["sinr_model"][h], np.nan)
        im = ax[0, h].imshow(d, cmap="RdBu_r", vmin=-6, vmax=6, interpolation="nearest")
        ax[0, h].set_title(f"{r['height_m']:g} m: SINR ray tracer - covpath", fontsize=9)
        ax[0, h].set_xticks([])
        ax[0, h].set_yticks([])
        fig.colorbar(im, ax=ax[0, h], shrink=0.8, label="dB")
        for key, label in (("sinr_rt", "ray tracer"), ("sinr_model", f"covpath ({result['model']})")):
            v = np.sort(result[key][h][ok])
            ax[1, h].plot(v, np.arange(1, v.size + 1) / v.size, label=label)
        ax[1, h].axvline(OUTAGE_DB, color="k", lw=0.8, ls=":")
        ax[1, h].set_xlim(-15, 40)
        ax[1, h].set_xlabel("SINR (dB)")
        ax[1, h].set_ylabel("CDF")
        ax[1, h].legend(fontsize=8)
        ax[1, h].grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
