"""GeoJSON (RFC 7946): the path as a Feature with a LineString of every node.

Coordinates are ``[lon, lat, altitude]`` (7 decimals; map x/y with 2 decimals for a map without CRS,
``properties.crs`` says which); the altitude is metres in the map's vertical datum (AMSL), as
``properties.vertical_reference`` states. Per-node ``agl``, ``amsl``, ``sinr_db`` and ``serving_cell``
lists follow the coordinates; ``metrics`` are :func:`covpath.metrics.path_metrics`; ``mission`` holds
the simplified waypoints the mission formats fly through (:meth:`covpath.simplify.Simplified.describe`).
"""

from __future__ import annotations

import json
from typing import Any

from covpath.formats._base import Format
from covpath.path import PlannedPath


def feature(path: PlannedPath) -> dict[str, Any]:
    """The path as a GeoJSON Feature (a dict)."""
    a, b = path.lonlat_or_xy()
    digits = 7 if path.lon is not None else 2
    coords = [
        [round(float(u), digits), round(float(v), digits), round(float(h), 2)]
        for u, v, h in zip(a, b, path.amsl, strict=True)
    ]
    return {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {
            "map_id": path.map_id,
            "band": path.band,
            "planner": path.planner,
            "params": dict(path.request.params),
            "crs": "EPSG:4326" if path.lon is not None else "local map grid (no CRS)",
            "map_crs": f"EPSG:{path.crs_epsg}" if path.crs_epsg is not None else None,
            "vertical_reference": "AMSL",
            "vertical_reference_note": "coordinate altitudes are metres in the map's vertical datum "
            "(AMSL); 'agl' gives each node's height above the ground below it",
            "amsl": [round(float(v), 2) for v in path.amsl],
            "agl": [round(float(v), 2) for v in path.agl],
            "sinr_db": [round(float(v), 2) for v in path.sinr_db],
            "serving_cell": path.serving_cell,
            "metrics": path.metrics,
            "start": path.request.start.model_dump(exclude_none=True),
            "goal": path.request.goal.model_dump(exclude_none=True),
            "constraints": path.request.constraints.model_dump(),
            "mission": path.mission.describe() if path.mission is not None else None,
        },
    }


def render(path: PlannedPath) -> bytes:
    """The Feature as compact JSON."""
    return json.dumps(feature(path), separators=(",", ":")).encode()


FORMAT = Format("geojson", "application/geo+json", ".geojson", "GeoJSON Feature", render, attachment=False)
"""The registration of GeoJSON (:data:`covpath.formats.FORMATS`)."""
