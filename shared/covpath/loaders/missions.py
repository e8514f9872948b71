"""Readers for UAV missions planned by other tools: :func:`read_mission` turns a mission file sent by fleet
software into a :class:`Mission` (its waypoints with their altitude references, speeds and stops) that
covpath can check for coverage.

Formats (``Mission.format``) and what their altitudes mean
-----------------------------------------------------------

Each :class:`MissionPoint` keeps the file's altitude ``alt`` with its reference ``ref``; nothing is
converted (that needs the map's terrain and a geoid). With ``G(lon, lat)`` the ground (AMSL) below a
point, ``H_home`` home's altitude AMSL and ``N`` the geoid undulation (EGM96, -107 to +85 m), the
altitude AMSL of a point is::

    ref "amsl":      alt
    ref "home":      H_home + alt          (above home, the take-off point)
    ref "agl":       G(lon, lat) + alt     (above the ground below the point)
    ref "ellipsoid": alt - N(lon, lat)     (above the WGS 84 ellipsoid: h = H + N)

``alt`` None means the file gives no altitude (a KML clamped to the ground, a GPX point without ``ele``,
a return to launch at the vehicle's own RTL altitude).

- ``qgc``: QGroundControl plan file (``.plan``, JSON ``"fileType": "Plan"``; QGC's "Plan File Format"
  documentation). ``mission.plannedHomePosition`` is ``[lat, lon, alt AMSL]``. ``mission.items`` are
  ``SimpleItem`` entries of MAVLink ``command``, ``frame`` and ``params`` (7 numbers or null, params[4],
  params[5], params[6] = lat, lon, alt; QGC's older items with ``params`` [4] and ``coordinate``
  [lat, lon, alt] are read too); a survey or corridor scan (``ComplexItem``) is read through the
  simple items QGC stores in ``TransectStyleComplexItem.Items``, other complex items are ignored with a
  note. When params[6] is null the altitude comes from QGC's ``AltitudeMode`` (1 relative = home,
  2 absolute = amsl, 3 calculated above terrain = ``AMSLAltAboveTerrain`` amsl, 4 terrain frame = agl)
  and ``Altitude``. ``cruiseSpeed`` is the mission's speed.
- ``ardupilot``: ArduPilot / Mission Planner ``.waypoints`` (``QGC WPL 110``; MAVLink "Mission file
  formats"): one tab-separated line per item, ``seq current frame command p1 p2 p3 p4 lat lon alt
  autocontinue``. Line 0 (seq 0) is home, altitude AMSL; it is not a waypoint.
- Both MAVLink formats: frames 0 ``GLOBAL`` and 5 ``GLOBAL_INT``: amsl; 3 ``GLOBAL_RELATIVE_ALT`` and 6:
  home; 10 ``GLOBAL_TERRAIN_ALT`` and 11: agl (MAVLink ``MAV_FRAME``); other frames of a positioned item
  are refused. Commands (``MAV_CMD``): 16 ``NAV_WAYPOINT`` and 82 ``NAV_SPLINE_WAYPOINT`` (a stop when
  param1, the hold time, is > 0), 17/18/19/31 ``NAV_LOITER_*`` (stops), 22 ``NAV_TAKEOFF`` and 84
  ``NAV_VTOL_TAKEOFF`` (stops; lat/lon 0, 0 or unset: at home), 21 ``NAV_LAND`` and 85 ``NAV_VTOL_LAND``
  (stops, at the ground: ``alt`` 0, ``ref`` agl, whatever param7 says; lat/lon 0, 0: where the vehicle
  is), 20 ``NAV_RETURN_TO_LAUNCH`` (a point at home with ``alt`` None; later items are never flown),
  178 ``DO_CHANGE_SPEED`` (param2 m/s; -1 no change). Lat/lon 0, 0 (or unset) of any positioned item
  is the vehicle's position (the previous point, or home). Other commands are ignored with a note.
- ``wpml``: DJI WPML KMZ (DJI Cloud API "WPML" reference, 1.0.2): ``wpmz/waylines.wpml`` (the executable
  wayline) is read, else ``wpmz/template.kml``, else any ``.kml`` inside (a plain Google Earth KMZ, read
  as ``kml``). waylines: ``wpml:executeHeightMode`` WGS84 = ellipsoid, relativeToStartPoint = home,
  realTimeFollowSurface = agl, with each Placemark's ``Point/coordinates`` ``lon,lat`` and
  ``wpml:executeHeight``. template: ``wpml:waylineCoordinateSysParam/wpml:heightMode`` EGM96 = amsl,
  relativeToStartPoint = home, aboveGroundLevel = agl, WGS84 = ellipsoid, heights ``wpml:height`` (WGS84:
  ``wpml:ellipsoidHeight``) or ``wpml:globalHeight`` when ``wpml:useGlobalHeight`` is 1. Speeds
  ``wpml:waypointSpeed`` (per point) and ``wpml:autoFlightSpeed`` (the mission's); a stop where the turn
  mode is ``toPointAndStop...`` or a ``hover`` action. ``wpml:takeOffRefPoint`` (``lat,lon,h``) gives home
  (its height is ellipsoidal and not kept); ``finishAction`` goHome adds an ``rtl`` point at home, autoLand
  a ``land`` point. A bare ``waylines.wpml`` / ``template.kml`` XML is read too.
- ``kml``: KML 2.2 (OGC 07-147r2) LineString, gx:Track and Point placemarks: ``altitudeMode``
  clampToGround (the default: on the ground, ``alt`` None with ``ref`` agl), relativeToGround (agl),
  absolute (amsl); gx:altitudeMode relativeToSeaFloor is taken as agl and clampToSeaFloor as
  clampToGround. The LineStrings (joined in document order, a repeated joint dropped) are the path;
  without any, the Points in document order. A KML in DJI's wpml namespace is read as ``wpml``.
- ``gpx``: GPX 1.0/1.1: the track points (``trkpt``), else the route points (``rtept``), else the
  waypoints (``wpt``), with ``<ele>`` taken as amsl: the GPX schema says "elevation in meters" on WGS 84
  without naming a vertical datum; GPS receivers and covpath write heights above the geoid (a note says
  so).
- ``geojson``: RFC 7946: a LineString (bare, as a Feature, or the one LineString of a FeatureCollection)
  or Point features in order, positions ``[lon, lat(, h)]``. ``h``'s reference comes from the properties
  ``altitude_reference`` / ``vertical_reference`` / ``reference`` (AGL, AMSL/MSL/EGM96, home/relative,
  WGS84/ellipsoid); without one it is taken as amsl with a note (RFC 7946 says the ellipsoid, but most
  tools write AMSL).

:class:`MissionPoint.index` is the item's place in its file: QGC ``mission.items[k]``, the ``.waypoints``
row (home is 0), the Placemark (WPML, KML: counted from 0 in document order; -1 for a point added by a
WPML ``finishAction``), the GPX ``trkpt``/``rtept``/``wpt`` (from 0), the GeoJSON position or feature.

Untrusted input
---------------

At most :data:`MAX_INPUT_BYTES` of input and of the ZIP member read (a bounded read: a member that
decompresses past it raises :class:`~covpath.errors.InputTooLarge`), at most :data:`MAX_ZIP_MEMBERS`
members, :data:`MAX_POINTS` points and :data:`MAX_XML_ELEMENTS` XML elements. XML with ``<!DOCTYPE`` or
``<!ENTITY`` is refused before it is parsed (no entity expansion). Every malformed file raises
:class:`~covpath.errors.InvalidInput` naming the field (``mission.items[3].params[5]``, ``waypoints line
4``, ``placemark 2: coordinates``) with every problem of the file in ``problems``; no exception of the
parsers escapes. Only the standard library is used.
"""

from __future__ import annotations

import io
import json
import math
import re
import xml.etree.ElementTree as ET
import zipfile
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import PurePath
from typing import Any, Literal

from covpath.errors import InputTooLarge, InvalidInput

AltRef = Literal["home", "agl", "amsl", "ellipsoid"]

