"""Tests of covpath.formats: every output format read back by its own parser (pymavlink, gpxpy, fastkml,
ElementTree for DJI WPML, csv) or checked against the file format's documented structure."""

from __future__ import annotations

import csv
import io
import json
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from covpath import formats, geoid
from covpath.coverage import CoverageMap
from covpath.formats import qgc, wpml
from covpath.path import PlannedPath
from covpath.planning import plan
from covpath.request import PlanRequest


@pytest.fixture(scope="module")
def planned(small_map: CoverageMap) -> PlannedPath:
    """An ``och`` path (many altitude changes) across the small map, landing at the goal."""
    a = small_map.area
    x0, y0 = small_map.city.grid_to_xy(a.col0 + 3, a.row1 - 4)
    x1, y1 = small_map.city.grid_to_xy(a.col1 - 4, a.row0 + 3)
    req = PlanRequest(band="nr3500", planner="och", start={"x": float(x0), "y": float(y0), "agl": 30},
                      goal={"x": float(x1), "y": float(y1)}, mission={"speed_mps": 12, "end": "land"})
    return plan(small_map, req)


def replan(p: PlannedPath, cmap: CoverageMap, **mission) -> PlannedPath:  # noqa: ANN003
    return plan(cmap, p.request.model_copy(update={"mission": p.request.mission.model_copy(update=mission)}))


def test_registry_offers_every_format() -> None:
    assert list(formats.FORMATS) == ["geojson", "plan", "waypoints", "wpml", "kml", "gpx", "csv", "intent"]
    assert formats.by_extension("m.kmz").name == "wpml"


# a structural schema of QGroundControl's plan file (docs: "Plan File Format", mission version 2)
ITEM_KEYS = {"autoContinue", "command", "doJumpId", "frame", "params", "type"}


def test_qgc_plan(planned: PlannedPath) -> None:
    q = json.loads(formats.render(planned, "plan"))
    assert q["fileType"] == "Plan" and q["version"] == 1 and q["groundStation"] == "QGroundControl"
    m = q["mission"]
    assert m["version"] == 2 and m["cruiseSpeed"] == 12 and len(m["plannedHomePosition"]) == 3
    assert m["hoverSpeed"] == m["cruiseSpeed"] and m["firmwareType"] == qgc.FIRMWARE_PX4
    assert m["vehicleType"] == 2
    items = m["items"]
    assert all(set(it) >= ITEM_KEYS and len(it["params"]) == 7 and it["type"] == "SimpleItem" for it in items)
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    cmds = [it["command"] for it in items]
    nodes = planned.mission_nodes()
    assert cmds == [22, 178] + [16] * (len(nodes) - 1) + [21]  # take-off, speed, waypoints, land
    assert items[1]["params"][:2] == [1, 12] and items[1]["frame"] == 2
    home = m["plannedHomePosition"]
    assert home[2] == pytest.approx(planned.amsl[0] - planned.agl[0], abs=0.01)
    assert items[0]["params"][6] == pytest.approx(planned.amsl[0] - home[2], abs=0.02)
    for it, k in zip(items[2:-1], nodes[1:], strict=True):
        assert it["frame"] == 3 and it["params"][3] is None  # yaw unset
        assert it["params"][4] == pytest.approx(planned.lat[k])
        assert it["params"][5] == pytest.approx(planned.lon[k])
        assert it["Altitude"] == pytest.approx(planned.amsl[k] - home[2], abs=0.02) == it["params"][6]
    amsl = qgc.mission(planned, altitude="amsl")["mission"]["items"]
    assert all(it["frame"] in (0, 2) for it in amsl)
    assert amsl[2]["Altitude"] == pytest.approx(planned.amsl[nodes[1]], abs=0.01)


