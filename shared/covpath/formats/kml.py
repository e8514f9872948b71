"""KML 2.2: the path as one Placemark LineString through its waypoints, ``altitudeMode`` absolute (AMSL).

The description states the band, the planner and the metrics (mean SINR, outage probability and mean
outage length, length, handovers). A map without CRS gives :class:`~covpath.errors.InvalidInput`.
"""

from __future__ import annotations

from xml.sax.saxutils import escape

from covpath.formats._base import Format
from covpath.path import PlannedPath


def document(path: PlannedPath) -> str:
    """The KML document (text)."""
    lon, lat = path.require_lonlat("KML")
    w = path.waypoints()
    coords = " ".join(f"{float(lon[i]):.8f},{float(lat[i]):.8f},{float(path.amsl[i]):.2f}" for i in w)
    m = path.metrics
    mol = m["mean_outage_length_m"]
    desc = (
        f"band {path.band}, planner {path.planner}: mean SINR {m['mean_sinr_db']:.2f} dB, outage "
        f"{100 * m['outage_probability']:.2f} %, mean outage length "
        f"{'-' if mol is None else f'{mol:.1f} m'}, length {m['length_m']:.1f} m, "
        f"{m['handovers']} handovers"
    )
    name = escape(f"covpath {path.planner} {path.band} ({path.map_id})")
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2">\n'
        f"<Document><name>{name}</name>\n"
        f"<Placemark><name>{name}</name><description>{escape(desc)}</description>\n"
        "<LineString><extrude>0</extrude><tessellate>0</tessellate>"
        "<altitudeMode>absolute</altitudeMode>\n"
        f"<coordinates>{coords}</coordinates>\n"
        "</LineString></Placemark>\n</Document>\n</kml>\n"
    )


def render(path: PlannedPath) -> bytes:
    """The document as UTF-8."""
    return document(path).encode()


FORMAT = Format("kml", "application/vnd.google-earth.kml+xml", ".kml", "KML (Google Earth)", render)
"""The registration of KML (:data:`covpath.formats.FORMATS`)."""
