"""Tests of covpath.loaders.missions: missions planned elsewhere (QGroundControl ``.plan``, ArduPilot
``.waypoints``, DJI WPML KMZ, KML, GPX, GeoJSON) read into points with their altitude references.

The fixtures are small hand-written files: those covpath's own writers produce (``covpath/formats/``) and
those of QGroundControl, Mission Planner, DJI Pilot 2 and Google Earth; then malformed and hostile files,
each of which must raise InvalidInput (or InputTooLarge) naming the field."""

from __future__ import annotations

import contextlib
import io
import json
import math
import zipfile

import pytest

from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders.missions import (
    FORMATS,
    MAX_INPUT_BYTES,
    MAX_POINTS,
    MAX_ZIP_MEMBERS,
    Mission,
    MissionPoint,
    read_mission,
)

LON0, LAT0, H0 = 4.35, 50.85, 30.0  # home: Brussels, ground 30 m AMSL
D = 1e-3


# --- fixtures ------------------------------------------------------------------------------------


def _simple(command: int, frame: int, params: list, mode: int | None = 1, **extra: object) -> dict:
    item: dict = {"autoContinue": True, "command": command, "doJumpId": 1, "frame": frame, "params": params,
                  "type": "SimpleItem"}
    if frame != 2 and mode is not None:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": mode})
    item.update(extra)
    return item


def _plan(items: list, home: list | None = None, **mission: object) -> bytes:
    """A .plan as covpath's qgc.py writes it (QGroundControl's own layout)."""
    doc = {"fileType": "Plan", "geoFence": {"circles": [], "polygons": [], "version": 2},
           "groundStation": "QGroundControl",
           "mission": {"cruiseSpeed": 8.0, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
                       "items": items, "plannedHomePosition": home or [LAT0, LON0, H0], "vehicleType": 2,
                       "version": 2, **mission},
           "rallyPoints": {"points": [], "version": 2}, "version": 1}
    return json.dumps(doc, indent=2).encode()


def _covpath_plan(frame: int = 3, end: str = "land") -> bytes:
    mode = 1 if frame == 3 else 2
    items = [_simple(22, frame, [0.0, 0.0, 0.0, None, LAT0, LON0, 40.0], mode),
             _simple(178, 2, [1.0, 8.0, -1.0, 0.0, 0.0, 0.0, 0.0]),
             _simple(16, frame, [0.0, 0.0, 0.0, None, LAT0 + D, LON0, 45.0], mode),
             _simple(16, frame, [0.0, 0.0, 0.0, None, LAT0 + D, LON0 + D, 50.0], mode)]
    if end == "land":
        items.append(_simple(21, frame, [0.0, 0.0, 0.0, None, LAT0 + D, LON0 + D, 0.0], mode))
    elif end == "rtl":
        items.append(_simple(20, 2, [0.0] * 7))
    return _plan(items)


def _wpl(*rows: tuple, header: str = "QGC WPL 110", sep: str = "\t", eol: str = "\n") -> bytes:
    """ArduPilot .waypoints rows (seq current frame command p1..p4 lat lon alt autocontinue)."""
    lines = [header]
    for seq, row in enumerate(rows):
        frame, command, *params = row
        cells = [str(seq), "1" if seq == 0 else "0", str(frame), str(command),
                 *(f"{v:.8f}" if isinstance(v, float) else str(v) for v in params), "1"]
        lines.append(sep.join(cells))
    return (eol.join(lines) + eol).encode()


