"""Cities: surface model, terrain, base-station sites and the evaluation area (docs/design.md 2.1).

Conventions used throughout covpath:

- Rasters are north-up with square 1 m pixels; ``transform`` is the GDAL affine
  ``(a, b, c, d, e, f)`` with ``x = c + a * (col + 0.5)`` and ``y = f + e * (row + 0.5)`` at pixel
  centres, ``a = 1``, ``e = -1``, ``b = d = 0``. Loaders resample other resolutions to 1 m.
- *Grid coordinates* ``(col, row)`` are floats in pixel units whose integer values are pixel centres;
  since pixels are 1 m, distances in grid coordinates are metres. All numerics work in grid coordinates;
  map coordinates (the CRS) and lon/lat appear only at the boundary.
- Heights (``dsm``, ``ground``, antenna and UAV altitudes) are metres above the vertical datum of the
  input (AMSL for real data); "AGL" means above ``ground`` at the same pixel.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from covpath.errors import InvalidInput
from covpath.frozen import Frozen

CONTENT_ID = r"[0-9a-f]{16}"
"""The form of every content-addressed id (cities, maps): 16 lower-case hex digits of a SHA-256."""

MAX_HOLE_SHARE = 0.01
"""Largest share of NaN/nodata pixels a DSM may have; smaller holes are filled from their neighbours."""

DEFAULT_MARGIN_M = 250
"""Default evaluation area: the DSM minus this margin on every side (the paper: 1.5 km map, 1 km^2 area)."""


class Sector(Frozen):
    """One sector antenna of a site (used by the ``sector3`` antenna model)."""

    azimuth_deg: Annotated[float, Field(ge=0.0, lt=360.0, description="clockwise from grid north")]
    downtilt_deg: Annotated[float, Field(ge=-90.0, le=90.0)] = 10.0


def _three_sectors() -> tuple[Sector, ...]:
    return (Sector(azimuth_deg=0.0), Sector(azimuth_deg=120.0), Sector(azimuth_deg=240.0))


class BandOverride(Frozen):
    """Per-site changes to a band's defaults."""

    enabled: bool = True
    tx_power_dbm: float | None = None


class Site(Frozen):
    """A base-station site: position in map coordinates, antenna height above ground, sectors."""

    id: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
    x: float
    y: float
    height_agl: Annotated[float, Field(gt=0.0, le=500.0, description="antenna height above ground, m")]
    sectors: tuple[Sector, ...] = Field(default_factory=_three_sectors, min_length=1)
    bands: dict[str, BandOverride] = Field(default_factory=dict)


class Area(Frozen):
    """A pixel bounding box ``[row0, row1) x [col0, col1)`` inside the DSM."""

    row0: Annotated[int, Field(ge=0)]
    row1: int
    col0: Annotated[int, Field(ge=0)]
    col1: int

    @model_validator(mode="after")
    def _ordered(self) -> Area:
        if self.row1 <= self.row0 or self.col1 <= self.col0:
            raise ValueError("area must have row1 > row0 and col1 > col0")
        return self

    @property
    def shape(self) -> tuple[int, int]:
        return (self.row1 - self.row0, self.col1 - self.col0)


