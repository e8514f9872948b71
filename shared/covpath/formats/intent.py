"""ASTM F3548-21 (U-space / UTM) operational intent: the path as 4D volumes a USS can file.

The document is the USS interface's ``OperationalIntentDetails`` (InterUSS ``uas_standards``
``astm.f3548.v21.api``): ``volumes`` (a list of ``Volume4D``), empty ``off_nominal_volumes`` and
``priority`` 0. The flight, from the request's ``mission`` options:

- the flight as the vehicle flies it (:mod:`covpath.vehicle`, the profile ``mission.vehicle``): a
  vertical take-off at ``departure`` from the ground at the start, the mission's simplified waypoints
  (:meth:`PlannedPath.mission_nodes`) at ``speed_mps`` with the profile's acceleration, vertical rates
  and stops or fly-through turns, and a vertical landing at the goal (the mission must end by landing:
  ``end`` ``rtl`` or ``hover`` is a 422, since what follows the goal is not planned), sampled densely
  (at most 1 m and 0.5 s apart);
- the samples cut into consecutive pieces of at most ``volume_s`` seconds; each piece is one
  ``Volume4D``: ``outline_polygon`` the piece's track buffered by ``lateral_buffer_m`` (round ends, in
  the map's CRS metres, then WGS 84; the track simplified within 0.25 m and the buffer widened by as
  much), ``altitude_lower``/``altitude_upper`` its lowest and highest altitude minus/plus
  ``vertical_buffer_m`` (``reference: W84``, ``units: M``, rounded outwards to the centimetre),
  ``time_start``/``time_end`` its first and last time minus/plus ``time_buffer_s`` (RFC 3339, UTC,
  rounded outwards to the millisecond). Consecutive volumes share their boundary sample, so every
  sample of the flight, take-off and landing included, lies inside a volume at its time (the vehicle
  model's error against the real controller is for ``time_buffer_s`` to cover).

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
from covpath.errors import InvalidInput, Unavailable
from covpath.formats._base import Format
from covpath.path import PlannedPath
from covpath.vehicle import VEHICLES, fly


def _rfc3339(t: datetime, up: bool = False) -> dict[str, str]:
    """RFC 3339 in UTC with milliseconds, rounded down (a start) or up (an end, ``up``), so that the
    window never shrinks by the rounding."""
    u = t.astimezone(UTC)
    ms = u.microsecond / 1000.0
    ms_i = int(np.ceil(ms - 1e-9)) if up else int(np.floor(ms + 1e-9))
    u = u.replace(microsecond=0) + timedelta(milliseconds=ms_i)
    return {"value": u.strftime("%Y-%m-%dT%H:%M:%S.") + f"{u.microsecond // 1000:03d}Z", "format": "RFC3339"}


def timeline(path: PlannedPath) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The flight as the vehicle flies it (:func:`covpath.vehicle.fly` with ``mission.vehicle``): dense
    samples ``(x, y, h_ellipsoidal, seconds after departure, node)`` from the take-off foot through every
    mission node to the landing foot (``node``: the planned path's node index a sample is at, -1
    between and at the feet)."""
    opts = path.request.mission
    nodes = path.mission_nodes()
    path.require_lonlat("an operational intent")
    if geoid.available() is None:
        raise Unavailable("an operational intent needs heights above the WGS 84 ellipsoid, and the EGM96 "
                          "grid is missing (covpath ships one; or Debian proj-data, or COVPATH_GEOID_DIR)",
                          "format")
    pts = np.stack([path.x[nodes], path.y[nodes], path.amsl[nodes]], axis=1)
    ground0 = float(path.amsl[0] - path.agl[0])
    ground1 = float(path.amsl[-1] - path.agl[-1]) if opts.end == "land" else None
    f = fly(pts, opts.speed_mps, VEHICLES[opts.vehicle], ground0, ground1)
    lon, lat = to_lonlat(path.crs_epsg, f.x, f.y)
    h = geoid.ellipsoidal(lon, lat, f.z)
    idx = np.where(f.node >= 0, np.asarray(nodes)[np.clip(f.node, 0, None)], -1)
    return f.x, f.y, h, f.t, idx


def volumes(x: np.ndarray, y: np.ndarray, h: np.ndarray, t: np.ndarray, epsg: int, departure: datetime,
            volume_s: float, lateral_buffer_m: float, vertical_buffer_m: float,
            time_buffer_s: float) -> list[dict[str, Any]]:
    """``Volume4D`` documents covering dense flight samples (map ``x``, ``y``; ellipsoidal ``h``; seconds
    ``t`` after ``departure``): consecutive pieces of at most ``volume_s`` seconds sharing their boundary
    sample, each the piece's track (simplified within 0.25 m) buffered by ``lateral_buffer_m`` + 0.25 m,
    its altitudes and times widened by their buffers (see the module docstring)."""
    pieces: list[tuple[int, int]] = []
    i, n = 0, len(t)
    while i < n - 1:
        j = int(np.searchsorted(t, t[i] + volume_s, side="right")) - 1
        j = min(max(j, i + 1), n - 1)
        pieces.append((i, j))
        i = j
    if not pieces:
        pieces = [(0, 0)]
    out = []
    for i, j in pieces:
        pts = list(zip(x[i : j + 1], y[i : j + 1], strict=True))
        distinct = len({(round(a, 3), round(b, 3)) for a, b in pts}) > 1
        geom = LineString(pts).simplify(0.25) if distinct else Point(pts[0])
        ring = np.asarray(geom.buffer(max(lateral_buffer_m, 0.5) + 0.25, quad_segs=4).exterior.coords)[:-1]
        ll = to_lonlat(epsg, ring[:, 0], ring[:, 1])
        assert ll is not None
        verts = [{"lat": round(float(b), 8), "lng": round(float(a), 8)} for a, b in zip(*ll, strict=True)]
        lo = float(h[i : j + 1].min()) - vertical_buffer_m
        hi = float(h[i : j + 1].max()) + vertical_buffer_m
        out.append({
            "volume": {"outline_polygon": {"vertices": verts},
                       "altitude_lower": {"value": float(np.floor(lo * 100) / 100), "reference": "W84",
                                          "units": "M"},
                       "altitude_upper": {"value": float(np.ceil(hi * 100) / 100), "reference": "W84",
                                          "units": "M"}},
            "time_start": _rfc3339(departure + timedelta(seconds=float(t[i]) - time_buffer_s)),
            "time_end": _rfc3339(departure + timedelta(seconds=float(t[j]) + time_buffer_s), up=True),
        })
    return out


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
    vols = volumes(x, y, h, t, int(path.crs_epsg), opts.departure, opts.volume_s, opts.lateral_buffer_m,
                   opts.vertical_buffer_m, opts.time_buffer_s)
    return {"volumes": vols, "off_nominal_volumes": [], "priority": 0}


def render(path: PlannedPath) -> bytes:
    """The document as indented JSON."""
    return json.dumps(details(path), indent=1).encode()


FORMAT = Format("intent", "application/json", ".intent.json", "ASTM F3548 operational intent (Volume4D)",
                render)
"""The registration of the operational intent (:data:`covpath.formats.FORMATS`)."""