MAX_INPUT_BYTES = 10_000_000
"""Largest input accepted, and largest ZIP member read (bytes, after decompression)."""
MAX_ZIP_MEMBERS = 100
"""Most members a KMZ may have."""
MAX_POINTS = 100_000
"""Most points (items, lines, coordinates) a mission may have."""
MAX_XML_ELEMENTS = 2_000_000
"""Most XML elements parsed (bounds the memory of the element tree)."""
FORMATS = ("qgc", "ardupilot", "wpml", "kml", "gpx", "geojson")
"""The values of :attr:`Mission.format` (and of ``read_mission(format=...)``)."""

_FORMAT_ALIASES = {"plan": "qgc", "waypoints": "ardupilot", "kmz": "wpml", "json": "geojson"}
"""Other names accepted for ``format``: covpath's own output format names."""
_SUFFIXES = {".plan": "qgc", ".waypoints": "ardupilot", ".kmz": "wpml", ".wpml": "wpml", ".kml": "kml",
             ".gpx": "gpx", ".geojson": "geojson"}
_MAX_PROBLEMS = 200
_FILE = "file"
"""The field of problems with the file as a whole."""


@dataclass(frozen=True)
class MissionPoint:
    """One waypoint: WGS 84 ``lon``/``lat`` (degrees) and ``alt`` (metres, meaning given by ``ref``; None:
    no altitude), the speed set at this point for the legs after it (``speed_mps``, None: unchanged),
    whether the vehicle stops here (``stop``: hover, take-off, land), the item's ``kind`` (``takeoff``,
    ``waypoint``, ``spline``, ``loiter``, ``land``, ``rtl``) and its ``index`` in the file."""

    lon: float
    lat: float
    alt: float | None
    ref: AltRef
    speed_mps: float | None = None
    stop: bool = False
    kind: str = "waypoint"
    index: int = 0


@dataclass(frozen=True)
class Mission:
    """A mission read from a file: its ``format`` (:data:`FORMATS`), the ``points`` in flight order,
    ``home`` (lon, lat, alt AMSL or None) when the file gives it, the mission's cruise ``speed_mps`` when
    given, and ``notes``: what the reader assumed or ignored, in words."""

    format: str
    points: tuple[MissionPoint, ...]
    home: tuple[float, float, float | None] | None
    speed_mps: float | None
    notes: tuple[str, ...]


def read_mission(data: bytes, filename: str | None = None, format: str | None = None) -> Mission:
    """Read a mission planned by another tool (see the module docstring for the formats).

    Parameters
    ----------
    data
        The file's bytes (at most :data:`MAX_INPUT_BYTES`).
    filename
        The file's name, used only for its suffix (``.plan``, ``.waypoints``, ``.kmz``, ``.wpml``,
        ``.kml``, ``.gpx``, ``.geojson``; ``.json`` and others: the content decides).
    format
        One of :data:`FORMATS` (or ``plan``, ``waypoints``, ``kmz``); None: from the suffix, then the
        content (a ZIP is WPML; JSON with ``"fileType": "Plan"`` is QGC, other JSON GeoJSON; text starting
        ``QGC WPL`` is ArduPilot; XML with ``<gpx`` GPX, with ``<kml`` KML, or WPML with DJI's namespace).

    Returns
    -------
    Mission
        At least two positioned points (an ``rtl`` point does not count).

    Raises
    ------
    InputTooLarge
        Past a limit (:data:`MAX_INPUT_BYTES`, :data:`MAX_ZIP_MEMBERS`, :data:`MAX_POINTS`,
        :data:`MAX_XML_ELEMENTS`).
    InvalidInput
        A malformed file, naming the field; every problem found is in ``problems``. ``field="format"``:
        an unknown or undetectable format.
    """
    if isinstance(data, bytearray | memoryview):
        data = bytes(data)
    if not isinstance(data, bytes):
        raise InvalidInput(f"must be bytes, got {type(data).__name__}", _FILE)
    if len(data) > MAX_INPUT_BYTES:
        raise InputTooLarge(f"has {len(data)} bytes, more than the limit of {MAX_INPUT_BYTES}", _FILE)
    if not data.strip():
        raise InvalidInput("is empty", _FILE)
    fmt = _resolve_format(data, filename, format)
    readers = {"qgc": _read_qgc, "ardupilot": _read_waypoints, "wpml": _read_wpml, "kml": _read_kml,
               "gpx": _read_gpx, "geojson": _read_geojson}
    try:
        return readers[fmt](data)
    except RecursionError as exc:  # a pathologically nested document
        raise InvalidInput("is nested too deeply", _FILE) from exc


# --- format detection -----------------------------------------------------------------------------


def _resolve_format(data: bytes, filename: str | None, format: str | None) -> str:
    if format is not None:
        name = str(format).strip().lower()
        name = _FORMAT_ALIASES.get(name, name)
        if name not in FORMATS:
            raise InvalidInput(f"must be one of {list(FORMATS)}, got {str(format)[:50]!r}", "format")
        return name
    if filename:
        suffix = PurePath(str(filename)).suffix.lower()
        if suffix in _SUFFIXES:
            return _SUFFIXES[suffix]
    return _sniff(data)


def _sniff(data: bytes) -> str:
    """The format of a mission from its content."""
    if data.startswith(b"PK\x03\x04"):
        return "wpml"
    head = _head_text(data)
    if head.startswith("QGC WPL"):
        return "ardupilot"
    if head.startswith(("{", "[")):
        doc = _parse_json(data)
        if isinstance(doc, Mapping) and doc.get("fileType") == "Plan":
            return "qgc"
        if isinstance(doc, Mapping) and isinstance(doc.get("type"), str) and doc["type"] in _GEOJSON_TYPES:
            return "geojson"
        raise InvalidInput("is JSON but neither a QGroundControl plan ('fileType': 'Plan') nor GeoJSON; "
                           "name the format", "format")
    if head.startswith("<"):
        if "dji.com/wpmz" in head:
            return "wpml"
        if re.search(r"<(\w+:)?gpx[\s>]", head):
            return "gpx"
        if re.search(r"<(\w+:)?kml[\s>]", head):
            return "kml"
        raise InvalidInput("is XML but neither GPX nor KML; name the format", "format")
    raise InvalidInput(f"cannot tell the format from the content; name it, one of {list(FORMATS)}",
                       "format")


def _head_text(data: bytes) -> str:
    """The first few kB as text, BOM and leading blanks removed (undecodable bytes replaced)."""
    head = data[:4096]
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        text = head.decode("utf-16", errors="replace")
    else:
        text = head.decode("utf-8", errors="replace")
    return text.lstrip("\ufeff \t\r\n")


# --- shared helpers -------------------------------------------------------------------------------


class _Problems:
    """The problems found in a file, raised together by :meth:`check`."""

    def __init__(self) -> None:
        self.items: list[tuple[str | None, str]] = []
        self.dropped = 0

    def add(self, field: str, reason: str) -> None:
        if len(self.items) < _MAX_PROBLEMS:
            self.items.append((field, reason))
        else:
            self.dropped += 1

    def check(self) -> None:
        if self.items:
            items = sorted(self.items, key=lambda fr: _natural(fr[0] or ""))  # stable: file order
            if self.dropped:
                items.append((None, f"{self.dropped} more problem(s) not listed"))
            raise InvalidInput.many(items)


def _natural(field: str) -> list[str | int]:
    """A sort key putting ``items[2]`` before ``items[10]`` (and ``line 3`` before ``line 12``)."""
    return [int(part) if k % 2 else part for k, part in enumerate(re.split(r"(\d+)", field))]