def test_ardupilot_waypoints_load_in_pymavlink(planned: PlannedPath, small_map: CoverageMap,
                                               tmp_path) -> None:  # noqa: ANN001
    from pymavlink import mavwp

    for end, last in (("land", 21), ("rtl", 20), ("hover", 16)):
        p = replan(planned, small_map, end=end)
        f = tmp_path / f"m-{end}.waypoints"
        f.write_bytes(formats.render(p, "waypoints"))
        assert f.read_text().startswith("QGC WPL 110\n")
        wp = mavwp.MAVWPLoader()
        n = wp.load(str(f))
        nodes = p.mission_nodes()
        assert n == wp.count() == 1 + 2 + (len(nodes) - 1) + (end != "hover")
        home = wp.wp(0)
        assert home.frame == 0 and home.z == pytest.approx(p.home_ground_amsl, abs=0.01)
        assert [wp.wp(i).command for i in (1, 2)] == [22, 178] and wp.wp(2).param2 == 12
        assert wp.wp(n - 1).command == last
        w3 = wp.wp(3)
        assert w3.x == pytest.approx(p.lat[nodes[1]], abs=1e-7)
        assert w3.y == pytest.approx(p.lon[nodes[1]], abs=1e-7)
        assert w3.frame == 3 and w3.z == pytest.approx(p.amsl[nodes[1]] - p.home_ground_amsl, abs=0.01)


def test_dji_wpml_kmz(planned: PlannedPath) -> None:
    z = zipfile.ZipFile(io.BytesIO(formats.render(planned, "wpml")))
    assert sorted(z.namelist()) == ["wpmz/template.kml", "wpmz/waylines.wpml"]
    ns = {"k": wpml.KML_NS, "wpml": wpml.WPML_NS}
    nodes = planned.mission_nodes()
    rel = planned.amsl[nodes] - planned.home_ground_amsl
    for name, height in (("wpmz/template.kml", "wpml:height"), ("wpmz/waylines.wpml", "wpml:executeHeight")):
        root = ET.fromstring(z.read(name))
        assert root.tag == f"{{{wpml.KML_NS}}}kml"
        mc = root.find("k:Document/wpml:missionConfig", ns)
        for tag, want in (("flyToWaylineMode", "safely"), ("finishAction", "autoLand"),
                          ("executeRCLostAction", "goBack"), ("globalTransitionalSpeed", "12")):
            assert mc.find(f"wpml:{tag}", ns).text == want, tag
        assert mc.find("wpml:droneInfo/wpml:droneEnumValue", ns).text == "67"
        assert mc.find("wpml:payloadInfo/wpml:payloadEnumValue", ns).text == "52"
        rth = float(mc.find("wpml:globalRTHHeight", ns).text)  # clears the highest surface near the route
        assert rth >= planned.surface_max_amsl - planned.home_ground_amsl + wpml.RTH_MARGIN_M - 1e-6
        assert 20 <= rth <= 1500 and planned.surface_max_amsl >= float(np.max(planned.amsl - planned.agl))
        folder = root.find("k:Document/k:Folder", ns)
        pms = folder.findall("k:Placemark", ns)
        assert [int(p.find("wpml:index", ns).text) for p in pms] == list(range(len(nodes)))
        for p, k, h in zip(pms, nodes, rel, strict=True):
            lon, lat = map(float, p.find("k:Point/k:coordinates", ns).text.split(","))
            assert lon == pytest.approx(planned.lon[k], abs=1e-7)
            assert lat == pytest.approx(planned.lat[k], abs=1e-7)
            assert float(p.find(height, ns).text) == pytest.approx(h, abs=0.01)
            if name.endswith("kml"):  # the template's waypoints also give their ellipsoidal height
                e = float(p.find("wpml:ellipsoidHeight", ns).text)
                assert e == pytest.approx(planned.amsl[k] + geoid.undulation(planned.lon[k], planned.lat[k]),
                                          abs=0.01)
            else:
                assert p.find("wpml:waypointHeadingParam/wpml:waypointHeadingPathMode", ns).text == \
                    "followBadArc"
        mode = ("wpml:waylineCoordinateSysParam/wpml:heightMode" if name.endswith("kml")
                else "wpml:executeHeightMode")
        assert folder.find(mode, ns).text == "relativeToStartPoint"


