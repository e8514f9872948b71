"""Helpers shared by the loaders: text and JSON inputs, GeoJSON feature collections and their
coordinates, map CRS checks, numbers and error wrapping.

Rules common to every loader:

- Inputs given as ``str`` are file paths, except for the text formats (CSV, GeoJSON) where a string that
  contains a newline or starts with ``{`` is the content itself; ``bytes`` are always content. Paths must
  name existing local files (no URLs, no GDAL virtual file systems).
- A map CRS is projected with metre axes (a compound CRS only with a vertical part in metres) and has an
  EPSG code. Lon/lat goes to the map CRS through the project's shared :func:`covpath.crs.transformer`.
- Errors from json, pyproj and pydantic are raised as :class:`~covpath.errors.InvalidInput` naming the
  offending ``field``, never leaked.

This module imports none of the other loader modules.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import rasterio.errors
import shapely
from pydantic import Field
from pyproj import CRS
from pyproj.exceptions import CRSError

from covpath.city import Site
from covpath.crs import WGS84, transformer
from covpath.errors import InvalidInput
from covpath.frozen import Frozen

_PIXEL_RTOL = 1e-6
"""Relative tolerance on pixel sizes (1 m, square) and on whole-metre extents."""

_RASTER_ERRORS = (rasterio.errors.RasterioError, OSError, ValueError, CRSError)

Coords = Literal["lonlat", "map"]

SitesInput = Sequence[Site] | str | Path | bytes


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


def _lonlat_to_map_geom(geom: Any, epsg: int | None, field: str) -> Any:
    ll = shapely.get_coordinates(geom)
    if not ((np.abs(ll[:, 0]) <= 180).all() and (np.abs(ll[:, 1]) <= 90).all()):
        raise InvalidInput("has coordinates outside lon [-180, 180], lat [-90, 90]; map coordinates?", field)
    tr = transformer(WGS84, epsg)  # type: ignore[arg-type]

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
    return _from_validation_one(exc.errors()[0], prefix, rename)


def _from_validation_one(err: Any, prefix: str, rename: Mapping[str, str]) -> InvalidInput:
    """The :class:`InvalidInput` of one pydantic error, its location under ``prefix``."""
    path = prefix
    for part in err.get("loc", ()):
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            part = rename.get(str(part), str(part))
            path = f"{path}.{part}" if path else part
    return InvalidInput(err.get("msg", "invalid"), path or None)


def _short(exc: BaseException) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return msg if len(msg) <= 300 else msg[:297] + "..."


SiteFormat = Literal["csv", "geojson", "opencellid"]


class SitesOptions(Frozen):
    """How to read a sites file: its format, a column mapping, and the OpenCelliD filters and rules.

    ``columns`` maps a field (a key of :data:`ALIASES`) to the name of the column that holds it, for a
    CSV whose names are not among the aliases (``{"height": "ant_h", "x": "east"}``)."""

    format: SiteFormat | None = None
    columns: dict[str, str] = Field(default_factory=dict)
    radios: tuple[str, ...] = ("LTE", "NR")
    operator: tuple[int, int] | None = Field(
        default=None, description="OpenCelliD (mcc, net) to keep; needed when the file has several"
    )
    merge_m: Annotated[float, Field(ge=0, le=500)] = 50.0
    roof_offset_m: Annotated[float, Field(ge=0, le=50)] = 3.0
    mast_height_m: Annotated[float, Field(gt=0, le=300)] = 25.0