def _short(exc: BaseException) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return msg if len(msg) <= 200 else msg[:197] + "..."


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _to_float(value: Any) -> float | None:
    """The float of a number or a numeric string; None for anything else (bools are not numbers)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        try:
            return float(value)
        except OverflowError:
            return math.inf
    if isinstance(value, float):
        return value
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            return None
    return None


def _number(value: Any, field: str, p: _Problems, label: str = "", *, lo: float | None = None,
            hi: float | None = None, positive: bool = False) -> float | None:
    """A finite float (in ``[lo, hi]``, or > 0), or None with the problem recorded."""
    if value is None or (isinstance(value, str) and not value.strip()):
        p.add(field, f"{label}is missing")
        return None
    x = _to_float(value)
    if x is None:
        p.add(field, f"{label}must be a number, got {_show(value)}")
        return None
    if not math.isfinite(x):
        p.add(field, f"{label}must be finite, got {_show(value)}")
        return None
    if lo is not None and hi is not None and not lo <= x <= hi:
        p.add(field, f"{label}must be in [{lo:g}, {hi:g}], got {x:g}")
        return None
    if positive and x <= 0:
        p.add(field, f"{label}must be > 0, got {x:g}")
        return None
    return x


def _lonlat(lon: Any, lat: Any, fields: tuple[str, str], p: _Problems,
            labels: tuple[str, str] = ("lon: ", "lat: ")) -> tuple[float, float] | None:
    x = _number(lon, fields[0], p, labels[0], lo=-180.0, hi=180.0)
    y = _number(lat, fields[1], p, labels[1], lo=-90.0, hi=90.0)
    return None if x is None or y is None else (x, y)


def _too_many(n: int, field: str) -> InputTooLarge:
    return InputTooLarge(f"has {n} or more points, more than the limit of {MAX_POINTS}", field)


def _list(indices: Sequence[int]) -> str:
    shown = ", ".join(str(i) for i in indices[:10])
    return shown + (f" and {len(indices) - 10} more" if len(indices) > 10 else "")


def _finish(fmt: str, points: list[MissionPoint], home: tuple[float, float, float | None] | None,
            speed: float | None, notes: list[str], field: str) -> Mission:
    """The mission, once it has at least two positioned points and at most :data:`MAX_POINTS`."""
    if len(points) > MAX_POINTS:
        raise _too_many(len(points), field)
    flown = sum(1 for pt in points if pt.kind != "rtl")
    if flown < 2:
        raise InvalidInput(f"has {flown} positioned point(s); a mission needs at least 2", field)
    return Mission(format=fmt, points=tuple(points), home=home, speed_mps=speed, notes=tuple(notes))


def _decode(data: bytes, field: str) -> str:
    try:
        if data.startswith((b"\xff\xfe", b"\xfe\xff")):
            return data.decode("utf-16")
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"is not UTF-8 text: {_short(exc)}", field) from exc


def _parse_json(data: bytes) -> Any:
    text = _decode(data, _FILE)
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, over-long integers, deep nesting
        raise InvalidInput(f"is not valid JSON: {_short(exc)}", _FILE) from exc


# --- MAVLink missions (QGC .plan, ArduPilot .waypoints) ---------------------------------------------

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT = 20, 21, 22, 31
NAV_SPLINE_WAYPOINT, NAV_VTOL_TAKEOFF, NAV_VTOL_LAND, DO_JUMP, DO_CHANGE_SPEED = 82, 84, 85, 177, 178

_FRAME_REF: dict[int, AltRef] = {0: "amsl", 5: "amsl", 3: "home", 6: "home", 10: "agl", 11: "agl"}
"""MAVLink ``MAV_FRAME`` -> altitude reference (GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT, _INT)."""
_POSITIONED: dict[int, tuple[str, bool]] = {
    NAV_WAYPOINT: ("waypoint", False), NAV_SPLINE_WAYPOINT: ("spline", False),
    NAV_LOITER_UNLIM: ("loiter", True), NAV_LOITER_TURNS: ("loiter", True),
    NAV_LOITER_TIME: ("loiter", True), NAV_LOITER_TO_ALT: ("loiter", True),
    NAV_TAKEOFF: ("takeoff", True), NAV_VTOL_TAKEOFF: ("takeoff", True),
    NAV_LAND: ("land", True), NAV_VTOL_LAND: ("land", True),
}
"""Positioned commands -> (kind, stop)."""
_COMMAND_NAMES = {DO_JUMP: "DO_JUMP", 93: "NAV_DELAY", 112: "CONDITION_DELAY", 115: "CONDITION_YAW",
                  183: "DO_SET_SERVO", 189: "DO_LAND_START", 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL",
                  205: "DO_MOUNT_CONTROL", 206: "DO_SET_CAM_TRIGG_DIST", 530: "SET_CAMERA_MODE",
                  2000: "IMAGE_START_CAPTURE", 2001: "IMAGE_STOP_CAPTURE"}
_QGC_ALT_MODES: dict[int, AltRef] = {1: "home", 2: "amsl", 3: "amsl", 4: "agl"}
"""QGC ``AltitudeMode`` -> reference (Relative, Absolute, CalcAboveTerrain: AMSLAltAboveTerrain, Terrain
frame)."""


@dataclass(frozen=True)
class _MavItem:
    """One MAVLink mission item: the 7 params (None: unset) and where each is in the file."""

    index: int
    command: int
    frame: int
    params: tuple[float | None, ...]
    fields: tuple[str, ...]
    labels: tuple[str, ...]
    frame_field: str = ""
    alt_fallback: tuple[Any, AltRef, str] | None = None
    """QGC: (value, reference, field) of the altitude when params[6] is null."""


def _param(it: _MavItem, i: int, p: _Problems, lo: float | None = None,
           hi: float | None = None) -> float | None:
    return _number(it.params[i], it.fields[i], p, it.labels[i], lo=lo, hi=hi)


def _unset(v: float | None) -> bool:
    return v is None or math.isnan(v)


def _mav_points(items: list[_MavItem], home: tuple[float, float, float | None] | None, p: _Problems,
                notes: list[str]) -> list[MissionPoint]:
    """The points of a MAVLink mission (see the module docstring for the commands and frames)."""
    points: list[MissionPoint] = []
    pending_speed: float | None = None
    ignored: dict[int, list[int]] = {}
    at_vehicle: list[int] = []
    for n, it in enumerate(items):
        cmd = it.command
        if cmd == DO_CHANGE_SPEED:
            speed = _param(it, 1, p)
            if speed is None:
                continue
            if speed > 0:
                if points:
                    points[-1] = replace(points[-1], speed_mps=speed)
                else:
                    pending_speed = speed
            elif speed == -2:
                notes.append(f"item {it.index}: DO_CHANGE_SPEED back to the vehicle's default speed "
                             "(not in the file)")
            elif speed not in (-1.0, 0.0):
                p.add(it.fields[1], f"{it.labels[1]}speed must be > 0, or -1 (no change), got {speed:g}")
            continue
        if cmd == NAV_RETURN_TO_LAUNCH:
            if home is None:
                notes.append(f"item {it.index}: RETURN_TO_LAUNCH with no home in the file: no point added")
            else:
                points.append(MissionPoint(home[0], home[1], None, "home", pending_speed, True, "rtl",
                                           it.index))
                notes.append(f"item {it.index}: RETURN_TO_LAUNCH flies home at the vehicle's RTL altitude "
                             "(a vehicle parameter, not in the file; alt None)")
            later = [x.index for x in items[n + 1:] if x.command in _POSITIONED]
            if later:
                notes.append(f"ignored item(s) {_list(later)} after RETURN_TO_LAUNCH (never flown)")
            break
        if cmd not in _POSITIONED:
            ignored.setdefault(cmd, []).append(it.index)
            continue
        kind, stop = _POSITIONED[cmd]
        ref = _FRAME_REF.get(it.frame)
        if ref is None:
            p.add(it.frame_field, f"{'' if it.frame_field.endswith('.frame') else 'frame (column 3): '}"
                                  f"{it.frame} is not a global frame; use 0, 3, 10 (or 5, 6, 11)")
            continue
        lat_v, lon_v = it.params[4], it.params[5]
        pos: tuple[float, float] | None
        if (_unset(lat_v) and _unset(lon_v)) or (lat_v == 0 and lon_v == 0):
            if kind == "takeoff" and home is not None:
                pos = (home[0], home[1])
            elif points:
                pos = (points[-1].lon, points[-1].lat)
            elif home is not None:
                pos = (home[0], home[1])
            else:
                notes.append(f"item {it.index}: lat/lon 0, 0 (the vehicle's position) before any point and "
                             "with no home: skipped")
                continue
            at_vehicle.append(it.index)
        else:
            lat = _param(it, 4, p, -90.0, 90.0)
            lon = _param(it, 5, p, -180.0, 180.0)
            pos = None if lat is None or lon is None else (lon, lat)
        alt: float | None
        if kind == "land":
            alt, ref = 0.0, "agl"
        elif _unset(it.params[6]) and it.alt_fallback is not None:
            value, ref, field = it.alt_fallback
            alt = _number(value, field, p)
        else:
            alt = _param(it, 6, p)
        if kind in ("waypoint", "spline"):
            hold = it.params[0]
            stop = hold is not None and math.isfinite(hold) and hold > 0
        if pos is None or alt is None:
            continue
        points.append(MissionPoint(pos[0], pos[1], alt, ref, pending_speed, stop, kind, it.index))
        pending_speed = None
    if at_vehicle:
        notes.append(f"item(s) {_list(at_vehicle)}: lat/lon 0, 0 or unset, taken as the vehicle's position "
                     "(home for a take-off, else the previous point)")
    for cmd, where in sorted(ignored.items()):
        name = _COMMAND_NAMES.get(cmd, "")
        extra = " (its loop is not expanded)" if cmd == DO_JUMP else ""
        notes.append(f"ignored command {cmd}{' ' + name if name else ''}{extra} at item(s) {_list(where)}")
    return points


def _int_of(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, str) and len(value) <= 20:
        try:
            return int(value)
        except ValueError:
            pass
        if re.fullmatch(r"\s*[+-]?\d{1,9}\.0*\s*", value):
            return int(float(value))
    return None


def _read_qgc(data: bytes) -> Mission:
    doc = _parse_json(data)
    if not isinstance(doc, Mapping):
        raise InvalidInput(f"must be a JSON object, got {type(doc).__name__}", _FILE)
    if doc.get("fileType") != "Plan":
        raise InvalidInput(f"must be 'Plan' (a QGroundControl plan file), got {_show(doc.get('fileType'))}",
                           "fileType")
    mission = doc.get("mission")
    if not isinstance(mission, Mapping):
        raise InvalidInput("must be an object with 'items'", "mission")
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise InvalidInput("must be a list", "mission.items")
    p = _Problems()
    notes: list[str] = []
    home = _qgc_home(mission.get("plannedHomePosition"), p, notes)
    speed = None
    if mission.get("cruiseSpeed") is not None:
        speed = _number(mission.get("cruiseSpeed"), "mission.cruiseSpeed", p, positive=True)
    hover = _to_float(mission.get("hoverSpeed"))
    if (speed is not None and hover is not None and math.isfinite(hover) and hover != speed
            and mission.get("vehicleType") in (2, 3, 4, 13, 14, 15)):
        notes.append(f"mission.cruiseSpeed {speed:g} m/s taken as the speed; QGroundControl flies a "
                     f"multirotor at hoverSpeed {hover:g} m/s where no DO_CHANGE_SPEED sets one")
    simple: list[tuple[int, str, Any]] = []
    for k, raw in enumerate(raw_items):
        field = f"mission.items[{k}]"
        kind = raw.get("type") if isinstance(raw, Mapping) else None
        if kind == "SimpleItem":
            simple.append((k, field, raw))
        elif kind == "ComplexItem":
            sub = raw.get("TransectStyleComplexItem")
            subs = sub.get("Items") if isinstance(sub, Mapping) else None
            if isinstance(subs, list) and subs:
                simple += [(k, f"{field}.TransectStyleComplexItem.Items[{j}]", s) for j, s in enumerate(subs)]
                notes.append(f"item {k}: complex item {_show(raw.get('complexItemType'))} read through the "
                             f"{len(subs)} simple items QGroundControl generated")
            else:
                notes.append(f"ignored item {k}: complex item {_show(raw.get('complexItemType'))} has no "
                             "generated simple items in the file (its path is not checked)")
        elif not isinstance(raw, Mapping):
            p.add(field, f"must be an object, got {type(raw).__name__}")
        else:
            p.add(f"{field}.type", f"must be 'SimpleItem' or 'ComplexItem', got {_show(kind)}")
        if len(simple) > MAX_POINTS:
            raise _too_many(len(simple), "mission.items")
    items = [it for it in (_qgc_item(k, field, raw, p) for k, field, raw in simple) if it is not None]
    points = _mav_points(items, home, p, notes)
    p.check()
    return _finish("qgc", points, home, speed, notes, "mission.items")


def _qgc_home(raw: Any, p: _Problems, notes: list[str]) -> tuple[float, float, float | None] | None:
    field = "mission.plannedHomePosition"
    if raw is None:
        notes.append("no mission.plannedHomePosition: home unknown")
        return None
    if not isinstance(raw, list) or len(raw) != 3:
        p.add(field, "must be [lat, lon, alt AMSL]")
        return None
    if raw[0] == 0 and raw[1] == 0:
        notes.append("mission.plannedHomePosition is at 0, 0: home unknown")
        return None
    ll = _lonlat(raw[1], raw[0], (f"{field}[1]", f"{field}[0]"), p)
    alt = None if raw[2] is None else _number(raw[2], f"{field}[2]", p)
    return None if ll is None else (ll[0], ll[1], alt)


def _qgc_item(k: int, field: str, raw: Any, p: _Problems) -> _MavItem | None:
    if not isinstance(raw, Mapping) or raw.get("type", "SimpleItem") != "SimpleItem":
        p.add(field, "must be a SimpleItem object")
        return None
    ok = True
    command, frame = (None if isinstance(raw.get(n), str) else _int_of(raw.get(n))
                      for n in ("command", "frame"))
    for name, value in (("command", command), ("frame", frame)):
        if value is None:
            got = raw.get(name)
            p.add(f"{field}.{name}", "is missing" if got is None else f"must be an integer, got {_show(got)}")
            ok = False
    params = raw.get("params")
    coordinate = raw.get("coordinate")  # QGC's older items: params [p1..p4], coordinate [lat, lon, alt]
    if (isinstance(params, list) and len(params) == 4 and isinstance(coordinate, list)
            and len(coordinate) == 3):
        params = params + coordinate
    if not isinstance(params, list) or len(params) != 7:
        got = "missing" if params is None else (f"{len(params)} values" if isinstance(params, list)
                                                else type(params).__name__)
        p.add(f"{field}.params", f"must be a list of 7 numbers or nulls, got {got}")
        return None
    values: list[float | None] = []
    for i, v in enumerate(params):
        x = None if v is None else _to_float(v)
        if v is not None and (x is None or isinstance(v, str)):
            p.add(f"{field}.params[{i}]", f"must be a number or null, got {_show(v)}")
            ok = False
        values.append(x)
    if not ok or command is None or frame is None:
        return None
    fallback = None
    mode = _int_of(raw.get("AltitudeMode"))
    if mode == 3 and raw.get("AMSLAltAboveTerrain") is not None:
        fallback = (raw.get("AMSLAltAboveTerrain"), "amsl", f"{field}.AMSLAltAboveTerrain")
    elif raw.get("Altitude") is not None:
        ref = _QGC_ALT_MODES.get(mode) if mode is not None else _FRAME_REF.get(frame)
        if ref is not None:
            fallback = (raw.get("Altitude"), ref, f"{field}.Altitude")
    fields = tuple(f"{field}.params[{i}]" for i in range(7))
    return _MavItem(k, command, frame, tuple(values), fields, ("",) * 7, f"{field}.frame", fallback)


_WPL_COLUMNS = ("seq", "current", "frame", "command", "p1", "p2", "p3", "p4", "lat", "lon", "alt",
                "autocontinue")
_WPL_LABELS = tuple(f"{name} (column {i + 5}): " for i, name in enumerate(_WPL_COLUMNS[4:11]))


def _read_waypoints(data: bytes) -> Mission:
    text = _decode(data, _FILE)
    lines = text.splitlines()
    first = next((n for n, line in enumerate(lines) if line.strip()), None)
    if first is None or not lines[first].strip().startswith("QGC WPL"):
        raise InvalidInput("must start with the header 'QGC WPL 110'", f"waypoints line {(first or 0) + 1}")
    header = lines[first].split()
    if len(header) < 3 or header[2] != "110":
        raise InvalidInput(f"header must be 'QGC WPL 110', got {_show(lines[first].strip())}",
                           f"waypoints line {first + 1}")
    p = _Problems()
    notes: list[str] = []
    rows: list[tuple[int, list[str]]] = []
    for n in range(first + 1, len(lines)):
        if lines[n].strip():
            rows.append((n + 1, lines[n].strip().split("\t") if "\t" in lines[n] else lines[n].split()))
            if len(rows) > MAX_POINTS + 1:
                raise _too_many(MAX_POINTS, "waypoints")
    home: tuple[float, float, float | None] | None = None
    items: list[_MavItem] = []
    out_of_order: list[int] = []
    for k, (line, cells) in enumerate(rows):
        field = f"waypoints line {line}"
        cells = [c.strip() for c in cells]
        if len(cells) != 12:
            p.add(field, f"has {len(cells)} fields, expected 12 ({' '.join(_WPL_COLUMNS)})")
            continue
        ints = [_int_of(cells[c]) for c in (0, 1, 2, 3, 11)]
        bad = False
        for c, v in zip((0, 1, 2, 3, 11), ints, strict=True):
            if v is None:
                p.add(field, f"{_WPL_COLUMNS[c]} (column {c + 1}): must be an integer, got {_show(cells[c])}")
                bad = True
        values: list[float | None] = []
        for c in range(4, 11):
            x = _to_float(cells[c])
            if x is None:
                p.add(field, f"{_WPL_COLUMNS[c]} (column {c + 1}): must be a number, got {_show(cells[c])}")
                bad = True
            values.append(x)
        if bad:
            continue
        seq, frame, command = ints[0], ints[2], ints[3]
        if seq != k:
            out_of_order.append(line)
        it = _MavItem(k, command, frame, tuple(values), (field,) * 7, _WPL_LABELS, field)  # type: ignore[arg-type]
        if k == 0:
            home = _wpl_home(it, p, notes)
        else:
            items.append(it)
    if not rows:
        raise InvalidInput("has no items after the header", "waypoints")
    if out_of_order:
        notes.append(f"waypoints line(s) {_list(out_of_order)}: seq out of order (the file's order is used)")
    points = _mav_points(items, home, p, notes)
    p.check()
    return _finish("ardupilot", points, home, None, notes, "waypoints")


def _wpl_home(it: _MavItem, p: _Problems, notes: list[str]) -> tuple[float, float, float | None] | None:
    if it.frame != 0:
        notes.append(f"home row (index 0) has frame {it.frame}; its altitude taken as AMSL all the same")
    lat, lon = it.params[4], it.params[5]
    if lat == 0 and lon == 0:
        notes.append("home row (index 0) is at 0, 0: home unknown")
        return None
    ll = _lonlat(lon, lat, (it.fields[5], it.fields[4]), p, (it.labels[5], it.labels[4]))
    alt = _param(it, 6, p)
    return None if ll is None else (ll[0], ll[1], alt)


# --- XML ---------------------------------------------------------------------------------------------

_XML_DECL = re.compile(r"^\s*<\?xml[^>]*\?>")
_XML_ENCODING = re.compile(rb"^\s*<\?xml[^>]*encoding\s*=\s*[\"']([A-Za-z0-9._-]+)[\"']")
_XML_ENCODINGS = {"utf-8": "utf-8-sig", "utf8": "utf-8-sig", "us-ascii": "ascii", "ascii": "ascii",
                  "iso-8859-1": "latin-1", "latin-1": "latin-1", "latin1": "latin-1",
                  "windows-1252": "cp1252", "cp1252": "cp1252", "utf-16": "utf-16"}
_FORBIDDEN_XML = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


def _xml_root(data: bytes, field: str) -> ET.Element:
    """The root element of an XML document, refusing DTDs and entities before parsing.

    The bytes are decoded here (BOM, else the declared encoding among UTF-8/UTF-16/ASCII/Latin-1/
    Windows-1252) and the checked text itself is parsed, so no encoding trick hides a declaration."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        codec = "utf-16"
    elif data.startswith(b"\xef\xbb\xbf"):
        codec = "utf-8-sig"
    else:
        m = _XML_ENCODING.match(data)
        declared = m.group(1).decode("ascii").lower() if m else "utf-8"
        if declared not in _XML_ENCODINGS:
            raise InvalidInput(f"declares the encoding {declared!r}; use UTF-8", field)
        codec = _XML_ENCODINGS[declared]
    try:
        text = data.decode(codec)
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"is not valid {codec} text: {_short(exc)}", field) from exc
    if _FORBIDDEN_XML.search(text):
        raise InvalidInput("contains a <!DOCTYPE> or <!ENTITY> declaration, refused (entity expansion)",
                           field)
    text = _XML_DECL.sub("", text.lstrip("\ufeff"), count=1)
    parser = ET.XMLPullParser(events=("start",))
    root: ET.Element | None = None
    count = 0
    try:
        for i in range(0, len(text), 1 << 16):
            parser.feed(text[i:i + (1 << 16)])
            for _, elem in parser.read_events():
                if root is None:
                    root = elem
                count += 1
            if count > MAX_XML_ELEMENTS:
                raise InputTooLarge(f"has more than {MAX_XML_ELEMENTS} XML elements", field)
        parser.close()
        for _, elem in parser.read_events():
            root = elem if root is None else root
    except ET.ParseError as exc:
        raise InvalidInput(f"is not well-formed XML: {_short(exc)}", field) from exc
    if root is None:
        raise InvalidInput("is not well-formed XML: no element", field)
    return root


