"""Figures (matplotlib, Agg backend): the city, coverage slices, profiles and evaluation plots."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from covpath.city import City  # noqa: E402
from covpath.metrics import OUTAGE_DB  # noqa: E402
from covpath.tiles import SINR_RANGE_DB  # noqa: E402

if TYPE_CHECKING:
    from covpath.coverage import CoverageMap


def city_figure(city: City, out: str | Path) -> Path:
    """PNG of the city's heights above ground, its evaluation area and its sites (with sector azimuths)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    h = city.dsm - city.ground
    fig, ax = plt.subplots(figsize=(7.5, 7))
    im = ax.imshow(h, cmap="magma", vmin=0, vmax=max(30.0, float(np.percentile(h, 99.5))), origin="upper")
    fig.colorbar(im, ax=ax, shrink=0.8, label="height above ground (m)")
    a = city.meta.area
    ax.add_patch(
        plt.Rectangle((a.col0 - 0.5, a.row0 - 0.5), a.col1 - a.col0, a.row1 - a.row0, fill=False, ec="white",
                      lw=1.5, ls="--")
    )
    sg = city.site_grid()
    for (c, r, _z), site in zip(sg, city.meta.sites, strict=True):
        ax.plot(c, r, "o", ms=7, mfc="#19d3f3", mec="black")
        for sec in site.sectors:
            az = np.radians(sec.azimuth_deg)
            ax.plot([c, c + 45 * np.sin(az)], [r, r - 45 * np.cos(az)], color="#19d3f3", lw=1.2)
        ax.annotate(site.id, (c, r), xytext=(4, 4), textcoords="offset points", color="white", fontsize=7)
    ax.set_title(f"{city.meta.name}: {h.shape[1]} x {h.shape[0]} m, {len(city.meta.sites)} sites")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# -- planning and evaluation ------------------------------------------------------------------------------
_PLANNER_COLOURS = {
    "Straight path": "#d62728",
    "22 m AGL": "#ff7f0e",
    "CAA*": "#2ca02c",
    "CAA* (allow_backward)": "#17becf",
    "OCH": "#9467bd",
}


def _colour(label: str, k: int) -> str:
    return _PLANNER_COLOURS.get(label, f"C{k % 10}")


def profile_figure(
    profile,  # noqa: ANN001 - covpath.profile.Profile
    paths: dict[str, tuple[np.ndarray, np.ndarray, str]],
    out: str | Path,
    title: str = "",
) -> Path:
    """The paper's Fig. 2: a path profile, buildings and terrain dark, the sky coloured by SINR.

    ``paths``: label -> (distance along the line (m), altitude (m), legend text with its metrics).
    The infeasible air (guard zone, minimum height, above the ceiling) is shaded.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n = profile.n
    dist = np.arange(n) * profile.step
    z = profile.z.astype(np.float64)
    sinr = np.asarray(profile.sinr, dtype=np.float32).T  # (nz, n)
    solid = z[:, None] < profile.surface[None, :]
    infeasible = ~profile.feasible().T & ~solid
    fin = sinr[np.isfinite(sinr) & ~solid]
    vmin, vmax = (float(np.percentile(fin, 1)), float(np.percentile(fin, 99))) if fin.size else (-10.0, 20.0)
    fig, ax = plt.subplots(figsize=(11, 4.8))
    extent = (dist[0] - profile.step / 2, dist[-1] + profile.step / 2, z[0] - 0.5, z[-1] + 0.5)
    im = ax.imshow(np.where(solid, np.nan, sinr), origin="lower", aspect="auto", extent=extent,
                   cmap="viridis", vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.imshow(np.where(solid, 1.0, np.nan), origin="lower", aspect="auto", extent=extent,
              cmap="Greys", vmin=0.0, vmax=1.3, interpolation="nearest")
    ax.imshow(np.where(infeasible, 1.0, np.nan), origin="lower", aspect="auto", extent=extent,
              cmap="Greys", vmin=0.0, vmax=1.0, alpha=0.35, interpolation="nearest")
    for k, (label, (d, alt, text)) in enumerate(paths.items()):
        wander = "backward" in label  # drawn thin and under the others: it doubles back
        ax.plot(d, alt, color=_colour(label, k), lw=0.8 if wander else 1.6, alpha=0.8 if wander else 1.0,
                zorder=2 if wander else 3, label=text)
    fig.colorbar(im, ax=ax, pad=0.01, label="SINR (dB)")
    ax.set_xlabel("distance along start -> goal (m)")
    ax.set_ylabel("altitude (m)")
    top = float(min(z[-1], np.max(profile.ceiling) + 5))
    ax.set_ylim(z[0] - 0.5, top)
    ax.set_title(title or "path profile")
    if paths:
        ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def sinr_cdf_figure(edges: np.ndarray, hists: dict[str, np.ndarray], title: str, out: str | Path) -> Path:
    """CDF of the SINR of every node, one curve per planner, from histograms over ``edges`` (dB)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lo, hi = np.inf, -np.inf
    for k, (label, h) in enumerate(hists.items()):
        c = np.cumsum(h).astype(np.float64)
        if c[-1] <= 0:
            continue
        c /= c[-1]
        ax.plot(edges[1:], c, color=_colour(label, k), label=label, lw=1.5)
        lo = min(lo, edges[1:][np.searchsorted(c, 0.001)])
        hi = max(hi, edges[1:][min(np.searchsorted(c, 0.999), c.shape[0] - 1)])
    if np.isfinite(lo):
        ax.set_xlim(lo, hi)
    ax.axvline(OUTAGE_DB, color="grey", ls=":", lw=1)
    ax.set_xlabel("SINR (dB)")
    ax.set_ylabel("CDF")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def bars_figure(
    values: dict[str, dict[str, float | None]],
    ylabel: str,
    title: str,
    out: str | Path,
    reference: float | None = None,
) -> Path:
    """Grouped bars: one group per band, one bar per planner (``values[planner][band]``), labelled."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    planners = list(values)
    bands = list(next(iter(values.values()))) if values else []
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    w = 0.8 / max(len(planners), 1)
    x = np.arange(len(bands))
    for k, p in enumerate(planners):
        v = np.array([np.nan if values[p][b] is None else values[p][b] for b in bands], dtype=np.float64)
        bars = ax.bar(x + (k - (len(planners) - 1) / 2) * w, v, w, color=_colour(p, k), label=p)
        ax.bar_label(bars, labels=["" if not np.isfinite(t) else f"{t:.2f}" for t in v], fontsize=6,
                     padding=1)
    if reference is not None:
        ax.axhline(reference, color="grey", ls=":", lw=1)
    ax.set_xticks(x, bands)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_ylim(0.0, ax.get_ylim()[1] * 1.08)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=min(len(planners), 5),
              frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def outage_length_cdf_figure(runs: dict[str, dict[str, np.ndarray]], out: str | Path) -> Path:
    """CDFs of outage lengths (m): one panel per band (``runs[band][planner]``), one curve per planner."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, max(len(runs), 1), figsize=(4.2 * max(len(runs), 1), 3.8), squeeze=False)
    for ax, (band, per) in zip(axes[0], runs.items(), strict=False):
        for k, (label, r) in enumerate(per.items()):
            if r.size == 0:
                continue
            s = np.sort(r)
            ax.step(s, np.arange(1, s.size + 1) / s.size, where="post", color=_colour(label, k),
                    label=f"{label} ({s.size})", lw=1.4)
        ax.set_xscale("log")
        ax.set_xlabel("outage length (m)")
        ax.set_title(band)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
        else:
            ax.text(0.5, 0.5, "no outages", transform=ax.transAxes, ha="center")
    axes[0][0].set_ylabel("CDF")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


