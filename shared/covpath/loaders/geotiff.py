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

Costs are checked before the work: the sites file is counted
(:func:`~covpath.loaders.sites.check_sites_count`) and the headers of the DSM and the DTM are checked
before any pixel is decoded: at most ``max_pixels`` pixels (width x height), and the blocks that hold
band 1 (tiles or strips, times the bands when they are interleaved by pixel, since GDAL then decodes
them all) at most ``2 x max_pixels`` + :data:`BLOCK_SLACK` values. Decoding holds about two copies of
the raster at its peak (the band and GDAL's cache of its blocks); a type other than float32, or
scale/offset tags, adds the float32 copy, converted by rows.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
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
    SitesOptions,
    _epsg_checked,
    _local_file,
    _short,
)
from covpath.loaders.ground import estimate_ground, ground_method
from covpath.loaders.sites import MAX_SITES, _make_city, check_sites_count

BLOCK_SLACK = 2**22
"""Values beyond ``2 x max_pixels`` that the blocks holding band 1 may cover (tiles overhanging the
raster's edge): 4 Mi values, 16 MB of float32."""

_CONVERT_VALUES = 2**18
"""Values converted to float32 at a time (rows of the band; 2 MB of float64)."""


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
        The DSM (or DTM) has more than ``max_pixels`` pixels, natively or at 1 m, or band 1 is stored in
        blocks that would decode more than ``2 x max_pixels`` + :data:`BLOCK_SLACK` values (both from the
        header, before any pixel is decoded); the sites file has more than ``max_sites`` sites (checked
        first).

    Notes
    -----
    Resampling to 1 m: a DSM with pixels finer than 1 m is reduced with the **maximum** of the source
    pixels under each 1 m pixel (GDAL warp ``max``), so thin structures and roof edges are kept and line
    of sight errs on the blocked side; a coarser DSM is interpolated bilinearly (the border half pixel is
    extended). Holes are filled before resampling.
    """
    if max_pixels < 1:
        raise InvalidInput("must be at least 1", "max_pixels")
    check_sites_count(sites, max_sites, sites_options)
    if dtm is not None:
        _check_geotiff_header(dtm, "dtm", max_pixels)
    surf = _read_geotiff(dsm, "dsm", max_pixels)
    grid, shape = _one_metre_grid(surf, "dsm", max_pixels)
    surface = _resample(surf, grid, shape, "dsm", fine=Resampling.max)
    epsg, vertical = surf.epsg, surf.vertical
    del surf  # its pixels, when resampling made a new raster
    if dtm is not None:
        terr = _read_geotiff(dtm, "dtm", max_pixels)
        if terr.epsg != epsg:
            raise InvalidInput(f"CRS EPSG:{terr.epsg} differs from the DSM's EPSG:{epsg}", "dtm")
        _check_covers(terr, grid, shape)
        ground = _resample(terr, grid, shape, "dtm", fine=Resampling.average)
        del terr
        ground_source = "dtm"
    else:
        ground = estimate_ground(surface, window_m=window_m)
        ground_source = ground_method(window_m)
    transform = (1.0, 0.0, float(grid.c), 0.0, -1.0, float(grid.f))
    return _make_city(  # clips the ground to the surface
        name=name,
        crs_epsg=epsg,
        transform=transform,
        dsm=surface,
        ground=ground,
        sites=sites,
        sites_options=sites_options,
        area=area,
        max_sites=max_sites,
        ground_source=ground_source,
        vertical_crs=vertical,
    )


@contextmanager
def _open(data: str | Path | bytes, field: str) -> Iterator[Any]:
    """The GeoTIFF of a path or bytes, opened with the GTiff driver only (its pixels are not read)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        if isinstance(data, bytes | bytearray | memoryview):
            if len(data) == 0:
                raise InvalidInput("is empty", field)
            with MemoryFile(bytes(data)) as mem, mem.open(driver="GTiff") as src:
                yield src
        else:
            with rasterio.open(_local_file(data, field), driver="GTiff") as src:
                yield src


def _wrapped(exc: Exception, field: str) -> InvalidInput:
    """The :class:`InvalidInput` (or :class:`InputTooLarge`) of an error of rasterio, GDAL or numpy."""
    if isinstance(exc, MemoryError):
        return InputTooLarge("does not fit in memory", field)
    reason = re.sub(r"'?/vsimem/[^\s']*'?\s*", "", _short(exc))
    return InvalidInput(f"cannot be read as a GeoTIFF raster: {reason}", field)


