"""Loaders for real cities (DESIGN 2.1, "Inputs for a real city").

Three ways in, each ending in a validated :class:`~covpath.city.City`:

- :func:`load_geotiff_city`: a GeoTIFF DSM (plus an optional DTM) in a projected metric CRS, resampled to
  the 1 m north-up grid covpath works on; without a DTM the ground is estimated by :func:`estimate_ground`.
- :func:`load_footprints_city`: building footprints (GeoJSON polygons with a ``height`` or
  ``building:levels`` property) rasterised onto a terrain.
- :func:`load_sites`: base-station sites from CSV or GeoJSON, in map coordinates or lon/lat, with antenna
  heights above ground or above the roof.

Every problem with the caller's input is raised as :class:`~covpath.errors.InvalidInput` (or
:class:`~covpath.errors.InputTooLarge`) naming the offending ``field``; errors from rasterio, GDAL, json,
pyproj and pydantic are wrapped, never leaked.

Inputs given as ``str`` are file paths, except for the text formats (CSV, GeoJSON) where a string that
contains a newline or starts with ``{`` is taken as the content itself; ``bytes`` are always content.
Paths must name existing local files (no URLs, no GDAL virtual file systems). GeoTIFFs are opened with
GDAL's GTiff driver only, so an uploaded VRT cannot make the service read other files.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic
import rasterio
import rasterio.errors
import shapely
import shapely.errors
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError
from rasterio.enums import Resampling
from rasterio.features import rasterize
from rasterio.io import MemoryFile
from rasterio.transform import Affine
from rasterio.warp import reproject
from scipy import ndimage
from shapely.geometry import shape as shapely_shape

from covpath.city import (
    DEFAULT_MARGIN_M,
    MAX_HOLE_SHARE,
    Area,
    City,
    CityMeta,
    Sector,
    Site,
    default_area,
)
from covpath.errors import CovpathError, InputTooLarge, InvalidInput

__all__ = [
    "GROUND_TOL_M",
    "METRES_PER_LEVEL",
    "estimate_ground",
    "ground_method",
    "load_footprints_city",
    "load_geotiff_city",
    "load_sites",
]

METRES_PER_LEVEL = 3.0
"""Building height per storey when a footprint gives ``building:levels`` instead of ``height``."""

MAX_BUILDING_HEIGHT_M = 1000.0
"""Largest footprint height accepted (the tallest building is 828 m)."""

GROUND_TOL_M = 0.5
""":func:`estimate_ground`: a pixel at most this far above the DSM's opening is taken as bare ground."""

_FILL_SMOOTH_M = 31
""":func:`estimate_ground`: size of the box filter smoothing the ground interpolated under buildings."""

_BORDER_SWITCH_M = 5.0
""":func:`estimate_ground`: the two border treatments of the opening differing by more than this means a
building cut by the map's edge survived one of them (see :func:`_opening`)."""

_PIXEL_RTOL = 1e-6
"""Relative tolerance on pixel sizes (1 m, square) and on whole-metre extents."""

_RASTER_ERRORS = (rasterio.errors.RasterioError, OSError, ValueError, CRSError)

Coords = Literal["lonlat", "map"]
SitesInput = Sequence[Site] | str | Path | bytes


