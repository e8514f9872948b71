"""What the command line and the API both do with a user's build options, in one place.

``covpath build-map`` and ``POST /v1/maps`` parse their inputs their own way (argparse strings, a JSON
body) and print their answers their own way; the decisions between -- which area an ``area`` or
``area_lonlat`` box means on the city's grid, how it is snapped to the voxel size, which bands, antenna,
far field and top a map gets by default, what ``demo`` names -- are made here, so the two front ends
give the same map (the same :class:`~covpath.volume.MapSpec`, the same map id) for the same options.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from covpath.city import Area, CityMeta, area_from_bounds
from covpath.errors import InvalidInput

if TYPE_CHECKING:  # the volume module loads the numba kernels: only when a spec is made
    from covpath.volume import MapSpec

DEMO = "demo"
"""The name of the built-in demo city (and, for a map, of the map built on it with the defaults)."""
DEFAULT_BANDS: tuple[str, ...] = ("lte1800", "nr3500", "mmw28")
"""The bands a map gets unless told otherwise: every built-in band (:data:`covpath.bands.DEFAULT_BANDS`,
which ``tests/core/test_specs.py`` checks this against)."""
DEFAULT_ANTENNA = "omni"
DEFAULT_TOP_AGL = 120.0
"""Metres above the highest ground of the area that the volume reaches."""
DEFAULT_RESOLUTION = 1
DEFAULT_PLANNER = "caastar"
"""The planner a path request gets unless it names one (the paper's CAA*)."""

Box = tuple[float, float, float, float]


def map_area(meta: CityMeta, area: Box | None = None, area_lonlat: Box | None = None) -> Area:
    """The grid area of ``area`` (``xmin, ymin, xmax, ymax`` in the city's CRS) or ``area_lonlat``
    (``lon0, lat0, lon1, lat1``, WGS 84: the map-CRS box enclosing it), or the city's evaluation area
    when neither is given; both is an :class:`~covpath.errors.InvalidInput` naming ``area``."""
    from covpath.crs import map_bbox

    if area is not None and area_lonlat is not None:
        raise InvalidInput("give area or area_lonlat, not both", "area")
    box = map_bbox(meta.crs_epsg, area_lonlat) if area_lonlat is not None else area
    if box is None:
        return meta.area
    return area_from_bounds(meta.transform, meta.shape, box, "area_lonlat" if area is None else "area")


def map_spec(city_id: str, meta: CityMeta, bands: Sequence[str] | str = DEFAULT_BANDS,
             antenna: str = DEFAULT_ANTENNA, top_agl: float = DEFAULT_TOP_AGL, exact: bool = False,
             resolution: int = DEFAULT_RESOLUTION, area: Box | None = None, area_lonlat: Box | None = None,
             tile: int | None = None) -> MapSpec:
    """The map of a build request on the city ``city_id`` (``meta``: its metadata).

    ``bands``: band ids (or one comma-separated string); ``exact``: every cell computed exactly at every
    voxel (no far field: the reference mode); ``resolution``: the horizontal voxel size, m, to which the
    area is snapped; ``area`` / ``area_lonlat``: :func:`map_area`; ``tile``: the build's fan-out (every
    multiple of 128 names the same map; ``None``: :class:`~covpath.volume.MapSpec`'s default)."""
    from covpath.antennas import AntennaModel
    from covpath.bands import resolve_bands
    from covpath.volume import FarField, MapSpec, snap_area

    ids = [b.strip() for b in bands.split(",")] if isinstance(bands, str) else list(bands)
    extra = {} if tile is None else {"tile": tile}
    return MapSpec(city_id=city_id, bands=resolve_bands([b for b in ids if b]),
                   antenna=AntennaModel(kind=antenna), area=snap_area(map_area(meta, area, area_lonlat),
                                                                      resolution),
                   top_agl=top_agl, far_field=None if exact else FarField(), resolution_m=resolution, **extra)


def demo_map_spec(size_m: int | None = None, n_sites: int | None = None) -> MapSpec:
    """The map that ``covpath build-map --city demo`` and ``make run`` build: the demo city (of ``size_m``
    and ``n_sites``, the built-in defaults when None) with every default above."""
    from covpath.demo import demo_city

    kw = {k: v for k, v in (("size", size_m), ("n_sites", n_sites)) if v is not None}
    city = demo_city(**kw)
    return map_spec(city.city_id, city.meta)