def _read_geotiff(data: str | Path | bytes, field: str, max_pixels: int) -> _Raster:
    """Open, validate (:func:`_check_open`, before any pixel is decoded) and read band 1 of a GeoTIFF; any
    failure is an :class:`InvalidInput`."""
    try:
        with _open(data, field) as src:
            epsg, vertical = _check_open(src, field, max_pixels)
            band, holes = _decode(src)
            transform, crs, scale, offset = src.transform, src.crs, src.scales[0], src.offsets[0]
        # the dataset is closed: GDAL's cache of its blocks is freed before the conversion
        return _raster(band, holes, transform, crs, epsg, vertical, scale, offset)
    except CovpathError:
        raise
    except (MemoryError, *_RASTER_ERRORS) as exc:
        raise _wrapped(exc, field) from exc


def _check_geotiff_header(data: str | Path | bytes, field: str, max_pixels: int) -> None:
    """Refuse a GeoTIFF over the size limits of :func:`_check_open` from its header alone, before other
    work; its other problems are left to :func:`_read_geotiff`, which reports them in their turn."""
    try:
        with _open(data, field) as src:
            _check_open(src, field, max_pixels)
    except InputTooLarge:
        raise
    except (CovpathError, MemoryError, *_RASTER_ERRORS):
        pass


def _check_open(src: Any, field: str, max_pixels: int) -> tuple[int, str | None]:
    """Check an open GeoTIFF from its header (no pixel decoded): band, CRS, transform, and the size limits
    of the module docstring. Returns the EPSG code and the vertical CRS."""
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
    block_rows, block_cols = src.block_shapes[0]
    bands = src.count if src.count > 1 and _by_pixel(src) else 1
    values = -(-rows // block_rows) * -(-cols // block_cols) * block_rows * block_cols * bands
    if values > 2 * max_pixels + BLOCK_SLACK:
        per = f" x {bands} bands interleaved by pixel" if bands > 1 else ""
        raise InputTooLarge(
            f"stores band 1 in blocks of {block_rows} x {block_cols}{per}: reading it decodes {values} "
            f"values, more than 2 x {max_pixels} + {BLOCK_SLACK}; write it as a single-band GeoTIFF with "
            "small tiles or strips", field)
    return epsg, vertical


def _by_pixel(src: Any) -> bool:
    """Whether the bands are interleaved by pixel (one block holds every band: GDAL decodes them all)."""
    interleaving = getattr(src, "interleaving", None)
    return interleaving is None or getattr(interleaving, "name", str(interleaving)).lower() == "pixel"


def _decode(src: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Band 1 in its own type and its holes (the pixels GDAL's mask marks invalid: nodata, a mask band),
    None when GDAL says every pixel is valid."""
    band = src.read(1)
    flags = src.mask_flag_enums[0]
    if all(f == rasterio.enums.MaskFlags.all_valid for f in flags):
        return band, None
    return band, src.read_masks(1) == 0


def _raster(band: np.ndarray, holes: np.ndarray | None, t: Affine, crs: Any, epsg: int, vertical: str | None,
            scale: float | None, offset: float | None) -> _Raster:
    """The :class:`_Raster` of a decoded band: scale and offset applied in float64 and the result rounded
    to float32 (float32 without them is used as it is, without a copy), holes NaN, flipped north-up."""
    scaled = scale not in (None, 1.0) or offset not in (None, 0.0)
    if band.dtype == np.float32 and not scaled and band.flags.writeable:
        values = band
    else:
        s, o = (1.0 if scale is None else scale), (0.0 if offset is None else offset)
        values = np.empty(band.shape, np.float32)
        step = max(1, _CONVERT_VALUES // max(band.shape[1], 1))
        for r in range(0, band.shape[0], step):
            chunk = band[r:r + step].astype(np.float64)
            if scaled:  # in place: the same values as chunk * s + o
                chunk *= s
                chunk += o
            values[r:r + step] = chunk
        del band
    if holes is not None:
        values[holes] = np.nan
        del holes
    rows, cols = values.shape
    a, c, e, f = t.a, t.c, t.e, t.f
    if e > 0:  # south-up: flip the rows
        _flip_rows(values)
        f, e = f + e * rows, -e
    if a < 0:  # east-to-west: flip the columns
        for row in values:
            row[:] = row[::-1].copy()
        c, a = c + a * cols, -a
    transform = Affine(a, 0.0, c, 0.0, e, f)
    return _Raster(values, transform, crs, epsg, vertical)


def _flip_rows(values: np.ndarray) -> None:
    """Reverse the rows of a 2D array in place (one row of scratch)."""
    rows = values.shape[0]
    for i in range(rows // 2):
        j = rows - 1 - i
        tmp = values[i].copy()
        values[i] = values[j]
        values[j] = tmp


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