def _local(tag: Any) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _kids(el: ET.Element, name: str) -> Iterator[ET.Element]:
    return (c for c in el if _local(c.tag) == name)


def _kid(el: ET.Element | None, name: str) -> ET.Element | None:
    return None if el is None else next(_kids(el, name), None)


def _kid_text(el: ET.Element | None, name: str) -> str | None:
    c = _kid(el, name)
    return None if c is None or c.text is None else c.text.strip()


def _all(el: ET.Element, name: str) -> Iterator[ET.Element]:
    return (e for e in el.iter() if _local(e.tag) == name)


# --- DJI WPML ------------------------------------------------------------------------------------

_WPML_EXECUTE_MODES: dict[str, AltRef] = {"wgs84": "ellipsoid", "relativetostartpoint": "home",
                                          "realtimefollowsurface": "agl"}
_WPML_TEMPLATE_MODES: dict[str, AltRef] = {"egm96": "amsl", "relativetostartpoint": "home",
                                           "abovegroundlevel": "agl", "wgs84": "ellipsoid"}
_ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, RuntimeError,
               NotImplementedError, ValueError, UnicodeDecodeError)


def _read_wpml(data: bytes) -> Mission:
    if not data.startswith(b"PK"):
        field = "waylines.wpml"
        return _wpml_document(_xml_root(data, field), field, [])
    eocd = data.rfind(b"PK\x05\x06", max(0, len(data) - 65_557))  # end of central directory: count first
    if eocd >= 0 and len(data) >= eocd + 22:
        total = int.from_bytes(data[eocd + 10:eocd + 12], "little")
        if MAX_ZIP_MEMBERS < total < 0xFFFF:
            raise InputTooLarge(f"has {total} members, more than the limit of {MAX_ZIP_MEMBERS}", "kmz")
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except _ZIP_ERRORS as exc:
        raise InvalidInput(f"is not a readable ZIP (KMZ): {_short(exc)}", "kmz") from exc
    if len(infos) > MAX_ZIP_MEMBERS:
        raise InputTooLarge(f"has {len(infos)} members, more than the limit of {MAX_ZIP_MEMBERS}", "kmz")
    files = {i.filename.replace("\\", "/").lower(): i for i in infos if not i.is_dir()}

    def find(name: str) -> zipfile.ZipInfo | None:
        return files.get(f"wpmz/{name}") or next((i for n, i in files.items() if n.endswith("/" + name)
                                                  or n == name), None)

    kmls = sorted((i for n, i in files.items() if n.endswith(".kml")),
                  key=lambda i: (PurePath(i.filename).name.lower() != "doc.kml", i.filename))
    member = find("waylines.wpml") or find("template.kml") or (kmls[0] if kmls else None)
    if member is None:
        raise InvalidInput("contains no wpmz/waylines.wpml, wpmz/template.kml or .kml file", "kmz")
    raw = _zip_member(zf, member)
    name = member.filename[:200]
    notes = [f"read {name} of the KMZ"]
    root = _xml_root(raw, name)
    if any(isinstance(e.tag, str) and "dji.com/wpmz" in e.tag for e in root.iter()):
        return _wpml_document(root, name, notes)
    return _kml_document(root, notes)