def _covpath_waypoints() -> bytes:
    return _wpl((0, 16, 0.0, 0.0, 0.0, 0.0, LAT0, LON0, H0),
                (3, 22, 0.0, 0.0, 0.0, 0.0, LAT0, LON0, 40.0),
                (2, 178, 1.0, 6.5, -1.0, 0.0, 0.0, 0.0, 0.0),
                (3, 16, 0.0, 0.0, 0.0, 0.0, LAT0 + D, LON0, 45.0),
                (3, 16, 2.0, 0.0, 0.0, 0.0, LAT0 + D, LON0 + D, 50.0),
                (2, 20, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


KML_NS = 'xmlns="http://www.opengis.net/kml/2.2" xmlns:wpml="http://www.dji.com/wpmz/1.0.2"'


def _waylines(mode: str = "relativeToStartPoint", finish: str = "autoLand", placemarks: str | None = None,
              config: str = "") -> bytes:
    """wpmz/waylines.wpml as covpath's wpml.py writes it."""
    if placemarks is None:
        placemarks = "".join(_wl_placemark(n, LON0 + n * D, LAT0, 40.0 + n) for n in range(3))
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<kml {KML_NS}><Document>'
            f"<wpml:missionConfig><wpml:flyToWaylineMode>safely</wpml:flyToWaylineMode>"
            f"<wpml:finishAction>{finish}</wpml:finishAction><wpml:takeOffSecurityHeight>40.0"
            f"</wpml:takeOffSecurityHeight><wpml:globalTransitionalSpeed>8</wpml:globalTransitionalSpeed>"
            f"{config}</wpml:missionConfig>"
            f"<Folder><wpml:templateId>0</wpml:templateId><wpml:executeHeightMode>{mode}"
            f"</wpml:executeHeightMode><wpml:waylineId>0</wpml:waylineId><wpml:autoFlightSpeed>8"
            f"</wpml:autoFlightSpeed>{placemarks}</Folder></Document></kml>").encode()


def _wl_placemark(n: int, lon: float, lat: float, h: float | str | None,
                  turn: str = "toPointAndStopWithDiscontinuityCurvature", speed: str = "8") -> str:
    height = "" if h is None else f"<wpml:executeHeight>{h}</wpml:executeHeight>"
    return (f"<Placemark><Point><coordinates>{lon:.8f},{lat:.8f}</coordinates></Point>"
            f"<wpml:index>{n}</wpml:index>{height}<wpml:waypointSpeed>{speed}</wpml:waypointSpeed>"
            f"<wpml:waypointHeadingParam><wpml:waypointHeadingMode>followWayline</wpml:waypointHeadingMode>"
            f"</wpml:waypointHeadingParam><wpml:waypointTurnParam><wpml:waypointTurnMode>{turn}"
            f"</wpml:waypointTurnMode><wpml:waypointTurnDampingDist>0</wpml:waypointTurnDampingDist>"
            f"</wpml:waypointTurnParam><wpml:useStraightLine>1</wpml:useStraightLine></Placemark>")


def _template(height_mode: str = "EGM96", template_type: str = "waypoint", finish: str = "goHome") -> bytes:
    """A DJI Pilot 2 template.kml: global height and speed, one point with its own height, speed, hover."""
    pms = [
        f"<Placemark><Point><coordinates>{LON0},{LAT0}</coordinates></Point><wpml:index>0</wpml:index>"
        "<wpml:useGlobalHeight>1</wpml:useGlobalHeight><wpml:useGlobalSpeed>1</wpml:useGlobalSpeed>"
        "<wpml:useGlobalTurnParam>1</wpml:useGlobalTurnParam></Placemark>",
        f"<Placemark><Point><coordinates>{LON0 + D},{LAT0}</coordinates></Point><wpml:index>1</wpml:index>"
        "<wpml:ellipsoidHeight>147.5</wpml:ellipsoidHeight><wpml:height>100</wpml:height>"
        "<wpml:useGlobalHeight>0</wpml:useGlobalHeight><wpml:waypointSpeed>5</wpml:waypointSpeed>"
        "<wpml:useGlobalSpeed>0</wpml:useGlobalSpeed><wpml:useGlobalTurnParam>1</wpml:useGlobalTurnParam>"
        "<wpml:actionGroup><wpml:action><wpml:actionId>0</wpml:actionId><wpml:actionActuatorFunc>hover"
        "</wpml:actionActuatorFunc></wpml:action></wpml:actionGroup></Placemark>",
        f"<Placemark><Point><coordinates>{LON0 + D},{LAT0 + D}</coordinates></Point>"
        "<wpml:index>2</wpml:index><wpml:useGlobalHeight>1</wpml:useGlobalHeight>"
        "<wpml:useGlobalSpeed>1</wpml:useGlobalSpeed></Placemark>",
    ]
    return (f'<?xml version="1.0" encoding="UTF-8"?><kml {KML_NS}><Document><wpml:author>fly</wpml:author>'
            f"<wpml:missionConfig><wpml:finishAction>{finish}</wpml:finishAction>"
            f"<wpml:takeOffRefPoint>{LAT0},{LON0},77.3</wpml:takeOffRefPoint></wpml:missionConfig>"
            f"<Folder><wpml:templateType>{template_type}</wpml:templateType><wpml:templateId>0"
            f"</wpml:templateId><wpml:waylineCoordinateSysParam><wpml:coordinateMode>WGS84"
            f"</wpml:coordinateMode><wpml:heightMode>{height_mode}</wpml:heightMode>"
            f"</wpml:waylineCoordinateSysParam><wpml:autoFlightSpeed>10</wpml:autoFlightSpeed>"
            f"<wpml:globalHeight>80</wpml:globalHeight><wpml:globalWaypointTurnMode>coordinateTurn"
            f"</wpml:globalWaypointTurnMode>{''.join(pms)}</Folder></Document></kml>").encode()


def _kmz(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _kml(body: str) -> bytes:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2" '
            f'xmlns:gx="http://www.google.com/kml/ext/2.2"><Document id="1">{body}</Document></kml>').encode()


def _covpath_kml() -> bytes:
    """As simplekml writes covpath's KML: two SINR runs sharing their joint node, then the waypoints."""
    a = f"{LON0},{LAT0},70.5 {LON0 + D},{LAT0},72.0"
    b = f"{LON0 + D},{LAT0},72.0 {LON0 + D},{LAT0 + D},75.25"
    runs = "".join(f'<Placemark id="{k}"><name>SINR 5 to 10 dB</name><LineString id="l{k}"><altitudeMode>'
                   f"absolute</altitudeMode><coordinates>{c}</coordinates></LineString></Placemark>"
                   for k, c in enumerate((a, b)))
    wps = (f'<Placemark id="7"><name>WP0</name><ExtendedData><Data name="node"><value>0</value></Data>'
           f'</ExtendedData><Point id="6"><coordinates>{LON0},{LAT0},70.5</coordinates><altitudeMode>'
           "absolute</altitudeMode></Point></Placemark>")
    return _kml(f'<Folder id="2"><name>path</name>{runs}</Folder><Folder id="5"><name>waypoints</name>'
                f"{wps}</Folder>")


def _gpx(body: str) -> bytes:
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<gpx xmlns="http://www.topografix.com/GPX/1/1" '
            'version="1.1" creator="covpath">' + body + "</gpx>").encode()


