"""KML 2.2 (simplekml) for Google Earth and GIS tools: the path coloured by SINR, outage legs marked.

- Folder ``path``: the path at full resolution (every node), cut into runs of consecutive nodes of the
  same 5 dB SINR class, each a LineString (``altitudeMode`` absolute: the map's vertical datum) in the
  viridis colour of its class over -10..30 dB; runs in outage (SINR <= -6 dB) are red, wider, and named
  ``outage``.
- Folder ``waypoints``: the mission's simplified waypoints as points with ``ExtendedData`` per node:
  ``node``, ``distance_m``, ``alt_amsl_m``, ``alt_agl_m``, ``sinr_db``, ``serving_cell``.
- The document's description states the band, the planner, the datum and the metrics.

A map without CRS gives :class:`~covpath.errors.InvalidInput` (field ``format``).
"""

from __future__ import annotations

import numpy as np
import simplekml

from covpath.formats._base import Format
from covpath.metrics import OUTAGE_DB
from covpath.path import PlannedPath

CLASS_DB = 5.0
"""Width of the SINR classes the path is coloured by."""
_VIRIDIS = ((68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37))
_OUTAGE = simplekml.Color.rgb(220, 20, 20)
_OUT_CLASS = -(10**6)


def _colour(db: float) -> str:
    t = min(max((db + 10.0) / 40.0, 0.0), 1.0) * (len(_VIRIDIS) - 1)
    i = min(int(t), len(_VIRIDIS) - 2)
    f = t - i
    r, g, b = (round(a + f * (c - a)) for a, c in zip(_VIRIDIS[i], _VIRIDIS[i + 1], strict=True))
    return simplekml.Color.rgb(r, g, b)


def document(path: PlannedPath) -> simplekml.Kml:
    """The KML document (a simplekml object)."""
    lon, lat = path.require_lonlat("KML")
    m = path.metrics
    mol = "-" if m["mean_outage_length_m"] is None else f"{m['mean_outage_length_m']:.1f} m"
    name = f"covpath {path.planner} {path.band} ({path.map_id})"
    kml = simplekml.Kml(name=name)
    kml.document.description = (
        f"band {path.band}, planner {path.planner}: mean SINR {m['mean_sinr_db']:.2f} dB, outage "
        f"{100 * m['outage_probability']:.2f} %, mean outage length {mol}, "
        f"length {m['length_m']:.1f} m, {m['handovers']} handovers; altitudes: {path.vertical_datum}")
    sinr = path.sinr_db.astype(float)
    out = sinr <= OUTAGE_DB
    cls = np.where(out, _OUT_CLASS, np.floor(sinr / CLASS_DB)).astype(int)
    cut = np.flatnonzero(cls[1:] != cls[:-1]) + 1
    runs = np.split(np.arange(path.n_nodes), cut)
    folder = kml.newfolder(name="path")
    for k, run in enumerate(runs):
        idx = run if k + 1 == len(runs) else np.append(run, runs[k + 1][0])  # joined to the next run
        ls = folder.newlinestring(coords=[(float(lon[i]), float(lat[i]), float(path.amsl[i])) for i in idx])
        ls.altitudemode = simplekml.AltitudeMode.absolute
        if cls[run[0]] == _OUT_CLASS:
            ls.name = "outage"
            ls.style.linestyle.color, ls.style.linestyle.width = _OUTAGE, 6
        else:
            lo = cls[run[0]] * CLASS_DB
            ls.name = f"SINR {lo:g} to {lo + CLASS_DB:g} dB"
            ls.style.linestyle.color, ls.style.linestyle.width = _colour(float(sinr[run].mean())), 4
    d = path.distance_m
    cells = path.serving_cell
    wps = kml.newfolder(name="waypoints")
    for n, i in enumerate(path.mission_nodes() if path.mission_error is None else ()):
        i = int(i)
        p = wps.newpoint(name=f"WP{n}", coords=[(float(lon[i]), float(lat[i]), float(path.amsl[i]))])
        p.altitudemode = simplekml.AltitudeMode.absolute
        for key, val in (("node", i), ("distance_m", f"{d[i]:.1f}"), ("alt_amsl_m", f"{path.amsl[i]:.2f}"),
                         ("alt_agl_m", f"{path.agl[i]:.2f}"), ("sinr_db", f"{sinr[i]:.2f}"),
                         ("serving_cell", cells[i])):
            p.extendeddata.newdata(name=key, value=str(val))
    return kml


def render(path: PlannedPath) -> bytes:
    """The document as UTF-8."""
    return document(path).kml().encode()


FORMAT = Format("kml", "application/vnd.google-earth.kml+xml", ".kml", "KML (Google Earth)", render)
"""The registration of KML (:data:`covpath.formats.FORMATS`)."""