# ---------------------------------------------------------------------------------------------------
# GeoTIFF
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Raster:
    """One band of a GeoTIFF, north-up (``a > 0``, ``e < 0``); holes are NaN."""

    values: np.ndarray
    transform: Affine
    crs: rasterio.crs.CRS
    epsg: int

    @property
    def pixel(self) -> float:
        return float(self.transform.a)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(left, bottom, right, top)``."""
        rows, cols = self.values.shape
        t = self.transform
        return (t.c, t.f + t.e * rows, t.c + t.a * cols, t.f)


def load_geotiff_city(
    dsm: str | Path | bytes,
    *,
    sites: SitesInput,
    dtm: str | Path | bytes | None = None,
    name: str = "city",
    max_pixels: int = 25_000_000,
    area: Area | None = None,
    window_m: int = 151,
    sites_format: Literal["csv", "geojson"] | None = None,
) -> City:
    """Load a city from a GeoTIFF DSM and, optionally, a GeoTIFF DTM.

    Parameters
    ----------
    dsm
        The digital surface model: a path to a GeoTIFF or its bytes. Band 1 is used; scale/offset tags are
        applied. It must be georeferenced in a projected CRS with metre axes that has an EPSG code (a
        compound CRS is accepted when its vertical part is in metres), with square pixels and no
        rotation. A south-up or east-to-west grid is flipped. Nodata/NaN pixels (holes) are filled from
        the nearest valid pixel when they are at most :data:`~covpath.city.MAX_HOLE_SHARE` of the
        raster.
    sites
        The base-station sites in the DSM's CRS: :class:`~covpath.city.Site` objects, or a CSV/GeoJSON
        file (path or bytes, see :func:`load_sites`) which is read against the loaded DSM and ground, so
        roof-relative antenna heights work.
    dtm
        Optional digital terrain model, a GeoTIFF in the same CRS that covers the DSM (holes as for the
        DSM). It is resampled onto the DSM's 1 m grid (bilinear; area average when its pixels are finer
        than 1 m) and clipped to be nowhere above the DSM. Without it the ground is estimated from the
        DSM by :func:`estimate_ground`.
    name
        The city's name.
    max_pixels
        Limit on the DSM's size, applied both to its own pixels and to its pixels at 1 m (the DTM is held
        to the same limit).
    area
        Default evaluation area; :func:`~covpath.city.default_area` of the DSM when None.
    window_m
        Window of :func:`estimate_ground` (unused with a DTM).
    sites_format
        Format of ``sites`` when it is a file and the format cannot be told from its name.

    Returns
    -------
    City
        North-up with 1 m pixels, ``transform = (1, 0, left, 0, -1, top)`` of the DSM's extent
        (truncated to whole metres when the extent is not), ``crs_epsg`` from the DSM's CRS and
        ``ground_source`` ``"dtm"`` or :func:`ground_method`.

    Raises
    ------
    InvalidInput
        ``field="dsm"`` or ``"dtm"``: unreadable or not a GeoTIFF, no CRS, geographic or non-metric CRS,
        no EPSG code, rotated transform, non-square pixels, too many holes, a DTM in another CRS or not
        covering the DSM. Other fields from the sites, the area and the name.
    InputTooLarge
        The DSM (or DTM) has more than ``max_pixels`` pixels, natively or at 1 m.

    Notes
    -----
    Resampling to 1 m: a DSM with pixels finer than 1 m is reduced with the **maximum** of the source
    pixels under each 1 m pixel (GDAL warp ``max``), so thin structures and roof edges are kept and line
    of sight errs on the blocked side; a coarser DSM is interpolated bilinearly (the border half pixel is
    extended). Holes are filled before resampling.
    """
    if max_pixels < 1:
        raise InvalidInput("must be at least 1", "max_pixels")
    surf = _read_geotiff(dsm, "dsm", max_pixels)
    grid, shape = _one_metre_grid(surf, "dsm", max_pixels)
    surface = _resample(surf, grid, shape, "dsm", fine=Resampling.max)
    if dtm is not None:
        terr = _read_geotiff(dtm, "dtm", max_pixels)
        if terr.epsg != surf.epsg:
            raise InvalidInput(f"CRS EPSG:{terr.epsg} differs from the DSM's EPSG:{surf.epsg}", "dtm")
        _check_covers(terr, grid, shape)
        ground = _resample(terr, grid, shape, "dtm", fine=Resampling.average)
        ground_source = "dtm"
    else:
        ground = estimate_ground(surface, window_m=window_m)
        ground_source = ground_method(window_m)
    ground = np.minimum(ground, surface)
    transform = (1.0, 0.0, float(grid.c), 0.0, -1.0, float(grid.f))
    return _make_city(
        name=name,
        crs_epsg=surf.epsg,
        transform=transform,
        dsm=surface,
        ground=ground,
        sites=sites,
        sites_format=sites_format,
        area=area,
        ground_source=ground_source,
    )


def _read_geotiff(data: str | Path | bytes, field: str, max_pixels: int) -> _Raster:
    """Open, validate and read band 1 of a GeoTIFF; any failure is an :class:`InvalidInput`."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            if isinstance(data, bytes | bytearray | memoryview):
                if len(data) == 0:
                    raise InvalidInput("is empty", field)
                with MemoryFile(bytes(data)) as mem, mem.open(driver="GTiff") as src:
                    return _read_open(src, field, max_pixels)
            path = _local_file(data, field)
            with rasterio.open(path, driver="GTiff") as src:
                return _read_open(src, field, max_pixels)
    except CovpathError:
        raise
    except MemoryError as exc:
        raise InputTooLarge("does not fit in memory", field) from exc
    except _RASTER_ERRORS as exc:
        reason = re.sub(r"'?/vsimem/[^\s']*'?\s*", "", _short(exc))
        raise InvalidInput(f"cannot be read as a GeoTIFF raster: {reason}", field) from exc