def _covpath_gpx() -> bytes:
    return _gpx(f'<wpt lat="{LAT0}" lon="{LON0}"><ele>31</ele><name>start</name></wpt>'
                f"<rte><name>r</name>"
                f'<rtept lat="{LAT0}" lon="{LON0}"><ele>70.5</ele><name>WP0</name></rtept>'
                f'<rtept lat="{LAT0 + D}" lon="{LON0}"><ele>72</ele><name>WP1</name></rtept>'
                f'<rtept lat="{LAT0 + D}" lon="{LON0 + D}"><ele>75.25</ele><name>WP2</name></rtept></rte>')


def _covpath_geojson(vertical: str = "WGS 84 ellipsoid") -> bytes:
    coords = [[LON0, LAT0, 117.6], [LON0 + D, LAT0, 119.0], [LON0 + D, LAT0 + D, 122.5]]
    return json.dumps({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                       "properties": {"map_id": "m", "band": "nr3500", "vertical_reference": vertical,
                                      "amsl": [70.5, 72.0, 75.25]}}, separators=(",", ":")).encode()


def _fc(*features: dict) -> bytes:
    return json.dumps({"type": "FeatureCollection", "features": list(features)}).encode()


def _feature(geom_type: str, coords: object, **props: object) -> dict:
    return {"type": "Feature", "geometry": {"type": geom_type, "coordinates": coords}, "properties": props}


def _bad(data: bytes, field: str, filename: str | None = None, exc: type[InvalidInput] = InvalidInput,
         format: str | None = None) -> InvalidInput:
    with pytest.raises(exc) as info:
        read_mission(data, filename, format)
    assert info.value.field == field, (info.value.field, info.value.reason)
    assert info.value.reason
    return info.value


def _xy(m: Mission) -> list[tuple[float, float]]:
    return _r([(pt.lon, pt.lat) for pt in m.points])


def _r(pairs: list[tuple[float, float]]) -> list[tuple[float, float]]:
    return [(round(x, 6), round(y, 6)) for x, y in pairs]


# --- QGroundControl .plan ------------------------------------------------------------------------


def test_qgc_plan_as_covpath_writes_it() -> None:
    m = read_mission(_covpath_plan(), "mission.plan")
    assert m.format == "qgc"
    assert m.home == (LON0, LAT0, H0)
    assert m.speed_mps == 8.0
    assert [pt.kind for pt in m.points] == ["takeoff", "waypoint", "waypoint", "land"]
    assert [pt.ref for pt in m.points] == ["home", "home", "home", "agl"]
    assert [pt.alt for pt in m.points] == [40.0, 45.0, 50.0, 0.0]
    assert [pt.stop for pt in m.points] == [True, False, False, True]
    assert [pt.index for pt in m.points] == [0, 2, 3, 4]
    assert [pt.speed_mps for pt in m.points] == [8.0, None, None, None]  # set after the take-off
    assert _xy(m) == _r([(LON0, LAT0), (LON0, LAT0 + D), (LON0 + D, LAT0 + D), (LON0 + D, LAT0 + D)])
    assert isinstance(m.points[0], MissionPoint)
    assert any("hoverSpeed" in n for n in m.notes)


@pytest.mark.parametrize(("frame", "ref"), [(0, "amsl"), (3, "home"), (10, "agl"), (5, "amsl"),
                                             (6, "home"), (11, "agl")])
def test_qgc_frames(frame: int, ref: str) -> None:
    items = [_simple(16, frame, [0, 0, 0, None, LAT0 + k * D, LON0, 50.0 + k], None) for k in range(2)]
    m = read_mission(_plan(items), "a.plan")
    assert [pt.ref for pt in m.points] == [ref, ref]
    assert [pt.alt for pt in m.points] == [50.0, 51.0]


def test_qgc_takeoff_at_home_rtl_hold_and_ignored_commands() -> None:
    items = [_simple(22, 3, [0, 0, 0, None, None, None, 30.0]),  # PX4: take off where the vehicle is
             _simple(16, 3, [5.0, 0, 0, None, LAT0 + D, LON0, 30.0]),  # hold 5 s
             _simple(183, 2, [9, 1500, 0, 0, 0, 0, 0]),
             _simple(177, 2, [1, 2, 0, 0, 0, 0, 0]),
             _simple(16, 3, [0, 0, 0, None, 0, 0, 60.0]),  # 0, 0: climb where it is
             _simple(20, 2, [0] * 7),
             _simple(16, 3, [0, 0, 0, None, LAT0, LON0 + D, 30.0])]
    m = read_mission(_plan(items, cruiseSpeed=None), "a.plan")
    assert [pt.kind for pt in m.points] == ["takeoff", "waypoint", "waypoint", "rtl"]
    assert _xy(m) == _r([(LON0, LAT0), (LON0, LAT0 + D), (LON0, LAT0 + D), (LON0, LAT0)])
    assert [pt.stop for pt in m.points] == [True, True, False, True]
    assert m.points[-1].alt is None and m.points[-1].ref == "home"
    assert m.speed_mps is None
    notes = " ".join(m.notes)
    assert "183 DO_SET_SERVO" in notes and "DO_JUMP" in notes and "never flown" in notes
    assert "RTL altitude" in notes


