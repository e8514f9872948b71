"""CSV: one row per node of the path, for spreadsheets and analysis.

Columns: ``node``, ``distance_m`` (along the path), ``lon``, ``lat`` (WGS 84; ``x``, ``y`` in the map's
CRS for a map without CRS), ``alt_amsl_m`` (the map's vertical datum, named in a ``#`` comment line
before the header), ``alt_agl_m``, ``sinr_db``, ``serving_cell``, ``outage`` (1 where SINR <=
-6 dB) and ``waypoint`` (1 for the mission's simplified waypoints).
"""

from __future__ import annotations

import csv
import io

import numpy as np

from covpath.formats._base import Format
from covpath.metrics import OUTAGE_DB
from covpath.path import PlannedPath


def render(path: PlannedPath) -> bytes:
    """The CSV text (UTF-8), a ``#`` comment line first that names the datums."""
    a, b = path.lonlat_or_xy()
    ll = path.lon is not None
    names = ("lon", "lat") if ll else ("x", "y")
    d = path.distance_m
    wp = np.zeros(path.n_nodes, bool)
    if path.mission_error is None:  # a path with no mission within max_items has no waypoints to mark
        wp[path.mission_nodes()] = True
    out = io.StringIO()
    hor = "WGS 84 (EPSG:4326)" if ll else "the map's local grid"
    out.write(f"# covpath {path.planner} path, band {path.band}, map {path.map_id}; positions {hor}; "
              f"alt_amsl_m: {path.vertical_datum}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["node", "distance_m", *names, "alt_amsl_m", "alt_agl_m", "sinr_db", "serving_cell", "outage",
                "waypoint"])
    fmt = "{:.7f}" if ll else "{:.2f}"
    for i, cell in enumerate(path.serving_cell):
        s = float(path.sinr_db[i])
        w.writerow([i, f"{d[i]:.1f}", fmt.format(a[i]), fmt.format(b[i]), f"{path.amsl[i]:.2f}",
                    f"{path.agl[i]:.2f}", f"{s:.2f}", cell, int(s <= OUTAGE_DB), int(wp[i])])
    return out.getvalue().encode()


FORMAT = Format("csv", "text/csv", ".csv", "CSV of the nodes", render)
"""The registration of CSV (:data:`covpath.formats.FORMATS`)."""