def _read_open(src: Any, field: str, max_pixels: int) -> _Raster:
    if src.count < 1:
        raise InvalidInput("has no raster band", field)
    epsg = _raster_epsg(src.crs, field)
    t = src.transform
    if abs(t.b) > 1e-12 * abs(t.a) or abs(t.d) > 1e-12 * abs(t.e):
        raise InvalidInput(f"has a rotated or sheared transform {tuple(t)[:6]}; only north-up grids", field)
    if t.a == 0 or t.e == 0:
        raise InvalidInput(f"has a degenerate transform {tuple(t)[:6]}", field)
    if abs(abs(t.a) - abs(t.e)) > _PIXEL_RTOL * abs(t.a):
        raise InvalidInput(f"has non-square pixels ({abs(t.a)} m x {abs(t.e)} m)", field)
    rows, cols = src.height, src.width
    if rows * cols > max_pixels:
        raise InputTooLarge(f"has {rows} x {cols} = {rows * cols} pixels, more than {max_pixels}", field)
    band = src.read(1, masked=True)
    holes = np.ma.getmaskarray(band)
    values = np.ma.getdata(band).astype(np.float64)
    scale, offset = src.scales[0], src.offsets[0]
    if scale not in (None, 1.0) or offset not in (None, 0.0):
        values = values * (1.0 if scale is None else scale) + (0.0 if offset is None else offset)
    values = values.astype(np.float32)
    values[holes] = np.nan
    a, c, e, f = t.a, t.c, t.e, t.f
    if e > 0:  # south-up: flip the rows
        values, f, e = values[::-1], f + e * rows, -e
    if a < 0:  # east-to-west: flip the columns
        values, c, a = values[:, ::-1], c + a * cols, -a
    transform = Affine(a, 0.0, c, 0.0, e, f)
    return _Raster(np.ascontiguousarray(values), transform, src.crs, epsg)


def _raster_epsg(rio_crs: Any, field: str) -> int:
    """The EPSG code of a raster's CRS, which must be projected with metre axes."""
    if rio_crs is None:
        raise InvalidInput("has no CRS; a DSM must be georeferenced in a projected metric CRS", field)
    try:
        crs = CRS.from_wkt(rio_crs.to_wkt())
    except (CRSError, ValueError) as exc:
        raise InvalidInput(f"has a CRS pyproj cannot read: {_short(exc)}", field) from exc
    return _metric_epsg(crs, field)


def _metric_epsg(crs: CRS, field: str) -> int:
    """Check that ``crs`` is projected with metre axes and return its (horizontal) EPSG code."""
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    label = horizontal.name
    if not horizontal.is_projected:
        raise InvalidInput(
            f"CRS {label!r} is not projected (geographic coordinates in degrees); "
            "reproject to a projected metric CRS such as the local UTM zone",
            field,
        )
    units = {ax.unit_name for ax in horizontal.axis_info}
    if any(ax.unit_conversion_factor != 1.0 for ax in horizontal.axis_info):
        raise InvalidInput(f"CRS {label!r} has axes in {sorted(units)}, not metres", field)
    if crs.is_compound:
        for sub in crs.sub_crs_list[1:]:
            if any(ax.unit_conversion_factor != 1.0 for ax in sub.axis_info):
                raise InvalidInput(f"vertical CRS {sub.name!r} is not in metres", field)
    epsg = horizontal.to_epsg()
    if epsg is None:
        raise InvalidInput(f"CRS {label!r} has no EPSG code; use an EPSG-registered CRS", field)
    return int(epsg)


