"""DJI WPML (KMZ) for DJI Pilot 2 and FlightHub 2: ``wpmz/template.kml`` and ``wpmz/waylines.wpml``.

DJI's WayPoint Markup Language 1.0.2 (KML 2.2 plus the ``wpml`` namespace): a waypoint template and the
executable wayline through the mission's simplified waypoints (:meth:`PlannedPath.mission_nodes`), in
WGS 84 with heights relative to the take-off point (``relativeToStartPoint``: the ground at the start, so
no datum has to agree), straight legs, stopping at each waypoint (``toPointAndStopWithDiscontinuity
Curvature``), heading along the wayline (``waypointHeadingPathMode`` ``followBadArc``), at the mission's
speed, clamped to the spec's 1-15 m/s (an XML comment says so when it was). ``finishAction`` follows
``mission.end``: ``autoLand``, ``goHome`` (rtl) or ``noAction``. On RC signal loss the aircraft returns
home at ``globalRTHHeight``: :data:`RTH_MARGIN_M` above the highest surface within 50 m of the route's
bounding box (:attr:`PlannedPath.surface_max_amsl`), relative to the take-off point, at least 20 m (the
spec's 20-1500 m), so a lost link does not fly it home into a tower. Template placemarks carry both
``height`` (relative) and ``ellipsoidHeight`` (WGS 84, EGM96 undulation added). ``droneInfo`` names the
Matrice 30 series (enum 67, sub-enum 0) and ``payloadInfo`` its camera (enum 52, position 0); DJI Pilot 2
asks to convert a mission made for another aircraft. Built with ElementTree, not text templates.
"""

from __future__ import annotations

import io
import time
import xml.etree.ElementTree as ET
import zipfile

import numpy as np

from covpath.formats._base import Format
from covpath.path import PlannedPath

KML_NS = "http://www.opengis.net/kml/2.2"
WPML_NS = "http://www.dji.com/wpmz/1.0.2"
DRONE_ENUM, DRONE_SUB_ENUM = 67, 0
PAYLOAD_ENUM = 52
SPEED_RANGE = (1.0, 15.0)
"""``autoFlightSpeed``, ``globalTransitionalSpeed`` and ``waypointSpeed`` limits of WPML 1.0.2, m/s."""
RTH_RANGE = (20.0, 1500.0)
"""``globalRTHHeight`` limits, m above the take-off point."""
RTH_MARGIN_M = 20.0
"""Metres above the highest surface near the route at which the aircraft returns home on a lost link."""
FINISH = {"land": "autoLand", "rtl": "goHome", "hover": "noAction"}
ET.register_namespace("", KML_NS)
ET.register_namespace("wpml", WPML_NS)


def _k(tag: str) -> str:
    return f"{{{KML_NS}}}{tag}"


def _w(parent: ET.Element, tag: str, text: object | None = None) -> ET.Element:
    e = ET.SubElement(parent, f"{{{WPML_NS}}}{tag}")
    if text is not None:
        e.text = str(text)
    return e


def rth_height(path: PlannedPath) -> float:
    """``globalRTHHeight``: :data:`RTH_MARGIN_M` above the highest surface near the route, relative to the
    take-off point, within :data:`RTH_RANGE`."""
    top = path.surface_max_amsl if path.surface_max_amsl is not None else float(np.max(path.amsl))
    return float(np.clip(np.ceil(top - path.home_ground_amsl + RTH_MARGIN_M), *RTH_RANGE))


def _mission_config(doc: ET.Element, path: PlannedPath, first_height: float, speed: float) -> None:
    opts = path.request.mission
    mc = _w(doc, "missionConfig")
    _w(mc, "flyToWaylineMode", "safely")
    _w(mc, "finishAction", FINISH[opts.end])
    _w(mc, "exitOnRCLost", "executeLostAction")
    _w(mc, "executeRCLostAction", "goBack")
    _w(mc, "takeOffSecurityHeight", f"{min(max(first_height, 1.2), 1500.0):.1f}")
    _w(mc, "globalTransitionalSpeed", f"{speed:g}")
    _w(mc, "globalRTHHeight", f"{rth_height(path):g}")
    di = _w(mc, "droneInfo")
    _w(di, "droneEnumValue", DRONE_ENUM)
    _w(di, "droneSubEnumValue", DRONE_SUB_ENUM)
    pi = _w(mc, "payloadInfo")
    _w(pi, "payloadEnumValue", PAYLOAD_ENUM)
    _w(pi, "payloadPositionIndex", 0)


def _point(pm: ET.Element, lon: float, lat: float) -> None:
    pt = ET.SubElement(pm, _k("Point"))
    ET.SubElement(pt, _k("coordinates")).text = f"{lon:.8f},{lat:.8f}"


