"""Airspace over HTTP: upload geozones, plan around them, check a mission planned elsewhere; bad files are
422 naming the field (a real Redis, Celery worker and uvicorn)."""

from __future__ import annotations

import json

import httpx
import numpy as np
import shapely
from e2e_support import pair
from shapely.geometry import Polygon

from covpath.crs import to_lonlat


def _zone_fc(info: dict, half: float = 25.0) -> tuple[dict, Polygon]:
    """A GeoJSON zone (lon/lat) on the middle of the diagonal ``pair`` plans along, and its map polygon."""
    start, goal = pair(info)
    cx, cy = (start["x"] + goal["x"]) / 2, (start["y"] + goal["y"]) / 2
    xs = np.array([cx - half, cx + half, cx + half, cx - half, cx - half])
    ys = np.array([cy - half, cy - half, cy + half, cy + half, cy - half])
    lon, lat = to_lonlat(31370, xs, ys)
    ring = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
    fc = {"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"id": "hospital", "name": "St Luke", "restriction": "PROHIBITED",
                                          "lower_m": 0, "upper_m": 150, "reference": "AGL"},
        "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    return fc, Polygon(zip(xs, ys, strict=True))


def test_zones_upload_plan_around_and_check(client: httpx.Client, built: dict) -> None:
    fc, square = _zone_fc(built)
    r = client.post("/v1/zones", content=json.dumps(fc), headers={"Content-Type": "application/geo+json"})
    assert r.status_code == 201, r.text
    zid = r.json()["id"]
    assert r.json()["geojson"]["features"][0]["id"] == "hospital"
    again = client.post("/v1/zones", content=json.dumps(fc), headers={"Content-Type": "application/json"})
    assert again.status_code == 200 and again.json()["id"] == zid
    assert zid in [z["id"] for z in client.get("/v1/zones").json()["zone_sets"]]
    start, goal = pair(built)
    for planner in ("caastar", "caa3d"):
        body = {"map": built["map_id"], "band": "lte1800", "planner": planner, "start": start, "goal": goal,
                "zones": [zid]}
        r = client.post("/v1/paths", json=body)
        assert r.status_code == 200, r.text
        props = r.json()["properties"]
        air = props["metrics"]["airspace"]
        assert air["violations"] == 0 and air["zones"] == [f"{zid}/hospital"] and air["route"]
        ll = np.array(r.json()["geometry"]["coordinates"])
        from covpath.crs import from_lonlat

        x, y = from_lonlat(31370, ll[:, 0], ll[:, 1])
        assert not shapely.contains_xy(square.buffer(9.9), x, y).any()  # outside the zone and its buffer
        plain = client.post("/v1/paths", json={**body, "zones": []})
        px = np.array(plain.json()["geometry"]["coordinates"])
        x, y = from_lonlat(31370, px[:, 0], px[:, 1])
        assert shapely.contains_xy(square, x, y).any()  # without the zone the path crosses it
    # an unknown zone set is 404 naming the field
    r = client.post("/v1/paths", json={**body, "zones": ["0123456789abcdef"]})
    assert r.status_code == 404 and r.json()["field"] == "zones[0]"
    # a mission planned elsewhere, straight across the zone: a GeoJSON LineString 40 m above home
    lon, lat = to_lonlat(31370, np.array([start["x"], goal["x"]]), np.array([start["y"], goal["y"]]))
    line = {"type": "Feature", "properties": {"altitude_reference": "home"},
            "geometry": {"type": "LineString", "coordinates": [[float(lon[0]), float(lat[0]), 40.0],
                                                               [float(lon[1]), float(lat[1]), 40.0]]}}
    files = {"file": ("m.geojson", json.dumps(line).encode(), "application/geo+json")}
    r = client.post("/v1/routes/check", files=files,
                    data={"map": built["map_id"], "band": "lte1800", "zones": zid})
    assert r.status_code == 200, r.text
    out = r.json()
    geo = [v for v in out["violations"] if v["kind"] == "geozone"]
    assert geo and geo[0]["zone"] == "hospital" and 40 < geo[0]["length_m"] < 80
    assert out["metrics"]["length_m"] > 100 and "outage_spans" in out["metrics"]
    assert out["track"]["type"] == "FeatureCollection"
    # the same mission repaired: the span across the zone re-planned, the file back as GeoJSON
    files = {"file": ("m.geojson", json.dumps(line).encode(), "application/geo+json")}
    r = client.post("/v1/routes/repair", files=files,
                    data={"map": built["map_id"], "band": "lte1800", "zones": zid, "planner": "caa3d"})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert rep["before"]["violations"]["geozone"] >= 1 and rep["after"]["violations"]["geozone"] == 0
    assert rep["mission"]["format"] == "geojson" and 0 < rep["changed_share"] < 1
    r = client.post("/v1/routes/repair", files=files, data={"map": built["map_id"], "band": "lte1800",
                                                            "planner": "nope"})
    assert r.status_code == 422 and r.json()["field"] == "planner"


def test_bad_zone_and_mission_files_are_422_naming_the_field(client: httpx.Client, built: dict) -> None:
    bad = [b"not json", b"{}", json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"upper_m": "high"},
         "geometry": {"type": "Polygon",
                      "coordinates": [[[3.7, 51.0], [3.71, 51.0], [3.7, 51.01], [3.7, 51.0]]]}}]}).encode()]
    for body in bad:
        r = client.post("/v1/zones", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, (body, r.text)
        assert r.json()["field"] and r.headers["content-type"] == "application/problem+json"
    for name, data in (("m.plan", b'{"fileType": "Plan"}'), ("m.waypoints", b"QGC WPL 110\n0\t1"),
                       ("m.kmz", b"PK\x03\x04garbage"), ("m.gpx", b"<gpx><trk></trk></gpx>")):
        r = client.post("/v1/routes/check", files={"file": (name, data)},
                        data={"map": built["map_id"], "band": "lte1800"})
        assert r.status_code == 422, (name, r.text)
        assert r.json()["field"] == "file" or r.json()["field"].startswith("file."), r.text  # the form field