def test_wpml_speeds_stay_within_the_spec(planned: PlannedPath, small_map: CoverageMap) -> None:
    fast = replan(planned, small_map, speed_mps=22.0)
    text = zipfile.ZipFile(io.BytesIO(formats.render(fast, "wpml"))).read("wpmz/waylines.wpml").decode()
    assert "covpath: the mission's 22 m/s is outside WPML's 1-15 m/s; flown at 15 m/s" in text
    root = ET.fromstring(text)
    ns = {"k": wpml.KML_NS, "wpml": wpml.WPML_NS}
    speeds = [float(e.text) for tag in ("autoFlightSpeed", "waypointSpeed", "globalTransitionalSpeed")
              for e in root.iter(f"{{{wpml.WPML_NS}}}{tag}")]
    assert speeds and max(speeds) == 15.0 and root.find("k:Document", ns) is not None


def colour(folder, placemark) -> str:  # noqa: ANN001 - fastkml objects
    """The line colour of a placemark, through its shared style."""
    styles = {st.id: st.styles[0].color for st in folder.styles}
    return styles[placemark.style_url.url.lstrip("#")]


def test_kml_coloured_by_sinr_with_outage_legs(planned: PlannedPath, small_map: CoverageMap) -> None:
    from fastkml import kml as fk

    doc = fk.KML.from_string(formats.render(planned, "kml"))
    d = next(iter(doc.features))
    path_f, wps = list(d.features)
    lines = list(path_f.features)
    # runs of one 5 dB class (or outage) join end to start and cover every node in order
    coords = [np.array(ls.geometry.coords) for ls in lines]
    joined = np.concatenate([coords[0]] + [c[1:] for c in coords[1:]])
    assert np.allclose(joined[:, 0], planned.lon) and np.allclose(joined[:, 2], planned.amsl)
    i = 0
    for ls, c in zip(lines, coords, strict=True):
        s = planned.sinr_db[i : i + len(c) - 1]
        if ls.name == "outage":
            assert (s <= -6).all() and colour(path_f, ls) == "ff1414dc"
        else:
            lo = float(ls.name.split()[1])
            assert ((s >= lo) & (s < lo + 5) & (s > -6)).all(), ls.name
        i += len(c) - 1
    points = list(wps.features)
    assert len(points) == len(planned.mission_nodes())
    data = {e.name: e.value for e in points[1].extended_data.elements}
    k = int(data["node"])
    assert k == planned.mission_nodes()[1]
    assert float(data["sinr_db"]) == pytest.approx(planned.sinr_db[k], abs=0.01)
    assert data["serving_cell"] == planned.serving_cell[k]
    assert "vertical datum" in d.description or "above mean sea level" in d.description
    # a path with outage has legs named so (and red, as checked above)
    low = plan(small_map, planned.request.model_copy(update={"band": "mmw28", "planner": "straight",
                                                              "start": planned.request.start.model_copy(
                                                                  update={"agl": 10})}))
    assert (low.sinr_db <= -6).any()  # mmw28 at 10 m: 11 nodes in outage
    doc = fk.KML.from_string(formats.render(low, "kml"))
    folder = next(iter(next(iter(doc.features)).features))
    red = [ls for ls in folder.features if ls.name == "outage"]
    assert red and all(colour(folder, ls) == "ff1414dc" for ls in red)


def test_gpx_route(planned: PlannedPath) -> None:
    import gpxpy

    g = gpxpy.parse(formats.render(planned, "gpx").decode())
    (rte,) = g.routes
    nodes = planned.mission_nodes()
    assert len(rte.points) == len(nodes)
    for p, k in zip(rte.points, nodes, strict=True):
        assert p.latitude == pytest.approx(planned.lat[k], abs=1e-7)
        assert p.elevation == pytest.approx(planned.amsl[k], abs=0.01)
    assert [w.name for w in g.waypoints] == ["start", "goal"]
    assert "elevations:" in g.description and "mean SINR" in g.description