def test_qgc_altitude_fallbacks_and_survey_items() -> None:
    terrain = _simple(16, 0, [0, 0, 0, None, LAT0, LON0, None], 3, Altitude=40, AMSLAltAboveTerrain=140.5)
    agl = _simple(16, 10, [0, 0, 0, None, LAT0 + D, LON0, None], 4, Altitude=25)
    survey = {"type": "ComplexItem", "complexItemType": "survey", "TransectStyleComplexItem": {
        "Items": [_simple(16, 3, [0, 0, 0, None, LAT0 + 2 * D, LON0, 50.0]),
                  _simple(16, 3, [0, 0, 0, None, LAT0 + 2 * D, LON0 + D, 50.0])]}}
    landing = {"type": "ComplexItem", "complexItemType": "fwLandingPattern"}
    older = {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0],
             "coordinate": [LAT0, LON0, 33.0]}
    m = read_mission(_plan([terrain, agl, survey, landing, older]))
    assert [(pt.alt, pt.ref) for pt in m.points] == [(140.5, "amsl"), (25.0, "agl"), (50.0, "home"),
                                                      (50.0, "home"), (33.0, "home")]
    assert [pt.index for pt in m.points] == [0, 1, 2, 2, 4]
    assert any("fwLandingPattern" in n for n in m.notes)


def test_qgc_speed_changes_attach_to_the_point_they_follow() -> None:
    items = [_simple(178, 2, [1, 4.0, -1, 0, 0, 0, 0]),
             _simple(16, 3, [0, 0, 0, None, LAT0, LON0, 30.0]),
             _simple(16, 3, [0, 0, 0, None, LAT0 + D, LON0, 30.0]),
             _simple(178, 2, [1, 12.0, -1, 0, 0, 0, 0]),
             _simple(178, 2, [1, -1, -1, 0, 0, 0, 0]),
             _simple(16, 3, [0, 0, 0, None, LAT0 + 2 * D, LON0, 30.0])]
    m = read_mission(_plan(items))
    assert [pt.speed_mps for pt in m.points] == [4.0, 12.0, None]


# --- ArduPilot .waypoints ------------------------------------------------------------------------


def test_waypoints_as_covpath_writes_them() -> None:
    m = read_mission(_covpath_waypoints(), "m.waypoints")
    assert m.format == "ardupilot"
    assert m.home == (LON0, LAT0, H0)
    assert [pt.kind for pt in m.points] == ["takeoff", "waypoint", "waypoint", "rtl"]
    assert [pt.index for pt in m.points] == [1, 3, 4, 5]
    assert [pt.ref for pt in m.points] == ["home", "home", "home", "home"]
    assert [pt.alt for pt in m.points] == [40.0, 45.0, 50.0, None]
    assert [pt.speed_mps for pt in m.points] == [6.5, None, None, None]
    assert [pt.stop for pt in m.points] == [True, False, True, True]
    assert _xy(m)[-1] == _r([(LON0, LAT0)])[0]


def test_waypoints_mission_planner_spaces_crlf_and_no_home() -> None:
    data = _wpl((0, 16, 0, 0, 0, 0, 0, 0, 0),
                (10, 22, 0, 0, 0, 0, 0, 0, 20),
                (10, 16, 0, 0, 0, 0, -35.363261, 149.165230, 20),
                (0, 16, 0, 0, 0, 0, -35.364261, 149.165230, 600.5),
                (3, 21, 0, 0, 0, 0, 0, 0, 0), sep=" ", eol="\r\n")
    m = read_mission(data)  # detected by content
    assert m.format == "ardupilot" and m.home is None
    assert [pt.kind for pt in m.points] == ["waypoint", "waypoint", "land"]  # take-off skipped: no home
    assert [pt.ref for pt in m.points] == ["agl", "amsl", "agl"]
    assert _xy(m)[-1] == _r([(149.16523, -35.364261)])[0]
    assert any("home unknown" in n for n in m.notes)


# --- DJI WPML ------------------------------------------------------------------------------------


def test_wpml_kmz_as_covpath_writes_it_reads_the_waylines() -> None:
    data = _kmz({"wpmz/template.kml": _template(), "wpmz/waylines.wpml": _waylines()})
    m = read_mission(data, "mission.kmz")
    assert m.format == "wpml"
    assert _xy(m) == _r([(LON0, LAT0), (LON0 + D, LAT0), (LON0 + 2 * D, LAT0), (LON0 + 2 * D, LAT0)])
    assert [(pt.alt, pt.ref) for pt in m.points] == [(40.0, "home"), (41.0, "home"), (42.0, "home"),
                                                      (0.0, "agl")]
    assert [pt.kind for pt in m.points] == ["waypoint"] * 3 + ["land"]
    assert all(pt.stop for pt in m.points)
    assert [pt.speed_mps for pt in m.points] == [8.0, 8.0, 8.0, None]
    assert m.speed_mps == 8.0 and m.home is None
    assert [pt.index for pt in m.points] == [0, 1, 2, -1]
    assert any("waylines.wpml" in n for n in m.notes)


@pytest.mark.parametrize(("mode", "ref"), [("WGS84", "ellipsoid"), ("realTimeFollowSurface", "agl"),
                                           ("relativeToStartPoint", "home")])
def test_wpml_execute_height_modes(mode: str, ref: str) -> None:
    placemarks = "".join(_wl_placemark(n, LON0, LAT0 + n * D, 100.0, turn="coordinateTurn")
                         for n in range(2))
    m = read_mission(_kmz({"wpmz/waylines.wpml": _waylines(mode, "noAction", placemarks)}))
    assert [pt.ref for pt in m.points] == [ref, ref]
    assert not any(pt.stop for pt in m.points)