def _one_metre_grid(r: _Raster, field: str, max_pixels: int) -> tuple[Affine, tuple[int, int]]:
    """The 1 m north-up grid over a raster's extent (truncated to whole metres)."""
    rows, cols = r.values.shape
    out_rows = int(math.floor(rows * r.pixel + _PIXEL_RTOL * max(rows * r.pixel, 1.0)))
    out_cols = int(math.floor(cols * r.pixel + _PIXEL_RTOL * max(cols * r.pixel, 1.0)))
    if out_rows < 1 or out_cols < 1:
        raise InvalidInput(f"covers less than 1 m x 1 m ({rows} x {cols} pixels of {r.pixel} m)", field)
    if out_rows * out_cols > max_pixels:
        raise InputTooLarge(
            f"is {out_rows} x {out_cols} = {out_rows * out_cols} pixels at 1 m, more than {max_pixels}", field
        )
    return Affine(1.0, 0.0, r.transform.c, 0.0, -1.0, r.transform.f), (out_rows, out_cols)


def _resample(
    r: _Raster, grid: Affine, shape: tuple[int, int], field: str, *, fine: Resampling
) -> np.ndarray:
    """Fill the holes, then bring the raster onto ``grid`` (``fine`` resampling for pixels under 1 m)."""
    values = _fill_holes(r.values, field)
    same_grid = (
        abs(r.pixel - 1.0) <= _PIXEL_RTOL
        and abs(r.transform.c - grid.c) <= 1e-6
        and abs(r.transform.f - grid.f) <= 1e-6
    )
    if same_grid:
        return np.ascontiguousarray(values[: shape[0], : shape[1]])
    method = fine if r.pixel < 1.0 else Resampling.bilinear
    out = np.full(shape, np.nan, dtype=np.float32)
    try:
        reproject(
            source=values,
            destination=out,
            src_transform=r.transform,
            src_crs=r.crs,
            dst_transform=grid,
            dst_crs=r.crs,
            src_nodata=np.nan,
            dst_nodata=np.nan,
            resampling=method,
        )
    except _RASTER_ERRORS as exc:
        raise InvalidInput(f"cannot be resampled to 1 m: {_short(exc)}", field) from exc
    return _fill_holes(out, field, what="not covered after resampling")


def _fill_holes(values: np.ndarray, field: str, what: str = "nodata or NaN") -> np.ndarray:
    """Replace NaN pixels by their nearest valid pixel; too many of them is an error."""
    holes = ~np.isfinite(values)
    n = int(holes.sum())
    if n == 0:
        return values
    share = n / holes.size
    if share > MAX_HOLE_SHARE:
        raise InvalidInput(
            f"{share:.2%} of its pixels are {what}, more than the {MAX_HOLE_SHARE:.0%} that can be filled",
            field,
        )
    idx = ndimage.distance_transform_edt(holes, return_distances=False, return_indices=True)
    return np.ascontiguousarray(values[tuple(idx)], dtype=np.float32)


def _check_covers(terr: _Raster, grid: Affine, shape: tuple[int, int]) -> None:
    left, bottom, right, top = terr.bounds
    need = (grid.c, grid.f - shape[0], grid.c + shape[1], grid.f)
    tol = 0.5 * max(terr.pixel, 1.0) + 1e-6
    if left > need[0] + tol or bottom > need[1] + tol or right < need[2] - tol or top < need[3] - tol:
        raise InvalidInput(
            f"extent {tuple(round(v, 3) for v in terr.bounds)} does not cover the DSM's "
            f"{tuple(round(v, 3) for v in need)} (left, bottom, right, top)",
            "dtm",
        )


# ---------------------------------------------------------------------------------------------------
# Ground estimation
# ---------------------------------------------------------------------------------------------------
def ground_method(window_m: int = 151) -> str:
    """The ``ground_source`` recorded for :func:`estimate_ground` with this window."""
    return f"estimated:opening-{int(window_m)}m"