def test_csv_of_every_node(planned: PlannedPath) -> None:
    text = formats.render(planned, "csv").decode()
    head, body = text.split("\n", 1)
    assert head.startswith("# covpath och path") and "alt_amsl_m:" in head
    rows = list(csv.DictReader(io.StringIO(body)))
    assert len(rows) == planned.n_nodes
    assert sum(int(r["waypoint"]) for r in rows) == len(planned.mission_nodes())
    assert float(rows[-1]["alt_amsl_m"]) == pytest.approx(planned.amsl[-1], abs=0.01)
    d = [float(r["distance_m"]) for r in rows]
    assert d == sorted(d) and d[-1] == pytest.approx(planned.metrics["length_m"], rel=0.05)
    assert all(int(r["outage"]) == (float(r["sinr_db"]) <= -6) for r in rows)
    assert not math.isnan(float(rows[0]["lon"]))


def test_operational_intent_contains_the_flight(planned: PlannedPath, small_map: CoverageMap,
                                                with_geoid: str) -> None:
    """The intent parses as InterUSS's ASTM F3548-21 OperationalIntentDetails, and every planned node at its
    time (and the take-off and landing) lies inside some volume, horizontally, vertically and in time."""
    from datetime import UTC, datetime, timedelta

    from implicitdict import ImplicitDict
    from shapely.geometry import Point, Polygon
    from uas_standards.astm.f3548.v21.api import OperationalIntentDetails

    from covpath import geoid
    from covpath.crs import to_lonlat
    from covpath.formats import intent

    dep = datetime(2026, 12, 17, 9, 30, tzinfo=UTC)
    p = replan(planned, small_map, departure=dep, volume_s=15.0, lateral_buffer_m=8.0, vertical_buffer_m=5.0)
    doc = json.loads(formats.render(p, "intent"))
    parsed = ImplicitDict.parse(doc, OperationalIntentDetails)
    assert len(parsed.volumes) >= 3 and parsed.off_nominal_volumes == []
    vols = []
    for v in parsed.volumes:
        assert v.volume.altitude_lower.reference == "W84" and v.volume.altitude_upper.units == "M"
        assert v.volume.outline_circle is None and len(v.volume.outline_polygon.vertices) >= 3
        ring = [(q.lng, q.lat) for q in v.volume.outline_polygon.vertices]
        assert ring[0] != ring[-1]  # F3548: the last vertex does not repeat the first
        vols.append((Polygon(ring), v.volume.altitude_lower.value, v.volume.altitude_upper.value,
                     v.time_start.value.datetime, v.time_end.value.datetime))
    assert vols[0][3] == dep - timedelta(seconds=30)  # the time buffer before take-off
    # every node of the planned path, at the time the mission reaches it (interpolated along the legs)
    x, y, h, t, node = intent.timeline(p)
    k = node >= 0
    px, py = p.x, p.y
    lon, lat = p.lon, p.lat
    hh = geoid.ellipsoidal(lon, lat, p.amsl)
    steps = np.sqrt(np.diff(px) ** 2 + np.diff(py) ** 2 + np.diff(p.amsl) ** 2)
    d = np.concatenate([[0.0], np.cumsum(steps)])
    dn = d[node[k]]
    tn = np.interp(d, dn, t[k])  # straight legs at constant speed: time is linear in distance
    samples = [(lon[i], lat[i], hh[i], tn[i]) for i in range(p.n_nodes)]
    flon, flat = to_lonlat(31370, x[[0, -1]], y[[0, -1]])
    samples += [(flon[0], flat[0], h[0], t[0]), (flon[1], flat[1], h[-1], t[-1])]  # take-off, touch-down
    for a, b, z, s in samples:
        when = dep + timedelta(seconds=float(s))
        assert any(poly.contains(Point(a, b)) and lo <= z <= hi and t0 <= when <= t1
                   for poly, lo, hi, t0, t1 in vols), (a, b, z, when)
    assert p.request.mission.end == "land" and node[-1] == -1