@pytest.mark.parametrize(("mode", "ref", "h1"), [("EGM96", "amsl", 100.0), ("aboveGroundLevel", "agl", 100.0),
                                                 ("relativeToStartPoint", "home", 100.0),
                                                 ("WGS84", "ellipsoid", 147.5)])
def test_wpml_template_only_kmz_as_dji_pilot_writes_it(mode: str, ref: str, h1: float) -> None:
    m = read_mission(_kmz({"wpmz/template.kml": _template(mode), "wpmz/res/": b""}), "t.kmz")
    assert m.format == "wpml"
    assert [pt.alt for pt in m.points[:3]] == [80.0, h1, 80.0]
    assert {pt.ref for pt in m.points[:3]} == {ref}
    assert [pt.speed_mps for pt in m.points[:3]] == [None, 5.0, None]
    assert [pt.stop for pt in m.points[:3]] == [False, True, False]  # coordinateTurn; a hover action
    assert m.speed_mps == 10.0
    assert m.home == (LON0, LAT0, None)
    assert m.points[-1].kind == "rtl" and _xy(m)[-1] == (LON0, LAT0)


def test_wpml_bare_waylines_file_and_plain_kmz() -> None:
    m = read_mission(_waylines(), "waylines.wpml")
    assert m.format == "wpml" and len(m.points) == 4
    m = read_mission(_template("aboveGroundLevel"), "template.kml")  # DJI's namespace: WPML, not KML
    assert m.format == "wpml" and m.points[0].ref == "agl"
    assert read_mission(_waylines()).format == "wpml"  # the DJI namespace, by content
    m = read_mission(_kmz({"doc.kml": _covpath_kml(), "files/icon.png": b"\x89PNG"}), "earth.kmz")
    assert m.format == "kml" and len(m.points) == 3


# --- KML -----------------------------------------------------------------------------------------


def test_kml_as_covpath_writes_it() -> None:
    m = read_mission(_covpath_kml(), "path.kml")
    assert m.format == "kml"
    assert _xy(m) == [(LON0, LAT0), (LON0 + D, LAT0), (LON0 + D, LAT0 + D)]  # the joint once
    assert [(pt.alt, pt.ref) for pt in m.points] == [(70.5, "amsl"), (72.0, "amsl"), (75.25, "amsl")]
    assert [pt.index for pt in m.points] == [0, 0, 1]
    notes = " ".join(m.notes)
    assert "joined 2 LineStrings" in notes and "ignored 1 Point" in notes


def test_kml_google_earth_points_modes_and_track() -> None:
    body = (f"<Placemark><name>A</name><Point><altitudeMode>relativeToGround</altitudeMode>"
            f"<coordinates>{LON0},{LAT0},50</coordinates></Point></Placemark>"
            f"<Placemark><Point><gx:altitudeMode>relativeToSeaFloor</gx:altitudeMode>"
            f"<coordinates>{LON0 + D}, {LAT0}, 60</coordinates></Point></Placemark>"
            f"<Placemark><Point><coordinates>{LON0 + D},{LAT0 + D},99</coordinates></Point></Placemark>"
            f"<Placemark><Point><altitudeMode>absolute</altitudeMode><coordinates>\n  {LON0},{LAT0 + D},"
            f"123.5\n</coordinates></Point></Placemark>")
    m = read_mission(_kml(body))
    assert [(pt.alt, pt.ref) for pt in m.points] == [(50.0, "agl"), (60.0, "agl"), (None, "agl"),
                                                      (123.5, "amsl")]
    assert any("clampToGround" in n for n in m.notes)
    track = (f"<Placemark><gx:Track><altitudeMode>absolute</altitudeMode><when>2024-01-01T00:00:00Z</when>"
             f"<gx:coord>{LON0} {LAT0} 100</gx:coord><gx:coord>{LON0 + D} {LAT0} 101</gx:coord>"
             f"</gx:Track></Placemark>")
    m = read_mission(_kml(track), "track.kml")
    assert [(pt.lon, pt.alt, pt.ref) for pt in m.points] == [(LON0, 100.0, "amsl"), (LON0 + D, 101.0, "amsl")]


# --- GPX and GeoJSON -----------------------------------------------------------------------------


def test_gpx_route_track_and_waypoints() -> None:
    m = read_mission(_covpath_gpx(), "route.gpx")
    assert m.format == "gpx"
    assert [(pt.alt, pt.ref) for pt in m.points] == [(70.5, "amsl"), (72.0, "amsl"), (75.25, "amsl")]
    assert any("1 wpt" in n for n in m.notes) and any("AMSL" in n for n in m.notes)
    trk = _gpx(f'<trk><trkseg><trkpt lat="{LAT0}" lon="{LON0}"><ele>10</ele></trkpt></trkseg><trkseg>'
               f'<trkpt lat="{LAT0 + D}" lon="{LON0}"/></trkseg></trk>')
    m = read_mission(trk)
    assert [pt.alt for pt in m.points] == [10.0, None] and m.points[1].index == 1
    wpts = _gpx(f'<wpt lat="{LAT0}" lon="{LON0}"/><wpt lat="{LAT0}" lon="{LON0 + D}"><ele>5</ele></wpt>')
    assert read_mission(wpts, "w.gpx").points[1].alt == 5.0


def test_geojson_as_covpath_writes_it() -> None:
    m = read_mission(_covpath_geojson(), "path.geojson")
    assert m.format == "geojson"
    assert [(pt.alt, pt.ref) for pt in m.points] == [(117.6, "ellipsoid"), (119.0, "ellipsoid"),
                                                      (122.5, "ellipsoid")]
    assert {pt.ref for pt in read_mission(_covpath_geojson("AMSL")).points} == {"amsl"}