def estimate_ground(dsm: np.ndarray, *, window_m: int = 151) -> np.ndarray:
    """Estimate the bare terrain under a DSM (1 m pixels).

    Method (a morphological filter, all with ``scipy.ndimage``):

    1. Grey **opening** of the DSM with a flat ``window_m`` x ``window_m`` square (minimum filter then
       maximum filter). It removes every object narrower than the window (buildings, trees) and keeps
       planar terrain exactly, slopes included. At the map's border the window is handled two ways:
       replicating the edge (exact on slopes, but a building cut by a corner of the map survives) and
       using only windows wholly inside the map (never keeps a building, biased low on slopes near the
       edge); the first is used unless it is more than 5 m above the second.
    2. Pixels at most :data:`GROUND_TOL_M` (0.5 m) above the opening are **bare ground** and keep their
       DSM height.
    3. The other pixels (buildings, vegetation, cars) take the height of the nearest ground pixel
       (Euclidean distance transform), smoothed by a 31 m box filter to remove the Voronoi steps.
    4. The result is clipped to be nowhere above the DSM.

    Measured error (``|estimate - true terrain|``, 1500 m x 1500 m synthetic cities, 0.3 s on one core):

    - terrain with a 1 % / 0.5 % slope plus a +-2 m undulation, one box 20-80 m wide and 10-40 m tall
      per 100 m cell (25 % built, the case in ``tests/core/test_loaders.py``): median 0.00 m, 95th
      percentile 0.06 m (0.10 m under buildings), 99th 0.12 m, max 0.5 m;
    - a harsher case, a 2 % slope plus +-8 m hills (slopes up to 6 %), perimeter blocks of 60-120 m
      with courtyards and 12 m streets (54 % built): median 0.00 m, 95th percentile 0.43 m (0.56 m under
      buildings), 99th 1.2 m, max 3.6 m (near the map's corners, where no window sees beyond the edge).

    Limits: a building or connected roof wider than the window in both directions is taken as ground
    (raise ``window_m``); large low areas (water, quarries) pull the estimate down around them; the
    estimate knows nothing of bridges or tunnels.

    Parameters
    ----------
    dsm
        2D surface heights (m), finite.
    window_m
        Side of the opening's window in pixels (= metres), larger than the widest building; made odd and
        at most the DSM's size.

    Returns
    -------
    numpy.ndarray
        float32 ground heights of the DSM's shape, ``<= dsm`` everywhere.

    Raises
    ------
    InvalidInput
        ``field="dsm"`` for a non-2D, empty or non-finite array; ``field="window_m"`` below 3.
    """
    arr = np.asarray(dsm, dtype=np.float32)
    if arr.ndim != 2 or arr.size == 0:
        raise InvalidInput(f"must be a non-empty 2D array, got shape {arr.shape}", "dsm")
    if not np.isfinite(arr).all():
        raise InvalidInput("contains NaN or infinite values; fill its holes first", "dsm")
    if int(window_m) < 3:
        raise InvalidInput(f"must be at least 3, got {window_m}", "window_m")
    size = tuple(_odd_at_most(int(window_m), n) for n in arr.shape)
    opened = _opening(arr, size)
    is_ground = (arr - opened) <= GROUND_TOL_M
    # The global minimum of the DSM is always ground (the opening equals it there), so is_ground is never
    # empty and every pixel has a nearest ground pixel.
    idx = ndimage.distance_transform_edt(~is_ground, return_distances=False, return_indices=True)
    nearest = arr[idx[0], idx[1]]
    smooth = ndimage.uniform_filter(nearest, size=min(_FILL_SMOOTH_M, *arr.shape), mode="nearest")
    ground = np.where(is_ground, arr, smooth)
    return np.minimum(ground, arr).astype(np.float32)


def _odd_at_most(w: int, n: int) -> int:
    w = min(w, n)
    return w if w % 2 == 1 else max(w - 1, 1)


def _opening(arr: np.ndarray, size: tuple[int, ...]) -> np.ndarray:
    """Grey opening with the two border treatments of :func:`estimate_ground` combined."""
    low = ndimage.minimum_filter(arr, size=size, mode="nearest")
    replicated = ndimage.maximum_filter(low, size=size, mode="nearest")
    # Only windows wholly inside the map: invalidate the centres closer than half a window to an edge.
    inside_low = low.copy()
    for axis, w in enumerate(size):
        r = w // 2
        if r:
            head = [slice(None)] * arr.ndim
            tail = [slice(None)] * arr.ndim
            head[axis], tail[axis] = slice(0, r), slice(arr.shape[axis] - r, None)
            inside_low[tuple(head)] = -np.inf
            inside_low[tuple(tail)] = -np.inf
    inside = ndimage.maximum_filter(inside_low, size=size, mode="nearest")
    return np.where(replicated - inside > _BORDER_SWITCH_M, inside, replicated)