def test_operational_intent_needs_a_departure_and_the_geoid(planned: PlannedPath, small_map: CoverageMap,
                                                            without_geoid: None) -> None:
    from datetime import UTC, datetime

    from covpath.errors import InvalidInput, Unavailable

    with pytest.raises(InvalidInput) as e:
        formats.render(planned, "intent")
    assert e.value.field == "mission.departure"
    p = replan(planned, small_map, departure=datetime(2026, 12, 17, tzinfo=UTC))
    with pytest.raises(Unavailable) as e:  # the server's lack (501, not cached for long), not the client's
        formats.render(p, "intent")
    assert e.value.field == "format" and "EGM96" in str(e.value)


def test_an_intent_needs_a_landing_and_volumes_stay_short(planned: PlannedPath, small_map: CoverageMap,
                                                          with_geoid: str) -> None:
    from datetime import UTC, datetime

    from covpath.errors import InvalidInput

    dep = datetime(2026, 12, 17, tzinfo=UTC)
    with pytest.raises(InvalidInput) as e:
        formats.render(replan(planned, small_map, departure=dep, end="rtl"), "intent")
    assert e.value.field == "mission.end"
    short = replan(planned, small_map, departure=dep, volume_s=4.0, time_buffer_s=0.0)
    doc = json.loads(formats.render(short, "intent"))

    def when(t: dict) -> datetime:
        return datetime.fromisoformat(t["value"].replace("Z", "+00:00"))

    spans = [when(v["time_end"]) - when(v["time_start"]) for v in doc["volumes"]]
    assert max(s.total_seconds() for s in spans) <= 4.0 + 1e-3


@pytest.mark.parametrize("vehicle", ["px4-multirotor", "ardupilot-copter", "dji"])
def test_every_moment_of_the_flight_is_inside_its_intent(planned: PlannedPath, small_map: CoverageMap,
                                                         with_geoid: str, vehicle: str) -> None:
    """The flight as each vehicle profile flies it (take-off, accelerations, stops or turns, landing),
    sampled every metre and half second, lies inside one of its volumes at every sample's time, with no
    time buffer at all (the windows rounded outwards to the millisecond)."""
    from datetime import UTC, datetime, timedelta

    from shapely.geometry import Point, Polygon

    from covpath.crs import to_lonlat
    from covpath.formats import intent

    dep = datetime(2026, 12, 17, 9, 30, 0, 123456, tzinfo=UTC)
    p = replan(planned, small_map, departure=dep, volume_s=10.0, lateral_buffer_m=2.0, vertical_buffer_m=0.5,
               time_buffer_s=0.0, vehicle=vehicle)
    doc = json.loads(formats.render(p, "intent"))

    def when(v: dict) -> datetime:
        return datetime.fromisoformat(v["value"].replace("Z", "+00:00"))

    vols = [(Polygon([(q["lng"], q["lat"]) for q in v["volume"]["outline_polygon"]["vertices"]]),
             v["volume"]["altitude_lower"]["value"], v["volume"]["altitude_upper"]["value"],
             when(v["time_start"]), when(v["time_end"])) for v in doc["volumes"]]
    x, y, h, t, node = intent.timeline(p)
    lon, lat = to_lonlat(31370, x, y)
    assert node[0] == -1 and node[-1] == -1 and (node >= 0).sum() == len(p.mission_nodes())
    for a, b, z, s in zip(lon, lat, h, t, strict=True):
        at = dep + timedelta(seconds=float(s))
        assert any(poly.contains(Point(a, b)) and lo <= z <= hi and t0 <= at <= t1
                   for poly, lo, hi, t0, t1 in vols), (a, b, z, at)
    assert vols[-1][4] >= dep + timedelta(seconds=float(t[-1]))  # the landing, not 1 ms outside
