"""Geozone files -> :class:`~covpath.airspace.zones.ZoneSet`: :func:`read_zones` reads EUROCAE ED-269,
GeoJSON and ASTM F3548-21 documents (JSON, UTF-8) into covpath's zone model.

The input is untrusted: at most :data:`MAX_BYTES` of text, :data:`MAX_ZONES` zones and
:data:`MAX_VERTICES` polygon vertices in all (:class:`~covpath.errors.InputTooLarge` beyond). Every
other problem of a file is collected and raised at once as one :class:`~covpath.errors.InvalidInput`
(``InvalidInput.many``) whose ``problems`` hold each ``(field, reason)``; a field is a path into the
document, e.g. ``features[3].geometry[0].lowerLimit``, ``features[1].properties.upper_m`` or
``volumes[2].time_end.value`` (``data`` for the file as a whole). Checked: JSON syntax (no NaN or
Infinity), the structure below, finite numbers, lon in [-180, 180] and lat in [-90, 90] (lon/lat
coordinates), rings of at least 3 distinct vertices, polygons that do not intersect themselves (shapely
``is_valid``; the reason is its ``explain_validity``), upper limit above the lower one (same
reference), known codes, times with a time zone and ends after starts, unique zone ids, at least one
zone. Times are stored in UTC (so equal content gives an equal ``zone_set_id``).

``format=None`` detects the format: ED-269 (an object whose ``features`` have a ``geometry`` list, or a
``restriction`` / ``zoneAuthority`` member), F3548 (an object with ``volumes``, ``off_nominal_volumes``,
``extents``, ``volume``, ``reference`` + ``details``, ``operational_intent`` or ``constraint``, or a
list whose items have a ``volume``), else GeoJSON.

**ED-269** (EUROCAE ED-269 "UAS Geographical Zones", ``{"title", "description", "features":
[UASZoneVersion, ...]}``; ``source="ed269"``, EPSG:4326):

- each item of a feature's ``geometry`` list (``UASZoneAirspaceVolume``) is one :class:`Zone`, with id
  ``identifier``, then ``identifier#2``, ``identifier#3``, ... for the next items;
- ``name`` -> ``name``, ``restriction`` (``PROHIBITED``, ``REQ_AUTHORISATION``, ``CONDITIONAL``,
  ``NO_RESTRICTION``) -> ``restriction``, ``message`` -> ``message``; country, type, reason,
  restrictionConditions, zoneAuthority and the other members are not kept;
- ``lowerLimit`` / ``upperLimit`` in ``uomDimensions`` (``M``, or ``FT`` x 0.3048) -> ``lower_m`` /
  ``upper_m`` (missing: 0 / 100 000 m, i.e. from the reference surface / unlimited), with
  ``lowerVerticalReference`` / ``upperVerticalReference`` (``AGL``, ``AMSL``, ``WGS84``) ->
  ``lower_ref`` / ``upper_ref``;
- ``horizontalProjection`` ``{"type": "Polygon", "coordinates": [[[lon, lat], ...]]}`` (closed rings,
  exterior first) -> ``polygons``; ``{"type": "Circle", "center": [lon, lat], "radius": r}`` (``r`` in
  ``uomDimensions``) -> ``circle``;
- ``applicability`` -> ``windows``: none (or any item with ``permanent: "YES"``) -> permanent (no
  window); else per item ``startDateTime`` .. ``endDateTime`` (RFC 3339 with a time zone; either may be
  missing), and for each ``schedule`` entry one window with ``day`` (``MON`` .. ``SUN``, ``ANY`` = every
  day) and ``startTime`` .. ``endTime`` (``hh:mm[:ss[.f]]`` with ``Z``, ``+hh:mm`` or ``+hhmm``; none =
  UTC; ``24:00`` as an end; an end at or before the start runs past midnight), converted to UTC: the
  days move with the start when the conversion crosses midnight (``SAT 01:00+02:00`` -> ``FRI 23:00``).

**GeoJSON** (RFC 7946 FeatureCollection, Feature, or a bare Polygon / MultiPolygon; ``source="geojson"``):

- coordinates are lon/lat unless a legacy ``crs`` member (``{"type": "name", "properties": {"name":
  "EPSG:31370"}}``, or ``urn:ogc:def:crs:EPSG::31370``) names a projected CRS in metres, which becomes
  ``crs_epsg`` (one CRS for all features);
- a Polygon is one polygon (rings must be closed), a MultiPolygon one zone of several polygons, a Point
  with a ``radius_m`` property a circle;
- properties: ``id`` (else the feature's ``id``, else ``zone-<n>``, n from 1), ``name``,
  ``restriction`` (default ``PROHIBITED``), ``lower_m`` (default 0), ``upper_m`` (default 100 000 m,
  unlimited), ``reference`` (default ``AGL``) or ``lower_reference`` / ``upper_reference``, ``message``;
  and for one time window ``start`` / ``end`` (RFC 3339), ``days`` (a list or ``"MON,TUE"``),
  ``daily_start`` / ``daily_end`` (as ED-269's times, converted to UTC; ``days`` alone: whole UTC days).

**F3548** (ASTM F3548-21 UTM API ``Volume4D``; ``source="f3548"``): a list of Volume4D, an
``OperationalIntentDetails`` (``volumes``, ``off_nominal_volumes``, ``priority``), an
``OperationalIntent`` (``reference`` + ``details``), a ``ConstraintDetails`` (``volumes``, ``type``,
``geozone``) or ``Constraint``, the ``operational_intent`` / ``constraint`` of a GET response, a
reference's ``extents``, or one Volume4D:

- each Volume4D is one zone, id ``<base>/<k>`` (``<base>/off_nominal/<k>`` for off-nominal volumes),
  ``<base>`` the ``reference.id``, else ``constraint`` for a constraint, else ``intent`` (the fields of
  a bare list's items are ``volumes[k]...``);
- restriction ``PROHIBITED`` (a constraint's ``geozone`` gives its ``restriction``, ``name`` and
  ``message``);
- ``volume.outline_polygon.vertices`` ``[{"lng", "lat"}, ...]`` (an open ring: closed here) ->
  ``polygons``; ``volume.outline_circle`` (``center``, ``radius`` in ``M`` or ``FT``) -> ``circle``;
- ``altitude_lower`` / ``altitude_upper`` (``value``, ``reference`` ``W84`` -> ``WGS84``, ``units``
  ``M`` or ``FT``) -> limits (missing: 0 m AGL / unlimited in the lower limit's reference);
- ``time_start`` / ``time_end`` (``value`` RFC 3339) -> one window (either side may be open; neither:
  permanent).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, time
from typing import Any, Literal

import pydantic
import shapely
import shapely.errors
import shapely.validation
from pyproj import CRS
from pyproj.exceptions import CRSError

from covpath.airspace.zones import WEEKDAYS, TimeWindow, Zone, ZoneSet
from covpath.errors import InputTooLarge, InvalidInput

__all__ = ["FEET", "MAX_BYTES", "MAX_VERTICES", "MAX_ZONES", "ZoneFormat", "read_zones"]

ZoneFormat = Literal["geojson", "ed269", "f3548"]

MAX_BYTES = 10_000_000
"""Largest file read (bytes of UTF-8 text; characters for a ``str``)."""
MAX_ZONES = 10_000
"""Most zones in one file."""
MAX_VERTICES = 100_000
"""Most polygon vertices in one file, all zones together."""
FEET = 0.3048
"""Metres in a foot."""

_UNLIMITED_M = 100_000.0
_MIN_M, _MAX_M = -1_000.0, 100_000.0
_MAX_RADIUS_M = 1_000_000.0
_MAX_ID, _MAX_NAME, _MAX_MESSAGE = 128, 256, 2000
_RESTRICTIONS = ("PROHIBITED", "REQ_AUTHORISATION", "CONDITIONAL", "NO_RESTRICTION")
_REFERENCES = ("AGL", "AMSL", "WGS84")
_DAY_S = 86_400
_CLOCK = re.compile(r"(\d{2}):(\d{2})(?::(\d{2})(?:[.,](\d{1,9}))?)?(Z|[+-]\d{2}(?::?\d{2})?)?")
_EPSG_NAME = re.compile(
    r"(?:EPSG:{1,2}|URN:OGC:DEF:CRS:EPSG:[\d.]*:|HTTPS?://WWW\.OPENGIS\.NET/DEF/CRS/EPSG/[\d.]+/)(\d{1,6})"
)
_CRS84 = re.compile(r"(?:URN:OGC:DEF:CRS:OGC:[\d.]*:|HTTPS?://WWW\.OPENGIS\.NET/DEF/CRS/OGC/[\d.]+/)?CRS84")
_F3548_KEYS = ("volumes", "off_nominal_volumes", "extents", "volume", "details", "operational_intent",
               "constraint")

_Problems = list[tuple[str | None, str]]


@dataclass
class _Ctx:
    """The state of one read: the problems found, the vertices counted, the coordinates' kind."""

    problems: _Problems = field(default_factory=list)
    vertices: int = 0
    lonlat: bool = True
    """Whether coordinates are lon/lat degrees (range-checked) rather than projected metres."""

    def get(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, or None with its problem recorded (a size limit is raised at once)."""
        try:
            return fn(*args)
        except InputTooLarge:
            raise
        except InvalidInput as exc:
            self.problems.extend(exc.problems)
            return None

    def add(self, where: str | None, reason: str) -> None:
        self.problems.append((where, reason))

    def count(self, n: int, where: str) -> None:
        self.vertices += n
        if self.vertices > MAX_VERTICES:
            raise InputTooLarge(f"the file has more than {MAX_VERTICES} polygon vertices", where)


@dataclass
class _Draft:
    """A zone before validation, and where each of its fields came from (for error messages)."""

    where: str
    fields: dict[str, Any]
    sources: dict[str, str]


def read_zones(data: bytes | str, format: ZoneFormat | None = None, name: str = "zones") -> ZoneSet:
    """The :class:`~covpath.airspace.zones.ZoneSet` of a geozone file.

    ``data`` is the file's content (UTF-8 bytes, or text; never a path); ``format`` is ``"ed269"``,
    ``"geojson"`` or ``"f3548"`` (None: detected, see the module docstring); ``name`` names the set.
    Raises :class:`~covpath.errors.InputTooLarge` beyond the size limits and
    :class:`~covpath.errors.InvalidInput` with every problem of the file in ``problems``.
    """
    if format is not None and format not in ("geojson", "ed269", "f3548"):
        raise InvalidInput(f"must be 'geojson', 'ed269' or 'f3548', got {str(format)[:40]!r}", "format")
    if not isinstance(name, str) or not _text(name, "name", _MAX_NAME):
        raise InvalidInput(f"must be a text of 1 to {_MAX_NAME} characters", "name")
    doc = _parse_json(_text_of(data))
    fmt: ZoneFormat = format or _detect(doc)
    ctx = _Ctx()
    drafts: list[_Draft] = []
    crs_epsg = 4326
    try:
        if fmt == "ed269":
            drafts = _ed269(doc, ctx)
        elif fmt == "f3548":
            drafts = _f3548(doc, ctx)
        else:
            crs_epsg, drafts = _geojson(doc, ctx)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError, RecursionError,
            shapely.errors.ShapelyError) as exc:  # a safety net: every expected problem is named above
        ctx.add("data", f"cannot be read as {fmt}: {_short(exc)}")
    zones = _build(drafts, ctx) if not ctx.problems else []
    if not ctx.problems and not zones:
        ctx.add("data", "has no zone (at least one is needed)")
    if ctx.problems:
        raise InvalidInput.many(ctx.problems)
    try:
        return ZoneSet(name=name.strip(), source=fmt, crs_epsg=crs_epsg, zones=tuple(zones))
    except pydantic.ValidationError as exc:
        raise InvalidInput.many([_pydantic_problem(e, {"name": "name", "crs_epsg": "crs"})
                                 for e in exc.errors()]) from exc


# ---------------------------------------------------------------------------------------------------
# text, JSON, detection


def _text_of(data: Any) -> str:
    if isinstance(data, str):
        if len(data) > MAX_BYTES:
            raise InputTooLarge(f"is larger than {MAX_BYTES} characters", "data")
        return data.lstrip("\ufeff")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidInput(f"must be bytes or str, got {type(data).__name__}", "data")
    raw = bytes(data)
    if len(raw) > MAX_BYTES:
        raise InputTooLarge(f"is larger than {MAX_BYTES} bytes ({len(raw)})", "data")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"is not UTF-8 text: {_short(exc)}", "data") from exc


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _parse_json(text: str) -> Any:
    if not text.strip():
        raise InvalidInput("is empty", "data")
    try:
        return json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise InvalidInput(f"is not valid JSON: {_short(exc)}", "data") from exc


def _detect(doc: Any) -> ZoneFormat:
    """The format of a parsed document (see the module docstring)."""
    if isinstance(doc, list):
        first = doc[0] if doc else None
        return "f3548" if isinstance(first, Mapping) and "volume" in first else "geojson"
    if not isinstance(doc, Mapping):
        return "geojson"
    feats = doc.get("features")
    if isinstance(feats, list):
        for f in feats[:100]:
            if isinstance(f, Mapping) and (
                isinstance(f.get("geometry"), list) or "restriction" in f or "zoneAuthority" in f
            ):
                return "ed269"
        return "geojson" if "type" in doc or not ("title" in doc or "description" in doc) else "ed269"
    if any(k in doc for k in _F3548_KEYS):
        return "f3548"
    return "geojson"


# ---------------------------------------------------------------------------------------------------
# values


def _obj(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise InvalidInput(f"must be an object, got {_kind(value)}", where)
    return value


def _arr(value: Any, where: str, nonempty: bool = True) -> list[Any]:
    if not isinstance(value, list):
        raise InvalidInput(f"must be a list, got {_kind(value)}", where)
    if nonempty and not value:
        raise InvalidInput("is empty", where)
    return value


def _num(value: Any, where: str) -> float:
    """A finite JSON number (not a boolean, not a numeric text)."""
    if value is None:
        raise InvalidInput("is missing", where)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInput(f"must be a number, got {_kind(value)}", where)
    try:
        out = float(value)
    except OverflowError as exc:  # an integer beyond a float's range
        raise InvalidInput("must be finite (the number is too large)", where) from exc
    if not math.isfinite(out):
        raise InvalidInput(f"must be finite, got {value!r}", where)
    return out


def _text(value: Any, where: str, max_len: int) -> str:
    """A text member ('' when missing or null)."""
    if value is None:
        return ""
    if not isinstance(value, str):
        raise InvalidInput(f"must be a text, got {_kind(value)}", where)
    out = value.strip()
    if len(out) > max_len:
        raise InvalidInput(f"is longer than {max_len} characters ({len(out)})", where)
    try:
        out.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise InvalidInput("is not valid Unicode text (a lone surrogate)", where) from exc
    return out


def _ident(value: Any, where: str) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    if not isinstance(value, str):
        raise InvalidInput("is missing" if value is None else f"must be a text, got {_kind(value)}", where)
    out = _text(value, where, _MAX_ID)
    if not out:
        raise InvalidInput("is empty", where)
    return out


def _code(value: Any, where: str, allowed: tuple[str, ...], default: str | None = None) -> str:
    """One of ``allowed`` (case-insensitive); ``default`` when missing (None: required)."""
    if value is None and default is not None:
        return default
    if not isinstance(value, str) or value.strip().upper() not in allowed:
        got = "nothing" if value is None else repr(value)[:60]
        raise InvalidInput(f"must be one of {', '.join(allowed)}, got {got}", where)
    return value.strip().upper()


def _limit_m(value: float, where: str) -> float:
    if not _MIN_M <= value <= _MAX_M:
        raise InvalidInput(f"must be between {_MIN_M:g} and {_MAX_M:g} m, got {value:g} m", where)
    return value


def _radius_m(value: float, where: str) -> float:
    if not 0.0 < value <= _MAX_RADIUS_M:
        raise InvalidInput(f"must be above 0 and at most {_MAX_RADIUS_M:g} m, got {value:g} m", where)
    return value


# ---------------------------------------------------------------------------------------------------
# coordinates and shapes


def _check_lonlat(x: float, y: float, where: str, ctx: _Ctx) -> None:
    if not ctx.lonlat:
        return
    if not -180.0 <= x <= 180.0:
        raise InvalidInput(f"longitude must be in [-180, 180], got {x:g}", where)
    if not -90.0 <= y <= 90.0:
        raise InvalidInput(f"latitude must be in [-90, 90], got {y:g}", where)


def _position(value: Any, where: str, ctx: _Ctx) -> tuple[float, float]:
    """``[x, y]`` or ``[x, y, z]`` (z ignored)."""
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise InvalidInput(f"must be a position [x, y] or [x, y, z], got {_kind(value)}", where)
    x, y = _num(value[0], f"{where}[0]"), _num(value[1], f"{where}[1]")
    if len(value) == 3:
        _num(value[2], f"{where}[2]")
    _check_lonlat(x, y, where, ctx)
    return x, y


def _latlng(value: Any, where: str, ctx: _Ctx) -> tuple[float, float]:
    """An F3548 ``LatLngPoint`` ``{"lng", "lat"}`` as ``(lng, lat)``."""
    point = _obj(value, where)
    x, y = _num(point.get("lng"), f"{where}.lng"), _num(point.get("lat"), f"{where}.lat")
    _check_lonlat(x, y, where, ctx)
    return x, y


def _geojson_ring(value: Any, where: str, ctx: _Ctx) -> tuple[tuple[float, float], ...] | None:
    """A closed GeoJSON linear ring (None: problems recorded)."""
    pts = ctx.get(_arr, value, where)
    if pts is None:
        return None
    ctx.count(len(pts), where)
    found = len(ctx.problems)
    ring = tuple(ctx.get(_position, p, f"{where}[{i}]", ctx) for i, p in enumerate(pts))
    if len(ctx.problems) > found:
        return None
    if len(ring) < 4 or ring[0] != ring[-1]:
        ctx.add(where, "must be a closed ring (its first and last positions equal, at least 4 positions)")
        return None
    return ring if ctx.get(_distinct, ring, where) else None


def _distinct(ring: tuple[tuple[float, float], ...], where: str) -> bool:
    n = len(set(ring[:-1]))
    if n < 3:
        raise InvalidInput(f"must have at least 3 distinct vertices, has {n}", where)
    return True


def _valid_polygon(rings: tuple[tuple[tuple[float, float], ...], ...], where: str) -> bool:
    """Check a polygon with shapely (self-intersections, holes outside, ...)."""
    try:
        poly = shapely.Polygon(rings[0], rings[1:])
        ok = bool(poly.is_valid)
        why = "" if ok else shapely.validation.explain_validity(poly)
    except (shapely.errors.ShapelyError, ValueError) as exc:
        raise InvalidInput(f"is not a valid polygon: {_short(exc)}", where) from exc
    if not ok:
        raise InvalidInput(f"is not a valid polygon: {why}", where)
    return True


def _geojson_polygon(value: Any, where: str, ctx: _Ctx) -> tuple[tuple[tuple[float, float], ...], ...] | None:
    """A GeoJSON Polygon's coordinates: closed rings, the exterior first (None: problems recorded)."""
    rings_in = ctx.get(_arr, value, where)
    if rings_in is None:
        return None
    rings = [_geojson_ring(ring, f"{where}[{r}]", ctx) for r, ring in enumerate(rings_in)]
    if any(r is None for r in rings):
        return None
    out = tuple(r for r in rings if r is not None)
    return out if ctx.get(_valid_polygon, out, where) else None


# ---------------------------------------------------------------------------------------------------
# times


def _instant(value: Any, where: str) -> datetime:
    """An RFC 3339 date-time with a time zone, in UTC."""
    if not isinstance(value, str) or not value.strip():
        got = "nothing" if value is None else _kind(value)
        raise InvalidInput(f"must be an RFC 3339 date-time text, got {got}", where)
    s = value.strip().upper()
    try:
        if len(s) > 64 or len(s) < 16:
            raise ValueError(s)
        dt = datetime.fromisoformat(s)
    except ValueError as exc:
        raise InvalidInput(f"is not an RFC 3339 date-time: {value[:64]!r}", where) from exc
    if dt.tzinfo is None or dt.utcoffset() is None:
        raise InvalidInput(f"needs a time zone ('Z' or '+hh:mm'), got {value[:64]!r}", where)
    try:
        return dt.astimezone(UTC)
    except OverflowError as exc:
        raise InvalidInput(f"is out of range: {value[:64]!r}", where) from exc


def _clock(value: Any, where: str, end: bool = False) -> int:
    """A time of day ``hh:mm[:ss[.f]][Z|+hh:mm]`` as microseconds after midnight UTC (may be negative or
    past a day: the caller wraps it); ``24:00`` only as an end."""
    if not isinstance(value, str):
        got = "nothing" if value is None else _kind(value)
        raise InvalidInput(f"must be a time of day text 'hh:mm[:ss][Z|+hh:mm]', got {got}", where)
    m = _CLOCK.fullmatch(value.strip().upper())
    if m is None:
        raise InvalidInput(f"is not a time of day 'hh:mm[:ss][Z|+hh:mm]': {value[:40]!r}", where)
    hh, mm, ss = int(m[1]), int(m[2]), int(m[3] or 0)
    frac = int((m[4] or "0")[:6].ljust(6, "0"))
    if mm > 59 or ss > 59 or hh > 24 or (hh == 24 and (mm or ss or frac or not end)):
        raise InvalidInput(f"is not a valid time of day: {value[:40]!r}", where)
    offset_min = 0
    tz = m[5]
    if tz and tz != "Z":
        digits = tz[1:].replace(":", "")
        oh, om = int(digits[:2]), int(digits[2:] or 0)
        if oh > 23 or om > 59:
            raise InvalidInput(f"has an invalid UTC offset: {value[:40]!r}", where)
        offset_min = (oh * 60 + om) * (1 if tz[0] == "+" else -1)
    return ((hh * 60 + mm - offset_min) * 60 + ss) * 1_000_000 + frac


def _days(value: Any, where: str) -> tuple[str, ...] | None:
    """Weekdays from a list or ``"MON,TUE"`` (None: every day, for ``ANY``)."""
    items = value.split(",") if isinstance(value, str) else value
    if not isinstance(items, list) or not items:
        raise InvalidInput("must be a non-empty list of days (MON .. SUN or ANY)", where)
    out: list[str] = []
    for i, d in enumerate(items):
        day = _code(d, f"{where}[{i}]" if isinstance(value, list) else where, (*WEEKDAYS, "ANY"))
        if day == "ANY":
            return None
        if day not in out:
            out.append(day)
    return tuple(sorted(out, key=WEEKDAYS.index))


def _daily(days: tuple[str, ...] | None, start_us: int, end_us: int) -> dict[str, Any]:
    """The UTC daily period of local ``[start, end]`` on ``days`` (microseconds from midnight UTC)."""
    day_us = _DAY_S * 1_000_000
    shift, ds = divmod(start_us, day_us)
    dur = (end_us - start_us) % day_us  # 0: a whole day (the model runs daily_end <= daily_start on)
    de = (ds + dur) % day_us
    if days is not None and shift:
        days = tuple(sorted({WEEKDAYS[(WEEKDAYS.index(d) + shift) % 7] for d in days}, key=WEEKDAYS.index))
    return {"days": days, "daily_start": _us_time(ds), "daily_end": _us_time(de)}


def _us_time(us: int) -> time:
    s, micro = divmod(us, 1_000_000)
    return time(s // 3600, (s // 60) % 60, s % 60, micro)


def _window(ctx: _Ctx, start: datetime | None, end: datetime | None, end_where: str,
            **daily: Any) -> TimeWindow | None:
    if start is not None and end is not None and end <= start:
        ctx.add(end_where, f"must be after the start ({start.isoformat()}), got {end.isoformat()}")
        return None
    try:
        return TimeWindow(start=start, end=end, **daily)
    except pydantic.ValidationError as exc:
        for e in exc.errors():
            ctx.add(end_where, str(e.get("msg", "invalid")))
        return None


# ---------------------------------------------------------------------------------------------------
# building zones


def _build(drafts: list[_Draft], ctx: _Ctx) -> list[Zone]:
    """The zones of the drafts: duplicate ids and the model's own checks are problems too."""
    if len(drafts) > MAX_ZONES:
        raise InputTooLarge(f"the file has {len(drafts)} zones, more than {MAX_ZONES}", "data")
    seen: dict[str, str] = {}
    out: list[Zone] = []
    for d in drafts:
        zid = d.fields["id"]
        id_where = d.sources.get("id", d.where)
        if len(zid) > _MAX_ID:
            ctx.add(id_where, f"gives the zone id {zid[:40]!r}..., longer than {_MAX_ID} characters")
            continue
        if zid in seen:
            ctx.add(id_where, f"zone id {zid!r} appears twice (also at {seen[zid]})")
            continue
        seen[zid] = id_where
        try:
            out.append(Zone(**d.fields))
        except pydantic.ValidationError as exc:
            ctx.problems.extend(_pydantic_problem(e, d.sources, d.where) for e in exc.errors())
    return out


def _pydantic_problem(err: Any, sources: Mapping[str, str], where: str = "data") -> tuple[str, str]:
    loc = err.get("loc", ())
    key = str(loc[0]) if loc else ""
    msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
    return sources.get(key, where), msg


def _vertical(ctx: _Ctx, lower: tuple[float, str] | None, upper: tuple[float, str] | None,
              upper_where: str) -> dict[str, Any] | None:
    """``lower_m``/``lower_ref``/``upper_m``/``upper_ref`` with the upper-above-lower check."""
    if lower is None or upper is None:
        return None
    if lower[1] == upper[1] and upper[0] <= lower[0]:
        ctx.add(upper_where, f"upper limit {upper[0]:g} m {upper[1]} must be above the lower limit "
                             f"{lower[0]:g} m {lower[1]}")
        return None
    return {"lower_m": lower[0], "lower_ref": lower[1], "upper_m": upper[0], "upper_ref": upper[1]}


# ---------------------------------------------------------------------------------------------------
# ED-269


def _ed269(doc: Any, ctx: _Ctx) -> list[_Draft]:
    root = ctx.get(_obj, doc, "data")
    if root is None:
        return []
    feats = ctx.get(_arr, root.get("features"), "features")
    if feats is None:
        return []
    n = sum(len(f["geometry"]) if isinstance(f, Mapping) and isinstance(f.get("geometry"), list) else 1
            for f in feats)
    if n > MAX_ZONES:
        raise InputTooLarge(f"the file has {n} zones, more than {MAX_ZONES}", "features")
    drafts: list[_Draft] = []
    for k, feat in enumerate(feats):
        drafts.extend(_ed269_feature(feat, f"features[{k}]", ctx))
    return drafts


def _ed269_feature(value: Any, where: str, ctx: _Ctx) -> list[_Draft]:
    feat = ctx.get(_obj, value, where)
    if feat is None:
        return []
    found = len(ctx.problems)
    ident = ctx.get(_ident, feat.get("identifier"), f"{where}.identifier")
    name = ctx.get(_text, feat.get("name"), f"{where}.name", _MAX_NAME)
    restriction = ctx.get(_code, feat.get("restriction"), f"{where}.restriction", _RESTRICTIONS)
    message = ctx.get(_text, feat.get("message"), f"{where}.message", _MAX_MESSAGE)
    windows = _ed269_windows(feat.get("applicability"), f"{where}.applicability", ctx)
    geoms = ctx.get(_arr, feat.get("geometry"), f"{where}.geometry")
    shapes = [_ed269_volume(g, f"{where}.geometry[{j}]", ctx) for j, g in enumerate(geoms or [])]
    if len(ctx.problems) > found:
        return []
    drafts = []
    for j, shape in enumerate(shapes):
        gw = f"{where}.geometry[{j}]"
        fields = {"id": ident if j == 0 else f"{ident}#{j + 1}", "name": name, "restriction": restriction,
                  "message": message, "windows": windows, **shape}
        sources = {"id": f"{where}.identifier", "name": f"{where}.name",
                   "restriction": f"{where}.restriction", "message": f"{where}.message",
                   "windows": f"{where}.applicability",
                   "polygons": f"{gw}.horizontalProjection", "circle": f"{gw}.horizontalProjection",
                   "lower_m": f"{gw}.lowerLimit", "upper_m": f"{gw}.upperLimit",
                   "lower_ref": f"{gw}.lowerVerticalReference", "upper_ref": f"{gw}.upperVerticalReference"}
        drafts.append(_Draft(gw, fields, sources))
    return drafts


def _ed269_volume(value: Any, where: str, ctx: _Ctx) -> dict[str, Any]:
    vol = ctx.get(_obj, value, where)
    if vol is None:
        return {}
    found = len(ctx.problems)
    uom = ctx.get(_code, vol.get("uomDimensions"), f"{where}.uomDimensions", ("M", "FT"))
    factor = FEET if uom == "FT" else 1.0

    def limit(key: str, ref_key: str, default: float) -> tuple[float, str] | None:
        ref = ctx.get(_code, vol.get(ref_key), f"{where}.{ref_key}", _REFERENCES)
        raw = vol.get(key)
        value = default if raw is None else ctx.get(_num, raw, f"{where}.{key}")
        if value is not None and raw is not None:
            value = ctx.get(_limit_m, value * factor, f"{where}.{key}")
        return None if value is None or ref is None else (value, ref)

    lower = limit("lowerLimit", "lowerVerticalReference", 0.0)
    upper = limit("upperLimit", "upperVerticalReference", _UNLIMITED_M)
    shape = _ed269_projection(vol.get("horizontalProjection"), f"{where}.horizontalProjection", factor, ctx)
    if len(ctx.problems) > found or uom is None:
        return {}
    vertical = _vertical(ctx, lower, upper, f"{where}.upperLimit")
    return {} if vertical is None or shape is None else {**shape, **vertical}


def _ed269_projection(value: Any, where: str, factor: float, ctx: _Ctx) -> dict[str, Any] | None:
    proj = ctx.get(_obj, value, where)
    if proj is None:
        return None
    kind = proj.get("type")
    if kind == "Polygon":
        poly = _geojson_polygon(proj.get("coordinates"), f"{where}.coordinates", ctx)
        return None if poly is None else {"polygons": (poly,)}
    if kind == "Circle":
        center = ctx.get(_position, proj.get("center"), f"{where}.center", ctx)
        radius = ctx.get(_num, proj.get("radius"), f"{where}.radius")
        if radius is not None:
            radius = ctx.get(_radius_m, radius * factor, f"{where}.radius")
        if center is None or radius is None:
            return None
        return {"circle": {"center": center, "radius_m": radius}}
    ctx.add(f"{where}.type", f"must be 'Polygon' or 'Circle', got {repr(kind)[:40]}")
    return None


def _ed269_windows(value: Any, where: str, ctx: _Ctx) -> tuple[TimeWindow, ...]:
    if value is None:
        return ()
    items = ctx.get(_arr, value, where, False)
    windows: list[TimeWindow] = []
    permanent = False
    for j, item in enumerate(items or []):
        iw = f"{where}[{j}]"
        ap = ctx.get(_obj, item, iw)
        if ap is None:
            continue
        perm = ctx.get(_code, ap.get("permanent"), f"{iw}.permanent", ("YES", "NO"))
        if perm == "YES":
            permanent = True
            continue
        start = None if ap.get("startDateTime") is None else ctx.get(_instant, ap["startDateTime"],
                                                                      f"{iw}.startDateTime")
        end = None if ap.get("endDateTime") is None else ctx.get(_instant, ap["endDateTime"],
                                                                f"{iw}.endDateTime")
        if start is not None and end is not None and end <= start:
            ctx.add(f"{iw}.endDateTime",
                    f"must be after the start ({start.isoformat()}), got {end.isoformat()}")
            continue
        schedule = ap.get("schedule")
        periods = [] if schedule is None else ctx.get(_arr, schedule, f"{iw}.schedule", False)
        if not periods:
            w = _window(ctx, start, end, f"{iw}.endDateTime")
            windows.extend([w] if w is not None else [])
            continue
        for s, period in enumerate(periods):
            sw = f"{iw}.schedule[{s}]"
            p = ctx.get(_obj, period, sw)
            if p is None:
                continue
            found = len(ctx.problems)
            days = ctx.get(_days, p.get("day"), f"{sw}.day")
            t0 = ctx.get(_clock, p.get("startTime"), f"{sw}.startTime")
            t1 = ctx.get(_clock, p.get("endTime"), f"{sw}.endTime", True)
            if len(ctx.problems) > found or t0 is None or t1 is None:
                continue
            w = _window(ctx, start, end, f"{iw}.endDateTime", **_daily(days, t0, t1))
            windows.extend([w] if w is not None else [])
    return () if permanent else tuple(windows)


# ---------------------------------------------------------------------------------------------------
# GeoJSON


def _geojson(doc: Any, ctx: _Ctx) -> tuple[int, list[_Draft]]:
    root = ctx.get(_obj, doc, "data")
    if root is None:
        return 4326, []
    kind = root.get("type")
    crs_epsg = 4326
    member = root.get("crs")
    if member is not None:
        got = ctx.get(_crs, member, "crs")
        crs_epsg = 4326 if got is None else got
        ctx.lonlat = crs_epsg == 4326 if got is not None else False
    if kind == "FeatureCollection":
        feats = ctx.get(_arr, root.get("features"), "features")
        if feats is None:
            return crs_epsg, []
        if len(feats) > MAX_ZONES:
            raise InputTooLarge(f"the file has {len(feats)} zones, more than {MAX_ZONES}", "features")
        items = [(f, f"features[{k}]") for k, f in enumerate(feats)]
    elif kind == "Feature":
        items = [(root, "")]
    elif kind in ("Polygon", "MultiPolygon"):
        items = [({"type": "Feature", "geometry": root, "properties": {}}, "")]
    else:
        ctx.add("type", f"must be FeatureCollection, Feature, Polygon or MultiPolygon, got {repr(kind)[:40]}")
        return crs_epsg, []
    drafts = []
    for k, (feat, where) in enumerate(items):
        if where and isinstance(feat, Mapping) and feat.get("crs") is not None:
            got = ctx.get(_crs, feat["crs"], f"{where}.crs")
            if got is not None and got != crs_epsg:
                ctx.add(f"{where}.crs", f"names EPSG:{got}, but the file's coordinates are in "
                                        f"EPSG:{crs_epsg} (one CRS for all features)")
        d = _geojson_feature(feat, where, k, kind == "Polygon" or kind == "MultiPolygon", ctx)
        if d is not None:
            drafts.append(d)
    return crs_epsg, drafts


def _crs(value: Any, where: str) -> int:
    """The EPSG code of a legacy GeoJSON ``crs`` member: 4326 (lon/lat) or a projected CRS in metres."""
    member = _obj(value, where)
    props = member.get("properties")
    kind = member.get("type")
    if kind == "name" and isinstance(props, Mapping) and isinstance(props.get("name"), str):
        text = props["name"].strip().upper()
        if _CRS84.fullmatch(text):
            return 4326
        m = _EPSG_NAME.fullmatch(text)
        if m is None:
            raise InvalidInput(f"must name an EPSG CRS ('EPSG:<code>' or 'urn:ogc:def:crs:EPSG::<code>'), "
                               f"got {props['name'][:60]!r}", f"{where}.properties.name")
        epsg = int(m[1])
    elif kind == "EPSG" and isinstance(props, Mapping):
        epsg = props.get("code")
        if isinstance(epsg, bool) or not isinstance(epsg, int):
            raise InvalidInput("must be an integer EPSG code", f"{where}.properties.code")
    else:
        raise InvalidInput("must be {'type': 'name', 'properties': {'name': 'EPSG:<code>'}}", where)
    return _metric_crs(epsg, where)


def _metric_crs(epsg: int, where: str) -> int:
    if epsg == 4326:
        return 4326
    try:
        crs = CRS.from_epsg(epsg)
    except CRSError as exc:
        raise InvalidInput(f"EPSG:{epsg} is not a known CRS", where) from exc
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    if not horizontal.is_projected or any(ax.unit_conversion_factor != 1.0 for ax in horizontal.axis_info):
        raise InvalidInput(f"EPSG:{epsg} ({horizontal.name}) is neither lon/lat WGS 84 nor a projected CRS "
                           "in metres", where)
    if not 1024 <= epsg <= 999_999:
        raise InvalidInput(f"EPSG:{epsg} is out of the supported range of codes", where)
    return epsg


def _dot(where: str, key: str) -> str:
    """The field ``key`` of ``where`` (``""`` or ``"data"``: the document itself)."""
    return f"{where}.{key}" if where and where != "data" else key


def _geojson_feature(value: Any, where: str, k: int, bare: bool, ctx: _Ctx) -> _Draft | None:
    feat = ctx.get(_obj, value, where or "data")
    if feat is None:
        return None
    if feat.get("type") != "Feature":
        ctx.add(_dot(where, "type"), f"must be 'Feature', got {repr(feat.get('type'))[:40]}")
        return None
    found = len(ctx.problems)
    pw = _dot(where, "properties")
    props = {} if feat.get("properties") is None else ctx.get(_obj, feat.get("properties"), pw)
    gw = "" if bare else _dot(where, "geometry")
    geom = ctx.get(_obj, feat.get("geometry"), gw or "data")
    if props is None or geom is None:
        return None

    def p(key: str) -> str:
        return f"{pw}.{key}"

    if props.get("id") is not None:
        zid, id_where = ctx.get(_ident, props["id"], p("id")), p("id")
    elif feat.get("id") is not None:
        zid, id_where = ctx.get(_ident, feat["id"], _dot(where, "id")), _dot(where, "id")
    else:
        zid, id_where = f"zone-{k + 1}", where or "data"
    name = ctx.get(_text, props.get("name"), p("name"), _MAX_NAME)
    message = ctx.get(_text, props.get("message"), p("message"), _MAX_MESSAGE)
    restriction = ctx.get(_code, props.get("restriction"), p("restriction"), _RESTRICTIONS, "PROHIBITED")
    ref = ctx.get(_code, props.get("reference"), p("reference"), _REFERENCES, "AGL")
    lower_ref = ctx.get(_code, props.get("lower_reference"), p("lower_reference"), _REFERENCES, ref or "AGL")
    upper_ref = ctx.get(_code, props.get("upper_reference"), p("upper_reference"), _REFERENCES, ref or "AGL")

    def limit(key: str, default: float) -> float | None:
        if props.get(key) is None:
            return default
        v = ctx.get(_num, props[key], p(key))
        return None if v is None else ctx.get(_limit_m, v, p(key))

    lower_m, upper_m = limit("lower_m", 0.0), limit("upper_m", _UNLIMITED_M)
    shape = _geojson_shape(geom, gw, props, pw, ctx)
    windows = _geojson_windows(props, pw, ctx)
    if (len(ctx.problems) > found or lower_m is None or upper_m is None or lower_ref is None
            or upper_ref is None or shape is None):
        return None
    vertical = _vertical(ctx, (lower_m, lower_ref), (upper_m, upper_ref), p("upper_m"))
    if vertical is None:
        return None
    fields = {"id": zid, "name": name, "restriction": restriction, "message": message, "windows": windows,
              **shape, **vertical}
    sources = {"id": id_where, "name": p("name"), "restriction": p("restriction"), "message": p("message"),
               "windows": pw, "polygons": _dot(gw, "coordinates"), "circle": gw or "data",
               "lower_m": p("lower_m"), "upper_m": p("upper_m"), "lower_ref": p("lower_reference"),
               "upper_ref": p("upper_reference")}
    return _Draft(where or "data", fields, sources)


def _geojson_shape(geom: Mapping[str, Any], gw: str, props: Mapping[str, Any], pw: str,
                   ctx: _Ctx) -> dict[str, Any] | None:
    kind = geom.get("type")
    cw = _dot(gw, "coordinates")
    if kind == "Polygon":
        poly = _geojson_polygon(geom.get("coordinates"), cw, ctx)
        return None if poly is None else {"polygons": (poly,)}
    if kind == "MultiPolygon":
        parts = ctx.get(_arr, geom.get("coordinates"), cw)
        if parts is None:
            return None
        found = len(ctx.problems)
        polys = [_geojson_polygon(part, f"{cw}[{i}]", ctx) for i, part in enumerate(parts)]
        return None if len(ctx.problems) > found else {"polygons": tuple(polys)}
    if kind == "Point":
        center = ctx.get(_position, geom.get("coordinates"), cw, ctx)
        rw = f"{pw}.radius_m"
        if props.get("radius_m") is None:
            ctx.add(rw, "is missing: a Point zone is a circle of radius_m metres")
            return None
        radius = ctx.get(_num, props["radius_m"], rw)
        radius = None if radius is None else ctx.get(_radius_m, radius, rw)
        if center is None or radius is None:
            return None
        return {"circle": {"center": center, "radius_m": radius}}
    ctx.add(_dot(gw, "type"),
            f"must be Polygon, MultiPolygon or Point (with radius_m), got {repr(kind)[:40]}")
    return None


def _geojson_windows(props: Mapping[str, Any], pw: str, ctx: _Ctx) -> tuple[TimeWindow, ...]:
    keys = ("start", "end", "days", "daily_start", "daily_end")
    if all(props.get(k) is None for k in keys):
        return ()
    found = len(ctx.problems)
    start = None if props.get("start") is None else ctx.get(_instant, props["start"], f"{pw}.start")
    end = None if props.get("end") is None else ctx.get(_instant, props["end"], f"{pw}.end")
    days = None if props.get("days") is None else ctx.get(_days, props["days"], f"{pw}.days")
    ds_raw, de_raw = props.get("daily_start"), props.get("daily_end")
    daily: dict[str, Any] = {}
    if (ds_raw is None) != (de_raw is None):
        missing = "daily_end" if de_raw is None else "daily_start"
        ctx.add(f"{pw}.{missing}", "is missing: daily_start and daily_end go together")
    elif ds_raw is not None:
        t0 = ctx.get(_clock, ds_raw, f"{pw}.daily_start")
        t1 = ctx.get(_clock, de_raw, f"{pw}.daily_end", True)
        if t0 is not None and t1 is not None:
            daily = _daily(days, t0, t1)
    elif days is not None:
        daily = {"days": days}
    if len(ctx.problems) > found:
        return ()
    w = _window(ctx, start, end, f"{pw}.end", **daily)
    return () if w is None else (w,)


# ---------------------------------------------------------------------------------------------------
# ASTM F3548-21


@dataclass
class _Intent:
    """What the zones of an F3548 document share: the base of their ids (a reference's ``id``, else
    ``intent`` or ``constraint``) and, for a constraint with a geo zone, its restriction and texts."""

    base: str = "intent"
    base_where: str = "data"
    named: bool = False
    """Whether ``base`` is a reference's id."""
    restriction: str = "PROHIBITED"
    name: str = ""
    message: str = ""


_Group = tuple[_Intent, bool, list[tuple[str, Any]]]
"""What an F3548 list of volumes shares, whether they are off-nominal, and each (field, Volume4D)."""


def _f3548(doc: Any, ctx: _Ctx) -> list[_Draft]:
    groups = _f3548_groups(doc, "", ctx, _Intent())
    n = sum(len(items) for _, _, items in groups)
    if n > MAX_ZONES:
        raise InputTooLarge(f"the file has {n} volumes, more than {MAX_ZONES}", "data")
    drafts = []
    for intent, off, items in groups:
        for i, (where, vol) in enumerate(items):
            zid = f"{intent.base}/off_nominal/{i}" if off else f"{intent.base}/{i}"
            d = _f3548_volume(vol, where, zid, intent, ctx)
            if d is not None:
                drafts.append(d)
    return drafts


def _f3548_groups(doc: Any, prefix: str, ctx: _Ctx, intent: _Intent) -> list[_Group]:
    """The lists of Volume4D of a document (``prefix``: its path, ending with a dot unless empty)."""
    here = prefix.rstrip(".")
    if isinstance(doc, list):
        where = here or "volumes"
        return [(intent, False, [(f"{where}[{i}]", v) for i, v in enumerate(doc)])]
    root = ctx.get(_obj, doc, here or "data")
    if root is None:
        return []
    for wrapper in ("operational_intent", "constraint"):
        if root.get(wrapper) is not None:
            inner = _Intent("constraint") if wrapper == "constraint" else _Intent()
            return _f3548_groups(root[wrapper], f"{prefix}{wrapper}.", ctx, inner)
    if "details" in root:
        if root.get("reference") is not None:
            ref = ctx.get(_obj, root["reference"], f"{prefix}reference")
            ident = None if ref is None else ctx.get(_ident, ref.get("id"), f"{prefix}reference.id")
            if ident is None:
                return []
            intent = _Intent(ident, f"{prefix}reference.id", True)
        return _f3548_groups(root["details"], f"{prefix}details.", ctx, intent)
    if "volume" in root:
        return [(intent, False, [(here or "data", root)])]
    if "extents" in root:
        ext = root["extents"]
        where = f"{prefix}extents"
        if isinstance(ext, list):
            return [(intent, False, [(f"{where}[{i}]", v) for i, v in enumerate(ext)])]
        return [(intent, False, [(where, ext)])]
    if "volumes" not in root and "off_nominal_volumes" not in root:
        ctx.add(here or "data", "must be F3548 volumes: a list of Volume4D, an operational intent or its "
                                "details, or a constraint (no 'volumes' member)")
        return []
    constraint = ("geozone" in root or "type" in root) and not (
        "priority" in root or "off_nominal_volumes" in root)
    if constraint and not intent.named:
        intent = _Intent("constraint")
    if constraint and root.get("geozone") is not None:
        gw = f"{prefix}geozone"
        g = ctx.get(_obj, root["geozone"], gw)
        if g is not None:
            intent.restriction = ctx.get(_code, g.get("restriction"), f"{gw}.restriction", _RESTRICTIONS,
                                         "PROHIBITED") or "PROHIBITED"
            intent.name = ctx.get(_text, g.get("name"), f"{gw}.name", _MAX_NAME) or ""
            intent.message = ctx.get(_text, g.get("message"), f"{gw}.message", _MAX_MESSAGE) or ""
    groups: list[_Group] = []
    for key, off in (("volumes", False), ("off_nominal_volumes", True)):
        if root.get(key) is None:
            continue
        vols = ctx.get(_arr, root[key], f"{prefix}{key}", False)
        if vols is not None:
            groups.append((intent, off, [(f"{prefix}{key}[{i}]", v) for i, v in enumerate(vols)]))
    return groups


def _f3548_volume(value: Any, where: str, zid: str, intent: _Intent, ctx: _Ctx) -> _Draft | None:
    v4 = ctx.get(_obj, value, where)
    if v4 is None:
        return None
    found = len(ctx.problems)
    vw = _dot(where, "volume")
    vol = ctx.get(_obj, v4.get("volume"), vw)
    shape = None
    lower: tuple[float, str] | None = (0.0, "AGL")
    upper: tuple[float, str] | None = None
    if vol is not None:
        shape = _f3548_outline(vol, vw, ctx)
        if vol.get("altitude_lower") is not None:
            lower = _f3548_altitude(vol["altitude_lower"], f"{vw}.altitude_lower", ctx)
        if vol.get("altitude_upper") is not None:
            upper = _f3548_altitude(vol["altitude_upper"], f"{vw}.altitude_upper", ctx)
        elif lower is not None:
            upper = (_UNLIMITED_M, lower[1])
    start = _f3548_time(v4.get("time_start"), _dot(where, "time_start"), ctx)
    tew = _dot(where, "time_end")
    end = _f3548_time(v4.get("time_end"), tew, ctx)
    if len(ctx.problems) > found or shape is None:
        return None
    vertical = _vertical(ctx, lower, upper, f"{vw}.altitude_upper.value")
    windows: tuple[TimeWindow, ...] = ()
    if start is not None or end is not None:
        w = _window(ctx, start, end, f"{tew}.value")
        if w is None:
            return None
        windows = (w,)
    if vertical is None:
        return None
    fields = {"id": zid, "name": intent.name, "restriction": intent.restriction, "message": intent.message,
              "windows": windows, **shape, **vertical}
    sources = {"id": intent.base_where, "polygons": f"{vw}.outline_polygon",
               "circle": f"{vw}.outline_circle",
               "lower_m": f"{vw}.altitude_lower.value", "upper_m": f"{vw}.altitude_upper.value",
               "windows": where}
    return _Draft(where, fields, sources)


def _f3548_outline(vol: Mapping[str, Any], vw: str, ctx: _Ctx) -> dict[str, Any] | None:
    poly, circle = vol.get("outline_polygon"), vol.get("outline_circle")
    if (poly is None) == (circle is None):
        ctx.add(vw, "must have exactly one of outline_polygon and outline_circle")
        return None
    if poly is not None:
        pw = f"{vw}.outline_polygon"
        p = ctx.get(_obj, poly, pw)
        if p is None:
            return None
        verts = ctx.get(_arr, p.get("vertices"), f"{pw}.vertices")
        if verts is None:
            return None
        ctx.count(len(verts) + 1, f"{pw}.vertices")
        found = len(ctx.problems)
        pts = [ctx.get(_latlng, v, f"{pw}.vertices[{i}]", ctx) for i, v in enumerate(verts)]
        if len(ctx.problems) > found:
            return None
        ring = tuple(pts)
        if len(ring) > 1 and ring[0] == ring[-1]:
            ring = ring[:-1]
        ring = (*ring, ring[0])
        if not ctx.get(_distinct, ring, f"{pw}.vertices") or not ctx.get(_valid_polygon, (ring,), pw):
            return None
        return {"polygons": ((ring,),)}
    cw = f"{vw}.outline_circle"
    c = ctx.get(_obj, circle, cw)
    if c is None:
        return None
    center = ctx.get(_latlng, c.get("center"), f"{cw}.center", ctx)
    rw = f"{cw}.radius"
    r = ctx.get(_obj, c.get("radius"), rw)
    radius = None
    if r is not None:
        units = ctx.get(_code, r.get("units"), f"{rw}.units", ("M", "FT"), "M")
        value = ctx.get(_num, r.get("value"), f"{rw}.value")
        if units is not None and value is not None:
            radius = ctx.get(_radius_m, value * (FEET if units == "FT" else 1.0), f"{rw}.value")
    if center is None or radius is None:
        return None
    return {"circle": {"center": center, "radius_m": radius}}


def _f3548_altitude(value: Any, where: str, ctx: _Ctx) -> tuple[float, str] | None:
    alt = ctx.get(_obj, value, where)
    if alt is None:
        return None
    ref = ctx.get(_code, alt.get("reference"), f"{where}.reference", ("W84",), "W84")
    units = ctx.get(_code, alt.get("units"), f"{where}.units", ("M", "FT"), "M")
    v = ctx.get(_num, alt.get("value"), f"{where}.value")
    if v is None or units is None or ref is None:
        return None
    m = ctx.get(_limit_m, v * (FEET if units == "FT" else 1.0), f"{where}.value")
    return None if m is None else (m, "WGS84")


def _f3548_time(value: Any, where: str, ctx: _Ctx) -> datetime | None:
    if value is None:
        return None
    t = ctx.get(_obj, value, where)
    if t is None:
        return None
    ctx.get(_code, t.get("format"), f"{where}.format", ("RFC3339",), "RFC3339")
    return ctx.get(_instant, t.get("value"), f"{where}.value")


# ---------------------------------------------------------------------------------------------------
# misc


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "an object", list: "a list", str: "a text", bool: "a boolean", int: "a number",
            float: "a number"}.get(type(value), type(value).__name__)


def _short(exc: BaseException) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return msg if len(msg) <= 300 else msg[:297] + "..."
