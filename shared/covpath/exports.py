"""Coverage for GIS tools: :func:`slice_geotiff` writes a horizontal slice of a map as a Cloud-Optimized
GeoTIFF that QGIS, GDAL and rasterio open georeferenced.

The slice is taken at a height above the ground of each voxel column (``agl``) or at one altitude
(``amsl``, the map's vertical datum; the nearest 1 m level), over the map's area, one pixel per voxel
column (``resolution_m`` m) in the map CRS. Three float32 bands, NaN inside buildings and the ground:

1. ``sinr_db``: SINR in dB (the stored float16 value);
2. ``serving_cell``: index of the serving cell in the ``cells`` tag (a JSON list of cell ids);
3. ``outage``: 1 where SINR <= -6 dB (:data:`~covpath.metrics.OUTAGE_DB`), else 0.

Tags: ``map_id``, ``band``, ``agl`` or ``amsl``, ``cells``, ``units``. Written with GDAL's COG driver
(deflate, 512 x 512 blocks).
"""

from __future__ import annotations

import json

import numpy as np
from rasterio.io import MemoryFile
from rasterio.transform import from_origin

from covpath.coverage import CoverageMap
from covpath.metrics import OUTAGE_DB

BANDS = ("sinr_db", "serving_cell", "outage")
"""The bands of :func:`slice_geotiff`, in order."""


def slice_geotiff(cmap: CoverageMap, band: str, *, agl: float | None = None, amsl: float | None = None
                  ) -> bytes:
    """The slice of ``band`` at ``agl`` m above ground or at altitude ``amsl`` as COG bytes (see the
    module docstring). Raises :class:`~covpath.errors.InvalidInput` (``agl``) unless exactly one height
    is given, :class:`~covpath.errors.NotFound` for a band the map lacks."""
    sinr = cmap.horizontal_slice(band, agl, amsl=amsl).astype(np.float32)
    serving = cmap.horizontal_slice(band, agl, amsl=amsl, array="serving").astype(np.float32)
    inside = ~np.isfinite(sinr)
    serving[inside] = np.nan
    outage = np.where(inside, np.nan, (sinr <= OUTAGE_DB).astype(np.float32))
    a, r = cmap.area, cmap.res
    _, _, c, _, _, f = cmap.city.meta.transform
    transform = from_origin(c + a.col0, f - a.row0, r, r)
    ny, nx = sinr.shape
    crs = None if cmap.city.meta.crs_epsg is None else f"EPSG:{cmap.city.meta.crs_epsg}"
    height = {"agl": f"{agl:g}"} if agl is not None else {"amsl": f"{amsl:g}"}
    with MemoryFile() as mem:
        with mem.open(driver="COG", width=nx, height=ny, count=3, dtype="float32", crs=crs,
                      transform=transform, nodata=np.nan, compress="deflate", blocksize=512) as dst:
            dst.write(np.stack([sinr, serving, outage]))
            for i, name in enumerate(BANDS, start=1):
                dst.set_band_description(i, name)
            dst.update_tags(map_id=cmap.map_id, band=band, units="dB", cells=json.dumps(list(cmap.cells)),
                            **height)
        return mem.read()