def _zip_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    """A ZIP member's bytes, refused past :data:`MAX_INPUT_BYTES` (declared or read: a bounded read)."""
    field = info.filename[:200]
    if info.file_size > MAX_INPUT_BYTES:
        raise InputTooLarge(f"decompresses to {info.file_size} bytes, more than the limit of "
                            f"{MAX_INPUT_BYTES}", field)
    try:
        with zf.open(info) as f:
            out = f.read(MAX_INPUT_BYTES + 1)
    except _ZIP_ERRORS as exc:
        raise InvalidInput(f"cannot be read from the ZIP: {_short(exc)}", field) from exc
    if len(out) > MAX_INPUT_BYTES:
        raise InputTooLarge(f"decompresses past the limit of {MAX_INPUT_BYTES} bytes", field)
    return out


def _wpml_document(root: ET.Element, member: str, notes: list[str]) -> Mission:
    """A waylines.wpml (``executeHeightMode``) or template.kml (``heightMode``) document."""
    if _local(root.tag) != "kml":
        raise InvalidInput(f"must be a <kml> document, got <{_local(root.tag)}>", member)
    doc = _kid(root, "Document")
    if doc is None:
        raise InvalidInput("has no <Document>", member)
    p = _Problems()
    config = _kid(doc, "missionConfig")
    home = _wpml_home(_kid_text(config, "takeOffRefPoint"), f"{member}: wpml:takeOffRefPoint", p, notes)
    folders = [f for f in _all(doc, "Folder") if _kid(f, "Placemark") is not None]
    if not folders:
        ttype = next((_kid_text(f, "templateType") for f in _all(doc, "Folder")), None)
        if ttype and ttype != "waypoint":
            raise InvalidInput(f"is a {ttype!r} template without waypoints (DJI Pilot generates them); send "
                               "the KMZ with wpmz/waylines.wpml", f"{member}: wpml:templateType")
        raise InvalidInput("has no Folder with Placemark waypoints", member)
    if len(folders) > 1:
        notes.append(f"{len(folders)} waylines joined in order")
    points: list[MissionPoint] = []
    speed: float | None = None
    k = 0
    for fn, folder in enumerate(folders):
        where = f"{member} folder {fn}"
        ref, waylines = _wpml_ref(folder, where, p)
        auto = _kid_text(folder, "autoFlightSpeed")
        fspeed = None if auto is None else _number(auto, f"{where}: wpml:autoFlightSpeed", p, positive=True)
        speed = fspeed if speed is None else speed
        global_turn = _kid_text(folder, "globalWaypointTurnMode") or ""
        for pm in _kids(folder, "Placemark"):
            if k >= MAX_POINTS:
                raise _too_many(MAX_POINTS, member)
            pt = _wpml_point(pm, k, folder, ref, waylines, global_turn, f"{member} placemark {k}", p)
            if pt is not None:
                points.append(pt)
            k += 1
    if any(pt.ref == "ellipsoid" for pt in points):
        notes.append("heights are above the WGS 84 ellipsoid (WGS84): AMSL = h - N, N the geoid undulation")
    finish = _kid_text(config, "finishAction")
    if finish == "goHome":
        if home is not None:
            points.append(MissionPoint(home[0], home[1], None, "home", None, True, "rtl", -1))
            notes.append("finishAction goHome: returns to the take-off point at the RTH altitude (an "
                         "aircraft setting, alt None)")
        else:
            notes.append("finishAction goHome: returns to the take-off point, which the file does not give "
                         "(no wpml:takeOffRefPoint): no point added")
    elif finish == "autoLand" and points:
        last = points[-1]
        points.append(MissionPoint(last.lon, last.lat, 0.0, "agl", None, True, "land", -1))
    elif finish and finish != "noAction":
        notes.append(f"finishAction {finish!r}: not modelled")
    p.check()
    return _finish("wpml", points, home, speed, notes, member)


