"""GeoTIFF input: :func:`load_geotiff_city` reads a DSM (plus an optional DTM) and resamples it to the
1 m north-up grid covpath works on.

Rules:

- A raster is band 1 of a GeoTIFF, a local path or bytes, opened with GDAL's GTiff driver only, so an
  uploaded VRT cannot make the service read other files. Scale/offset tags are applied.
- Its CRS is projected with metre axes and has an EPSG code; the transform has no rotation and square
  pixels; a south-up or east-to-west grid is flipped.
- Holes (nodata/NaN) are filled from the nearest valid pixel when they are at most
  :data:`~covpath.city.MAX_HOLE_SHARE` of the raster.
- To 1 m: a finer DSM takes the maximum of its pixels (a DTM their average), a coarser raster is
  interpolated bilinearly. A DTM must share the DSM's CRS and cover it, and is clipped to be nowhere
  above the DSM; without one the ground is :func:`~covpath.loaders.ground.estimate_ground`.
- Errors from rasterio, GDAL and pyproj are raised as :class:`~covpath.errors.InvalidInput` (``field``
  ``"dsm"`` or ``"dtm"``), sizes over ``max_pixels`` as :class:`~covpath.errors.InputTooLarge`.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rasterio
import rasterio.crs
import rasterio.errors
import rasterio.warp
from pyproj import CRS
from pyproj.exceptions import CRSError
from rasterio.enums import Resampling
from rasterio.io import MemoryFile
from rasterio.transform import Affine
from rasterio.warp import reproject
from scipy import ndimage

from covpath.city import MAX_HOLE_SHARE, Area, City
from covpath.crs import utm_epsg
from covpath.errors import CovpathError, InputTooLarge, InvalidInput
from covpath.loaders._common import (
    _PIXEL_RTOL,
    _RASTER_ERRORS,
    SitesInput,
    _epsg_checked,
    _local_file,
    _short,
)
from covpath.loaders.ground import estimate_ground, ground_method
from covpath.loaders.sites import MAX_SITES, SitesOptions, _make_city


@dataclass(frozen=True)
class _Raster:
    """One band of a GeoTIFF, north-up (``a > 0``, ``e < 0``); holes are NaN."""

    values: np.ndarray
    transform: Affine
    crs: rasterio.crs.CRS
    epsg: int
    vertical: str | None = None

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
    max_sites: int = MAX_SITES,
    area: Area | None = None,
    window_m: int = 151,
    sites_options: SitesOptions | None = None,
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
    max_sites
        At most this many sites (:class:`~covpath.errors.InputTooLarge` naming ``sites``).
    max_pixels
        Limit on the DSM's size, applied both to its own pixels and to its pixels at 1 m (the DTM is held
        to the same limit).
    area
        Default evaluation area; :func:`~covpath.city.default_area` of the DSM when None.
    window_m
        Window of :func:`estimate_ground` (unused with a DTM).
    sites_options
        How to read ``sites`` when it is a file: format, column mapping, OpenCelliD rules
        (:class:`~covpath.loaders.sites.SitesOptions`).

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
        sites_options=sites_options,
        area=area,
        max_sites=max_sites,
        ground_source=ground_source,
        vertical_crs=surf.vertical,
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
    epsg, vertical = _raster_crs(src, field)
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
    return _Raster(np.ascontiguousarray(values), transform, src.crs, epsg, vertical)


def _raster_crs(src: Any, field: str) -> tuple[int, str | None]:
    """The horizontal EPSG code of a raster's CRS and its vertical CRS (``"EPSG:5717"``, a name or None).

    rasterio (GDAL and its own PROJ database) identifies the CRS: the GeoTIFF's keys name it by EPSG
    code, and the PROJ database bundled with pyproj may be older and fail to recognise the same
    definition (EPSG:3067 and 3879 with PROJ 9.5 against 9.7), so pyproj is only asked to split a
    compound CRS. The horizontal part must be projected with metre axes; one in feet is refused with the
    commands that convert it.
    """
    rio_crs = src.crs
    if rio_crs is None:
        raise InvalidInput("has no CRS; a DSM must be georeferenced in a projected metric CRS", field)
    horizontal, vertical = rio_crs, None
    wkt = rio_crs.to_wkt()
    if wkt.lstrip().upper().startswith(("COMPD_CS", "COMPOUNDCRS")):
        try:
            parts = CRS.from_wkt(wkt).sub_crs_list
            horizontal = rasterio.crs.CRS.from_wkt(parts[0].to_wkt())
        except (CRSError, rasterio.errors.CRSError, IndexError, ValueError) as exc:
            raise InvalidInput(f"has a compound CRS that cannot be split: {_short(exc)}", field) from exc
        vertical = _crs_label(parts[1]) if len(parts) > 1 else None
    label = _crs_name(horizontal)
    if not horizontal.is_projected:
        raise InvalidInput(
            f"CRS {label!r} is not projected (geographic coordinates in degrees); "
            "reproject to a projected metric CRS such as the local UTM zone",
            field,
        )
    epsg = horizontal.to_epsg()
    unit, factor = horizontal.linear_units_factor
    if abs(factor - 1.0) > 1e-12:
        raise InvalidInput(_not_metres(src, label, epsg, unit, factor), field)
    if vertical is not None and _vertical_factor(parts[1]) not in (None, 1.0):
        raise InvalidInput(f"vertical CRS {vertical!r} is not in metres", field)
    if epsg is None:
        raise InvalidInput(f"CRS {label!r} has no EPSG code; use an EPSG-registered CRS", field)
    return _epsg_checked(int(epsg), field), vertical


def _crs_name(crs: Any) -> str:
    try:
        return str(CRS.from_wkt(crs.to_wkt()).name)
    except (CRSError, ValueError):
        return str(crs)


def _crs_label(crs: CRS) -> str:
    """``"EPSG:5717"`` when the CRS names its code, else its name."""
    auth = crs.to_json_dict().get("id") or {}
    if auth.get("authority") and auth.get("code"):
        return f"{auth['authority']}:{auth['code']}"
    found = crs.to_authority(min_confidence=90)
    return f"{found[0]}:{found[1]}" if found else str(crs.name)


def _vertical_factor(crs: CRS) -> float | None:
    factors = {ax.unit_conversion_factor for ax in crs.axis_info}
    return factors.pop() if len(factors) == 1 else None


def _not_metres(src: Any, label: str, epsg: int | None, unit: str, factor: float) -> str:
    """How to convert a raster whose CRS is in feet (or another unit) to metres."""
    code = f"EPSG:{epsg}" if epsg else label
    try:
        left, bottom, right, top = src.bounds
        lon, lat = rasterio.warp.transform(src.crs, "EPSG:4326", [(left + right) / 2], [(top + bottom) / 2])
        target = f"EPSG:{utm_epsg(lon[0], lat[0])}"
    except (rasterio.errors.RasterioError, ValueError, CRSError):
        target = "EPSG:<the local UTM zone>"
    return (
        f"CRS {label!r} ({code}) has its axes in {unit}, not metres (1 {unit} = {factor:.7g} m). "
        f"Reproject to a metric CRS first, e.g. `gdalwarp -t_srs {target} -tr 1 1 -r max "
        f"dsm.tif dsm_m.tif` ({target} is the UTM zone of its centre), and if its heights are in "
        f"{unit} too, scale them: `gdal_calc.py -A dsm_m.tif --calc=A*{factor:.7g} --outfile=dsm_m2.tif`"
    )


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
