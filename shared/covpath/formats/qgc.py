"""QGroundControl ``.plan`` (JSON): one ``MAV_CMD_NAV_WAYPOINT`` (16) per waypoint of the path.

Waypoints are :meth:`~covpath.path.PlannedPath.waypoints` (the nodes where the direction changes, with
the first and the last). ``altitude="relative"`` (default): frame 3 (``MAV_FRAME_GLOBAL_RELATIVE_ALT``),
altitudes in metres above the *home* position, which is the ground at the start
(``plannedHomePosition``): the vehicle takes off from the start and needs no agreement between its AMSL
datum and the map's. ``altitude="amsl"``: frame 0 (``MAV_FRAME_GLOBAL``), altitudes in the map's datum.
A map without CRS has no lon/lat and gives :class:`~covpath.errors.InvalidInput` (field ``format``).
"""

from __future__ import annotations

import json
from typing import Any, Literal

from covpath.formats._base import Format
from covpath.path import PlannedPath


def mission(path: PlannedPath, altitude: Literal["relative", "amsl"] = "relative") -> dict[str, Any]:
    """The ``.plan`` document (a dict)."""
    lon, lat = path.require_lonlat("a QGroundControl plan")
    rel = altitude == "relative"
    frame, mode = (3, 1) if rel else (0, 2)
    items = []
    for n, w in enumerate(path.waypoints(), start=1):
        alt = float(path.amsl[w]) - (path.home_ground_amsl if rel else 0.0)
        items.append(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": round(alt, 2),
                "AltitudeMode": mode,
                "autoContinue": True,
                "command": 16,
                "doJumpId": n,
                "frame": frame,
                "params": [0, 0, 0, None, round(float(lat[w]), 8), round(float(lon[w]), 8), round(alt, 2)],
                "type": "SimpleItem",
            }
        )
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 12,
            "globalPlanAltitudeMode": mode,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": [round(float(lat[0]), 8), round(float(lon[0]), 8),
                                    round(path.home_ground_amsl, 2)],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def render(path: PlannedPath) -> bytes:
    """The mission as indented JSON (relative altitudes)."""
    return json.dumps(mission(path), indent=2).encode()


FORMAT = Format("plan", "application/json", ".plan", "QGroundControl mission", render)
"""The registration of the ``.plan`` format (:data:`covpath.formats.FORMATS`)."""
