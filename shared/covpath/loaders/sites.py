"""Base-station sites input: :func:`load_sites` reads sites from CSV or GeoJSON, and ``_make_city``
assembles the validated :class:`~covpath.city.City` that the raster loaders return.

Rules:

- Positions are map coordinates (``x,y``) or WGS 84 lon/lat, converted to the map CRS (``crs_epsg``,
  which lon/lat therefore needs) with the shared pyproj transformer (``always_xy``).
- Antenna heights are above ground (``height_ref=agl``, the default) or above the roof
  (``roof``: plus DSM minus ground at the site's pixel, which needs the city's rasters).
- Sectors come from ``azimuths``/``downtilt`` (default: three sectors at 0/120/240 degrees).
- A loader's ``sites`` argument is :class:`~covpath.city.Site` objects or a sites file read against the
  city's DSM and ground, so roof-relative heights work there too.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic

from covpath.city import Area, City, CityMeta, Sector, Site, default_area
from covpath.crs import WGS84, transformer
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders._common import (
    Coords,
    SitesInput,
    _check_epsg,
    _feature_list,
    _from_validation,
    _load_text,
    _number,
    _number_list,
    _parse_json,
    _resolve_coords,
    _short,
)

_CSV_COLUMNS = {"id", "x", "y", "lon", "lat", "height", "height_ref", "azimuths", "downtilt"}


@dataclass
class _SiteRecord:
    field: str
    id: Any
    height: Any
    x: Any = None
    y: Any = None
    lon: Any = None
    lat: Any = None
    height_ref: Any = None
    azimuths: Any = None
    downtilt: Any = None
    bands: Any = None



MAX_SITES = 2000
"""Default limit of sites per city (a setting of the service: ``COVPATH_MAX_SITES``)."""

def load_sites(
    data: str | Path | bytes,
    *,
    fmt: Literal["csv", "geojson"] | None = None,
    crs_epsg: int | None = None,
    coords: Coords | None = None,
    ground: np.ndarray | None = None,
    dsm: np.ndarray | None = None,
    transform: Sequence[float] | None = None,
    max_sites: int = MAX_SITES,
) -> tuple[Site, ...]:
    """Read base-station sites from CSV or GeoJSON (at most ``max_sites``).

    CSV: a header row, then one site per row. Columns (case-insensitive, no others allowed): ``id``;
    the position as ``x,y`` (map CRS) or ``lon,lat`` (WGS 84 degrees); ``height`` (m); optional
    ``height_ref`` (``agl``, the default: above the ground; ``roof``: above the DSM surface at the site's
    pixel); optional ``azimuths`` (degrees clockwise from grid north, ``"0;120;240"``, one sector each;
    empty: three sectors at 0/120/240) and ``downtilt`` (degrees, one value for all sectors or one per
    azimuth; default 10).

    GeoJSON: a FeatureCollection of Point features with the same properties (``id`` may also be the
    feature's ``id``; ``azimuths``/``downtilt`` may be JSON lists; an optional ``bands`` object of
    per-band overrides). The coordinates are lon/lat (RFC 7946) unless ``coords="map"`` or the
    document's legacy ``crs`` member names the map CRS (``{"type": "name", "properties": {"name":
    "EPSG:31370"}}``); a ``crs`` member naming EPSG:4326/CRS84 means lon/lat (always in lon, lat order).

    Parameters
    ----------
    data
        Path, bytes or text (a ``str`` with a newline or starting with ``{`` is content, else a path).
    fmt
        ``"csv"`` or ``"geojson"``; None: from the file suffix (``.csv``/``.txt``, ``.geojson``/``.json``)
        or else the content (``{`` first means GeoJSON).
    crs_epsg
        EPSG code of the map CRS (projected, metres); lon/lat positions are converted to it with pyproj
        (``always_xy``), so they need it. None: a local grid, map coordinates only.
    coords
        GeoJSON only, see above.
    ground, dsm, transform
        The city's rasters and GDAL transform (north-up), needed only for ``height_ref=roof``:
        ``height_agl = dsm - ground + height`` at the pixel containing the site.

    Returns
    -------
    tuple[Site, ...]
        In input order. Whether they lie on the map is checked by :class:`~covpath.city.City`.

    Raises
    ------
    InvalidInput
        ``field="sites"`` for an unreadable file, a missing or unknown column, no sites; ``"sites[k]..."``
        (k counts sites from 0) for a bad number, duplicate id, bad height reference or sector;
        ``"crs_epsg"`` for lon/lat without a CRS or a non-metric CRS.
    """
    field = "sites"
    text, suffix = _load_text(data, field)
    if fmt is None:
        if suffix in (".csv", ".txt"):
            fmt = "csv"
        elif suffix in (".geojson", ".json"):
            fmt = "geojson"
        else:
            fmt = "geojson" if text.lstrip().startswith("{") else "csv"
    if fmt == "csv":
        if coords is not None:
            raise InvalidInput("applies to GeoJSON only; CSV says x,y or lon,lat in its header", "coords")
        records = _csv_records(text, field)
    elif fmt == "geojson":
        doc = _parse_json(text, field)
        features = _feature_list(doc, field)
        coords = _resolve_coords(doc, coords, crs_epsg, field)
        records = [_geojson_record(k, feat, coords) for k, feat in enumerate(features)]
    else:
        raise InvalidInput(f"must be 'csv' or 'geojson', got {fmt!r}", "fmt")
    if not records:
        raise InvalidInput("contains no sites", field)
    if len(records) > max_sites:
        raise InputTooLarge(f"has {len(records)} sites, more than the limit of {max_sites}", field)
    if crs_epsg is not None:
        crs_epsg = _check_epsg(crs_epsg, "crs_epsg")
    out: list[Site] = []
    seen: dict[str, int] = {}
    for rec in records:
        site = _make_site(rec, crs_epsg, ground, dsm, transform)
        if site.id in seen:
            raise InvalidInput(
                f"duplicate site id {site.id!r} (first at sites[{seen[site.id]}])", f"{rec.field}.id"
            )
        seen[site.id] = len(out)
        out.append(site)
    return tuple(out)


def _csv_records(text: str, field: str) -> list[_SiteRecord]:
    try:
        reader = csv.reader(io.StringIO(text))
        rows = [row for row in reader if any(cell.strip() for cell in row)]
    except csv.Error as exc:
        raise InvalidInput(f"is not valid CSV: {_short(exc)}", field) from exc
    if not rows:
        raise InvalidInput("is empty (expected a header row and one row per site)", field)
    header = [h.strip().lower() for h in rows[0]]
    unknown = [h for h in header if h not in _CSV_COLUMNS]
    if unknown:
        raise InvalidInput(f"unknown column(s) {unknown}; allowed: {sorted(_CSV_COLUMNS)}", field)
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise InvalidInput(f"repeated column(s) {dupes}", field)
    cols = set(header)
    has_xy, has_ll = bool(cols & {"x", "y"}), bool(cols & {"lon", "lat"})
    if has_xy and has_ll:
        raise InvalidInput("has both x/y and lon/lat columns; give one position", field)
    required = ["id", "height"] + (["lon", "lat"] if has_ll else ["x", "y"])
    missing = [c for c in required if c not in cols]
    if missing:
        raise InvalidInput(f"missing column(s) {missing} (needs id, x,y or lon,lat, height)", field)
    records = []
    for k, row in enumerate(rows[1:]):
        where = f"{field}[{k}]"
        if len(row) != len(header):
            raise InvalidInput(f"has {len(row)} values, the header has {len(header)} columns", where)
        values = {h: cell.strip() for h, cell in zip(header, row, strict=True)}
        records.append(_SiteRecord(field=where, **values))
    return records


def _geojson_record(k: int, feat: Any, coords: Coords) -> _SiteRecord:
    where = f"sites[{k}]"
    if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
        raise InvalidInput("must be a GeoJSON Feature", where)
    geom = feat.get("geometry")
    if not isinstance(geom, Mapping) or geom.get("type") != "Point":
        got = geom.get("type") if isinstance(geom, Mapping) else type(geom).__name__
        raise InvalidInput(f"must be a Point, got {got}", f"{where}.geometry")
    xy = geom.get("coordinates")
    if not isinstance(xy, list | tuple) or len(xy) not in (2, 3):
        raise InvalidInput("must be [x, y] or [lon, lat]", f"{where}.geometry.coordinates")
    props = feat.get("properties") or {}
    if not isinstance(props, Mapping):
        raise InvalidInput("must be an object", f"{where}.properties")
    allowed = {"id", "height", "height_ref", "azimuths", "downtilt", "bands"}
    unknown = sorted(set(props) - allowed)
    if unknown:
        raise InvalidInput(
            f"unknown propert(ies) {unknown}; allowed: {sorted(allowed)}", f"{where}.properties"
        )
    pos = {"lon": xy[0], "lat": xy[1]} if coords == "lonlat" else {"x": xy[0], "y": xy[1]}
    return _SiteRecord(
        field=where,
        id=props.get("id", feat.get("id")),
        height=props.get("height"),
        height_ref=props.get("height_ref"),
        azimuths=props.get("azimuths"),
        downtilt=props.get("downtilt"),
        bands=props.get("bands"),
        **pos,
    )


def _make_site(
    rec: _SiteRecord,
    crs_epsg: int | None,
    ground: np.ndarray | None,
    dsm: np.ndarray | None,
    transform: Sequence[float] | None,
) -> Site:
    where = rec.field
    if rec.id is None or isinstance(rec.id, bool) or str(rec.id).strip() == "":
        raise InvalidInput("is missing", f"{where}.id")
    site_id = str(rec.id).strip()
    if rec.lon is not None or rec.lat is not None:
        lon, lat = _number(rec.lon, f"{where}.lon"), _number(rec.lat, f"{where}.lat")
        if not -180.0 <= lon <= 180.0:
            raise InvalidInput(f"must be in [-180, 180] degrees, got {lon}", f"{where}.lon")
        if not -90.0 <= lat <= 90.0:
            raise InvalidInput(f"must be in [-90, 90] degrees, got {lat}", f"{where}.lat")
        if crs_epsg is None:
            raise InvalidInput(
                "lon/lat site positions need crs_epsg, the map CRS to convert them to", "crs_epsg"
            )
        x, y = transformer(WGS84, crs_epsg).transform(lon, lat)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InvalidInput(f"({lon}, {lat}) has no position in EPSG:{crs_epsg}", f"{where}.lon")
    else:
        x, y = _number(rec.x, f"{where}.x"), _number(rec.y, f"{where}.y")
    height = _number(rec.height, f"{where}.height")
    ref = "agl" if rec.height_ref in (None, "") else str(rec.height_ref).strip().lower()
    if ref == "roof":
        height += _roof_height(x, y, ground, dsm, transform, where)
    elif ref != "agl":
        raise InvalidInput(f"must be 'agl' or 'roof', got {rec.height_ref!r}", f"{where}.height_ref")
    kwargs: dict[str, Any] = {}
    sectors = _sectors(rec.azimuths, rec.downtilt, where)
    if sectors is not None:
        kwargs["sectors"] = sectors
    if rec.bands is not None:
        kwargs["bands"] = rec.bands
    try:
        return Site(id=site_id, x=float(x), y=float(y), height_agl=height, **kwargs)
    except pydantic.ValidationError as exc:
        raise _from_validation(exc, where, {"height_agl": "height"}) from exc


def _sectors(azimuths: Any, downtilt: Any, where: str) -> tuple[Sector, ...] | None:
    az = _number_list(azimuths, f"{where}.azimuths")
    tilt = _number_list(downtilt, f"{where}.downtilt")
    if not az and not tilt:
        return None
    if not az:
        az = [0.0, 120.0, 240.0]
    if tilt and len(tilt) not in (1, len(az)):
        raise InvalidInput(
            f"has {len(tilt)} values for {len(az)} azimuths (give 1 or {len(az)})", f"{where}.downtilt"
        )
    tilts = (tilt * len(az) if len(tilt) == 1 else tilt) if tilt else [None] * len(az)
    for t in tilts:
        if t is not None and not -90.0 <= t <= 90.0:
            raise InvalidInput(f"must be in [-90, 90] degrees, got {t}", f"{where}.downtilt")
    out = []
    for a, t in zip(az, tilts, strict=True):
        a = a % 360.0
        a = 0.0 if a >= 360.0 else a  # -1e-20 % 360 == 360.0
        out.append(Sector(azimuth_deg=a) if t is None else Sector(azimuth_deg=a, downtilt_deg=t))
    return tuple(out)


def _roof_height(
    x: float,
    y: float,
    ground: np.ndarray | None,
    dsm: np.ndarray | None,
    transform: Sequence[float] | None,
    where: str,
) -> float:
    """DSM minus ground at the pixel containing ``(x, y)``."""
    if ground is None or dsm is None or transform is None:
        raise InvalidInput("'roof' needs the city's dsm, ground and transform", f"{where}.height_ref")
    d, g = np.asarray(dsm), np.asarray(ground)
    if d.ndim != 2 or d.shape != g.shape:
        raise InvalidInput(
            f"dsm {d.shape} and ground {g.shape} must be 2D of one shape", f"{where}.height_ref"
        )
    a, b, c, dd, e, f = (float(v) for v in tuple(transform)[:6])
    if b != 0 or dd != 0 or a <= 0 or e >= 0:
        raise InvalidInput("must be a north-up GDAL transform (a > 0, e < 0, b = d = 0)", "transform")
    col, row = math.floor((x - c) / a), math.floor((y - f) / e)
    if not (0 <= row < d.shape[0] and 0 <= col < d.shape[1]):
        raise InvalidInput(f"({x}, {y}) is outside the map; cannot resolve a roof-relative height", where)
    return float(d[row, col]) - float(g[row, col])


def _make_city(
    *,
    name: str,
    crs_epsg: int | None,
    transform: tuple[float, float, float, float, float, float],
    dsm: np.ndarray,
    ground: np.ndarray,
    sites: SitesInput,
    sites_format: Literal["csv", "geojson"] | None,
    area: Area | None,
    ground_source: str,
    max_sites: int = MAX_SITES,
    vertical_crs: str | None = None,
) -> City:
    dsm = np.ascontiguousarray(dsm, dtype=np.float32)
    ground = np.minimum(np.ascontiguousarray(ground, dtype=np.float32), dsm)
    if isinstance(sites, str | Path | bytes | bytearray):
        site_list = load_sites(
            bytes(sites) if isinstance(sites, bytearray) else sites,
            fmt=sites_format,
            crs_epsg=crs_epsg,
            ground=ground,
            dsm=dsm,
            transform=transform,
            max_sites=max_sites,
        )
    else:
        try:
            site_list = tuple(sites)
        except TypeError as exc:
            raise InvalidInput("must be Site objects or a CSV/GeoJSON file", "sites") from exc
        for k, s in enumerate(site_list):
            if not isinstance(s, Site):
                raise InvalidInput(f"must be a Site, got {type(s).__name__}", f"sites[{k}]")
    try:
        meta = CityMeta(
            name=name,
            crs_epsg=crs_epsg,
            transform=transform,
            shape=(int(dsm.shape[0]), int(dsm.shape[1])),
            sites=site_list,
            area=area if area is not None else default_area(dsm.shape),
            ground_source=ground_source,
            vertical_crs=vertical_crs,
        )
    except pydantic.ValidationError as exc:
        raise _from_validation(exc, "", {}) from exc
    return City(meta=meta, dsm=dsm, ground=ground)