def _wpml_home(text: str | None, field: str, p: _Problems,
               notes: list[str]) -> tuple[float, float, float | None] | None:
    if not text:
        return None
    parts = [s.strip() for s in text.split(",")]
    if len(parts) < 2:
        p.add(field, f"must be 'lat,lon,height', got {_show(text)}")
        return None
    ll = _lonlat(parts[1], parts[0], (field, field), p)
    if ll is None:
        return None
    notes.append("home from wpml:takeOffRefPoint; its height is ellipsoidal (WGS 84), not kept as AMSL")
    return (ll[0], ll[1], None)


def _wpml_ref(folder: ET.Element, where: str, p: _Problems) -> tuple[AltRef | None, bool]:
    """The folder's height reference, and whether it is an executable wayline (else a template)."""
    ttype = _kid_text(folder, "templateType")
    if ttype and ttype != "waypoint":
        p.add(f"{where}: wpml:templateType", f"must be 'waypoint', got {ttype!r} (send waylines.wpml)")
        return None, False
    mode = _kid_text(folder, "executeHeightMode")
    waylines = mode is not None
    if waylines:
        table, name = _WPML_EXECUTE_MODES, "wpml:executeHeightMode"
    else:
        mode = _kid_text(_kid(folder, "waylineCoordinateSysParam"), "heightMode")
        table, name = _WPML_TEMPLATE_MODES, "wpml:waylineCoordinateSysParam/wpml:heightMode"
    if mode is None:
        p.add(f"{where}: wpml:executeHeightMode", "is missing (no wpml:executeHeightMode or "
                                                  "wpml:waylineCoordinateSysParam/wpml:heightMode)")
        return None, False
    ref = table.get(mode.lower())
    if ref is None:
        p.add(f"{where}: {name}", f"must be one of {sorted(table)}, got {mode!r}")
    return ref, waylines


def _wpml_point(pm: ET.Element, k: int, folder: ET.Element, ref: AltRef | None, waylines: bool,
                global_turn: str, where: str, p: _Problems) -> MissionPoint | None:
    coords = _kid_text(_kid(pm, "Point"), "coordinates")
    ll = None
    if not coords:
        p.add(f"{where}: coordinates", "is missing (Point/coordinates 'lon,lat')")
    else:
        parts = [s.strip() for s in coords.split(",")]
        if len(parts) < 2:
            p.add(f"{where}: coordinates", f"must be 'lon,lat', got {_show(coords)}")
        else:
            ll = _lonlat(parts[0], parts[1], (f"{where}: coordinates",) * 2, p)
    if waylines:
        h_name = "executeHeight"
        h_text = _kid_text(pm, h_name)
    elif _kid_text(pm, "useGlobalHeight") == "1":
        h_name, h_text = "globalHeight", _kid_text(folder, "globalHeight")
    else:
        h_name = "ellipsoidHeight" if ref == "ellipsoid" and _kid(pm, "ellipsoidHeight") is not None \
            else "height"
        h_text = _kid_text(pm, h_name)
    alt = _number(h_text, f"{where}: wpml:{h_name}", p)
    speed = None
    s_text = _kid_text(pm, "waypointSpeed")
    if s_text is not None and _kid_text(pm, "useGlobalSpeed") != "1":
        speed = _number(s_text, f"{where}: wpml:waypointSpeed", p, positive=True)
    turn = global_turn
    if _kid_text(pm, "useGlobalTurnParam") != "1":
        turn = _kid_text(_kid(pm, "waypointTurnParam"), "waypointTurnMode") or turn
    hover = any((e.text or "").strip() == "hover" for e in _all(pm, "actionActuatorFunc"))
    if ll is None or alt is None or ref is None:
        return None
    return MissionPoint(ll[0], ll[1], alt, ref, speed, "Stop" in turn or hover, "waypoint", k)


