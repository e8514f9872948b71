"""Heights above the WGS 84 ellipsoid from heights above mean sea level: the EGM96 geoid.

``h = H + N(lon, lat)``: ellipsoidal height ``h`` (m, WGS 84, what GeoJSON (RFC 7946) and ASTM F3548
``W84`` altitudes mean), orthometric height ``H`` (m above the geoid), geoid undulation ``N`` (m) of
EGM96 (NGA), bilinear in its 15' grid: PROJ's ``egm96_15.gtx`` where one is installed (a folder named by
``COVPATH_GEOID_DIR``, Debian ``proj-data``'s ``/usr/share/proj``, pyproj's data folder), else the copy
that ships with covpath (:data:`PACKAGED`), so intents and ellipsoidal heights work on any machine.
NOAA's GTX format: a big-endian header (south latitude, west longitude, latitude and longitude step in
degrees; rows, columns) and float32 rows from the south. The packaged copy is the same 721 x 1440 grid
(from Debian's proj-data 9.1.1; EGM96 is public domain, NGA) rounded to whole centimetres, each row stored
as int16 differences, LZMA-compressed (717 KB instead of 4.2 MB): it differs from the GTX grid by at most
0.5 cm (``tests/core/test_geoid.py``), far below EGM96's own ~1 m.

Approximation, stated where it is used: a map's altitudes are in the city's own vertical datum (AMSL as
its data give it, e.g. EPSG:5717 N60 or Belgium's Ostend heights), not EGM96. Treating them as EGM96
heights is off by that datum's offset from EGM96 -- decimetres for most national datums, up to ~2.3 m
for Ostend heights -- on top of EGM96's own ~1 m. Without the grid, :func:`available` is ``None`` and
callers keep AMSL and say so.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

GRID_NAME = "egm96_15.gtx"
SEARCH = ("/usr/share/proj", "/usr/local/share/proj")
MODEL = "EGM96 (egm96_15.gtx)"
PACKAGED = Path(__file__).parent / "data" / "egm96_15.cm.xz"
"""The EGM96 grid that ships with covpath (see the module docstring), used where no GTX grid is found."""
_PACKAGED_GRID = (-90.0, -180.0, 0.25, 0.25, 721, 1440)
"""South latitude, west longitude, steps (degrees), rows and columns of :data:`PACKAGED`."""


def _candidates() -> list[Path]:
    dirs = [os.environ.get("COVPATH_GEOID_DIR", ""), *SEARCH]
    try:
        import pyproj

        dirs.append(pyproj.datadir.get_data_dir())
    except Exception:  # noqa: BLE001 - pyproj's data folder is only one more place to look
        pass
    return [*(Path(d) / GRID_NAME for d in dirs if d), PACKAGED]


def available() -> Path | None:
    """The EGM96 grid file when one is installed, else ``None``."""
    return next((p for p in _candidates() if p.is_file()), None)


@lru_cache(maxsize=2)
def _grid(path: str) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    if path.endswith(".cm.xz"):
        import lzma

        lat0, lon0, dlat, dlon, rows, cols = _PACKAGED_GRID
        with lzma.open(path) as f:
            deltas = np.frombuffer(f.read(), dtype="<i2").reshape(rows, cols)
        return np.cumsum(deltas, axis=1, dtype=np.int32) / 100.0, (lat0, lon0, dlat, dlon)
    head = np.fromfile(path, dtype=">f8", count=4)
    rows, cols = (int(v) for v in np.fromfile(path, dtype=">i4", count=2, offset=32))
    data = np.fromfile(path, dtype=">f4", offset=40).reshape(rows, cols).astype(np.float64)
    return data, (float(head[0]), float(head[1]), float(head[2]), float(head[3]))


def undulation(lon: np.ndarray | float, lat: np.ndarray | float) -> np.ndarray:
    """EGM96 geoid undulation ``N`` (m) at WGS 84 lon/lat; :class:`FileNotFoundError` without the grid."""
    path = available()
    if path is None:
        raise FileNotFoundError(f"no {GRID_NAME}: install Debian's proj-data or set COVPATH_GEOID_DIR")
    g, (lat0, lon0, dlat, dlon) = _grid(str(path))
    rows, cols = g.shape
    y = (np.clip(np.asarray(lat, np.float64), -90.0, 90.0) - lat0) / dlat
    x = ((np.asarray(lon, np.float64) - lon0) % 360.0) / dlon
    i0 = np.clip(np.floor(y).astype(np.int64), 0, rows - 2)
    j0 = np.floor(x).astype(np.int64) % cols
    j1 = (j0 + 1) % cols
    fy, fx = y - i0, x - np.floor(x)
    return ((1 - fy) * ((1 - fx) * g[i0, j0] + fx * g[i0, j1])
            + fy * ((1 - fx) * g[i0 + 1, j0] + fx * g[i0 + 1, j1]))


def ellipsoidal(lon: np.ndarray, lat: np.ndarray, amsl: np.ndarray) -> np.ndarray:
    """``amsl + N(lon, lat)``: heights above the WGS 84 ellipsoid (see the module docstring)."""
    return np.asarray(amsl, np.float64) + undulation(lon, lat)
