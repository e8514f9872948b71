"""The MAVLink mission every autopilot format writes (QGroundControl ``.plan``, ArduPilot ``.waypoints``).

Home is the ground at the start. The items, in order (MAVLink ``MAV_CMD`` numbers):

1. ``NAV_TAKEOFF`` (22) at the start, to the first node's altitude;
2. ``DO_CHANGE_SPEED`` (178): ground speed ``mission.speed_mps``;
3. ``NAV_WAYPOINT`` (16) at every mission node after the first (:meth:`PlannedPath.mission_nodes`: the
   simplified waypoints of :mod:`covpath.simplify`);
4. by ``mission.end``: ``NAV_LAND`` (21) at the goal, ``NAV_RETURN_TO_LAUNCH`` (20), or nothing (hover).

Altitudes: ``relative`` (default), frame 3 (``MAV_FRAME_GLOBAL_RELATIVE_ALT``), metres above home, so the
vehicle needs no agreement between its datum and the map's; ``amsl``, frame 0 (``MAV_FRAME_GLOBAL``),
metres in the map's vertical datum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from covpath.path import PlannedPath

NAV_WAYPOINT, NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 20, 21, 22, 178
FRAME_GLOBAL, FRAME_MISSION, FRAME_RELATIVE = 0, 2, 3
Altitude = Literal["relative", "amsl"]


@dataclass(frozen=True)
class Item:
    """One mission item: command, frame and the seven MAVLink parameters (NaN: unset, e.g. yaw)."""

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]


def home(path: PlannedPath) -> tuple[float, float, float]:
    """``(lat, lon, altitude AMSL)`` of home: the ground at the start."""
    lon, lat = path.require_lonlat("a mission")
    return float(lat[0]), float(lon[0]), float(path.home_ground_amsl)


def items(path: PlannedPath, altitude: Altitude = "relative") -> list[Item]:
    """The mission items after home (see the module docstring)."""
    lon, lat = path.require_lonlat("a mission")
    opts = path.request.mission
    rel = altitude == "relative"
    frame = FRAME_RELATIVE if rel else FRAME_GLOBAL
    nodes = path.mission_nodes()

    def alt(i: int) -> float:
        return round(float(path.amsl[i]) - (path.home_ground_amsl if rel else 0.0), 2)

    def at(i: int) -> tuple[float, float, float]:
        return round(float(lat[i]), 8), round(float(lon[i]), 8), alt(i)

    nan = math.nan
    out = [Item(NAV_TAKEOFF, frame, (0.0, 0.0, 0.0, nan, *at(int(nodes[0])))),
           Item(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, float(opts.speed_mps), -1.0, 0.0, 0.0, 0.0, 0.0))]
    out += [Item(NAV_WAYPOINT, frame, (0.0, 0.0, 0.0, nan, *at(int(i)))) for i in nodes[1:]]
    last = int(nodes[-1])
    if opts.end == "land":
        la, lo, _ = at(last)
        out.append(Item(NAV_LAND, frame, (0.0, 0.0, 0.0, nan, la, lo, 0.0)))
    elif opts.end == "rtl":
        out.append(Item(NAV_RTL, FRAME_MISSION, (0.0,) * 7))
    return out
