"""Coordinate conversions between a map's CRS and WGS 84 (lon/lat), with one cache of pyproj transformers.

A map's CRS is a projected CRS in metres named by its EPSG code (:attr:`covpath.city.CityMeta.crs_epsg`);
``None`` is a local grid without CRS, which has no lon/lat. Every conversion of the project goes through
:func:`transformer` (``always_xy``: x/lon first), so a transformer is built once per process and pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from pyproj import Transformer

WGS84 = 4326
"""EPSG code of WGS 84 lon/lat."""


@lru_cache(maxsize=32)
def transformer(src: int, dst: int) -> Transformer:
    """The cached pyproj transformer EPSG:``src`` -> EPSG:``dst``, x/lon first."""
    return Transformer.from_crs(f"EPSG:{int(src)}", f"EPSG:{int(dst)}", always_xy=True)


def utm_epsg(lon: float, lat: float) -> int:
    """EPSG code of the WGS 84 UTM zone containing ``(lon, lat)`` (326zz north, 327zz south; the
    standard 6-degree zones, without the Norway/Svalbard exceptions)."""
    zone = min(int((float(lon) + 180.0) // 6.0) + 1, 60)
    return (32600 if float(lat) >= 0 else 32700) + zone


def to_lonlat(epsg: int | None, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """WGS 84 lon/lat of map coordinates (``None`` for a local grid without CRS)."""
    if epsg is None:
        return None
    lon, lat = transformer(int(epsg), WGS84).transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon), np.asarray(lat)


def from_lonlat(epsg: int, lon: np.ndarray | float, lat: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Map coordinates (EPSG:``epsg``) of WGS 84 lon/lat."""
    x, y = transformer(WGS84, int(epsg)).transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.asarray(x), np.asarray(y)


def lonlat_bbox(bbox: list[float] | tuple[float, ...], epsg: int | None) -> list[float] | None:
    """``[west, south, east, north]`` (WGS 84, 7 decimals) of a map-CRS ``[xmin, ymin, xmax, ymax]``, its
    edges densified so that the box contains the projected rectangle; ``None`` without CRS."""
    if epsg is None:
        return None
    w, s, e, n = transformer(int(epsg), WGS84).transform_bounds(*bbox)
    return [round(w, 7), round(s, 7), round(e, 7), round(n, 7)]


def lonlat_box(value: str | Sequence[float], field: str) -> tuple[float, float, float, float]:
    """A WGS 84 box ``(lon0, lat0, lon1, lat1)`` from four numbers or their text ``"lon0,lat0,lon1,lat1"``,
    checked (west < east, south < north, in range); :class:`~covpath.errors.InvalidInput` naming ``field``
    otherwise."""
    from covpath.errors import InvalidInput

    parts = value.split(",") if isinstance(value, str) else value
    try:
        w, s, e, n = (float(v) for v in parts)
    except (TypeError, ValueError):
        raise InvalidInput("must be four numbers lon0,lat0,lon1,lat1", field) from None
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise InvalidInput(f"needs -180 <= lon0 < lon1 <= 180 and -90 <= lat0 < lat1 <= 90, got "
                           f"{[w, s, e, n]}", field)
    return w, s, e, n


def map_bbox(epsg: int | None, lonlat: str | Sequence[float], field: str = "area_lonlat"
             ) -> tuple[float, float, float, float]:
    """The map-CRS box ``(xmin, ymin, xmax, ymax)`` enclosing a WGS 84 box (:func:`lonlat_box`; its edges
    densified); :class:`~covpath.errors.InvalidInput` naming ``field`` when it cannot be."""
    from covpath.errors import InvalidInput

    if epsg is None:
        raise InvalidInput("needs a city with a CRS (this one is a local grid); give map coordinates", field)
    box = transformer(WGS84, int(epsg)).transform_bounds(*lonlat_box(lonlat, field), densify_pts=21)
    if not all(np.isfinite(box)):
        raise InvalidInput(f"has no position in EPSG:{epsg}", field)
    return tuple(float(v) for v in box)  # type: ignore[return-value]


@lru_cache(maxsize=32)
def cf_grid_mapping(epsg: int) -> dict[str, object]:
    """The CF ``grid_mapping`` attributes of EPSG:``epsg`` (``grid_mapping_name``, its parameters,
    ``crs_wkt``) plus GDAL's ``spatial_ref`` (the same WKT), which xarray, rioxarray and GDAL read."""
    from pyproj import CRS

    crs = CRS.from_epsg(int(epsg))
    cf = {k: (v.item() if hasattr(v, "item") else v) for k, v in crs.to_cf().items()}
    cf["spatial_ref"] = cf.get("crs_wkt", crs.to_wkt())
    cf["epsg"] = int(epsg)
    return cf
