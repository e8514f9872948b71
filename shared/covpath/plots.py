"""Figures (matplotlib, Agg backend): the city, coverage slices, profiles and evaluation plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from covpath.city import City  # noqa: E402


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
