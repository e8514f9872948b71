"""UAS geographical zones (geozones): the model every parser fills and every planner obeys.

A :class:`Zone` is a forbidden (or informative) volume of airspace, as EUROCAE ED-269 / ED-318 and
ASTM F3548 describe them:

- a horizontal projection: one or more polygons (exterior ring and optional holes) or a circle (centre
  and radius in metres), in ``ZoneSet.crs_epsg`` coordinates (EPSG:4326 lon/lat by default);
- vertical limits ``lower_m`` .. ``upper_m`` in metres (feet are converted at parse time: 1 ft =
  0.3048 m), each with its reference: ``AGL`` (above the map's ground at the same point), ``AMSL``
  (the map's vertical datum) or ``WGS84`` (above the WGS 84 ellipsoid; converted through the EGM96
  undulation, :mod:`covpath.geoid`);
- a ``restriction`` (ED-269): ``PROHIBITED`` (never flown), ``REQ_AUTHORISATION`` and ``CONDITIONAL``
  (flown only when the request names the zone among its authorisations; a condition covpath cannot
  evaluate is treated as unmet), ``NO_RESTRICTION`` (informative: drawn, never enforced);
- when it applies: empty ``windows`` means permanently; else the zone is active during any of its
  :class:`TimeWindow` (a start/end period, optionally restricted to a daily schedule in UTC).

A :class:`ZoneSet` is what one file holds. Its id is content-addressed (16 hex digits of the SHA-256 of
its canonical JSON), like a city's: the same zones give the same id.
"""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime, time, timedelta
from typing import Annotated, Literal

import numpy as np
from pydantic import AwareDatetime, Field, model_validator

from covpath.frozen import Frozen

Reference = Literal["AGL", "AMSL", "WGS84"]
Restriction = Literal["PROHIBITED", "REQ_AUTHORISATION", "CONDITIONAL", "NO_RESTRICTION"]
Weekday = Literal["MON", "TUE", "WED", "THU", "FRI", "SAT", "SUN"]
WEEKDAYS: tuple[Weekday, ...] = ("MON", "TUE", "WED", "THU", "FRI", "SAT", "SUN")
ENFORCED: frozenset[str] = frozenset({"PROHIBITED", "REQ_AUTHORISATION", "CONDITIONAL"})
"""The restrictions that forbid flight (unless authorised, for the last two)."""

Coord = tuple[Annotated[float, Field(allow_inf_nan=False)], Annotated[float, Field(allow_inf_nan=False)]]
Ring = Annotated[tuple[Coord, ...], Field(min_length=4)]
Polygon = Annotated[tuple[Ring, ...], Field(min_length=1)]
"""A polygon: its exterior ring, then its holes; rings are closed (first == last), as in GeoJSON."""

__all__ = ["ENFORCED", "WEEKDAYS", "Circle", "Reference", "Restriction", "TimeWindow", "Zone", "ZoneSet"]


class Circle(Frozen):
    """A circular projection: centre (in the set's CRS) and radius (m)."""

    center: Coord
    radius_m: Annotated[float, Field(gt=0.0, le=1_000_000.0, allow_inf_nan=False)]


class TimeWindow(Frozen):
    """When a zone applies: from ``start`` to ``end`` (either open), and, with ``days``, only on those
    weekdays from ``daily_start`` to ``daily_end`` (UTC; ``daily_end <= daily_start`` runs past
    midnight)."""

    start: AwareDatetime | None = None
    end: AwareDatetime | None = None
    days: tuple[Weekday, ...] | None = None
    daily_start: time | None = None
    daily_end: time | None = None

    @model_validator(mode="after")
    def _ordered(self) -> TimeWindow:
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise ValueError("end must be after start")
        if (self.daily_start is None) != (self.daily_end is None):
            raise ValueError("daily_start and daily_end go together")
        return self

    def _daily(self) -> bool:
        return self.days is not None or self.daily_start is not None

    def overlaps(self, t0: datetime, t1: datetime) -> bool:
        """Whether the window is active at some instant of ``[t0, t1]`` (aware datetimes)."""
        lo = t0 if self.start is None else max(t0, self.start)
        hi = t1 if self.end is None else min(t1, self.end)
        if hi < lo:
            return False
        if not self._daily():
            return True
        days = set(self.days or WEEKDAYS)
        ds = self.daily_start or time(0, 0)
        de = self.daily_end or time(0, 0)
        lo_u, hi_u = lo.astimezone(UTC), hi.astimezone(UTC)
        day = datetime.combine(lo_u.date() - timedelta(days=1), time(0, 0), UTC)
        while day <= hi_u:  # each daily period that starts from the day before lo to hi
            if WEEKDAYS[day.weekday()] in days:
                p0 = datetime.combine(day.date(), ds, UTC)
                p1 = datetime.combine(day.date() + timedelta(days=1 if de <= ds else 0), de, UTC)
                if p0 <= hi_u and p1 >= lo_u:
                    return True
            day += timedelta(days=1)
        return False