# ---------------------------------------------------------------------------------------------------
# Footprints
# ---------------------------------------------------------------------------------------------------
def load_footprints_city(
    geojson: str | Path | bytes | dict,
    *,
    sites: SitesInput,
    terrain: np.ndarray | float = 0.0,
    bounds: tuple[float, float, float, float] | None = None,
    margin_m: float = DEFAULT_MARGIN_M,
    crs_epsg: int | None = None,
    coords: Coords | None = None,
    name: str = "city",
    max_pixels: int = 25_000_000,
    area: Area | None = None,
    sites_format: Literal["csv", "geojson"] | None = None,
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
        Margin around the footprints for the default bounds (250 m, so the default evaluation area is
        the footprints' extent).
    crs_epsg
        EPSG code of the map CRS (projected, metres), or None for a local metric grid.
    coords
        Coordinates of the footprints: ``"lonlat"`` (WGS 84, the RFC 7946 default) or ``"map"`` (already
        in the map CRS). None: from the document's legacy ``crs`` member if it has one, else lon/lat.
        Lon/lat is converted to ``crs_epsg``, which it therefore needs.
    name, max_pixels, area, sites_format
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
        The grid has more than ``max_pixels`` pixels.
    """
    field = "footprints"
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
        sites_format=sites_format,
        area=area,
        ground_source="footprints",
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


# ---------------------------------------------------------------------------------------------------
# Sites
# ---------------------------------------------------------------------------------------------------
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


def load_sites(
    data: str | Path | bytes,
    *,
    fmt: Literal["csv", "geojson"] | None = None,
    crs_epsg: int | None = None,
    coords: Coords | None = None,
    ground: np.ndarray | None = None,
    dsm: np.ndarray | None = None,
    transform: Sequence[float] | None = None,
) -> tuple[Site, ...]:
    """Read base-station sites from CSV or GeoJSON.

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
        x, y = _lonlat_transformer(crs_epsg).transform(lon, lat)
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


# ---------------------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------------------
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
        )
    except pydantic.ValidationError as exc:
        raise _from_validation(exc, "", {}) from exc
    return City(meta=meta, dsm=dsm, ground=ground)


def _local_file(data: Any, field: str) -> Path:
    if not isinstance(data, str | Path):
        raise InvalidInput(f"must be a path or bytes, got {type(data).__name__}", field)
    path = Path(data)
    try:
        ok = path.is_file()
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise InvalidInput(f"no such file: {str(data)[:200]!r}", field)
    return path


def _load_text(data: Any, field: str) -> tuple[str, str]:
    """Text content and the file suffix ('' for content)."""
    if isinstance(data, bytes | bytearray | memoryview):
        raw, suffix = bytes(data), ""
    elif isinstance(data, str) and ("\n" in data or data.lstrip().startswith("{")):
        return data.lstrip("\ufeff"), ""
    else:
        path = _local_file(data, field)
        suffix = path.suffix.lower()
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise InvalidInput(f"cannot be read: {_short(exc)}", field) from exc
    try:
        return raw.decode("utf-8-sig"), suffix
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"is not UTF-8 text: {_short(exc)}", field) from exc


def _parse_json(text: str, field: str) -> Any:
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise InvalidInput(f"is not valid JSON: {_short(exc)}", field) from exc


def _load_json(data: Any, field: str) -> Any:
    if isinstance(data, Mapping):
        return data
    return _parse_json(_load_text(data, field)[0], field)


def _feature_list(doc: Any, field: str) -> list[Any]:
    if not isinstance(doc, Mapping) or doc.get("type") != "FeatureCollection":
        got = doc.get("type") if isinstance(doc, Mapping) else type(doc).__name__
        raise InvalidInput(f"must be a GeoJSON FeatureCollection, got {got!r}", field)
    features = doc.get("features")
    if not isinstance(features, list):
        raise InvalidInput("must have a 'features' list", f"{field}.features")
    if not features:
        raise InvalidInput("is empty", f"{field}.features")
    return features