def test_geojson_references_collections_and_points() -> None:
    line = _feature("LineString", [[LON0, LAT0, 20], [LON0 + D, LAT0, 25]], altitude_reference="relative",
                    speed_mps=7)
    m = read_mission(_fc(line, _feature("Point", [LON0, LAT0], name="start")), "x.json")
    assert [pt.ref for pt in m.points] == ["home", "home"] and m.speed_mps == 7.0
    pts = [_feature("Point", [LON0 + k * D, LAT0, 30 + k], reference="AGL") for k in range(3)]
    m = read_mission(_fc(*pts))
    assert [(pt.alt, pt.ref, pt.index) for pt in m.points] == [(30.0, "agl", 0), (31.0, "agl", 1),
                                                                (32.0, "agl", 2)]
    bare = json.dumps({"type": "LineString", "coordinates": [[LON0, LAT0, 1], [LON0, LAT0 + D]]}).encode()
    m = read_mission(bare, "line.geojson")
    assert [(pt.alt, pt.ref) for pt in m.points] == [(1.0, "amsl"), (None, "amsl")]
    assert any("RFC 7946" in n for n in m.notes)


# --- detection -----------------------------------------------------------------------------------


def test_detection_by_name_and_by_content() -> None:
    samples = {"qgc": _covpath_plan(), "ardupilot": _covpath_waypoints(),
               "wpml": _kmz({"wpmz/waylines.wpml": _waylines()}), "kml": _covpath_kml(),
               "gpx": _covpath_gpx(), "geojson": _covpath_geojson()}
    names = {"qgc": "a.PLAN", "ardupilot": "a.waypoints", "wpml": "a.kmz", "kml": "a.kml", "gpx": "a.gpx",
             "geojson": "a.geojson"}
    assert set(samples) == set(FORMATS)
    for fmt, data in samples.items():
        assert read_mission(data, names[fmt]).format == fmt
        assert read_mission(data).format == fmt
        assert read_mission(data, "upload.bin").format == fmt
        assert read_mission(data, format=fmt).format == fmt
        assert read_mission(bytearray(data)).format == fmt
    assert read_mission(_covpath_plan(), "a.json").format == "qgc"
    assert read_mission(_covpath_plan(), format="plan").format == "qgc"
    assert read_mission(_covpath_waypoints(), "a.txt", format="waypoints").format == "ardupilot"
    assert read_mission(b"\xef\xbb\xbf" + _covpath_plan()).format == "qgc"  # a BOM


# --- bad files -----------------------------------------------------------------------------------


def _items_with(bad: dict) -> bytes:
    return _plan([_simple(16, 3, [0, 0, 0, None, LAT0, LON0, 30.0]), bad,
                  _simple(16, 3, [0, 0, 0, None, LAT0 + D, LON0, 30.0])])


def test_bad_qgc_plans() -> None:
    _bad(b'{"fileType": "Plan", "mission": {', "file", "a.plan")  # bad JSON
    _bad(json.dumps({"fileType": "Mission", "mission": {"items": []}}).encode(), "fileType", "a.plan")
    _bad(json.dumps({"fileType": "Plan"}).encode(), "mission", "a.plan")
    _bad(json.dumps({"fileType": "Plan", "mission": {"items": {}}}).encode(), "mission.items", "a.plan")
    _bad(json.dumps([1, 2]).encode(), "file", "a.plan")
    missing = {"type": "SimpleItem", "command": 16, "frame": 3}
    _bad(_items_with(missing), "mission.items[1].params")
    _bad(_items_with(_simple(16, 3, [0, 0, 0, None, 91.0, LON0, 30])), "mission.items[1].params[4]")
    _bad(_items_with(_simple(16, 3, [0, 0, 0, None, LAT0, "east", 30])), "mission.items[1].params[5]")
    nan = _items_with(_simple(16, 3, [0, 0, 0, None, LAT0, LON0, math.nan], mode=None))
    assert b"NaN" in nan
    err = _bad(nan, "mission.items[1].params[6]")
    assert "finite" in err.reason
    _bad(_items_with(_simple(16, 1, [0, 0, 0, None, LAT0, LON0, 30])), "mission.items[1].frame")
    _bad(_items_with({"type": "SimpleItem", "command": "16", "frame": 3, "params": [0] * 7}),
         "mission.items[1].command")
    _bad(_items_with({"type": "Waypoint"}), "mission.items[1].type")
    _bad(_items_with(_simple(178, 2, [1, -5.0, -1, 0, 0, 0, 0])), "mission.items[1].params[1]")
    _bad(_plan([_simple(16, 3, [0, 0, 0, None, LAT0, LON0, 30.0])], home=[LAT0, 200.0, 0]),
         "mission.plannedHomePosition[1]")


def test_every_problem_of_a_file_is_reported_at_once() -> None:
    data = _plan([_simple(16, 3, [0, 0, 0, None, 95.0, LON0, 30.0]),
                  _simple(16, 3, [0, 0, 0, None, LAT0, -181.0, 30.0]),
                  {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0]}])
    err = _bad(data, "mission.items[0].params[4]")
    assert [f for f, _ in err.problems] == ["mission.items[0].params[4]", "mission.items[1].params[5]",
                                            "mission.items[2].params"]
    assert "2 more" in err.reason
    data = _wpl((0, 16, 0, 0, 0, 0, LAT0, LON0, H0), (3, 16, 0, 0, 0, 0, "x", LON0, 30), (3, 16, 0, 0, 0),
                (3, 16, 0, 0, 0, 0, LAT0, LON0, "inf"))
    err = _bad(data, "waypoints line 3")
    assert [f for f, _ in err.problems] == ["waypoints line 3", "waypoints line 4", "waypoints line 5"]
    assert "lat (column 9)" in err.problems[0][1] and "has 8 fields" in err.problems[1][1]
    assert "alt (column 11): must be finite" in err.problems[2][1]