class CityMeta(Frozen):
    """Everything about a city except its rasters."""

    name: Annotated[str, Field(min_length=1, max_length=128)]
    crs_epsg: int | None = Field(default=None, description="EPSG code of the map CRS; None: local grid")
    transform: tuple[float, float, float, float, float, float] = (1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
    shape: tuple[int, int]
    sites: tuple[Site, ...]
    area: Area = Field(description="default evaluation area; a map build may choose another")
    ground_source: str = Field(default="dtm", description="'dtm', 'footprints', 'estimated:<method>'")
    vertical_crs: str | None = Field(
        default=None, description="vertical CRS of the heights when the input named one ('EPSG:5717')"
    )
    notes: tuple[str, ...] = Field(
        default=(), description="what the import did with the inputs: defaults filled, cells merged, ..."
    )


MIN_AREA_M = 100
"""The smallest default evaluation area an import leaves inside the margin (see :func:`import_area`)."""


def import_area(shape: tuple[int, int]) -> tuple[Area, str | None]:
    """The default evaluation area of an imported city and a note when it is not the usual one.

    The area is the grid minus :data:`DEFAULT_MARGIN_M` (250 m) on every side, for every input (a DSM,
    footprints, OpenStreetMap): the margin holds the buildings and sites that shadow or serve the area's
    edge. A grid too small to keep :data:`MIN_AREA_M` inside the margin (under 600 m on a side) gets the
    whole grid as its area, and the note says so, instead of an area of a few metres.
    """
    rows, cols = shape
    m = DEFAULT_MARGIN_M
    if rows >= 2 * m + MIN_AREA_M and cols >= 2 * m + MIN_AREA_M:
        return Area(row0=m, row1=rows - m, col0=m, col1=cols - m), None
    return Area(row0=0, row1=rows, col0=0, col1=cols), (
        f"area: the grid ({cols} x {rows} m) is too small for the default {m} m margin around a "
        f"{MIN_AREA_M} m area; the area is the whole grid, so what lies beyond its edges is not seen "
        "(give an area, or a larger input)"
    )


def area_from_bounds(transform: tuple[float, ...], shape: tuple[int, int],
                     bounds: tuple[float, float, float, float], field: str = "area") -> Area:
    """The pixels whose centres lie in ``bounds`` = ``(xmin, ymin, xmax, ymax)`` (map CRS) of a north-up
    1 m grid, checked to be inside the grid and at least 8 m x 8 m (:class:`InvalidInput` naming
    ``field`` otherwise)."""
    try:
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    except (TypeError, ValueError):
        raise InvalidInput("must be four numbers xmin, ymin, xmax, ymax", field) from None
    if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
        raise InvalidInput("must be four finite numbers", field)
    if not (xmax > xmin and ymax > ymin):
        raise InvalidInput("must be [xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin", field)
    c, f = transform[2], transform[5]
    col0, col1 = math.ceil(xmin - c - 0.5), math.floor(xmax - c - 0.5) + 1
    row0, row1 = math.ceil(f - ymax - 0.5), math.floor(f - ymin - 0.5) + 1
    rows, cols = shape
    if col0 < 0 or row0 < 0 or col1 > cols or row1 > rows:
        raise InvalidInput(f"{[xmin, ymin, xmax, ymax]} is not inside the city's extent "
                           f"[{c}, {f - rows}, {c + cols}, {f}]", field)
    if col1 - col0 < 8 or row1 - row0 < 8:
        raise InvalidInput("must be at least 8 m x 8 m", field)
    return Area(row0=row0, row1=row1, col0=col0, col1=col1)


def default_area(shape: tuple[int, int], margin: int = DEFAULT_MARGIN_M) -> Area:
    """The DSM minus ``margin`` pixels on every side (whole DSM when it is too small for the margin)."""
    rows, cols = shape
    if rows <= 2 * margin + 10 or cols <= 2 * margin + 10:
        margin = 0
    return Area(row0=margin, row1=rows - margin, col0=margin, col1=cols - margin)


@dataclass(frozen=True)
class City:
    """A validated city: rasters (read-only float32) plus :class:`CityMeta`.

    Construction checks every invariant the numerics rely on and raises :class:`InvalidInput`
    naming the field otherwise.
    """

    meta: CityMeta
    dsm: np.ndarray
    ground: np.ndarray
    _id: list[str] = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        dsm = np.ascontiguousarray(self.dsm, dtype=np.float32)
        ground = np.ascontiguousarray(self.ground, dtype=np.float32)
        if dsm.ndim != 2 or dsm.shape != tuple(self.meta.shape):
            raise InvalidInput(f"must be a 2D array of shape {self.meta.shape}, got {dsm.shape}", "dsm")
        if ground.shape != dsm.shape:
            raise InvalidInput(f"shape {ground.shape} differs from the DSM's {dsm.shape}", "ground")
        for name, arr in (("dsm", dsm), ("ground", ground)):
            if not np.isfinite(arr).all():
                raise InvalidInput("contains NaN or infinite values", name)
        if (dsm < ground - 0.01).any():
            raise InvalidInput("surface is below the ground somewhere", "dsm")
        a, b, _c, d, e, _f = self.meta.transform
        if b != 0 or d != 0 or a != 1.0 or e != -1.0:
            raise InvalidInput("must be north-up with 1 m square pixels (a=1, e=-1, b=d=0)", "transform")
        area = self.meta.area
        if area.row1 > dsm.shape[0] or area.col1 > dsm.shape[1]:
            raise InvalidInput(f"{area} is not inside the DSM of shape {dsm.shape}", "area")
        if not self.meta.sites:
            raise InvalidInput("a city needs at least one site", "sites")
        seen: set[str] = set()
        for k, site in enumerate(self.meta.sites):
            if site.id in seen:
                raise InvalidInput(f"duplicate site id {site.id!r}", f"sites[{k}].id")
            seen.add(site.id)
            col, row = self.xy_to_grid(site.x, site.y)
            if not (-0.5 <= row < dsm.shape[0] - 0.5 and -0.5 <= col < dsm.shape[1] - 0.5):
                raise InvalidInput(
                    f"site {site.id!r} at ({site.x}, {site.y}) is outside the map", f"sites[{k}]"
                )
        dsm.setflags(write=False)
        ground.setflags(write=False)
        object.__setattr__(self, "dsm", dsm)
        object.__setattr__(self, "ground", ground)

    # -- coordinates ---------------------------------------------------------------------------------
    def xy_to_grid(self, x: float | np.ndarray, y: float | np.ndarray) -> tuple:
        """Map coordinates -> grid coordinates ``(col, row)`` (floats; integers are pixel centres)."""
        _a, _b, c, _d, _e, f = self.meta.transform
        return (np.asarray(x) - c) - 0.5, (f - np.asarray(y)) - 0.5

    def grid_to_xy(self, col: float | np.ndarray, row: float | np.ndarray) -> tuple:
        """Grid coordinates ``(col, row)`` -> map coordinates ``(x, y)``."""
        _a, _b, c, _d, _e, f = self.meta.transform
        return c + np.asarray(col) + 0.5, f - np.asarray(row) - 0.5

    def site_grid(self) -> np.ndarray:
        """``(n_sites, 3)`` float64: grid col, grid row and antenna altitude (ground + height AGL)."""
        out = np.empty((len(self.meta.sites), 3))
        for k, s in enumerate(self.meta.sites):
            col, row = self.xy_to_grid(s.x, s.y)
            r = int(np.clip(round(float(row)), 0, self.dsm.shape[0] - 1))
            c = int(np.clip(round(float(col)), 0, self.dsm.shape[1] - 1))
            out[k] = (col, row, float(self.ground[r, c]) + s.height_agl)
        return out

    # -- identity ------------------------------------------------------------------------------------
    @property
    def city_id(self) -> str:
        """Content address: SHA-256 of DSM and ground bytes, transform, CRS and sites (16 hex digits).

        The name and the default area are not part of it: the area belongs to the map id."""
        if not self._id:
            h = hashlib.sha256()
            h.update(b"covpath-city-v1")
            h.update(self.dsm.tobytes())
            h.update(self.ground.tobytes())
            ident = self.meta.model_dump(mode="json", include={"crs_epsg", "transform", "sites"})
            h.update(json.dumps(ident, sort_keys=True).encode())
            self._id.append(h.hexdigest()[:16])
        return self._id[0]
