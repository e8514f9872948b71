"""Geozones on a map's grid: the forbidden volumes every planner, simplification and check obeys.

:func:`compile_airspace` places the zones of some :class:`~covpath.airspace.zones.ZoneSet` on a city's
1 m grid (grid coordinates, see :mod:`covpath.city`) for one flight:

- which zones count: the *enforced* ones (``PROHIBITED``; ``REQ_AUTHORISATION`` and ``CONDITIONAL``
  unless the request names the zone id among its authorisations), *active* at some instant of the
  flight's time interval ``[t0, t1]`` (:meth:`Zone.active`; without times every time-limited zone counts,
  the conservative reading);
- where: the zone's projection (polygons, or a circle of ``radius_m`` around its centre), transformed
  into the map's CRS (metres), buffered laterally by ``buffer_m`` (round joins), and rasterised with
  every pixel the buffered shape *touches* (so a point inside the buffered shape always lies in a marked
  pixel, whatever the rounding of a profile sample to its pixel);
- how high: ``lower``/``upper`` altitudes in the map's vertical datum, per pixel:
  ``AGL``: ``ground(pixel) + limit``; ``AMSL``: ``limit``; ``WGS84``: ``limit - N`` with ``N`` the EGM96
  undulation at the zone's centre (:mod:`covpath.geoid`; it varies by centimetres over a city).

The feasible heights of a column are one interval ``[floor, ceiling]`` (:mod:`covpath.profile`);
:meth:`Airspace.apply` removes each zone's ``[lower, upper]`` from it:

    lower <= floor and upper >= ceiling   ->  the column is closed (floor > ceiling)
    lower <= floor                        ->  floor   = upper + EPS   (fly above the zone)
    upper >= ceiling                      ->  ceiling = lower - EPS   (fly below the zone)
    floor < lower, upper < ceiling        ->  below it when a 1 m level fits there, else above it

(``EPS`` = 1 mm: a level exactly at a limit is inside the zone). A zone in the middle of a column thus
keeps one of the two free parts: this is conservative (never a voxel inside a zone), and it may close a
passage over the zone that a two-interval column would keep. Zones are applied one after the other, and
each only shrinks the interval, so the result avoids all of them.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np
import shapely
from rasterio import features
from rasterio.transform import Affine
from shapely.geometry import Point
from shapely.geometry import Polygon as ShapelyPolygon

from covpath import geoid
from covpath.airspace.zones import Zone, ZoneSet
from covpath.city import City
from covpath.crs import to_lonlat, transformer
from covpath.errors import InvalidInput, Unavailable

EPS = 1e-3
"""Margin (m) that keeps a level exactly at a zone's limit out of the feasible interval."""

DEFAULT_BUFFER_M = 10.0
"""Default lateral buffer around every zone (m)."""

__all__ = ["DEFAULT_BUFFER_M", "Airspace", "PlacedZone", "compile_airspace"]