def test_bad_waypoints_files() -> None:
    truncated = _covpath_waypoints().decode().splitlines()
    truncated[3] = truncated[3][:20]
    _bad("\n".join(truncated).encode(), "waypoints line 4", "a.waypoints")
    _bad(_covpath_waypoints().replace(b"QGC WPL 110", b"QGC WPL 100"), "waypoints line 1", "a.waypoints")
    _bad(b"hello\n0\t1\t0\t16", "waypoints line 1", "a.waypoints")
    _bad(b"QGC WPL 110\n", "waypoints", "a.waypoints")
    err = _bad(_wpl((0, 16, 0, 0, 0, 0, LAT0, LON0, H0), ("3.5", 16, 0, 0, 0, 0, LAT0, LON0, 30)),
               "waypoints line 3", "a.waypoints")
    assert "frame (column 3)" in err.reason
    _bad(_wpl((0, 16, 0, 0, 0, 0, LAT0, LON0, H0), (3, 16, 0, 0, 0, 0, LAT0, LON0, 30)), "waypoints",
         "a.waypoints")  # one point only


def test_bad_kmz_files() -> None:
    _bad(_kmz({"readme.txt": b"hello"}), "kmz", "a.kmz")  # a zip without kml
    _bad(b"PK\x03\x04" + b"\x00" * 100, "kmz", "a.kmz")  # a broken zip
    bomb = _kmz({"wpmz/waylines.wpml": b"\x00" * (MAX_INPUT_BYTES + 1)})
    assert len(bomb) < 100_000
    _bad(bomb, "wpmz/waylines.wpml", "a.kmz", InputTooLarge)
    _bad(_kmz({f"f{k}.txt": b"" for k in range(MAX_ZIP_MEMBERS + 1)}), "kmz", "a.kmz", InputTooLarge)
    no_height = _waylines(placemarks=_wl_placemark(0, LON0, LAT0, 40) + _wl_placemark(1, LON0, LAT0, None))
    _bad(_kmz({"wpmz/waylines.wpml": no_height}), "wpmz/waylines.wpml placemark 1: wpml:executeHeight")
    bad_coord = _waylines(placemarks=_wl_placemark(0, LON0, LAT0, 40) + _wl_placemark(1, LON0, 95.0, 41))
    _bad(_kmz({"wpmz/waylines.wpml": bad_coord}), "wpmz/waylines.wpml placemark 1: coordinates")
    _bad(_kmz({"wpmz/waylines.wpml": _waylines(mode="sea")}),
         "wpmz/waylines.wpml folder 0: wpml:executeHeightMode")
    _bad(_kmz({"wpmz/template.kml": _template(template_type="mapping2d").replace(b"<Placemark>", b"<X>")
               .replace(b"</Placemark>", b"</X>")}), "wpmz/template.kml: wpml:templateType")
    _bad(_kmz({"wpmz/waylines.wpml": b"<kml><Document>"}), "wpmz/waylines.wpml")  # truncated XML


ENTITY_BOMB = b"""<?xml version="1.0"?>
<!DOCTYPE kml [
 <!ENTITY a "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa">
 <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
 <!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
 <!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
]>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>&d;</name></Document></kml>"""


def test_bad_xml_files() -> None:
    _bad(ENTITY_BOMB, "kml", "bomb.kml")
    _bad(ENTITY_BOMB, "kml")  # detected by content, refused all the same
    xxe = _covpath_gpx().replace(b"<gpx ", b'<!DOCTYPE gpx SYSTEM "file:///etc/passwd"><gpx ', 1)
    _bad(xxe, "gpx", "a.gpx")
    _bad(_kmz({"doc.kml": ENTITY_BOMB}), "doc.kml", "a.kmz")
    _bad(b'<?xml version="1.0" encoding="UTF-7"?><kml/>', "kml", "a.kml")
    _bad(_covpath_kml()[:-40], "kml", "a.kml")  # truncated
    _bad(b"<gpx><rte></gpx>", "gpx", "a.gpx")
    _bad(_gpx("<metadata/>"), "gpx", "a.gpx")
    _bad(_covpath_kml(), "gpx", format="gpx")  # a KML said to be GPX
    _bad(b'<?xml version="1.0" encoding="UTF-8"?><kml>\xff\xfe</kml>', "kml", "a.kml")


