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

from covpath import formats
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
    assert list(formats.FORMATS) == ["geojson", "plan", "waypoints", "wpml", "kml", "gpx", "csv"]
    assert formats.by_extension("m.kmz").name == "wpml"


# a structural schema of QGroundControl's plan file (docs: "Plan File Format", mission version 2)
ITEM_KEYS = {"autoContinue", "command", "doJumpId", "frame", "params", "type"}


def test_qgc_plan(planned: PlannedPath) -> None:
    q = json.loads(formats.render(planned, "plan"))
    assert q["fileType"] == "Plan" and q["version"] == 1 and q["groundStation"] == "QGroundControl"
    m = q["mission"]
    assert m["version"] == 2 and m["cruiseSpeed"] == 12 and len(m["plannedHomePosition"]) == 3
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
        folder = root.find("k:Document/k:Folder", ns)
        pms = folder.findall("k:Placemark", ns)
        assert [int(p.find("wpml:index", ns).text) for p in pms] == list(range(len(nodes)))
        for p, k, h in zip(pms, nodes, rel, strict=True):
            lon, lat = map(float, p.find("k:Point/k:coordinates", ns).text.split(","))
            assert lon == pytest.approx(planned.lon[k], abs=1e-7)
            assert lat == pytest.approx(planned.lat[k], abs=1e-7)
            assert float(p.find(height, ns).text) == pytest.approx(h, abs=0.01)
        mode = ("wpml:waylineCoordinateSysParam/wpml:heightMode" if name.endswith("kml")
                else "wpml:executeHeightMode")
        assert folder.find(mode, ns).text == "relativeToStartPoint"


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
