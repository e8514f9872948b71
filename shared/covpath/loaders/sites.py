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
- At most ``max_sites`` sites (:data:`MAX_SITES`), counted as the file is read and refused
  (:class:`~covpath.errors.InputTooLarge` naming ``sites``) as soon as the count passes it, before the
  per-site work: CSV rows are read one at a time and reading stops at the first row past the limit;
  GeoJSON is refused while it is parsed, at the first ``Feature`` object past the limit. The city loaders
  call :func:`check_sites_count` before their rasters are read. An OpenCelliD export is limited by the
  sites its cells merge into (:mod:`covpath.loaders.opencellid`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pydantic

from covpath.city import Area, City, CityMeta, Sector, Site, import_area
from covpath.crs import WGS84, transformer
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders._common import (
    Coords,
    SiteFormat,
    SitesInput,
    SitesOptions,
    _check_epsg,
    _feature_list,
    _from_validation,
    _from_validation_one,
    _load_text,
    _number,
    _number_list,
    _resolve_coords,
    _short,
)
from covpath.loaders._text import csv_rows

ALIASES: dict[str, tuple[str, ...]] = {
    "id": ("id", "site_id", "site", "name", "site_name", "cell_id", "enodeb_id", "gnodeb_id"),
    "x": ("x", "easting", "east", "x_m"),
    "y": ("y", "northing", "north", "y_m"),
    "lon": ("lon", "lng", "long", "longitude"),
    "lat": ("lat", "latitude"),
    "height": ("height", "height_m", "height_agl", "agl", "antenna_height", "antenna_height_agl",
               "ant_height", "ant_h", "mast_height"),
    "height_ref": ("height_ref", "height_reference"),
    "azimuths": ("azimuths", "azimuth", "azimuth_deg", "az", "bearing"),
    "downtilt": ("downtilt", "tilt", "downtilt_deg", "tilt_deg", "mechanical_tilt"),
    "crs": ("crs", "epsg", "srid"),
}
"""CSV column names understood for each field (after lower-casing, blanks and hyphens as ``_``)."""


def sites_options(format: str | None = None, columns: str | None = None, radios: str | None = None,
                  operator: str | None = None, merge_m: float | None = None) -> SitesOptions:
    """:class:`SitesOptions` from the text of command-line options or form fields: ``columns``
    ``"height=ant_h,x=east"``, ``radios`` ``"LTE,NR"``, ``operator`` ``"244-91"`` (MCC-NET)."""
    kw: dict[str, Any] = {}
    if format:
        kw["format"] = format
    if columns:
        pairs = [p.partition("=") for p in columns.split(",") if p.strip()]
        bad = [k for k, sep, v in pairs if not sep or not k.strip() or not v.strip()]
        if bad:
            raise InvalidInput(f"must be FIELD=COLUMN pairs separated by commas, got {columns!r}",
                               "sites_columns")
        kw["columns"] = {k.strip(): v.strip() for k, _, v in pairs}
    if radios:
        kw["radios"] = tuple(r.strip().upper() for r in radios.split(",") if r.strip())
    if operator:
        mcc, sep, net = operator.partition("-")
        if not (sep and mcc.strip().isdigit() and net.strip().isdigit()):
            raise InvalidInput(f"must be MCC-NET (e.g. 244-91), got {operator!r}", "sites_operator")
        kw["operator"] = (int(mcc), int(net))
    if merge_m is not None:
        kw["merge_m"] = merge_m
    try:
        return SitesOptions(**kw)
    except pydantic.ValidationError as exc:
        raise _from_validation(exc, "", {"format": "sites_format", "merge_m": "sites_merge_m"}) from exc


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
    crs: Any = None
    where: str = ""
    """Where the record is in the file, for messages (``"line 5"``)."""


_GEOJSON_PROPERTIES = {"id", "height", "height_ref", "azimuths", "downtilt", "bands"}

MAX_SITES = 2000
"""Default limit of sites per city (a setting of the service: ``COVPATH_MAX_SITES``)."""


class SiteList(tuple):
    """The sites read from a file (a ``tuple`` of :class:`~covpath.city.Site`) and the ``notes`` of the
    reading: columns ignored, cells merged or dropped."""

    notes: tuple[str, ...]

    def __new__(cls, sites: Sequence[Site] = (), notes: Sequence[str] = ()) -> SiteList:
        out = super().__new__(cls, sites)
        out.notes = tuple(notes)
        return out


def load_sites(
    data: str | Path | bytes,
    *,
    fmt: SiteFormat | None = None,
    crs_epsg: int | None = None,
    coords: Coords | None = None,
    ground: np.ndarray | None = None,
    dsm: np.ndarray | None = None,
    transform: Sequence[float] | None = None,
    max_sites: int = MAX_SITES,
    options: SitesOptions | None = None,
) -> SiteList:
    """Read base-station sites from CSV, GeoJSON or an OpenCelliD export (at most ``max_sites``).

    CSV: a header row, then one site per row. Columns are matched case-insensitively through
    :data:`ALIASES` (``lon``/``lng``/``longitude``, ``height``/``antenna_height_agl``/``agl``, ...) or
    ``options.columns``; other columns are ignored (and listed in the ``notes``). The
    fields: ``id``; the position as ``x,y`` (map CRS) or ``lon,lat`` (WGS 84 degrees); ``height`` (m);
    optional ``height_ref`` (``agl``, the default: above the ground; ``roof``: above the DSM surface at
    the site's pixel); optional ``azimuths`` (degrees clockwise from grid north, ``"0;120;240"``, one
    sector each; empty: three sectors at 0/120/240) and ``downtilt`` (degrees, one value for all sectors
    or one per azimuth; default 10); optional ``crs`` (the same in every row: ``EPSG:<code>`` of the
    ``x,y`` columns when they are not in the map CRS; ``EPSG:4326`` means they are lon/lat).

    GeoJSON: a FeatureCollection of Point features with the same properties (``id`` may also be the
    feature's ``id``; ``azimuths``/``downtilt`` may be JSON lists; an optional ``bands`` object of
    per-band overrides). The coordinates are lon/lat (RFC 7946) unless ``coords="map"`` or the
    document's legacy ``crs`` member names the map CRS (``{"type": "name", "properties": {"name":
    "EPSG:31370"}}``); a ``crs`` member naming EPSG:4326/CRS84 means lon/lat (always in lon, lat order).

    OpenCelliD: see :mod:`covpath.loaders.opencellid` (it needs the city's rasters).

    Every problem of the file is reported at once: the :class:`~covpath.errors.InvalidInput` raised
    names the first and carries all in ``problems`` (``sites[k].<field>``, with the line and column).

    Parameters
    ----------
    data
        Path, bytes or text (a ``str`` with a newline or starting with ``{`` is content, else a path).
    fmt
        ``"csv"``, ``"geojson"`` or ``"opencellid"``; None: ``options.format``, else from the file suffix
        (``.csv``/``.txt``, ``.geojson``/``.json``) or the content (``{`` first means GeoJSON; an
        OpenCelliD header or row means OpenCelliD).
    crs_epsg
        EPSG code of the map CRS (projected, metres); lon/lat positions are converted to it with pyproj
        (``always_xy``), so they need it. None: a local grid, map coordinates only.
    coords
        GeoJSON only, see above.
    ground, dsm, transform
        The city's rasters and GDAL transform (north-up), needed only for ``height_ref=roof`` and
        OpenCelliD: ``height_agl = dsm - ground + height`` at the pixel containing the site.
    options
        Column mapping and OpenCelliD rules (:class:`SitesOptions`).

    Returns
    -------
    SiteList
        The sites in input order (a tuple; whether they lie on the map is checked by
        :class:`~covpath.city.City`) and its ``notes``: what was ignored, merged or dropped, in words.

    Raises
    ------
    InvalidInput
        ``field="sites"`` for an unreadable file, a missing or ambiguous column, no sites;
        ``"sites[k]..."`` (k counts sites from 0) for a bad number, duplicate id, bad height reference or
        sector; ``"crs_epsg"`` for lon/lat without a CRS or a non-metric CRS.
    """
    field = "sites"
    opts = options or SitesOptions()
    text, suffix = _load_text(data, field)
    fmt = fmt or opts.format or _sniff(text, suffix)
    if crs_epsg is not None:
        crs_epsg = _check_epsg(crs_epsg, "crs_epsg")
    notes: list[str] = []
    if fmt == "opencellid":
        from covpath.loaders.opencellid import read_opencellid

        if coords is not None:
            raise InvalidInput("applies to GeoJSON only; OpenCelliD positions are lon/lat", "coords")
        return SiteList(*read_opencellid(text, crs_epsg=crs_epsg, dsm=dsm, ground=ground,
                                         transform=transform, options=opts, max_sites=max_sites))
    if fmt == "csv":
        if coords is not None:
            raise InvalidInput("applies to GeoJSON only; CSV says x,y or lon,lat in its header", "coords")
        records = _csv_records(text, field, opts.columns, notes, max_sites)
    elif fmt == "geojson":
        doc = _parse_geojson(text, field, max_sites)
        features = _feature_list(doc, field)
        if len(features) > max_sites:
            raise InputTooLarge(f"has {len(features)} sites, more than the limit of {max_sites}", field)
        coords = _resolve_coords(doc, coords, crs_epsg, field)
        problems: list[tuple[str | None, str]] = []
        records = []
        for k, feat in enumerate(features):
            try:
                records.append(_geojson_record(k, feat, coords))
            except InvalidInput as exc:
                problems.extend(exc.problems)
        if problems:
            raise InvalidInput.many(problems)
        ignored = sorted({p for f in features for p in (f.get("properties") or {})} - _GEOJSON_PROPERTIES)
        if ignored:
            notes.append(f"sites: ignored propert(ies) {ignored}")
    else:
        raise InvalidInput(f"must be 'csv', 'geojson' or 'opencellid', got {fmt!r}", "fmt")
    if not records:
        raise InvalidInput("contains no sites", field)
    if len(records) > max_sites:
        raise InputTooLarge(f"has {len(records)} sites, more than the limit of {max_sites}", field)
    src_epsg = _records_crs(records, crs_epsg)
    out: list[Site] = []
    problems = []
    seen: dict[str, int] = {}
    for k, rec in enumerate(records):
        site = _make_site(rec, crs_epsg, src_epsg, ground, dsm, transform, problems)
        sid = None if rec.id is None else str(rec.id).strip()
        if sid and sid in seen:
            problems.append((f"{rec.field}.id", _at(rec, f"duplicate site id {sid!r} (first at "
                                                        f"sites[{seen[sid]}])")))
            continue
        if sid:
            seen[sid] = k
        if site is not None:
            out.append(site)
    if problems:
        raise InvalidInput.many(problems)
    return SiteList(out, notes)


def check_sites_count(sites: SitesInput, max_sites: int = MAX_SITES,
                      options: SitesOptions | None = None) -> None:
    """Refuse a sites file of more than ``max_sites`` sites before other work: what a city loader calls
    before it reads its rasters.

    CSV rows and GeoJSON features are counted as :func:`load_sites` counts them, stopping at the first
    past the limit. :class:`~covpath.city.Site` objects and OpenCelliD exports (whose sites are known
    only once their cells are merged on the city's rasters) pass, as do files with any other problem:
    :func:`load_sites` reports those in their turn.

    Raises
    ------
    InputTooLarge
        ``field="sites"``: more than ``max_sites`` rows or features.
    """
    if not isinstance(sites, str | Path | bytes | bytearray | memoryview):
        return
    field = "sites"
    opts = options or SitesOptions()
    try:
        text, suffix = _load_text(sites, field)
        fmt = opts.format or _sniff(text, suffix)
        if fmt == "csv":
            _csv_records(text, field, opts.columns, [], max_sites)
        elif fmt == "geojson":
            features = _feature_list(_parse_geojson(text, field, max_sites), field)
            if len(features) > max_sites:
                raise InputTooLarge(f"has {len(features)} sites, more than the limit of {max_sites}", field)
    except InputTooLarge:
        raise
    except InvalidInput:
        return


class _TooManyFeatures(Exception):
    """Raised from inside ``json.loads`` to stop parsing a GeoJSON past the sites limit."""


def _parse_geojson(text: str, field: str, max_sites: int) -> Any:
    """The JSON document of a GeoJSON sites file, parsed only until its objects of type ``Feature``
    (anywhere in the document) pass ``max_sites``."""
    count = 0

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        nonlocal count
        obj = dict(pairs)
        if obj.get("type") == "Feature":
            count += 1
            if count > max_sites:
                raise _TooManyFeatures
        return obj

    try:
        return json.loads(text, object_pairs_hook=hook)
    except _TooManyFeatures:
        raise InputTooLarge(f"has more than {max_sites} features, more than the limit of {max_sites} sites "
                            "(reading stopped there)", field) from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise InvalidInput(f"is not valid JSON: {_short(exc)}", field) from exc


def _sniff(text: str, suffix: str) -> SiteFormat:
    """The format of a sites file from its name or, failing that, its content."""
    from covpath.loaders.opencellid import looks_like_opencellid

    if suffix in (".geojson", ".json"):
        return "geojson"
    if text.lstrip().startswith("{"):
        return "geojson"
    return "opencellid" if looks_like_opencellid(text) else "csv"


def _at(rec: _SiteRecord, reason: str) -> str:
    return f"{reason} ({rec.where})" if rec.where else reason


def _norm(name: str) -> str:
    return "_".join(name.strip().lower().replace("-", " ").split())


def _csv_columns(header: list[str], columns: Mapping[str, str], field: str,
                 notes: list[str]) -> dict[str, int]:
    """Field -> column index, from the explicit mapping first, then the aliases."""
    names = [_norm(h) for h in header]
    problems: list[tuple[str | None, str]] = []
    out: dict[str, int] = {}
    for key, col in columns.items():
        if key not in ALIASES:
            problems.append(("sites_columns", f"{key!r} is not a field; the fields are {sorted(ALIASES)}"))
        elif _norm(col) not in names:
            problems.append(("sites_columns", f"{key}={col!r}: no such column; the file has {header}"))
        else:
            out[key] = names.index(_norm(col))
    taken = set(out.values())
    for key, aliases in ALIASES.items():
        if key in out:
            continue
        hits = [i for i, n in enumerate(names) if n in aliases and i not in taken]
        if len(hits) > 1:
            problems.append((field, f"columns {[header[i].strip() for i in hits]} all give {key!r}; "
                                    f"choose one with sites_columns {key}=<column>"))
        elif hits:
            out[key] = hits[0]
    dupes = sorted({n for n in names if names.count(n) > 1 and n})
    if dupes:
        problems.append((field, f"repeated column(s) {dupes}"))
    has_xy, has_ll = bool(out.keys() & {"x", "y"}), bool(out.keys() & {"lon", "lat"})
    if has_xy and has_ll:
        problems.append((field, "has both x/y and lon/lat columns; give one position (or map one with "
                                "sites_columns)"))
    required = ["id", "height"] + (["lon", "lat"] if has_ll else ["x", "y"])
    for key in required:
        if key not in out:
            problems.append((field, f"missing column {key!r}: name it one of {list(ALIASES[key])} or map "
                                    f"it with sites_columns {key}=<column>; the file has {header}"))
    if problems:
        raise InvalidInput.many(problems)
    ignored = [header[i].strip() for i in range(len(header)) if i not in out.values()]
    if ignored:
        notes.append(f"sites: ignored column(s) {ignored}")
    renamed = {k: header[i].strip() for k, i in out.items() if _norm(header[i]) != k}
    if renamed:
        notes.append("sites: columns read as " + ", ".join(f"{k}={v!r}" for k, v in renamed.items()))
    return out


def _csv_records(text: str, field: str, columns: Mapping[str, str], notes: list[str],
                 max_sites: int = MAX_SITES) -> list[_SiteRecord]:
    """The records of a CSV's rows, read one at a time: more than ``max_sites`` rows is refused at the
    first past the limit, before the rest is read."""
    rows = csv_rows(text, field)
    first = next(rows, None)
    if first is None:
        raise InvalidInput("is empty (expected a header row and one row per site)", field)
    header = first[1]
    cols = _csv_columns(header, columns, field, notes)
    records: list[_SiteRecord] = []
    problems: list[tuple[str | None, str]] = []
    for k, (line, row) in enumerate(rows):
        if k >= max_sites:
            raise InputTooLarge(f"has at least {k + 1} sites (line {line}), more than the limit of "
                                f"{max_sites}; reading stopped there", field)
        where = f"{field}[{k}]"
        if len(row) != len(header):
            problems.append((where, f"has {len(row)} values, the header has {len(header)} columns "
                                    f"(line {line})"))
            continue
        values = {key: row[i].strip() for key, i in cols.items()}
        records.append(_SiteRecord(field=where, where=f"line {line}", **values))
    if problems:
        raise InvalidInput.many(problems)
    return records


def _records_crs(records: list[_SiteRecord], crs_epsg: int | None) -> int | None:
    """The EPSG code of the ``x,y`` of the records from their ``crs`` column (None: the map CRS)."""
    values = {str(r.crs).strip().upper() for r in records if r.crs not in (None, "")}
    if not values:
        return None
    if len(values) > 1:
        raise InvalidInput(f"must be the same in every row, got {sorted(values)}", "sites.crs")
    value = values.pop()
    code = value.removeprefix("EPSG:")
    if not code.isdigit():
        raise InvalidInput(f"must be EPSG:<code>, got {value!r}", "sites.crs")
    epsg = int(code)
    if epsg == WGS84:
        return WGS84
    epsg = _check_epsg(epsg, "sites.crs")
    if crs_epsg is None and epsg is not None:
        raise InvalidInput(f"says EPSG:{epsg}, but the map has no CRS to convert to", "sites.crs")
    return epsg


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
    src_epsg: int | None,
    ground: np.ndarray | None,
    dsm: np.ndarray | None,
    transform: Sequence[float] | None,
    problems: list[tuple[str | None, str]],
) -> Site | None:
    """The site of a record, or None with every problem of the record appended to ``problems``."""
    where = rec.field
    found: list[tuple[str | None, str]] = []

    def get(fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except InvalidInput as exc:
            found.append((exc.field, _at(rec, exc.reason)))
            return None

    site_id = None
    if rec.id is None or isinstance(rec.id, bool) or str(rec.id).strip() == "":
        found.append((f"{where}.id", _at(rec, "is missing")))
    else:
        site_id = str(rec.id).strip()
    lonlat = rec.lon is not None or rec.lat is not None
    if src_epsg == WGS84 and not lonlat:  # x,y columns said to be lon/lat by the crs column
        rec.lon, rec.lat, rec.x, rec.y, lonlat = rec.x, rec.y, None, None, True
    xy = get(_position, rec, lonlat, crs_epsg, src_epsg)
    height = get(_number, rec.height, f"{where}.height")
    ref = "agl" if rec.height_ref in (None, "") else str(rec.height_ref).strip().lower()
    if ref not in ("agl", "roof"):
        found.append((f"{where}.height_ref", _at(rec, f"must be 'agl' or 'roof', got {rec.height_ref!r}")))
    elif ref == "roof" and xy is not None and height is not None:
        roof = get(_roof_height, xy[0], xy[1], ground, dsm, transform, where)
        height = None if roof is None else height + roof
    sectors = get(_sectors, rec.azimuths, rec.downtilt, where)
    if found or xy is None or height is None or site_id is None:
        problems.extend(found)
        return None
    kwargs: dict[str, Any] = {}
    if sectors is not None:
        kwargs["sectors"] = sectors
    if rec.bands is not None:
        kwargs["bands"] = rec.bands
    try:
        return Site(id=site_id, x=float(xy[0]), y=float(xy[1]), height_agl=height, **kwargs)
    except pydantic.ValidationError as exc:
        for e in exc.errors():
            one = _from_validation_one(e, where, {"height_agl": "height"})
            problems.append((one.field, _at(rec, one.reason)))
        return None


def _position(rec: _SiteRecord, lonlat: bool, crs_epsg: int | None, src_epsg: int | None
              ) -> tuple[float, float]:
    """A record's position in the map CRS."""
    where = rec.field
    if lonlat:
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
        return float(x), float(y)
    x, y = _number(rec.x, f"{where}.x"), _number(rec.y, f"{where}.y")
    if src_epsg is not None and crs_epsg is not None and src_epsg != crs_epsg:
        x, y = transformer(src_epsg, crs_epsg).transform(x, y)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InvalidInput(f"has no position in the map CRS EPSG:{crs_epsg}", f"{where}.x")
    return float(x), float(y)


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
    sites_options: SitesOptions | None,
    area: Area | None,
    ground_source: str,
    max_sites: int = MAX_SITES,
    vertical_crs: str | None = None,
    extra_notes: tuple[str, ...] = (),
) -> City:
    dsm = np.ascontiguousarray(dsm, dtype=np.float32)
    ground = np.ascontiguousarray(ground, dtype=np.float32)
    if not ground.flags.writeable or np.may_share_memory(ground, dsm):
        ground = np.minimum(ground, dsm)
    else:  # the loaders' own array: clipped in place, without another copy
        np.minimum(ground, dsm, out=ground)
    if isinstance(sites, str | Path | bytes | bytearray):
        site_list = load_sites(
            bytes(sites) if isinstance(sites, bytearray) else sites,
            crs_epsg=crs_epsg,
            ground=ground,
            dsm=dsm,
            transform=transform,
            max_sites=max_sites,
            options=sites_options,
        )
        notes = site_list.notes
    else:
        notes = ()
        try:
            site_list = tuple(sites)
        except TypeError as exc:
            raise InvalidInput("must be Site objects or a CSV/GeoJSON file", "sites") from exc
        for k, s in enumerate(site_list):
            if not isinstance(s, Site):
                raise InvalidInput(f"must be a Site, got {type(s).__name__}", f"sites[{k}]")
    if area is None:
        area, note = import_area(dsm.shape)
        extra_notes = (*extra_notes, note) if note else extra_notes
    try:
        meta = CityMeta(
            name=name,
            crs_epsg=crs_epsg,
            transform=transform,
            shape=(int(dsm.shape[0]), int(dsm.shape[1])),
            sites=site_list,
            area=area,
            ground_source=ground_source,
            vertical_crs=vertical_crs,
            notes=(*extra_notes, *notes),
        )
    except pydantic.ValidationError as exc:
        raise _from_validation(exc, "", {}) from exc
    return City(meta=meta, dsm=dsm, ground=ground)