# --- KML -----------------------------------------------------------------------------------------

_KML_MODES: dict[str, AltRef | None] = {"clamptoground": None, "relativetoground": "agl",
                                        "absolute": "amsl", "relativetoseafloor": "agl",
                                        "clamptoseafloor": None}


def _read_kml(data: bytes) -> Mission:
    if data.startswith(b"PK"):
        return _read_wpml(data)
    root = _xml_root(data, "kml")
    if any(isinstance(e.tag, str) and "dji.com/wpmz" in e.tag for e in root.iter()):
        return _wpml_document(root, "kml", ["a DJI WPML document (the wpml namespace): read as WPML"])
    return _kml_document(root, [])


def _kml_document(root: ET.Element, notes: list[str]) -> Mission:
    if _local(root.tag) != "kml":
        raise InvalidInput(f"must be a <kml> document, got <{_local(root.tag)}>", "kml")
    p = _Problems()
    lines: list[list[MissionPoint]] = []
    marks: list[MissionPoint] = []
    others: set[str] = set()
    clamped = False
    count = 0
    for k, pm in enumerate(_all(root, "Placemark")):
        where = f"placemark {k}"
        for geom, name in _kml_geometries(pm):
            if name not in ("LineString", "Point", "Track"):
                others.add(name)
                continue
            mode = _kid_text(geom, "altitudeMode") or "clampToGround"
            if mode.lower() not in _KML_MODES:
                p.add(f"{where}: altitudeMode", f"must be clampToGround, relativeToGround or absolute, got "
                                                f"{mode!r}")
                continue
            ref = _KML_MODES[mode.lower()]
            clamped = clamped or ref is None
            pts = _kml_coords(geom, name, k, where, ref, p, count)
            count += len(pts)
            if name == "Point":
                marks += pts
            else:
                lines.append(pts)
    p.check()
    if others:
        notes.append(f"ignored {', '.join(sorted(others))} geometries")
    if any(lines):
        points: list[MissionPoint] = []
        for run in lines:
            if points and run and (run[0].lon, run[0].lat, run[0].alt) == (points[-1].lon, points[-1].lat,
                                                                            points[-1].alt):
                run = run[1:]
            points += run
        if len(lines) > 1:
            notes.append(f"joined {len(lines)} LineStrings in document order")
        if marks:
            notes.append(f"ignored {len(marks)} Point placemark(s): the LineStrings are the path")
    else:
        points = marks
    if clamped:
        notes.append("altitudeMode clampToGround (KML's default): on the ground, no altitude (alt None)")
    return _finish("kml", points, None, None, notes, "kml")


def _kml_geometries(el: ET.Element) -> Iterator[tuple[ET.Element, str]]:
    for c in el:
        name = _local(c.tag)
        if name in ("MultiGeometry", "MultiTrack"):
            yield from _kml_geometries(c)
        elif name in ("LineString", "Point", "Track", "Polygon", "LinearRing", "Model"):
            yield c, name


def _kml_coords(geom: ET.Element, name: str, k: int, where: str, ref: AltRef | None, p: _Problems,
                count: int) -> list[MissionPoint]:
    """The points of a LineString, Point (``coordinates``) or gx:Track (``gx:coord``)."""
    if name == "Track":
        tuples = [((e.text or "").split(), f"{where}: gx:coord[{i}]")
                  for i, e in enumerate(_kids(geom, "coord"))]
        label = "gx:coord"
    else:
        text = _kid_text(geom, "coordinates") or ""
        text = re.sub(r"\s*,\s*", ",", text)
        tuples = []
        for i, m in enumerate(re.finditer(r"\S+", text)):
            if count + i >= MAX_POINTS:
                raise _too_many(MAX_POINTS, "kml")
            tuples.append((m.group().split(","), f"{where}: coordinates"))
        label = "coordinates"
    if not tuples:
        p.add(f"{where}: {label}", f"{name} is empty")
        return []
    if count + len(tuples) > MAX_POINTS:
        raise _too_many(MAX_POINTS, "kml")
    out = []
    for i, (parts, field) in enumerate(tuples):
        at = f"position {i}: " if name != "Point" else ""
        if len(parts) not in (2, 3):
            shown = " ".join(parts) if name == "Track" else ",".join(parts)
            p.add(field, f"{at}must be lon,lat[,alt], got {_show(shown)}")
            continue
        ll = _lonlat(parts[0], parts[1], (field, field), p, (f"{at}lon ", f"{at}lat "))
        alt = None
        if ref is not None:
            alt = _number(parts[2] if len(parts) == 3 else None, field, p, f"{at}altitude ")
            if alt is None:
                continue
        if ll is not None:
            out.append(MissionPoint(ll[0], ll[1], alt, ref or "agl", index=k))
    return out


# --- GPX -----------------------------------------------------------------------------------------


def _read_gpx(data: bytes) -> Mission:
    root = _xml_root(data, "gpx")
    if _local(root.tag) != "gpx":
        raise InvalidInput(f"must be a <gpx> document, got <{_local(root.tag)}>", "gpx")
    groups = {"trkpt": list(_all(root, "trkpt")), "rtept": list(_all(root, "rtept")),
              "wpt": [e for e in root if _local(e.tag) == "wpt"]}
    kind = next((k for k in ("trkpt", "rtept", "wpt") if groups[k]), None)
    if kind is None:
        raise InvalidInput("has no trkpt, rtept or wpt", "gpx")
    elems = groups[kind]
    if len(elems) > MAX_POINTS:
        raise _too_many(len(elems), "gpx")
    notes = [f"read the {len(elems)} {kind} points; GPX <ele> taken as AMSL (metres above the geoid: the "
             "GPX schema names no vertical datum)"]
    ignored = [f"{len(groups[k])} {k}" for k in ("trkpt", "rtept", "wpt") if k != kind and groups[k]]
    if ignored:
        notes.append(f"ignored {', '.join(ignored)}")
    p = _Problems()
    points: list[MissionPoint] = []
    no_ele = 0
    for i, e in enumerate(elems):
        where = f"{kind}[{i}]"
        ll = _lonlat(e.get("lon"), e.get("lat"), (f"{where}.lon", f"{where}.lat"), p, ("", ""))
        ele = _kid(e, "ele")
        alt = None
        if ele is None:
            no_ele += 1
        else:
            alt = _number(ele.text, f"{where}.ele", p)
            if alt is None:
                continue
        if ll is not None:
            points.append(MissionPoint(ll[0], ll[1], alt, "amsl", index=i))
    p.check()
    if no_ele:
        notes.append(f"{no_ele} point(s) without <ele>: no altitude (alt None)")
    return _finish("gpx", points, None, None, notes, "gpx")


# --- GeoJSON -------------------------------------------------------------------------------------

_GEOJSON_TYPES = {"FeatureCollection", "Feature", "Point", "MultiPoint", "LineString", "MultiLineString",
                  "Polygon", "MultiPolygon", "GeometryCollection"}
