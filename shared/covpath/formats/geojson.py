"""GeoJSON (RFC 7946): the path as a Feature with a LineString of every node.

Coordinates are ``[lon, lat, height]`` (7 decimals). RFC 7946 gives the height above the WGS 84
ellipsoid: when the EGM96 grid is installed (:mod:`covpath.geoid`) the height is the node's AMSL plus the
EGM96 undulation (the city's vertical datum taken as EGM96, within its offset from it) and
``properties.vertical_reference`` is ``"WGS 84 ellipsoid"``; without it the height stays AMSL and
``vertical_reference`` says ``"AMSL"``. A map without CRS gives map x/y (2 decimals), as
``properties.coordinate_system`` states. Per-node ``agl``, ``amsl`` (the map's vertical datum, named in
``vertical_datum``), ``sinr_db`` and ``serving_cell`` lists follow the coordinates; ``metrics`` are
:func:`covpath.metrics.path_metrics`; ``mission`` holds the simplified waypoints the mission formats fly
through (:meth:`covpath.simplify.Simplified.describe`).
"""

from __future__ import annotations

import json
from typing import Any

from covpath import geoid
from covpath.formats._base import Format
from covpath.path import PlannedPath


def feature(path: PlannedPath) -> dict[str, Any]:
    """The path as a GeoJSON Feature (a dict)."""
    a, b = path.lonlat_or_xy()
    digits = 7 if path.lon is not None else 2
    ellipsoid = path.lon is not None and geoid.available() is not None
    height = geoid.ellipsoidal(path.lon, path.lat, path.amsl) if ellipsoid else path.amsl
    coords = [
        [round(float(u), digits), round(float(v), digits), round(float(h), 2)]
        for u, v, h in zip(a, b, height, strict=True)
    ]
    vertical = ({"vertical_reference": "WGS 84 ellipsoid",
                 "vertical_reference_note": "coordinate heights are metres above the WGS 84 ellipsoid (RFC "
                 f"7946): AMSL plus the {geoid.MODEL} geoid undulation, the map's vertical datum taken as "
                 "EGM96; 'amsl' and 'agl' give each node's altitude and height above the ground"}
                if ellipsoid else
                {"vertical_reference": "AMSL",
                 "vertical_reference_note": "coordinate heights are metres in the map's vertical datum "
                 "(AMSL; no geoid model is installed to give heights above the WGS 84 ellipsoid); 'agl' "
                 "gives each node's height above the ground below it"})
    return {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {
            "map_id": path.map_id,
            "band": path.band,
            "planner": path.planner,
            "params": dict(path.request.params),
            **({} if path.lon is not None else {"coordinate_system": "local map grid x, y (no CRS)"}),
            "map_crs": f"EPSG:{path.crs_epsg}" if path.crs_epsg is not None else None,
            **vertical,
            "vertical_datum": path.vertical_datum,
            "amsl": [round(float(v), 2) for v in path.amsl],
            "agl": [round(float(v), 2) for v in path.agl],
            "sinr_db": [round(float(v), 2) for v in path.sinr_db],
            "serving_cell": path.serving_cell,
            "metrics": path.metrics,
            "start": path.request.start.model_dump(exclude_none=True),
            "goal": path.request.goal.model_dump(exclude_none=True),
            "constraints": path.request.constraints.model_dump(),
            "mission": (path.mission.describe() if path.mission is not None else
                        {"error": path.mission_error.reason} if path.mission_error is not None else None),
        },
    }


def render(path: PlannedPath) -> bytes:
    """The Feature as compact JSON."""
    return json.dumps(feature(path), separators=(",", ":")).encode()


FORMAT = Format("geojson", "application/geo+json", ".geojson", "GeoJSON Feature", render, attachment=False)
"""The registration of GeoJSON (:data:`covpath.formats.FORMATS`)."""