class Zone(Frozen):
    """One geozone (see the module docstring)."""

    id: Annotated[str, Field(min_length=1, max_length=128)]
    name: Annotated[str, Field(max_length=256)] = ""
    restriction: Restriction = "PROHIBITED"
    polygons: tuple[Polygon, ...] = ()
    circle: Circle | None = None
    lower_m: Annotated[float, Field(ge=-1_000.0, le=100_000.0, allow_inf_nan=False)] = 0.0
    lower_ref: Reference = "AGL"
    upper_m: Annotated[float, Field(ge=-1_000.0, le=100_000.0, allow_inf_nan=False)] = 100_000.0
    upper_ref: Reference = "AGL"
    windows: tuple[TimeWindow, ...] = ()
    message: Annotated[str, Field(max_length=2000)] = ""

    @model_validator(mode="after")
    def _shape(self) -> Zone:
        if bool(self.polygons) == (self.circle is not None):
            raise ValueError("a zone has polygons or a circle, exactly one of the two")
        for p in self.polygons:
            for ring in p:
                if ring[0] != ring[-1]:
                    raise ValueError("a polygon ring must be closed (its first and last positions equal)")
        if self.lower_ref == self.upper_ref and self.upper_m <= self.lower_m:
            raise ValueError(f"upper limit {self.upper_m:g} m is not above the lower {self.lower_m:g} m")
        return self

    @property
    def enforced(self) -> bool:
        """Whether the zone can forbid flight (``NO_RESTRICTION`` zones only inform)."""
        return self.restriction in ENFORCED

    def active(self, t0: datetime | None, t1: datetime | None) -> bool:
        """Whether the zone applies at some instant of ``[t0, t1]``; without times, a time-limited zone is
        taken as active (the conservative reading)."""
        if not self.windows or t0 is None or t1 is None:
            return True
        return any(w.overlaps(t0, t1) for w in self.windows)

    def limits_text(self) -> str:
        """``"0-120 m AGL"`` or ``"30 m AGL-150 m AMSL"``: the vertical limits in words."""
        if self.lower_ref == self.upper_ref:
            return f"{self.lower_m:g}-{self.upper_m:g} m {self.lower_ref}"
        return f"{self.lower_m:g} m {self.lower_ref}-{self.upper_m:g} m {self.upper_ref}"

    def describe(self) -> str:
        """The zone in words, for error messages: id, name, restriction and limits."""
        name = f" ({self.name})" if self.name else ""
        return f"geozone {self.id!r}{name}, {self.restriction}, {self.limits_text()}"


class ZoneSet(Frozen):
    """The zones of one file: ``crs_epsg`` of their coordinates, where they came from (``source``:
    ``geojson``, ``ed269``, ``f3548``) and a name."""

    name: Annotated[str, Field(max_length=256)] = "zones"
    source: Literal["geojson", "ed269", "f3548"] = "geojson"
    crs_epsg: Annotated[int, Field(ge=1024, le=999_999)] = 4326
    zones: Annotated[tuple[Zone, ...], Field(min_length=1)]

    @model_validator(mode="after")
    def _unique(self) -> ZoneSet:
        seen: set[str] = set()
        for z in self.zones:
            if z.id in seen:
                raise ValueError(f"zone id {z.id!r} appears twice")
            seen.add(z.id)
        return self

    @property
    def zone_set_id(self) -> str:
        """Content-addressed id: the first 16 hex digits of the SHA-256 of the set's JSON (name excluded,
        so the same zones uploaded under two names are one set)."""
        body = self.model_dump_json(exclude={"name"})
        return hashlib.sha256(b"zones:1:" + body.encode()).hexdigest()[:16]

    def to_geojson(self) -> dict:
        """The zones as a GeoJSON FeatureCollection in lon/lat (circles as 64-gon polygons), properties as
        the model's (``restriction``, limits, windows) for maps and the web page."""
        from shapely.geometry import Point, mapping
        from shapely.geometry import Polygon as ShapelyPolygon

        from covpath.crs import to_lonlat, transformer

        feats = []
        for z in self.zones:
            if z.circle is not None:
                if self.crs_epsg == 4326:  # the circle drawn in the local UTM zone's metres
                    from covpath.crs import utm_epsg

                    utm = utm_epsg(*z.circle.center)
                    cx, cy = transformer(4326, utm).transform(*z.circle.center)
                    ring = np.asarray(Point(cx, cy).buffer(z.circle.radius_m, quad_segs=16).exterior.coords)
                    lon, lat = transformer(utm, 4326).transform(ring[:, 0], ring[:, 1])
                else:
                    ring = np.asarray(Point(*z.circle.center).buffer(z.circle.radius_m,
                                                                     quad_segs=16).exterior.coords)
                    lon, lat = to_lonlat(self.crs_epsg, ring[:, 0], ring[:, 1])
                polys = [[list(zip(np.round(lon, 7).tolist(), np.round(lat, 7).tolist(), strict=True))]]
            else:
                polys = []
                for p in z.polygons:
                    rings = []
                    for r in p:
                        xy = np.asarray(r, np.float64)
                        lon, lat = (xy[:, 0], xy[:, 1]) if self.crs_epsg == 4326 else to_lonlat(
                            self.crs_epsg, xy[:, 0], xy[:, 1])
                        rings.append(list(zip(np.round(lon, 7).tolist(), np.round(lat, 7).tolist(),
                                              strict=True)))
                    polys.append(rings)
            geom = mapping(ShapelyPolygon(polys[0][0], polys[0][1:])) if len(polys) == 1 else {
                "type": "MultiPolygon", "coordinates": polys}
            props = z.model_dump(mode="json", exclude={"polygons", "circle"})
            feats.append({"type": "Feature", "id": z.id, "properties": props, "geometry": geom})
        return {"type": "FeatureCollection", "features": feats}

    def zone(self, zone_id: str) -> Zone:
        """The zone ``zone_id`` (KeyError when absent)."""
        for z in self.zones:
            if z.id == zone_id:
                return z
        raise KeyError(zone_id)
