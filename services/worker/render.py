"""PNG of a horizontal SINR slice with a colour bar (the ``/slice.png`` endpoint).

Presentation only: the values come from :meth:`covpath.store.CoverageMap.horizontal_slice`. (This
belongs next to :func:`covpath.plots.city_figure`; it lives here until the core offers it.)
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from covpath.store import OUTAGE_DB, CoverageMap  # noqa: E402

VMIN_DB, VMAX_DB = -10.0, 30.0


def slice_png(cmap: CoverageMap, band: str, agl: float) -> bytes:
    """The SINR of ``band`` at ``agl`` m above ground over the map's area, as PNG bytes."""
    values = cmap.horizontal_slice(band, agl).astype(np.float32)
    a = cmap.area
    x0, y0 = cmap.city.grid_to_xy(a.col0 - 0.5, a.row1 - 0.5)
    x1, y1 = cmap.city.grid_to_xy(a.col1 - 0.5, a.row0 - 0.5)
    fig, ax = plt.subplots(figsize=(7.2, 6.2))
    cm = plt.get_cmap("viridis").copy()
    cm.set_bad("#9e9e9e")
    im = ax.imshow(np.ma.masked_invalid(values), cmap=cm, vmin=VMIN_DB, vmax=VMAX_DB, origin="upper",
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
