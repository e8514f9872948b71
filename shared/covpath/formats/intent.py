"""ASTM F3548-21 (U-space / UTM) operational intent: the path as 4D volumes a USS can file.

The document is the USS interface's ``OperationalIntentDetails`` (InterUSS ``uas_standards``
``astm.f3548.v21.api``): ``volumes`` (a list of ``Volume4D``), empty ``off_nominal_volumes`` and
``priority`` 0. The flight, from the request's ``mission`` options:

- take-off at ``departure``: a vertical climb at the start at :data:`CLIMB_MPS` to the first node; then
  the mission's simplified waypoints (:meth:`PlannedPath.mission_nodes`) at ``speed_mps`` along the 3D
  legs; a vertical descent at the goal (the mission must end by landing: ``end`` ``rtl`` or ``hover``
  is a 422, since what follows the goal is not planned);
- node times ``t_k = departure + (climb + 3D distance along the legs to node k) / speed``;
- the flight (legs cut at least every ``volume_s / 2`` seconds) cut into consecutive pieces of at most
  ``volume_s`` seconds; each piece is one ``Volume4D``:
  ``outline_polygon`` the piece's track buffered by ``lateral_buffer_m`` (round ends, in the map's CRS
  metres, then WGS 84), ``altitude_lower``/``altitude_upper`` its lowest and highest altitude minus/plus
  ``vertical_buffer_m`` (``reference: W84``, ``units: M``), ``time_start``/``time_end`` its first and
  last time minus/plus ``time_buffer_s`` (RFC 3339, UTC). Consecutive volumes share their boundary node,
  so the whole flight, take-off and landing included, lies inside the union at every moment.

Altitudes are heights above the WGS 84 ellipsoid: the map's AMSL plus the EGM96 undulation
(:mod:`covpath.geoid`, with its stated approximation of the city's vertical datum by EGM96; choose
``vertical_buffer_m`` above that datum's offset). Without the EGM96 grid, or without ``departure``, or for
a map without CRS, :class:`~covpath.errors.InvalidInput` (field ``format`` or ``mission.departure``).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
from shapely.geometry import LineString, Point

from covpath import geoid
from covpath.crs import to_lonlat
from covpath.errors import InvalidInput
from covpath.formats._base import Format
from covpath.path import PlannedPath

CLIMB_MPS = 3.0
"""Vertical speed of the take-off and the landing, m/s."""


def _rfc3339(t: datetime) -> dict[str, str]:
    u = t.astimezone(UTC)
    return {"value": u.strftime("%Y-%m-%dT%H:%M:%S.") + f"{u.microsecond // 1000:03d}Z", "format": "RFC3339"}


def timeline(path: PlannedPath) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The flown points and their times: ``(x, y, h_ellipsoidal, seconds after departure, node)`` for the
    take-off foot, every mission node and, when landing, the landing foot (``node`` -1 for those)."""
    opts = path.request.mission
    nodes = path.mission_nodes()
    lon, lat = path.require_lonlat("an operational intent")
    if geoid.available() is None:
        raise InvalidInput("an operational intent needs heights above the WGS 84 ellipsoid: install the "
                           "EGM96 grid (Debian proj-data, egm96_15.gtx) or set COVPATH_GEOID_DIR", "format")
    h = geoid.ellipsoidal(lon, lat, path.amsl)
    ground0 = float(path.amsl[0] - path.agl[0])
    ground1 = float(path.amsl[-1] - path.agl[-1])
    n0 = float(geoid.undulation(lon[0], lat[0]))
    n1 = float(geoid.undulation(lon[-1], lat[-1]))
    xs = [path.x[0], *path.x[nodes]]
    ys = [path.y[0], *path.y[nodes]]
    hs = [ground0 + n0, *h[nodes]]
    idx = [-1, *nodes]
    t = [0.0, float(path.agl[0]) / CLIMB_MPS]
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        d = float(np.sqrt((path.x[b] - path.x[a]) ** 2 + (path.y[b] - path.y[a]) ** 2
                          + (path.amsl[b] - path.amsl[a]) ** 2))
        t.append(t[-1] + d / opts.speed_mps)
    if opts.end == "land":
        xs.append(path.x[-1])
        ys.append(path.y[-1])
        hs.append(ground1 + n1)
        idx.append(-1)
        t.append(t[-1] + float(path.agl[-1]) / CLIMB_MPS)
    return (np.asarray(xs, float), np.asarray(ys, float), np.asarray(hs, float), np.asarray(t, float),
            np.asarray(idx, np.int64))


def details(path: PlannedPath) -> dict[str, Any]:
    """The ``OperationalIntentDetails`` document (a dict; see the module docstring)."""
    opts = path.request.mission
    if opts.departure is None:
        raise InvalidInput("an operational intent needs the take-off time: give mission.departure "
                           "(RFC 3339 with a time zone)", "mission.departure")
    if opts.end != "land":
        raise InvalidInput(f"an operational intent covers a flight that lands at the goal; with end "
                           f"{opts.end!r} what follows the goal is not planned: use end 'land'",
                           "mission.end")
    x, y, h, t, _ = timeline(path)
    # cut long legs so that no volume covers more than volume_s of flight
    step = opts.volume_s / 2.0
    fine = np.concatenate([[0.0], np.cumsum(np.maximum(1, np.ceil(np.diff(t) / step)))]).astype(int)
    u = np.interp(np.arange(fine[-1] + 1), fine, np.arange(len(t)))
    x, y, h, t = (np.interp(u, np.arange(len(t)), v) for v in (x, y, h, t))
    pieces: list[tuple[int, int]] = []
    i = 0
    while i < len(t) - 1:
        j = i + 1
        while j + 1 < len(t) and t[j + 1] - t[i] <= opts.volume_s:
            j += 1
        pieces.append((i, j))
        i = j
    dep = opts.departure
    volumes = []
    for i, j in pieces:
        pts = list(zip(x[i : j + 1], y[i : j + 1], strict=True))
        geom = (LineString(pts) if len({(round(a, 3), round(b, 3)) for a, b in pts}) > 1 else Point(pts[0]))
        ring = np.asarray(geom.buffer(max(opts.lateral_buffer_m, 0.5), quad_segs=4).exterior.coords)[:-1]
        ll = to_lonlat(path.crs_epsg, ring[:, 0], ring[:, 1])
        assert ll is not None  # require_lonlat passed
        verts = [{"lat": round(float(b), 8), "lng": round(float(a), 8)} for a, b in zip(*ll, strict=True)]
        lo = float(h[i : j + 1].min()) - opts.vertical_buffer_m
        hi = float(h[i : j + 1].max()) + opts.vertical_buffer_m
        volumes.append({
            "volume": {"outline_polygon": {"vertices": verts},
                       "altitude_lower": {"value": round(lo, 2), "reference": "W84", "units": "M"},
                       "altitude_upper": {"value": round(hi, 2), "reference": "W84", "units": "M"}},
            "time_start": _rfc3339(dep + timedelta(seconds=float(t[i]) - opts.time_buffer_s)),
            "time_end": _rfc3339(dep + timedelta(seconds=float(t[j]) + opts.time_buffer_s)),
        })
    return {"volumes": volumes, "off_nominal_volumes": [], "priority": 0}


def render(path: PlannedPath) -> bytes:
    """The document as indented JSON."""
    return json.dumps(details(path), indent=1).encode()


FORMAT = Format("intent", "application/json", ".intent.json", "ASTM F3548 operational intent (Volume4D)",
                render)
"""The registration of the operational intent (:data:`covpath.formats.FORMATS`)."""