def test_bad_kml_and_gpx_content() -> None:
    empty = "<Placemark><LineString><altitudeMode>absolute</altitudeMode><coordinates> </coordinates>" \
            "</LineString></Placemark>"
    _bad(_kml(empty), "placemark 0: coordinates", "a.kml")
    _bad(_kml(empty.replace("absolute", "floating")), "placemark 0: altitudeMode", "a.kml")
    line = f"<Placemark><LineString><altitudeMode>absolute</altitudeMode><coordinates>{LON0},{LAT0},10 " \
           f"{LON0},north,11 {LON0},{LAT0},12,13 {LON0},{LAT0}</coordinates></LineString></Placemark>"
    err = _bad(_kml(f"<Placemark><Point><coordinates>0,0</coordinates></Point></Placemark>{line}"),
               "placemark 1: coordinates", "a.kml")
    assert len(err.problems) == 3 and "position 1: lat" in err.problems[0][1]
    _bad(_kml(f"<Placemark><Point><coordinates>{LON0},{LAT0}</coordinates></Point></Placemark>"), "kml")
    _bad(_kml("<Placemark><Polygon/></Placemark>"), "kml")
    one = _gpx(f'<rte><rtept lat="{LAT0}" lon="{LON0}"><ele>70.5</ele></rtept></rte>')
    _bad(one, "gpx", "one.gpx")  # one point only
    _bad(_gpx(f'<trk><trkseg><trkpt lat="{LAT0}" lon="{LON0}"/><trkpt lat="{LAT0}" lon="{LON0}"><ele>high'
              "</ele></trkpt></trkseg></trk>"), "trkpt[1].ele", "a.gpx")
    _bad(_gpx(f'<rte><rtept lat="{LAT0}" lon="190"/><rtept lat="{LAT0}" lon="{LON0}"/></rte>'),
         "rtept[0].lon", "a.gpx")
    _bad(_gpx(f'<rte><rtept lon="{LON0}"/><rtept lat="{LAT0}" lon="{LON0}"/></rte>'), "rtept[0].lat")


def test_bad_geojson_files() -> None:
    polygon = _feature("Polygon", [[[LON0, LAT0], [LON0 + D, LAT0], [LON0, LAT0 + D], [LON0, LAT0]]])
    _bad(json.dumps(polygon).encode(), "geometry.type", "a.geojson")
    _bad(_fc(polygon), "features[0].geometry.type", "a.geojson")
    _bad(json.dumps({"type": "Polygon", "coordinates": []}).encode(), "type", "a.geojson")
    line = _feature("LineString", [[LON0, LAT0, 1], [LON0 + D, LAT0, 2]])
    _bad(_fc(line, line), "features", "a.geojson")
    _bad(_fc(), "features", "a.geojson")
    _bad(json.dumps(_feature("LineString", [])).encode(), "geometry.coordinates", "a.geojson")
    _bad(json.dumps(_feature("LineString", [[LON0, LAT0, 1]])).encode(), "geometry.coordinates",
         "a.geojson")  # one point only
    _bad(json.dumps(_feature("LineString", [[LON0, LAT0], [LON0, 99], [LON0]])).encode(),
         "geometry.coordinates[1]", "a.geojson")
    _bad(json.dumps(_feature("LineString", [[LON0, LAT0, 1], [LON0, LAT0, 2]], vertical_reference="moon"))
         .encode(), "properties.vertical_reference", "a.geojson")
    local = _feature("LineString", [[10.0, 20.0, 1], [30.0, 40.0, 2]],
                     coordinate_system="local map grid x, y (no CRS)")
    _bad(json.dumps(local).encode(), "properties.coordinate_system", "a.geojson")
    _bad(json.dumps({**line, "crs": {"type": "name", "properties": {"name": "EPSG:31370"}}}).encode(), "crs",
         "a.geojson")
    _bad(json.dumps({"type": "Feature", "geometry": None, "properties": {}}).encode(), "geometry",
         "a.geojson")


def test_bad_files_of_any_format() -> None:
    _bad(b"", "file")
    _bad(b"\x00\x01\x02\xffgarbage\x89", "format")  # binary garbage
    _bad(bytes(range(256)) * 4, "format", "upload.bin")
    _bad(_covpath_plan(), "format", format="shapefile")  # unknown format
    _bad(b'{"hello": "world"}', "format")  # JSON, neither plan nor GeoJSON
    _bad(b"<svg/>", "format")
    _bad(b"\xff\xfe\xfa" + _covpath_plan(), "file", "a.plan")  # not UTF-8
    _bad(b"[" * 100_000 + b"]" * 100_000, "file", "deep.geojson")  # nested too deeply
    _bad(b"{" + b" " * MAX_INPUT_BYTES + b"}", "file", "big.plan", InputTooLarge)
    too_many = json.dumps({"type": "LineString", "coordinates": [[0, 0]] * (MAX_POINTS + 1)}).encode()
    _bad(too_many, "coordinates", "big.geojson", InputTooLarge)
    with pytest.raises(InvalidInput) as info:
        read_mission("QGC WPL 110\n", "a.waypoints")  # type: ignore[arg-type]
    assert info.value.field == "file"


def test_no_raw_exception_escapes_from_truncated_or_corrupted_files() -> None:
    samples = [(_covpath_plan(), "a.plan"), (_covpath_waypoints(), "a.waypoints"),
               (_kmz({"wpmz/waylines.wpml": _waylines()}), "a.kmz"), (_waylines(), "w.wpml"),
               (_template(), "template.kml"), (_covpath_kml(), "a.kml"), (_covpath_gpx(), "a.gpx"),
               (_covpath_geojson(), "a.geojson")]
    for data, name in samples:
        step = max(1, len(data) // 40)
        cases = [data[:cut] for cut in range(0, len(data), step)]
        cases += [data[:cut] + b"\xff\x00<{[" + data[cut + 5:] for cut in range(0, len(data), step * 3)]
        for case in cases:
            for filename in (name, None):
                with contextlib.suppress(InvalidInput):  # any other exception fails the test
                    read_mission(case, filename)