def _resolve_coords(doc: Mapping, coords: Coords | None, crs_epsg: int | None, field: str) -> Coords:
    """Lon/lat or map coordinates for a GeoJSON document (parameter, legacy ``crs`` member, RFC 7946)."""
    if coords is not None and coords not in ("lonlat", "map"):
        raise InvalidInput(f"must be 'lonlat' or 'map', got {coords!r}", "coords")
    member = doc.get("crs")
    if member is None:
        return coords or "lonlat"
    name = member.get("properties", {}).get("name") if isinstance(member, Mapping) else None
    if not isinstance(name, str):
        raise InvalidInput("must be {'type': 'name', 'properties': {'name': 'EPSG:<code>'}}", f"{field}.crs")
    try:
        crs = CRS.from_user_input(name)
    except CRSError as exc:
        raise InvalidInput(f"names an unknown CRS {name!r}", f"{field}.crs") from exc
    if crs.is_geographic and crs.equals(CRS.from_epsg(4326), ignore_axis_order=True):
        found: Coords = "lonlat"
    elif crs_epsg is not None and crs.to_epsg() == crs_epsg:
        found = "map"
    else:
        raise InvalidInput(
            f"names {name!r}, which is neither lon/lat (EPSG:4326/CRS84) nor the map CRS "
            f"{'EPSG:' + str(crs_epsg) if crs_epsg is not None else '(none given)'}",
            f"{field}.crs",
        )
    if coords is not None and coords != found:
        raise InvalidInput(f"coords={coords!r} contradicts the document's crs {name!r}", "coords")
    return found


def _check_epsg(epsg: Any, field: str) -> int:
    if isinstance(epsg, bool) or not isinstance(epsg, int | np.integer):
        raise InvalidInput(f"must be an integer EPSG code, got {epsg!r}", field)
    return _epsg_checked(int(epsg), field)


@lru_cache(maxsize=64)
def _epsg_checked(epsg: int, field: str) -> int:
    try:
        crs = CRS.from_epsg(epsg)
    except CRSError as exc:
        raise InvalidInput(f"EPSG:{epsg} is not a known CRS", field) from exc
    _metric_epsg(crs, field)
    return epsg


@lru_cache(maxsize=16)
def _lonlat_transformer(epsg: int) -> Transformer:
    return Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True)


def _lonlat_to_map_geom(geom: Any, epsg: int | None, field: str) -> Any:
    ll = shapely.get_coordinates(geom)
    if not ((np.abs(ll[:, 0]) <= 180).all() and (np.abs(ll[:, 1]) <= 90).all()):
        raise InvalidInput("has coordinates outside lon [-180, 180], lat [-90, 90]; map coordinates?", field)
    tr = _lonlat_transformer(int(epsg))  # type: ignore[arg-type]

    def to_map(xy: np.ndarray) -> np.ndarray:
        x, y = tr.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    out = shapely.transform(geom, to_map)
    if not np.isfinite(shapely.get_coordinates(out)).all():
        raise InvalidInput(f"cannot be converted to EPSG:{epsg}", field)
    return out


def _number(value: Any, field: str) -> float:
    """A finite float from a number or a numeric string."""
    if value is None or (isinstance(value, str) and value.strip() == ""):
        raise InvalidInput("is missing", field)
    if isinstance(value, bool):
        raise InvalidInput(f"must be a number, got {value!r}", field)
    try:
        out = float(value.strip() if isinstance(value, str) else value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"must be a number, got {str(value)[:50]!r}", field) from exc
    if not math.isfinite(out):
        raise InvalidInput(f"must be finite, got {value!r}", field)
    return out


def _number_list(value: Any, field: str) -> list[float]:
    """Numbers from ``"0;120;240"`` (``;``, ``,`` or blank separated), a list, or one number."""
    if value is None:
        return []
    if isinstance(value, str):
        parts = [p for p in re.split(r"[;,\s]+", value.strip()) if p]
    elif isinstance(value, list | tuple):
        parts = list(value)
    else:
        parts = [value]
    return [_number(p, field) for p in parts]


def _from_validation(exc: pydantic.ValidationError, prefix: str, rename: Mapping[str, str]) -> InvalidInput:
    err = exc.errors()[0]
    path = prefix
    for part in err.get("loc", ()):
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            part = rename.get(str(part), str(part))
            path = f"{path}.{part}" if path else part
    return InvalidInput(err.get("msg", str(exc)), path or None)


def _short(exc: BaseException) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return msg if len(msg) <= 300 else msg[:297] + "..."
