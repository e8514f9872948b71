"""QGroundControl ``.plan`` (JSON, plan file format version 1, mission version 2).

Home (``plannedHomePosition``) is the ground at the start; the items are those of
:mod:`covpath.formats._mission` (take-off, cruise speed, the simplified waypoints, land or return to
launch), as ``SimpleItem`` entries; ``cruiseSpeed`` and ``hoverSpeed`` are the mission's speed (a
multirotor flies its waypoint legs at the hover speed); ``firmwareType`` is PX4 (12) or ArduPilot (3) as
the request's ``mission.vehicle`` says; ``vehicleType`` multirotor (2). ``altitude="relative"``
(default): frame 3, altitudes above home; ``"amsl"``: frame 0, the map's vertical datum. A map without CRS
has no lon/lat and gives :class:`~covpath.errors.InvalidInput` (field ``format``).
"""

from __future__ import annotations

import json
import math
from typing import Any

from covpath.formats._base import Format
from covpath.formats._mission import FRAME_MISSION, Altitude, home, items
from covpath.path import PlannedPath


def mission(path: PlannedPath, altitude: Altitude = "relative") -> dict[str, Any]:
    """The ``.plan`` document (a dict)."""
    lat0, lon0, h0 = home(path)
    mode = 1 if altitude == "relative" else 2
    out = []
    for n, it in enumerate(items(path, altitude), start=1):
        params = [None if math.isnan(p) else p for p in it.params]
        item: dict[str, Any] = {"autoContinue": True, "command": it.command, "doJumpId": n,
                                "frame": it.frame, "params": params, "type": "SimpleItem"}
        if it.frame != FRAME_MISSION:
            item.update({"AMSLAltAboveTerrain": None, "Altitude": it.params[6], "AltitudeMode": mode})
        out.append(item)
    speed = float(path.request.mission.speed_mps)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed,
            "firmwareType": FIRMWARE.get(path.request.mission.vehicle, FIRMWARE_PX4),
            "globalPlanAltitudeMode": mode,
            "hoverSpeed": speed,  # a multirotor flies its mission at this speed: the same as the cruise
            "items": out,
            "plannedHomePosition": [round(lat0, 8), round(lon0, 8), round(h0, 2)],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


FIRMWARE_PX4, FIRMWARE_ARDUPILOT = 12, 3
FIRMWARE = {"px4-multirotor": FIRMWARE_PX4, "ardupilot-copter": FIRMWARE_ARDUPILOT}
"""MAVLink ``MAV_AUTOPILOT`` per vehicle profile (:data:`covpath.vehicle.VEHICLES`); PX4 otherwise."""


def render(path: PlannedPath) -> bytes:
    """The mission as indented JSON (relative altitudes)."""
    return json.dumps(mission(path), indent=2).encode()


FORMAT = Format("plan", "application/json", ".plan", "QGroundControl mission", render)
"""The registration of the ``.plan`` format (:data:`covpath.formats.FORMATS`)."""
