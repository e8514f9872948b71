"""JSON documents the API returns: maps, cities, OGC job status.

Built from the core's own metadata (``CoverageMap.info``, ``height_summary``, ``CityMeta``); only the
bounding boxes are converted here (map CRS -> WGS 84, :mod:`covpath.crs`), so the API stays free of numerics.
"""

from __future__ import annotations

import json
from typing import Any

from fastapi.responses import Response

from covpath.crs import lonlat_bbox
from covpath.formats import FORMATS
from covpath.tiles import LAYERS, SINR_RANGE_DB, zoom_range
from services.api.errors import problem_from_record


def area_bbox(transform: list[float] | tuple, row0: int, row1: int, col0: int, col1: int) -> list[float]:
    """``[xmin, ymin, xmax, ymax]`` (map CRS) of the pixels ``[row0, row1) x [col0, col1)``."""
    c, f = float(transform[2]), float(transform[5])
    return [c + col0, f - row1, c + col1, f - row0]


def map_document(cmap: Any) -> dict[str, Any]:
    """Metadata of a complete map: bands, bounds, grid, per-height mean SINR and outage share."""
    info = cmap.info()
    a = cmap.area
    g = info["grid"]
    bbox = area_bbox(g["transform"], a.row0, a.row1, a.col0, a.col1)
    mid = f"/v1/maps/{info['map_id']}"
    info["state"] = "complete"
    info["bounds"] = {"crs_epsg": g["crs_epsg"], "bbox": bbox,
                      "bbox_lonlat": lonlat_bbox(bbox, g["crs_epsg"])}
    info["vertical"] = {"z_min_amsl": g["z0"], "z_max_amsl": g["z0"] + g["nz"] - 1,
                        "top_agl": cmap.spec.top_agl, "datum": "heights in the city's vertical datum (AMSL)"}
    info["height_summary"] = {b: cmap.height_summary(b) for b in cmap.bands}
    info["links"] = [
        {"rel": "self", "href": mid, "type": "application/json"},
        {"rel": "point", "href": f"{mid}/point?band={{band}}&x={{x}}&y={{y}}&agl={{agl}}",
         "type": "application/json", "templated": True},
        {"rel": "slice", "href": f"{mid}/slice.png?band={{band}}&agl={{agl}}", "type": "image/png",
         "templated": True},
        {"rel": "slice-geotiff", "href": f"{mid}/slice.tif?band={{band}}&agl={{agl}}", "type": "image/tiff",
         "templated": True},
        {"rel": "profile", "href": f"{mid}/profile?band={{band}}&from={{x0,y0}}&to={{x1,y1}}",
         "type": "application/json", "templated": True},
        {"rel": "tiles", "href": f"{mid}/tiles/{{layer}}/{{z}}/{{x}}/{{y}}.png?band={{band}}&agl={{agl}}",
         "type": "image/png", "templated": True},
        {"rel": "paths", "href": "/v1/paths", "type": "application/geo+json"},
    ]
    if g["crs_epsg"] is not None:
        lo, hi = zoom_range(cmap)
        info["tiles"] = {"scheme": "xyz", "crs": "EPSG:3857", "size": 256, "minzoom": lo, "maxzoom": hi,
                         "layers": list(LAYERS), "sinr_range_db": list(SINR_RANGE_DB)}
    return info


def city_document(city_id: str, meta: Any, builtin: bool = False, name: str | None = None) -> dict[str, Any]:
    """A city's metadata (no rasters); ``name``: the asking tenant's name for it, if not the stored one."""
    a = meta.area
    rows, cols = meta.shape
    bbox = area_bbox(meta.transform, 0, rows, 0, cols)
    return {
        "id": city_id,
        "name": meta.name if name is None else name,
        "builtin": builtin,
        "crs_epsg": meta.crs_epsg,
        "shape": list(meta.shape),
        "transform": list(meta.transform),
        "bounds": {"bbox": bbox, "bbox_lonlat": lonlat_bbox(bbox, meta.crs_epsg)},
        "area": {**a.model_dump(), "bbox": area_bbox(meta.transform, a.row0, a.row1, a.col0, a.col1)},
        "ground_source": meta.ground_source,
        "vertical_crs": meta.vertical_crs,
        "notes": list(meta.notes),
        "sites": [{"id": s.id, "x": s.x, "y": s.y, "height_agl": s.height_agl, "sectors": len(s.sectors)}
                  for s in meta.sites],
        "links": [{"rel": "self", "href": f"/v1/cities/{city_id}", "type": "application/json"},
                  {"rel": "maps", "href": "/v1/maps", "type": "application/json"}],
    }


def path_response(h: list[bytes | None], fmt: str, cache_key: str, cache: str, name: str | None = None
                  ) -> Response:
    """The answer for the cached fields ``[fmt, fmt_error, error]`` of a path: the body in its media type
    (a download named ``<name>.<ext>`` for an attachment format -- e.g. ``caastar-lte1800.plan``, or
    ``covpath-<key>.<ext>`` without a name), or the cached problem."""
    body, fmt_err, err = h
    if err is not None or fmt_err is not None:
        return problem_from_record(json.loads(err or fmt_err))
    f = FORMATS[fmt]
    headers = {"X-Covpath-Cache": cache, "X-Covpath-Path": cache_key}
    if f.attachment:
        stem = name or f"covpath-{cache_key[:12]}"
        headers["Content-Disposition"] = f'attachment; filename="{stem}{f.extension}"'
    return Response(body, media_type=f.media_type, headers=headers)
