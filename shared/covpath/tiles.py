"""Web map tiles of a map: XYZ tiles in Web Mercator (EPSG:3857), 256 x 256 px PNG, for slippy maps.

Tile ``(z, x, y)`` (x east, y south, as OpenStreetMap) covers Web Mercator ``[X0, X0 + w] x [Y1 - w, Y1]``
with ``w = 2E / 2^z``, ``X0 = -E + x w``, ``Y1 = E - y w`` and ``E = pi R`` (R = 6 378 137 m). Pixel
``(i, j)`` has its centre at ``(X0 + (j + 1/2) s, Y1 - (i + 1/2) s)``, ``s = w / 256``. Each centre is
projected into the map's CRS (pyproj, :mod:`covpath.crs`) and shows the value of the 1 m DSM pixel or
voxel column that contains it: nearest neighbour, nothing smoothed, so a tile pixel is a stored value.
Outside the map's area (or the city, for the relief) pixels are transparent.

Layers (:data:`LAYERS`):

- ``sinr``: SINR (dB) at ``agl`` m above each column's ground (the level of
  :meth:`covpath.coverage.CoverageMap.horizontal_slice`), colour map viridis over
  :data:`SINR_RANGE_DB` (-10 to 30 dB, clipped), opaque; transparent inside surfaces;
- ``outage``: red where SINR <= -6 dB (:data:`covpath.metrics.OUTAGE_DB`), transparent elsewhere;
- ``serving``: the serving cell, one colour per cell index (matplotlib ``tab20``, cycling);
- ``hillshade``: the relief of the city's DSM, for a basemap that needs no network. With the slope
  ``S`` and aspect ``A`` of the DSM (central differences on its 1 m grid, or every ``n`` th pixel when a
  tile pixel spans ``n`` m),
  the sun at azimuth 315 deg and altitude 45 deg (zenith ``Z``),
  ``shade = cos Z cos S + sin Z sin S cos(315 deg - A)`` (Burrough and McDonnell, *Principles of GIS*,
  1998), clipped to [0, 1], drawn as grey over a light ground tint.

Cost: a data tile reads the chunks its pixels fall in, through the map's byte-bounded chunk cache
(:meth:`~covpath.coverage.CoverageMap.columns`); a tile that would need more than
:data:`MAX_TILE_CHUNKS` chunks is refused (zoom in). :func:`zoom_range` gives the lowest zoom that never
needs more at the map's latitude; the relief reads the DSM held in memory at any zoom.
"""

from __future__ import annotations

import io
import math
from functools import lru_cache
from typing import Literal

import numpy as np

from covpath.coverage import CoverageMap
from covpath.crs import transformer
from covpath.errors import InvalidInput
from covpath.metrics import OUTAGE_DB

SIZE = 256
"""Tile edge, pixels."""
E = math.pi * 6378137.0
"""Half the Web Mercator world width, m."""
WEB_MERCATOR = 3857
MAX_ZOOM = 24
MAX_TILE_CHUNKS = 64
"""Most chunks one data tile may read (8 x 8: a window of about 900 columns)."""
SINR_RANGE_DB = (-10.0, 30.0)
"""Colour range (dB) of the ``sinr`` layer, and of the slice images of :mod:`covpath.plots`."""
Layer = Literal["sinr", "outage", "serving", "hillshade"]
LAYERS: tuple[str, ...] = ("sinr", "outage", "serving", "hillshade")


def check_tile(z: int, x: int, y: int) -> None:
    """:class:`~covpath.errors.InvalidInput` (naming ``z``, ``x`` or ``y``) unless ``(z, x, y)`` is a tile."""
    if not 0 <= z <= MAX_ZOOM:
        raise InvalidInput(f"zoom {z} is outside 0..{MAX_ZOOM}", "z")
    n = 1 << z
    for v, name in ((x, "x"), (y, "y")):
        if not 0 <= v < n:
            raise InvalidInput(f"{name} = {v} is outside 0..{n - 1} at zoom {z}", name)


def tile_bounds(z: int, x: int, y: int) -> tuple[float, float, float, float]:
    """Web Mercator ``(xmin, ymin, xmax, ymax)`` (m) of tile ``(z, x, y)``."""
    w = 2 * E / (1 << z)
    return -E + x * w, E - (y + 1) * w, -E + (x + 1) * w, E - y * w


