"""Building footprints input: :func:`load_footprints_city` rasterises GeoJSON polygons onto a terrain.

Rules:

- A GeoJSON FeatureCollection of Polygon/MultiPolygon features, each with a ``height`` property (m above
  ground, a number or numeric string, an ``m`` suffix allowed) or else ``building:levels``
  (x :data:`METRES_PER_LEVEL`); heights must lie in (0, :data:`MAX_BUILDING_HEIGHT_M`].
- Coordinates are lon/lat (RFC 7946, converted to ``crs_epsg``) or map coordinates, from the ``coords``
  parameter or the document's legacy ``crs`` member.
- The grid is 1 m north-up over ``bounds`` (default: the footprints plus a margin, snapped outwards to
  whole metres); a footprint raises the pixels whose centre it covers, the tallest wins where they
  overlap, and the roof follows the terrain under it.
- A sites file of more than ``max_sites`` sites is refused before the footprints are read
  (:func:`~covpath.loaders.sites.check_sites_count`), a grid of more than ``max_pixels`` before it is
  rasterised.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.errors
from rasterio.features import rasterize
from rasterio.transform import Affine
from shapely.geometry import shape as shapely_shape

from covpath.city import Area, City
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders._common import (
    _PIXEL_RTOL,
    _RASTER_ERRORS,
    Coords,
    SitesInput,
    SitesOptions,
    _check_epsg,
    _feature_list,
    _load_json,
    _lonlat_to_map_geom,
    _number,
    _resolve_coords,
    _short,
)
from covpath.loaders.sites import MAX_SITES, _make_city, check_sites_count

METRES_PER_LEVEL = 3.0
"""Building height per storey when a footprint gives ``building:levels`` instead of ``height``."""

MAX_BUILDING_HEIGHT_M = 1000.0
"""Largest footprint height accepted (the tallest building is 828 m)."""


def load_footprints_city(
    geojson: str | Path | bytes | dict,
    *,
    sites: SitesInput,
    terrain: np.ndarray | float = 0.0,
    bounds: tuple[float, float, float, float] | None = None,
    margin_m: float = 0.0,
    crs_epsg: int | None = None,
    coords: Coords | None = None,
    name: str = "city",
    max_pixels: int = 25_000_000,
    max_sites: int = MAX_SITES,
    area: Area | None = None,
    sites_options: SitesOptions | None = None,
) -> City:
    """Build a city by rasterising building footprints onto a terrain.

    Parameters
    ----------
    geojson
        A GeoJSON FeatureCollection (path, bytes, text or parsed dict) of Polygon/MultiPolygon features,
        each with a ``height`` property (m above ground; a number or a numeric string, an ``m`` suffix
        allowed) or else ``building:levels`` (x :data:`METRES_PER_LEVEL` = 3 m).
    sites
        The sites in the map CRS: :class:`~covpath.city.Site` objects or a CSV/GeoJSON file read by
        :func:`load_sites` against the rasterised city (roof-relative heights work).
    terrain
        The ground: a constant height (m) or a 2D array on the grid given by ``bounds`` (row 0 north).
    bounds
        ``(xmin, ymin, xmax, ymax)`` of the grid in map coordinates; the grid is ``(1, 0, xmin, 0, -1,
        ymax)`` with ``floor(ymax - ymin)`` rows and ``floor(xmax - xmin)`` columns. Required with a
        terrain array. Default: the footprints' bounds plus ``margin_m`` on every side, snapped outwards
        to whole metres (sites are not included: give ``bounds`` when sites lie farther out).
    margin_m
        Margin of bare terrain added around the footprints for the default bounds (0: the grid is the
        footprints' extent, and the default evaluation area that minus the 250 m margin, as for a DSM:
        :func:`~covpath.city.import_area`).
    crs_epsg
        EPSG code of the map CRS (projected, metres), or None for a local metric grid.
    coords
        Coordinates of the footprints: ``"lonlat"`` (WGS 84, the RFC 7946 default) or ``"map"`` (already
        in the map CRS). None: from the document's legacy ``crs`` member if it has one, else lon/lat.
        Lon/lat is converted to ``crs_epsg``, which it therefore needs.
    name, max_pixels, max_sites, area, sites_options
        As for :func:`load_geotiff_city`; ``max_pixels`` limits the grid.

    Returns
    -------
    City
        ``dsm = ground + height`` under every footprint covering a pixel centre (the tallest where
        footprints overlap), ``ground`` elsewhere; ``ground_source="footprints"``. A roof follows the
        terrain under it; footprints covering no pixel centre vanish; parts outside ``bounds`` are cut.

    Raises
    ------
    InvalidInput
        ``field="footprints"`` (or ``"footprints.features[k]..."``): not JSON, not a FeatureCollection,
        no features, a non-polygon geometry, a missing or invalid height, no footprint on the grid;
        ``"terrain"``, ``"bounds"``, ``"crs_epsg"`` for those parameters.
    InputTooLarge
        The grid has more than ``max_pixels`` pixels (``"bounds"``); the sites file more than
        ``max_sites`` sites (``"sites"``, checked first).
    """
    field = "footprints"
    check_sites_count(sites, max_sites, sites_options)
    doc = _load_json(geojson, field)
    features = _feature_list(doc, field)
    coords = _resolve_coords(doc, coords, crs_epsg, field)
    if crs_epsg is not None:
        crs_epsg = _check_epsg(crs_epsg, "crs_epsg")
    if coords == "lonlat" and crs_epsg is None:
        raise InvalidInput(
            "lon/lat footprints need crs_epsg, the projected CRS to convert them to", "crs_epsg"
        )
    shapes: list[tuple[Any, float]] = []
    for k, feat in enumerate(features):
        where = f"{field}.features[{k}]"
        geom = _footprint_geometry(feat, where)
        if coords == "lonlat":
            geom = _lonlat_to_map_geom(geom, crs_epsg, f"{where}.geometry")
        shapes.append((geom, _footprint_height(feat.get("properties"), where)))

    return buildings_city(
        shapes, sites=sites, terrain=terrain, bounds=bounds, margin_m=margin_m, crs_epsg=crs_epsg, name=name,
        max_pixels=max_pixels, max_sites=max_sites, area=area, sites_options=sites_options,
        ground_source="footprints", field=field,
    )


def buildings_city(
    shapes: list[tuple[Any, float]],
    *,
    sites: SitesInput,
    terrain: np.ndarray | float,
    bounds: tuple[float, float, float, float] | None,
    margin_m: float,
    crs_epsg: int | None,
    name: str,
    max_pixels: int,
    max_sites: int,
    area: Area | None,
    sites_options: SitesOptions | None,
    ground_source: str,
    field: str,
    notes: tuple[str, ...] = (),
) -> City:
    """The city of building shapes ``(polygon in map coordinates, height above ground in m)`` on a 1 m
    grid over ``bounds`` (default: the shapes' bounds plus ``margin_m``, snapped outwards to whole metres);
    the rasterising that :func:`load_footprints_city` and :func:`covpath.loaders.osm.load_osm_city`
    share."""
    if bounds is None:
        if np.ndim(terrain) != 0:
            raise InvalidInput("a terrain array needs bounds to place it", "bounds")
        if not math.isfinite(float(margin_m)) or margin_m < 0:
            raise InvalidInput(f"must be a finite number >= 0, got {margin_m}", "margin_m")
        minx, miny, maxx, maxy = shapely.total_bounds([g for g, _ in shapes])
        bounds = (
            math.floor(minx - margin_m),
            math.floor(miny - margin_m),
            math.ceil(maxx + margin_m),
            math.ceil(maxy + margin_m),
        )
    xmin, ymin, xmax, ymax = _check_bounds(bounds)
    rows = int(math.floor(ymax - ymin + _PIXEL_RTOL * max(ymax - ymin, 1.0)))
    cols = int(math.floor(xmax - xmin + _PIXEL_RTOL * max(xmax - xmin, 1.0)))
    if rows < 1 or cols < 1:
        raise InvalidInput(f"{bounds} is smaller than one 1 m pixel", "bounds")
    if rows * cols > max_pixels:
        raise InputTooLarge(
            f"the grid is {rows} x {cols} = {rows * cols} pixels, more than {max_pixels}", "bounds"
        )
    ground = _terrain_grid(terrain, (rows, cols))

    transform = Affine(1.0, 0.0, float(xmin), 0.0, -1.0, float(ymax))
    shapes.sort(key=lambda gh: gh[1])  # later shapes overwrite earlier ones: the tallest wins
    try:
        heights = rasterize(
            [(shapely.geometry.mapping(g), h) for g, h in shapes],
            out_shape=(rows, cols),
            transform=transform,
            fill=0.0,
            dtype="float32",
        )
    except _RASTER_ERRORS as exc:
        raise InvalidInput(f"cannot be rasterised: {_short(exc)}", field) from exc
    if not (heights > 0).any():
        raise InvalidInput(f"no footprint covers a pixel centre of the grid {bounds}; wrong CRS?", field)
    dsm = ground + heights
    return _make_city(
        name=name,
        crs_epsg=crs_epsg,
        transform=(1.0, 0.0, float(xmin), 0.0, -1.0, float(ymax)),
        dsm=dsm,
        ground=ground,
        sites=sites,
        sites_options=sites_options,
        area=area,
        max_sites=max_sites,
        ground_source=ground_source,
        extra_notes=notes,
    )


def _footprint_geometry(feat: Any, where: str) -> Any:
    if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
        raise InvalidInput("must be a GeoJSON Feature", where)
    gj = feat.get("geometry")
    if not isinstance(gj, Mapping) or gj.get("type") not in ("Polygon", "MultiPolygon"):
        got = gj.get("type") if isinstance(gj, Mapping) else type(gj).__name__
        raise InvalidInput(f"must be a Polygon or MultiPolygon, got {got}", f"{where}.geometry")
    try:
        geom = shapely_shape(gj)
    except (shapely.errors.ShapelyError, ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
        raise InvalidInput(f"is not a valid polygon: {_short(exc)}", f"{where}.geometry") from exc
    if geom.is_empty:
        raise InvalidInput("is empty", f"{where}.geometry")
    if not np.isfinite(shapely.get_coordinates(geom)).all():
        raise InvalidInput("has non-finite coordinates", f"{where}.geometry")
    return geom


def _footprint_height(props: Any, where: str) -> float:
    if not isinstance(props, Mapping):
        raise InvalidInput("has no properties (needs 'height' or 'building:levels')", f"{where}.properties")
    if props.get("height") not in (None, ""):
        key, factor = "height", 1.0
    elif props.get("building:levels") not in (None, ""):
        key, factor = "building:levels", METRES_PER_LEVEL
    else:
        raise InvalidInput("has no 'height' or 'building:levels' property", f"{where}.properties.height")
    f = f"{where}.properties.{key}"
    raw = props[key]
    if key == "height" and isinstance(raw, str):
        raw = re.sub(r"\s*m\s*$", "", raw.strip())
    value = _number(raw, f) * factor
    if not 0.0 < value <= MAX_BUILDING_HEIGHT_M:
        raise InvalidInput(f"gives a height of {value} m, outside (0, {MAX_BUILDING_HEIGHT_M:.0f}] m", f)
    return value


def _check_bounds(bounds: Any) -> tuple[float, float, float, float]:
    try:
        b = tuple(float(v) for v in bounds)
    except (TypeError, ValueError) as exc:
        raise InvalidInput("must be four numbers (xmin, ymin, xmax, ymax)", "bounds") from exc
    if len(b) != 4 or not all(math.isfinite(v) for v in b):
        raise InvalidInput("must be four finite numbers (xmin, ymin, xmax, ymax)", "bounds")
    if b[2] <= b[0] or b[3] <= b[1]:
        raise InvalidInput(f"needs xmax > xmin and ymax > ymin, got {b}", "bounds")
    return b  # type: ignore[return-value]


def _terrain_grid(terrain: np.ndarray | float, shape: tuple[int, int]) -> np.ndarray:
    if isinstance(terrain, bool | np.bool_):
        raise InvalidInput("must be a number or a 2D array", "terrain")
    if np.ndim(terrain) == 0:
        try:
            terrain = float(terrain)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"must be a number or a 2D array, got {terrain!r}", "terrain") from exc
        if not math.isfinite(terrain):
            raise InvalidInput(f"must be finite, got {terrain}", "terrain")
        return np.full(shape, float(terrain), dtype=np.float32)
    try:
        arr = np.asarray(terrain, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise InvalidInput("must be a number or a 2D array of numbers", "terrain") from exc
    if arr.shape != shape:
        raise InvalidInput(f"has shape {arr.shape}, the grid from bounds at 1 m is {shape}", "terrain")
    if not np.isfinite(arr).all():
        raise InvalidInput("contains NaN or infinite values", "terrain")
    return arr.copy()