def documents(path: PlannedPath) -> tuple[bytes, bytes]:
    """``(template.kml, waylines.wpml)`` as UTF-8 XML."""
    lon, lat = path.require_lonlat("a DJI WPML mission")
    nodes = [int(i) for i in path.mission_nodes()]
    rel = [round(float(path.amsl[i]) - path.home_ground_amsl, 2) for i in nodes]
    asked = float(path.request.mission.speed_mps)
    speed = float(np.clip(asked, *SPEED_RANGE))
    from covpath import geoid

    ell = (geoid.ellipsoidal(lon[nodes], lat[nodes], path.amsl[nodes]) if geoid.available() is not None
           else path.amsl[nodes])
    now = str(int(time.time() * 1000))
    pos = np.stack([path.x[nodes], path.y[nodes], path.amsl[nodes]], axis=1)
    dist = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
    out = []
    for kind in ("template", "waylines"):
        root = ET.Element(_k("kml"))
        if speed != asked:
            lo, hi = SPEED_RANGE
            root.append(ET.Comment(f" covpath: the mission's {asked:g} m/s is outside WPML's {lo:g}-{hi:g} "
                                   f"m/s; flown at {speed:g} m/s "))
        doc = ET.SubElement(root, _k("Document"))
        if kind == "template":
            _w(doc, "author", "covpath")
            _w(doc, "createTime", now)
            _w(doc, "updateTime", now)
        _mission_config(doc, path, rel[0], speed)
        folder = ET.SubElement(doc, _k("Folder"))
        if kind == "template":
            _w(folder, "templateType", "waypoint")
            _w(folder, "templateId", 0)
            cs = _w(folder, "waylineCoordinateSysParam")
            _w(cs, "coordinateMode", "WGS84")
            _w(cs, "heightMode", "relativeToStartPoint")
            _w(folder, "autoFlightSpeed", f"{speed:g}")
            _w(folder, "globalHeight", f"{rel[0]:.2f}")
            _w(folder, "caliFlightEnable", 0)
            _w(folder, "gimbalPitchMode", "manual")
            hp = _w(folder, "globalWaypointHeadingParam")
            _w(hp, "waypointHeadingMode", "followWayline")
            _w(hp, "waypointHeadingPathMode", "followBadArc")
            _w(folder, "globalWaypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
            _w(folder, "globalUseStraightLine", 1)
        else:
            _w(folder, "templateId", 0)
            _w(folder, "executeHeightMode", "relativeToStartPoint")
            _w(folder, "waylineId", 0)
            _w(folder, "distance", f"{dist:.1f}")
            _w(folder, "duration", f"{dist / speed:.1f}")
            _w(folder, "autoFlightSpeed", f"{speed:g}")
        for n, (i, h, e) in enumerate(zip(nodes, rel, ell, strict=True)):
            pm = ET.SubElement(folder, _k("Placemark"))
            _point(pm, float(lon[i]), float(lat[i]))
            _w(pm, "index", n)
            if kind == "template":
                _w(pm, "height", f"{h:.2f}")
                _w(pm, "ellipsoidHeight", f"{float(e):.2f}")
                _w(pm, "useGlobalHeight", 0)
                _w(pm, "useGlobalSpeed", 1)
                _w(pm, "useGlobalHeadingParam", 1)
                _w(pm, "useGlobalTurnParam", 1)
                _w(pm, "useStraightLine", 1)
            else:
                _w(pm, "executeHeight", f"{h:.2f}")
                _w(pm, "waypointSpeed", f"{speed:g}")
                hp = _w(pm, "waypointHeadingParam")
                _w(hp, "waypointHeadingMode", "followWayline")
                _w(hp, "waypointHeadingPathMode", "followBadArc")
                tp = _w(pm, "waypointTurnParam")
                _w(tp, "waypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
                _w(tp, "waypointTurnDampingDist", 0)
                _w(pm, "useStraightLine", 1)
        ET.indent(root)
        out.append(ET.tostring(root, encoding="UTF-8", xml_declaration=True))
    return out[0], out[1]


def render(path: PlannedPath) -> bytes:
    """The KMZ (a zip of ``wpmz/template.kml`` and ``wpmz/waylines.wpml``)."""
    template, waylines = documents(path)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("wpmz/template.kml", template)
        z.writestr("wpmz/waylines.wpml", waylines)
    return buf.getvalue()


FORMAT = Format("wpml", "application/vnd.google-earth.kmz", ".kmz", "DJI WPML mission (KMZ)", render)
"""The registration of DJI WPML (:data:`covpath.formats.FORMATS`)."""
