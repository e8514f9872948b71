"""Loaders for real cities (docs/design.md 2.1, "Inputs for a real city").

Three ways in, each ending in a validated :class:`~covpath.city.City`:

- :func:`load_geotiff_city`: a GeoTIFF DSM (plus an optional DTM) in a projected metric CRS, resampled to
  the 1 m north-up grid covpath works on; without a DTM the ground is estimated by :func:`estimate_ground`.
- :func:`load_footprints_city`: building footprints (GeoJSON polygons with a ``height`` or
  ``building:levels`` property) rasterised onto a terrain.
- :func:`load_osm_city`: the buildings of an OpenStreetMap extract (heights from tags, levels or a
  default per building type) rasterised to a 1 m DSM in the local UTM zone.
- :func:`load_sites`: base-station sites from CSV (column aliases or a mapping), GeoJSON or an
  OpenCelliD export, in map coordinates or lon/lat, with antenna heights above ground or above the roof.

The code is split by input: :mod:`.geotiff`, :mod:`.ground`, :mod:`.footprints`, :mod:`.osm`,
:mod:`.sites`, :mod:`.opencellid`,
with the helpers they share in :mod:`._common`.

Every problem with the caller's input is raised as :class:`~covpath.errors.InvalidInput` (or
:class:`~covpath.errors.InputTooLarge`) naming the offending ``field``; errors from rasterio, GDAL, json,
pyproj and pydantic are wrapped, never leaked.

Inputs given as ``str`` are file paths, except for the text formats (CSV, GeoJSON) where a string that
contains a newline or starts with ``{`` is taken as the content itself; ``bytes`` are always content.
Paths must name existing local files (no URLs, no GDAL virtual file systems). GeoTIFFs are opened with
GDAL's GTiff driver only, so an uploaded VRT cannot make the service read other files.
"""

from covpath.loaders._common import Coords, SitesInput, SitesOptions
from covpath.loaders.footprints import MAX_BUILDING_HEIGHT_M, METRES_PER_LEVEL, load_footprints_city
from covpath.loaders.geotiff import load_geotiff_city
from covpath.loaders.ground import GROUND_TOL_M, estimate_ground, ground_method
from covpath.loaders.osm import load_osm_city
from covpath.loaders.sites import SiteList, load_sites, sites_options

__all__ = [
    "GROUND_TOL_M",
    "MAX_BUILDING_HEIGHT_M",
    "METRES_PER_LEVEL",
    "Coords",
    "SitesInput",
    "estimate_ground",
    "ground_method",
    "load_footprints_city",
    "load_geotiff_city",
    "load_osm_city",
    "load_sites",
    "SiteList",
    "sites_options",
    "SitesOptions",
]