def _pixel_centres(z: int, x: int, y: int, pad: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Web Mercator coordinates of the tile's pixel centres, ``(SIZE + 2 pad)^2`` each."""
    x0, _y0, _x1, y1 = tile_bounds(z, x, y)
    s = 2 * E / (1 << z) / SIZE
    k = np.arange(-pad, SIZE + pad, dtype=np.float64) + 0.5
    return np.meshgrid(x0 + k * s, y1 - k * s)


def _grid_pixels(cmap: CoverageMap, z: int, x: int, y: int, pad: int = 0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows and columns (1 m pixels of the city grid) under the tile's pixel centres, and their map x, y."""
    epsg = cmap.city.meta.crs_epsg
    if epsg is None:
        raise InvalidInput("this map has a local grid without CRS: it has no web map tiles", "map")
    mx, my = _pixel_centres(z, x, y, pad)
    px, py = transformer(WEB_MERCATOR, int(epsg)).transform(mx, my)
    _a, _b, c, _d, _e, f = cmap.city.meta.transform
    with np.errstate(invalid="ignore"):
        col = np.floor(np.asarray(px) - c)
        row = np.floor(f - np.asarray(py))
    col = np.where(np.isfinite(col), col, -1).astype(np.int64)
    row = np.where(np.isfinite(row), row, -1).astype(np.int64)
    return row, col, np.asarray(px), np.asarray(py)


def zoom_range(cmap: CoverageMap) -> tuple[int, int]:
    """``(minzoom, maxzoom)`` of the data layers: the lowest zoom whose tiles read at most
    :data:`MAX_TILE_CHUNKS` chunks anywhere on the map (a tile's window at the map's centre latitude,
    with a 20 % margin for the CRS's rotation and scale), and :data:`MAX_ZOOM`."""
    meta = cmap.city.meta
    if meta.crs_epsg is None:
        return MAX_ZOOM, MAX_ZOOM
    a = cmap.area
    cx, cy = (float(v) for v in cmap.city.grid_to_xy((a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2))
    _lon, lat = transformer(int(meta.crs_epsg), 4326).transform(cx, cy)
    side = math.isqrt(MAX_TILE_CHUNKS) - 1  # chunks a window may span fully, one more for its misalignment
    for z in range(MAX_ZOOM + 1):
        width_m = 2 * E / (1 << z) * math.cos(math.radians(lat)) * 1.2
        if width_m / cmap.res <= side * cmap.chunk:
            return z, MAX_ZOOM
    return MAX_ZOOM, MAX_ZOOM


def _png(rgba: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


@lru_cache(maxsize=1)
def empty_tile() -> bytes:
    """A fully transparent tile."""
    return _png(np.zeros((SIZE, SIZE, 4), np.uint8))


@lru_cache(maxsize=4)
def _lut(name: str) -> np.ndarray:
    import matplotlib

    cm = matplotlib.colormaps[name]
    n = 256 if name == "viridis" else cm.N
    return (np.asarray(cm(np.linspace(0, 1, n) if name == "viridis" else np.arange(n))) * 255).round().astype(
        np.uint8)


def colourise(layer: str, sinr: np.ndarray, serving: np.ndarray) -> np.ndarray:
    """RGBA (uint8, ``shape + (4,)``) of SINR values (dB, NaN inside) and serving cells (-1 inside)."""
    out = np.zeros((*sinr.shape, 4), np.uint8)
    inside = ~np.isfinite(sinr)
    if layer == "sinr":
        lo, hi = SINR_RANGE_DB
        t = np.clip((np.nan_to_num(sinr, nan=lo) - lo) / (hi - lo), 0.0, 1.0)
        out[:] = _lut("viridis")[np.rint(t * 255).astype(np.int64)]
    elif layer == "outage":
        out[np.nan_to_num(sinr, nan=np.inf) <= OUTAGE_DB] = (220, 20, 20, 255)
    elif layer == "serving":
        lut = _lut("tab20")
        out[:] = lut[np.maximum(serving, 0).astype(np.int64) % len(lut)]
    else:
        raise InvalidInput(f"unknown layer {layer!r}; the layers are {list(LAYERS)}", "layer")
    out[inside] = 0
    return out


def data_tile(cmap: CoverageMap, band: str, agl: float, layer: str, z: int, x: int, y: int) -> bytes:
    """PNG of ``layer`` (``sinr``, ``outage`` or ``serving``) of ``band`` at ``agl`` m above ground.

    Raises :class:`~covpath.errors.InvalidInput` for a bad tile (``z``/``x``/``y``), a layer it does
    not know (``layer``) or a tile that would read more than :data:`MAX_TILE_CHUNKS` chunks (``z``);
    :class:`~covpath.errors.NotFound` for a band the map lacks."""
    check_tile(z, x, y)
    if layer not in LAYERS or layer == "hillshade":
        raise InvalidInput(f"unknown data layer {layer!r}; the layers are {list(LAYERS)}", "layer")
    cmap.columns(band, np.zeros(0, np.int64), np.zeros(0, np.int64))  # NotFound for a band it lacks
    row, col, _px, _py = _grid_pixels(cmap, z, x, y)
    a = cmap.area
    ri, ci = row - a.row0, col - a.col0
    ny, nx = a.shape
    inside = (ri >= 0) & (ri < ny) & (ci >= 0) & (ci < nx)
    if not inside.any():
        return empty_tile()
    r = cmap.res
    vr, vc = ri[inside] // r, ci[inside] // r  # voxel columns
    nxc = -(-nx // r)
    uniq, inverse = np.unique(vr * nxc + vc, return_inverse=True)
    ur, uc = uniq // nxc, uniq % nxc
    ch = cmap.chunk
    n_chunks = len(np.unique((ur // ch) * (1 << 20) + uc // ch))
    if n_chunks > MAX_TILE_CHUNKS:
        lo, _hi = zoom_range(cmap)
        raise InvalidInput(f"tile {z}/{x}/{y} covers {n_chunks} chunks of the map (at most "
                           f"{MAX_TILE_CHUNKS}): zoom in to {lo} or more", "z")
    sinr_c, serv_c = cmap.columns(band, ur * r, uc * r)
    k = np.clip(np.rint(cmap.column_ground[ur, uc] + agl - cmap.z0).astype(np.int64), 0, cmap.nz - 1)
    sinr = np.full((SIZE, SIZE), np.nan, np.float32)
    serv = np.full((SIZE, SIZE), -1, np.int64)
    pick = np.arange(len(uniq))
    sinr[inside] = sinr_c[pick, k].astype(np.float32)[inverse]
    serv[inside] = serv_c[pick, k][inverse]
    return _png(colourise(layer, sinr, serv))


SUN_AZIMUTH_DEG = 315.0
SUN_ALTITUDE_DEG = 45.0


def hillshade(dsm: np.ndarray, spacing_m: float) -> np.ndarray:
    """Shade in [0, 1] of a DSM window (rows north to south) with square pixels of ``spacing_m``
    (see the module docstring); the border pixels use one-sided differences. NaN stays NaN."""
    dzdy, dzdx = np.gradient(dsm.astype(np.float64), spacing_m)  # rows run south: dz/dy = -dzdy
    slope = np.arctan(np.hypot(dzdx, dzdy))
    aspect = np.arctan2(-dzdx, dzdy)  # downslope direction, clockwise from north
    zen = math.radians(90.0 - SUN_ALTITUDE_DEG)
    az = math.radians(SUN_AZIMUTH_DEG)
    shade = math.cos(zen) * np.cos(slope) + math.sin(zen) * np.sin(slope) * np.cos(az - aspect)
    return np.clip(shade, 0.0, 1.0)


def hillshade_tile(cmap: CoverageMap, z: int, x: int, y: int) -> bytes:
    """PNG of the relief of the map's city (the ``hillshade`` layer), opaque over the city grid.

    The shade is computed on the DSM's own grid (every ``step`` th pixel, ``step`` = the tile's pixel
    size in whole metres, at least 1) over the window the tile covers, then sampled nearest: zoomed in,
    a 1 m pixel is one flat shade with sharp edges rather than a staircase of finite differences."""
    check_tile(z, x, y)
    row, col, px, py = _grid_pixels(cmap, z, x, y)
    dsm = cmap.city.dsm
    rows, cols = dsm.shape
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    if not inside.any():
        return empty_tile()
    i, j = (int(np.median(v)) for v in np.nonzero(inside[:, :-1]))  # a pixel over the city (and its right)
    spacing = float(np.hypot(px[i, j + 1] - px[i, j], py[i, j + 1] - py[i, j]))  # ground m per tile pixel
    if not np.isfinite(spacing) or spacing <= 0:
        spacing = 1.0
    step = max(1, int(spacing))
    r0, c0 = int(row[inside].min()) - step, int(col[inside].min()) - step
    rs = np.arange(r0, int(row[inside].max()) + 2 * step, step)
    cs = np.arange(c0, int(col[inside].max()) + 2 * step, step)
    win = dsm[np.ix_(np.clip(rs, 0, rows - 1), np.clip(cs, 0, cols - 1))]
    shade = hillshade(win, float(step))
    si = np.clip((row - r0) // step, 0, len(rs) - 1)
    sj = np.clip((col - c0) // step, 0, len(cs) - 1)
    grey = np.rint(70 + 185 * shade[si, sj]).astype(np.uint8)
    out = np.zeros((SIZE, SIZE, 4), np.uint8)
    out[..., 0] = out[..., 1] = out[..., 2] = grey
    out[..., 3] = np.where(inside, 255, 0)
    return _png(out)


def render_tile(cmap: CoverageMap, layer: str, z: int, x: int, y: int, band: str | None = None,
                agl: float = 30.0) -> bytes:
    """PNG of any layer of :data:`LAYERS`: :func:`hillshade_tile` or :func:`data_tile` (``band`` needed)."""
    if layer == "hillshade":
        return hillshade_tile(cmap, z, x, y)
    if band is None:
        raise InvalidInput(f"the {layer!r} layer needs a band", "band")
    return data_tile(cmap, band, float(agl), layer, z, x, y)