_REF_KEYS = ("altitude_reference", "vertical_reference", "reference")
_GEOJSON_REFS: dict[str, AltRef] = {
    **dict.fromkeys(("agl", "aboveground", "abovegroundlevel", "relativetoground", "terrain", "ground"),
                    "agl"),
    **dict.fromkeys(("amsl", "msl", "abovemeansealevel", "egm96", "egm2008", "geoid", "orthometric",
                     "absolute", "asl"), "amsl"),
    **dict.fromkeys(("home", "relative", "relativetohome", "abovehome", "relativetostartpoint", "takeoff",
                     "relativetotakeoff", "ath"), "home"),
    **dict.fromkeys(("wgs84", "ellipsoid", "wgs84ellipsoid", "ellipsoidal", "hae", "ellipsoidheight"),
                    "ellipsoid"),
}
_CRS84 = {"urn:ogc:def:crs:ogc:1.3:crs84", "urn:ogc:def:crs:ogc::crs84", "epsg:4326", "crs84",
          "urn:ogc:def:crs:epsg::4326", "epsg:4979", "urn:ogc:def:crs:epsg::4979"}


def _read_geojson(data: bytes) -> Mission:
    doc = _parse_json(data)
    if not isinstance(doc, Mapping):
        raise InvalidInput(f"must be a GeoJSON object, got {type(doc).__name__}", _FILE)
    p = _Problems()
    notes: list[str] = []
    _geojson_crs(doc)
    kind = doc.get("type")
    points: list[MissionPoint] = []
    speed: float | None = None
    if kind == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list) or not feats:
            raise InvalidInput("must be a non-empty list of Features", "features")
        if len(feats) > MAX_POINTS:
            raise _too_many(len(feats), "features")
        types = [_geometry_type(f) for f in feats]
        lines = [k for k, t in enumerate(types) if t == "LineString"]
        marks = [k for k, t in enumerate(types) if t == "Point"]
        if len(lines) > 1:
            raise InvalidInput(f"has {len(lines)} LineString features ({_list(lines)}); a mission is one",
                               "features")
        if lines:
            k = lines[0]
            props = _properties(feats[k], f"features[{k}]")
            ref = _geojson_ref(props, doc, f"features[{k}].properties", p, notes)
            points = _geojson_line(feats[k]["geometry"], f"features[{k}].geometry", ref, p)
            speed = _geojson_speed(props, f"features[{k}].properties", p)
            if len(feats) > 1:
                notes.append(f"ignored {len(feats) - 1} feature(s) other than the LineString")
        elif marks:
            refs: set[AltRef | None] = set()
            for k in marks:
                props = _properties(feats[k], f"features[{k}]")
                ref = _geojson_ref(props, doc, f"features[{k}].properties", p, [])
                refs.add(ref)
                base = f"features[{k}].geometry.coordinates"
                pt = _geojson_position(feats[k]["geometry"].get("coordinates"), base, ref, k, p)
                if pt is not None:
                    points.append(pt)
            if len(refs) > 1 and None not in refs:
                notes.append(f"the Point features give several altitude references: {sorted(refs)}")
            if not any(_ref_value(_properties(feats[k], "")) for k in marks) and not _ref_value(doc):
                notes.append(_DEFAULT_REF_NOTE)
            if len(marks) < len(feats):
                notes.append(f"ignored {len(feats) - len(marks)} feature(s) other than Points")
        else:
            bad = next(k for k, t in enumerate(types) if t not in ("LineString", "Point"))
            _bad_geometry(feats[bad], f"features[{bad}]")
    elif kind == "Feature":
        geom = doc.get("geometry")
        props = _properties(doc, "")
        if _geometry_type(doc) != "LineString":
            _bad_geometry(doc, "")
        ref = _geojson_ref(props, {}, "properties", p, notes)
        points = _geojson_line(geom, "geometry", ref, p)  # type: ignore[arg-type]
        speed = _geojson_speed(props, "properties", p)
    elif kind == "LineString":
        ref = _geojson_ref({}, doc, "properties", p, notes)
        points = _geojson_line(doc, "", ref, p)
    else:
        raise InvalidInput(f"must be a FeatureCollection, Feature or LineString, got {_show(kind)}", "type")
    p.check()
    return _finish("geojson", points, None, speed, notes, "geometry.coordinates")


_DEFAULT_REF_NOTE = ("no altitude_reference / vertical_reference property: heights taken as AMSL (RFC 7946 "
                     "says above the WGS 84 ellipsoid; most tools write AMSL)")


def _geojson_crs(doc: Mapping) -> None:
    crs = doc.get("crs")
    if crs is None:
        return
    name = crs.get("properties", {}).get("name") if isinstance(crs, Mapping) else None
    if not isinstance(crs.get("properties") if isinstance(crs, Mapping) else None, Mapping) or \
            not isinstance(name, str) or name.strip().lower() not in _CRS84:
        raise InvalidInput(f"must name lon/lat (CRS84 / EPSG:4326), got {_show(name if name else crs)}",
                           "crs")


def _geometry_type(feat: Any) -> str | None:
    geom = feat.get("geometry") if isinstance(feat, Mapping) else None
    return geom.get("type") if isinstance(geom, Mapping) else None


def _bad_geometry(feat: Any, base: str) -> None:
    prefix = f"{base}." if base else ""
    if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
        raise InvalidInput("must be a GeoJSON Feature", base or "type")
    geom = feat.get("geometry")
    if not isinstance(geom, Mapping):
        raise InvalidInput("must be a LineString or Point geometry", f"{prefix}geometry")
    raise InvalidInput(f"must be LineString (or Point features in order), got {_show(geom.get('type'))}",
                       f"{prefix}geometry.type")


def _properties(feat: Any, base: str) -> Mapping:
    props = feat.get("properties") if isinstance(feat, Mapping) else None
    if props is None:
        return {}
    if not isinstance(props, Mapping):
        raise InvalidInput("must be an object", f"{base}.properties" if base else "properties")
    if props.get("coordinate_system") and "local" in str(props.get("coordinate_system")):
        raise InvalidInput(f"says {_show(props.get('coordinate_system'))}: positions must be lon/lat",
                           f"{base}.properties.coordinate_system" if base else "properties.coordinate_system")
    return props


def _ref_value(props: Mapping) -> tuple[str, Any] | None:
    return next(((key, props[key]) for key in _REF_KEYS if props.get(key) is not None), None)


def _geojson_ref(props: Mapping, doc: Mapping, base: str, p: _Problems, notes: list[str]) -> AltRef | None:
    found = _ref_value(props) or _ref_value(doc.get("properties") if isinstance(doc.get("properties"),
                                                                                  Mapping) else {})
    if found is None:
        notes.append(_DEFAULT_REF_NOTE)
        return "amsl"
    key, value = found
    ref = _GEOJSON_REFS.get(re.sub(r"[^a-z0-9]", "", str(value).lower()))
    if ref is None:
        p.add(f"{base}.{key}",
              f"must name AGL, AMSL, home (relative) or WGS84 (ellipsoid), got {_show(value)}")
    return ref


def _geojson_speed(props: Mapping, base: str, p: _Problems) -> float | None:
    value = props.get("speed_mps")
    return None if value is None else _number(value, f"{base}.speed_mps", p, positive=True)


def _geojson_line(geom: Mapping, base: str, ref: AltRef | None, p: _Problems) -> list[MissionPoint]:
    field = f"{base}.coordinates" if base else "coordinates"
    coords = geom.get("coordinates")
    if not isinstance(coords, list):
        raise InvalidInput("must be a list of [lon, lat(, h)] positions", field)
    if not coords:
        raise InvalidInput("LineString is empty", field)
    if len(coords) > MAX_POINTS:
        raise _too_many(len(coords), field)
    out = []
    for i, c in enumerate(coords):
        pt = _geojson_position(c, f"{field}[{i}]", ref, i, p)
        if pt is not None:
            out.append(pt)
    return out


def _geojson_position(c: Any, field: str, ref: AltRef | None, index: int,
                      p: _Problems) -> MissionPoint | None:
    if not isinstance(c, list) or len(c) < 2:
        p.add(field, f"must be [lon, lat] or [lon, lat, h], got {_show(c)}")
        return None
    ll = _lonlat(c[0], c[1], (field, field), p)
    alt = None
    if len(c) >= 3:
        alt = _number(c[2], field, p, "h: ")
        if alt is None:
            return None
    if ll is None or ref is None:
        return None
    return MissionPoint(ll[0], ll[1], alt, ref, index=index)
