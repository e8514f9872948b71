"""GPX 1.1 (gpxpy): the mission as a route, for moving-map apps and flight logs.

One ``rte`` through the mission's simplified waypoints (``rtept`` with ``ele``: metres in the map's
vertical datum, and the SINR and serving cell in its description), and ``wpt`` marks for the start and the
goal. The metadata description names the datum, the band, the planner and the metrics. A map without CRS
gives :class:`~covpath.errors.InvalidInput` (field ``format``).
"""

from __future__ import annotations

import gpxpy.gpx

from covpath.formats._base import Format
from covpath.path import PlannedPath


def document(path: PlannedPath) -> gpxpy.gpx.GPX:
    """The GPX object."""
    lon, lat = path.require_lonlat("GPX")
    m = path.metrics
    g = gpxpy.gpx.GPX()
    g.creator = "covpath"
    g.name = f"covpath {path.planner} {path.band} ({path.map_id})"
    g.description = (f"elevations: {path.vertical_datum}; band {path.band}, planner {path.planner}: "
                     f"mean SINR {m['mean_sinr_db']:.2f} dB, outage {100 * m['outage_probability']:.2f} %, "
                     f"length {m['length_m']:.1f} m")
    cells = path.serving_cell
    rte = gpxpy.gpx.GPXRoute(name=g.name)
    for n, i in enumerate(path.mission_nodes()):
        i = int(i)
        rte.points.append(gpxpy.gpx.GPXRoutePoint(
            round(float(lat[i]), 8), round(float(lon[i]), 8), elevation=round(float(path.amsl[i]), 2),
            name=f"WP{n}", description=f"{path.agl[i]:.1f} m above ground, SINR {path.sinr_db[i]:.2f} dB, "
                                       f"cell {cells[i]}"))
    g.routes.append(rte)
    for i, name in ((0, "start"), (path.n_nodes - 1, "goal")):
        g.waypoints.append(gpxpy.gpx.GPXWaypoint(round(float(lat[i]), 8), round(float(lon[i]), 8),
                                                 elevation=round(float(path.amsl[i]), 2), name=name))
    return g


def render(path: PlannedPath) -> bytes:
    """The GPX 1.1 XML (UTF-8)."""
    return document(path).to_xml(version="1.1").encode()


FORMAT = Format("gpx", "application/gpx+xml", ".gpx", "GPX route", render)
"""The registration of GPX (:data:`covpath.formats.FORMATS`)."""