def _cut(f: np.ndarray, c: np.ndarray, lo: np.ndarray, up: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(floor, ceiling, closed)``: the intervals ``[f, c]`` with the zone's ``[lo, up]`` taken out (the
    module docstring's four cases); ``closed``: the columns the zone closes."""
    touch = (up >= f) & (lo <= c) & (f <= c)
    shut = touch & (lo <= f) & (up >= c)
    above = touch & ~shut & (lo <= f)
    below = touch & ~shut & ~above & (up >= c)
    middle = touch & ~shut & ~above & ~below
    fits_below = lo - EPS - f >= 1.0  # room for a 1 m level between the floor and the zone
    below |= middle & fits_below
    above |= middle & ~fits_below
    f2 = np.where(above, up + EPS, f)
    c2 = np.where(below, lo - EPS, c)
    f2 = np.where(shut, np.maximum(f2, c2 + 1.0), f2)
    return f2.astype(np.float32), c2.astype(np.float32), shut


@dataclass(frozen=True)
class PlacedZone:
    """One enforced zone on the grid: pixel window ``[r0, r0 + h) x [c0, c0 + w)`` of the city, the
    marked pixels ``mask`` of that window, the altitude limits ``lower``/``upper`` (map datum, m) of each
    pixel, and ``shape`` / ``buffered`` in grid coordinates (the zone's own projection, and with the
    buffer)."""

    zone: Zone
    set_id: str
    r0: int
    c0: int
    mask: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    shape: shapely.Geometry
    buffered: shapely.Geometry

    def at(self, cols: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For grid points: whether each lies in a marked pixel, and the zone's ``lower``/``upper`` there
        (NaN outside)."""
        ri = np.rint(rows).astype(np.int64) - self.r0
        ci = np.rint(cols).astype(np.int64) - self.c0
        h, w = self.mask.shape
        inside = (ri >= 0) & (ri < h) & (ci >= 0) & (ci < w)
        hit = np.zeros(ri.shape, bool)
        lo = np.full(ri.shape, np.nan, np.float32)
        up = np.full(ri.shape, np.nan, np.float32)
        k = np.flatnonzero(inside)
        m = self.mask[ri[k], ci[k]]
        k = k[m]
        hit[k] = True
        lo[k] = self.lower[ri[k], ci[k]]
        up[k] = self.upper[ri[k], ci[k]]
        return hit, lo, up


@dataclass(frozen=True)
class Airspace:
    """The enforced zones of one flight on one city's grid (:func:`compile_airspace`).

    ``zones``: the placed zones; ``ignored``: ``(zone, why)`` for the zones of the sets that do not count
    for this flight (not enforced, authorised, not active in ``[t0, t1]``, or off the map); ``key``: a
    digest of what decides the placed zones (cache keys of level rasters)."""

    zones: tuple[PlacedZone, ...]
    ignored: tuple[tuple[Zone, str], ...] = ()
    buffer_m: float = DEFAULT_BUFFER_M
    t0: datetime | None = None
    t1: datetime | None = None
    key: str = ""
    _all: tuple[PlacedZone, ...] = field(default=(), repr=False)

    def __bool__(self) -> bool:
        return bool(self.zones)

    def apply(self, cols: np.ndarray, rows: np.ndarray, floor: np.ndarray,
              ceiling: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(floor, ceiling, closed_by)`` of grid points with the zones removed (module docstring);
        ``closed_by`` is the index into :attr:`zones` of the zone that closed each point's column (-1 when
        it is open, or was closed by the flight constraints alone)."""
        floor = np.array(floor, np.float32, copy=True)
        ceiling = np.array(ceiling, np.float32, copy=True)
        closed = np.full(floor.shape, -1, np.int64)
        cols = np.asarray(cols, np.float64)
        rows = np.asarray(rows, np.float64)
        for j, pz in enumerate(self.zones):
            hit, lo, up = pz.at(cols, rows)
            k = np.flatnonzero(hit)
            if not k.size:
                continue
            f, c, shut = _cut(floor[k], ceiling[k], lo[k], up[k])
            floor[k], ceiling[k] = f, c
            closed[k[shut]] = j
        return floor, ceiling, closed

    def apply_levels(self, lo: np.ndarray, hi: np.ndarray, z: np.ndarray,
                     origin: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Feasible level rasters ``lo``/``hi`` (of levels ``z``; raster pixel ``(0, 0)`` at city pixel
        ``origin = (row0, col0)``) with the zones taken out: :meth:`apply` on each zone's own window only,
        with each column's limits taken at its levels (``z[lo]``, ``z[hi]``), so only levels outside
        every zone stay (the same levels as :meth:`apply` on the exact limits, up to a zone limit lying
        between a column's exact floor and its first level, where this keeps fewer)."""
        lo = np.array(lo, copy=True)
        hi = np.array(hi, copy=True)
        row0, col0 = origin
        ny, nx = lo.shape
        top = len(z) - 1
        for pz in self.zones:
            h, w = pz.mask.shape
            r0, r1 = max(pz.r0, row0), min(pz.r0 + h, row0 + ny)
            c0, c1 = max(pz.c0, col0), min(pz.c0 + w, col0 + nx)
            if r0 >= r1 or c0 >= c1:
                continue
            sub = (slice(r0 - row0, r1 - row0), slice(c0 - col0, c1 - col0))
            L, H = lo[sub], hi[sub]
            m = pz.mask[r0 - pz.r0 : r1 - pz.r0, c0 - pz.c0 : c1 - pz.c0] & (L <= H)
            if not m.any():
                continue
            rr, cc = np.nonzero(m)
            zr, zc = rr + r0 - pz.r0, cc + c0 - pz.c0
            f = z[np.clip(L[rr, cc], 0, top)].astype(np.float32)
            c = z[np.clip(H[rr, cc], 0, top)].astype(np.float32)
            f2, c2, _shut = _cut(f, c, pz.lower[zr, zc], pz.upper[zr, zc])
            L[rr, cc] = np.searchsorted(z, f2, side="left")
            H[rr, cc] = np.searchsorted(z, c2, side="right") - 1
        return lo, hi

    def violations(self, cols: np.ndarray, rows: np.ndarray, z: np.ndarray,
                   buffered: bool = False) -> list[tuple[int, PlacedZone]]:
        """``(point index, zone)`` for every grid point ``(cols, rows)`` at altitude ``z`` that lies inside
        a zone: inside its projection (with the buffer when ``buffered``; shapely, exact geometry, not the
        rasterised mask) and within its altitude limits there."""
        out: list[tuple[int, PlacedZone]] = []
        cols = np.asarray(cols, np.float64)
        rows = np.asarray(rows, np.float64)
        z = np.asarray(z, np.float64)
        for pz in self.zones:
            geom = pz.buffered if buffered else pz.shape
            inside = shapely.contains_xy(geom, cols, rows) | shapely.intersects_xy(geom.boundary, cols, rows)
            k = np.flatnonzero(inside)
            if not k.size:
                continue
            _hit, lo, up = pz.at(cols[k], rows[k])
            lo_k = np.where(np.isnan(lo), pz.lower.min(), lo)
            up_k = np.where(np.isnan(up), pz.upper.max(), up)
            bad = (z[k] >= lo_k) & (z[k] <= up_k)
            out += [(int(i), pz) for i in k[bad]]
        return sorted(out, key=lambda t: t[0])

    def blocking(self, closed_by: np.ndarray) -> list[PlacedZone]:
        """The zones named in a ``closed_by`` array of :meth:`apply`, in order of first appearance."""
        seen: list[int] = []
        for j in closed_by[closed_by >= 0]:
            if int(j) not in seen:
                seen.append(int(j))
        return [self.zones[j] for j in seen]


def _rings_to_grid(city: City, src_epsg: int, rings: Sequence[Sequence[tuple[float, float]]],
                   where: str) -> list[np.ndarray]:
    epsg = city.meta.crs_epsg
    out = []
    for ring in rings:
        xy = np.asarray(ring, np.float64)
        if epsg is None and src_epsg == 4326:
            raise InvalidInput("this map has a local grid without CRS: its zones need map coordinates "
                               "(a GeoJSON 'crs' member)", where)
        if epsg is not None and src_epsg != epsg:
            x, y = transformer(src_epsg, int(epsg)).transform(xy[:, 0], xy[:, 1])
        else:
            x, y = xy[:, 0], xy[:, 1]
        c, r = city.xy_to_grid(np.asarray(x), np.asarray(y))
        out.append(np.stack([np.asarray(c, np.float64), np.asarray(r, np.float64)], axis=1))
    return out


def _shape(city: City, zs: ZoneSet, zone: Zone, where: str) -> shapely.Geometry:
    """The zone's projection in grid coordinates."""
    if zone.circle is not None:
        (c, r), = _rings_to_grid(city, zs.crs_epsg, [[zone.circle.center]], where)[0]
        return Point(c, r).buffer(zone.circle.radius_m, quad_segs=32)
    parts = []
    for poly in zone.polygons:
        rings = _rings_to_grid(city, zs.crs_epsg, poly, where)
        parts.append(ShapelyPolygon(rings[0], rings[1:]))
    geom = shapely.union_all(parts) if len(parts) > 1 else parts[0]
    return geom if geom.is_valid else shapely.make_valid(geom)


def _limit(city: City, ground: np.ndarray, value: float, ref: str, centre_lonlat: tuple[float, float] | None,
           where: str) -> np.ndarray:
    if ref == "AGL":
        return (ground + np.float32(value)).astype(np.float32)
    if ref == "AMSL":
        return np.full(ground.shape, value, np.float32)
    if centre_lonlat is None:
        raise InvalidInput("a WGS 84 (ellipsoidal) limit needs a map with a CRS", where)
    if geoid.available() is None:
        raise Unavailable("a WGS 84 (ellipsoidal) limit needs the EGM96 geoid grid, which is missing "
                          "(covpath ships one; or Debian proj-data, or COVPATH_GEOID_DIR)", where)
    n = float(geoid.undulation(*centre_lonlat))
    return np.full(ground.shape, value - n, np.float32)


_PLACED: OrderedDict[tuple, PlacedZone | None] = OrderedDict()
_PLACED_MAX = 1024
"""Zones placed on a city's grid, kept by (city, set, zone, buffer): a zone set never changes, so a warm
plan only checks which zones count for its flight (~20 ms for 20 zones otherwise)."""


def _place(city: City, set_id: str, zs: ZoneSet, zone: Zone, buffer_m: float,
           where: str) -> PlacedZone | None:
    """``zone`` on ``city``'s grid (``None`` when it is off the map), cached."""
    wgs84 = "WGS84" in (zone.lower_ref, zone.upper_ref)
    key = (city.city_id, set_id, zone.id, buffer_m, wgs84 and geoid.available() is not None)
    if key in _PLACED:
        _PLACED.move_to_end(key)
        return _PLACED[key]
    ny, nx = city.dsm.shape
    shape = _shape(city, zs, zone, where)
    buffered = shape.buffer(buffer_m, quad_segs=16) if buffer_m > 0 else shape
    c0, r0, c1, r1 = buffered.bounds
    ca, ra = max(int(np.floor(c0)) - 1, 0), max(int(np.floor(r0)) - 1, 0)
    cb, rb = min(int(np.ceil(c1)) + 2, nx), min(int(np.ceil(r1)) + 2, ny)
    pz = None
    if ca < cb and ra < rb:
        # pixel (r, c) spans grid [c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]
        tr = Affine(1.0, 0.0, ca - 0.5, 0.0, 1.0, ra - 0.5)
        mask = features.rasterize([(buffered, 1)], out_shape=(rb - ra, cb - ca), transform=tr,
                                  all_touched=True, dtype=np.uint8).astype(bool)
        if mask.any():
            ground = city.ground[ra:rb, ca:cb]
            cx, cy = (float(v) for v in city.grid_to_xy(shape.centroid.x, shape.centroid.y))
            ll = to_lonlat(city.meta.crs_epsg, np.array([cx]), np.array([cy]))
            centre = None if ll is None else (float(ll[0][0]), float(ll[1][0]))
            lower = _limit(city, ground, zone.lower_m, zone.lower_ref, centre, f"{where}.lower")
            upper = _limit(city, ground, zone.upper_m, zone.upper_ref, centre, f"{where}.upper")
            for arr in (mask, lower, upper):
                arr.setflags(write=False)
            pz = PlacedZone(zone, set_id, ra, ca, mask, lower, upper, shape, buffered)
    _PLACED[key] = pz
    while len(_PLACED) > _PLACED_MAX:
        _PLACED.popitem(last=False)
    return pz


def compile_airspace(
    city: City,
    zone_sets: Sequence[tuple[str, ZoneSet]],
    authorised: Sequence[str] = (),
    t0: datetime | None = None,
    t1: datetime | None = None,
    buffer_m: float = DEFAULT_BUFFER_M,
) -> Airspace:
    """The enforced zones of ``zone_sets`` (``(set id, set)`` pairs) for a flight during ``[t0, t1]`` on
    ``city``'s grid (see the module docstring); ``authorised``: zone ids the operator may enter.

    Raises :class:`InvalidInput` (field ``zones``) for a zone that cannot be placed (a WGS 84 limit without
    the geoid grid, lon/lat zones on a map without CRS)."""
    placed: list[PlacedZone] = []
    ignored: list[tuple[Zone, str]] = []
    auth = set(authorised)
    for set_id, zs in zone_sets:
        for zone in zs.zones:
            where = f"zones[{set_id}].{zone.id}"
            if not zone.enforced:
                ignored.append((zone, "informative (NO_RESTRICTION)"))
                continue
            if zone.restriction != "PROHIBITED" and zone.id in auth:
                ignored.append((zone, "authorised"))
                continue
            if not zone.active(t0, t1):
                ignored.append((zone, "not active during the flight"))
                continue
            pz = _place(city, set_id, zs, zone, float(buffer_m), where)
            if pz is None:
                ignored.append((zone, "off the map"))
                continue
            placed.append(pz)
    h = hashlib.sha256(f"{float(buffer_m)!r}".encode())
    for pz in placed:
        h.update(f"|{pz.set_id}/{pz.zone.id}".encode())
    return Airspace(tuple(placed), tuple(ignored), float(buffer_m), t0, t1, h.hexdigest()[:16])