SLICE_RANGE_DB = SINR_RANGE_DB
"""Colour range (dB) of slice images: the web tiles' (:data:`covpath.tiles.SINR_RANGE_DB`)."""


def slice_png(cmap: CoverageMap, band: str, agl: float) -> bytes:
    """The SINR of ``band`` at ``agl`` m above ground over the map's area, as PNG bytes."""
    values = cmap.horizontal_slice(band, agl).astype(np.float32)
    a = cmap.area
    x0, y0 = cmap.city.grid_to_xy(a.col0 - 0.5, a.row1 - 0.5)
    x1, y1 = cmap.city.grid_to_xy(a.col1 - 0.5, a.row0 - 0.5)
    fig, ax = plt.subplots(figsize=(7.2, 6.2))
    cm = plt.get_cmap("viridis").copy()
    cm.set_bad("#9e9e9e")
    lo, hi = SLICE_RANGE_DB
    im = ax.imshow(np.ma.masked_invalid(values), cmap=cm, vmin=lo, vmax=hi, origin="upper",
                   extent=(float(x0), float(x1), float(y0), float(y1)), interpolation="nearest")
    bar = fig.colorbar(im, ax=ax, shrink=0.85, extend="both")
    bar.set_label("SINR (dB)")
    bar.ax.axhline(OUTAGE_DB, color="red", lw=1.5)
    bar.ax.text(1.6, OUTAGE_DB, "outage", color="red", va="center", fontsize=7,
                transform=bar.ax.get_yaxis_transform())
    finite = values[np.isfinite(values)]
    share = float((finite <= OUTAGE_DB).mean()) if finite.size else float("nan")
    ax.set_title(f"{cmap.city.meta.name} {band}, {agl:g} m AGL (outage {100 * share:.1f} %; grey: obstacles)",
                 fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.ticklabel_format(useOffset=False, style="plain")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def pareto_figure(
    curves: dict[str, list[tuple[float, float, float, float]]],
    points: dict[str, tuple[float, float]],
    point_sinr: dict[str, float],
    title: str,
    out: str | Path,
) -> Path:
    """Two panels against normalised path length: mean SINR and outage probability (%).

    ``curves[planner]``: ``(w, length_normalised, mean_sinr_db, outage_probability)`` per swept weight
    (a line with the weights labelled); ``points[planner]``: ``(length_normalised, outage_probability)``
    of the paper's planners (markers), with their mean SINR in ``point_sinr``.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2))
    for k, (name, pts) in enumerate(curves.items()):
        pts = sorted(pts)
        ln = [p[1] for p in pts]
        for ax, vals in ((axes[0], [p[2] for p in pts]), (axes[1], [100 * p[3] for p in pts])):
            ax.plot(ln, vals, "-o", ms=3, color=_colour(name, k), label=name)
            for p, x, y in zip(pts, ln, vals, strict=True):
                ax.annotate(f"w={p[0]:g}", (x, y), fontsize=6, textcoords="offset points", xytext=(3, 3))
    for k, (name, (ln, op)) in enumerate(points.items()):
        c = _colour(name, k + len(curves))
        axes[0].plot([ln], [point_sinr[name]], "s", color=c, label=name)
        axes[1].plot([ln], [100 * op], "s", color=c, label=name)
    axes[0].set_ylabel("mean SINR (dB)")
    axes[1].set_ylabel("outage probability (%)")
    for ax in axes:
        ax.set_xlabel("normalised path length (mean / mean straight)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
