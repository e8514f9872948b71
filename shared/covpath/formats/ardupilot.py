"""ArduPilot / Mission Planner waypoint file (``QGC WPL 110``): the mission of
:mod:`covpath.formats._mission`, one tab-separated line per item.

Line format: ``seq current frame command p1 p2 p3 p4 lat lon alt autocontinue``. Line 0 is home (the
ground at the start, frame 0, altitude AMSL in the map's datum); the rest are take-off, speed, waypoints
and land or RTL with altitudes relative to home (frame 3). Unset parameters (yaw) are 0, as Mission
Planner writes them.
"""

from __future__ import annotations

import math

from covpath.formats._base import Format
from covpath.formats._mission import FRAME_GLOBAL, NAV_WAYPOINT, home, items
from covpath.path import PlannedPath


def _line(seq: int, current: int, frame: int, command: int, params: tuple[float, ...]) -> str:
    vals = [0.0 if math.isnan(p) else p for p in params]
    p = "\t".join(f"{v:.8f}" for v in vals)
    return f"{seq}\t{current}\t{frame}\t{command}\t{p}\t1"


def render(path: PlannedPath) -> bytes:
    """The ``.waypoints`` text."""
    lat0, lon0, h0 = home(path)
    lines = ["QGC WPL 110", _line(0, 1, FRAME_GLOBAL, NAV_WAYPOINT, (0, 0, 0, 0, lat0, lon0, round(h0, 2)))]
    for seq, it in enumerate(items(path), start=1):
        lines.append(_line(seq, 0, it.frame, it.command, it.params))
    return ("\n".join(lines) + "\n").encode()


FORMAT = Format("waypoints", "text/plain", ".waypoints", "ArduPilot / Mission Planner mission", render)
"""The registration of ``.waypoints`` (:data:`covpath.formats.FORMATS`)."""
