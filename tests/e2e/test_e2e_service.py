"""The service end to end over HTTP: uvicorn, a real Redis server and a real Celery worker process.

Build a small map, plan with every planner, repeat (cache hit, no worker round trip, no zarr), batch,
formats, point query, slice PNG and GeoTIFF, profile, web map tiles, job status and progress, dismissal.
"""

from __future__ import annotations

import io
import json
import time
import xml.etree.ElementTree as ET

import httpx
import numpy as np
import pytest
from e2e_support import MAP_REQUEST, pair, redis_client, wait_job

from covpath.formats import geojson
from covpath.planning import plan
from covpath.request import PlanRequest
from services import keys

PLANNERS = ["straight", "agl22", "och", "caastar", "caastar_safe", "caa3d"]


def stats(stack) -> dict[str, int]:  # noqa: ANN001
    return {k.decode(): int(v) for k, v in redis_client(stack).hgetall(keys.STATS).items()}


def test_build_reports_progress_and_repeat_is_200(client: httpx.Client, built: dict) -> None:
    seen = built["_progress_seen"]
    assert seen[-1] == 100 and seen == sorted(seen), seen
    assert {b["id"] for b in built["bands"]} == {"lte1800", "mmw28"}
    assert built["state"] == "complete" and len(built["bounds"]["bbox"]) == 4
    assert built["bounds"]["bbox_lonlat"][0] == pytest.approx(3.71, abs=0.01)
    assert built["grid"]["shape"] == [built["grid"]["nz"], 200, 200]
    for band in ("lte1800", "mmw28"):
        rows = built["height_summary"][band]
        at30 = next(r for r in rows if r["agl"] == 30)
        assert np.isfinite(at30["mean_sinr_db"]) and 0 <= at30["outage_share"] <= 1
    r = client.post("/v1/maps", json=MAP_REQUEST)
    assert r.status_code == 200 and r.json()["map_id"] == built["map_id"]
    listed = client.get("/v1/maps").json()["maps"]
    assert built["map_id"] in [m["map_id"] for m in listed]
    job = client.get("/v1/jobs").json()["jobs"]
    done = [j for j in job if j.get("mapID") == built["map_id"] and j["processID"] == "build-map"]
    assert done and done[0]["status"] == "successful" and done[0]["finished"] >= done[0]["started"]
    assert done[0]["tiles"] == {"total": 49, "done": 49}


@pytest.mark.parametrize("planner", PLANNERS)
def test_every_planner_and_cache_hit(client: httpx.Client, built: dict, stack, planner: str) -> None:
    start, goal = pair(built, 0.12)
    body = {"map": built["map_id"], "band": "lte1800", "planner": planner,
            "start": {**start, "agl": 30}, "goal": goal}
    r = client.post("/v1/paths", json=body)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/geo+json")
    f = r.json()
    assert f["type"] == "Feature" and f["geometry"]["type"] == "LineString"
    coords = f["geometry"]["coordinates"]
    p = f["properties"]
    assert len(coords[0]) == 3 and len(coords) == len(p["agl"]) == len(p["amsl"]) == len(p["sinr_db"])
    # heights above the WGS 84 ellipsoid: the EGM96 grid ships with covpath
    assert p["vertical_reference"] == "WGS 84 ellipsoid" and "agl" in p["vertical_reference_note"]
    lift = coords[0][2] - p["amsl"][0]  # the EGM96 undulation at Ghent, ~45.5 m
    assert 40 < lift < 50
    assert p["planner"] == planner and p["agl"][0] == pytest.approx(30, abs=0.6)
    assert {"mean_sinr_db", "outage_probability", "length_m", "handovers"} <= set(p["metrics"])
    before = stats(stack)
    r2 = client.post("/v1/paths", json=body)
    assert r2.status_code == 200 and r2.headers["x-covpath-cache"] == "hit"
    assert r2.content == r.content
    assert stats(stack).get("plans") == before.get("plans")  # no worker round trip


def test_repeat_plan_on_hot_map_touches_no_zarr(client: httpx.Client, built: dict, stack) -> None:
    start, goal = pair(built, 0.2)
    base = {"map": built["map_id"], "band": "lte1800", "planner": "caastar", "start": start, "goal": goal}
    assert client.post("/v1/paths", json=base).status_code == 200
    before = stats(stack)
    other = {**base, "start": goal, "goal": start}  # a new path along the same columns (the same chunks)
    r = client.post("/v1/paths", json=other)
    assert r.status_code == 200 and r.headers["x-covpath-cache"] == "miss"
    after = stats(stack)
    assert after["plans"] == before["plans"] + 1
    assert before.get("chunk_loads", 0) > 0, "the first plan decoded the chunks along its line"
    assert after["map_loads"] == before["map_loads"] and after.get("chunk_loads") == before.get("chunk_loads")


def test_path_matches_the_core(client: httpx.Client, built: dict, store_of, stack,  # noqa: ANN001
                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COVPATH_GEOID_DIR", raising=False)  # the grid the services use: the packaged one
    start, goal = pair(built, 0.15)
    body = {"map": built["map_id"], "band": "mmw28", "planner": "och", "start": start, "goal": goal}
    f = client.post("/v1/paths", json=body).json()
    req = PlanRequest.model_validate({k: v for k, v in body.items() if k != "map"})
    path = plan(store_of.open_map(built["map_id"]), req)
    assert f["properties"]["metrics"] == json.loads(json.dumps(path.metrics))
    assert f["geometry"]["coordinates"] == geojson.feature(path)["geometry"]["coordinates"]


def test_every_format_on_demand(client: httpx.Client, built: dict, stack) -> None:
    """A path is cached with its GeoJSON; another format is rendered when first asked for (a worker
    plans the cached request again) and then answered from the cache."""
    from covpath.formats import FORMATS

    start, goal = pair(built, 0.12)
    body = {"map": built["map_id"], "band": "lte1800", "planner": "caastar", "start": start, "goal": goal}
    r = client.post("/v1/paths", json=body)
    assert r.status_code == 200
    ck = r.headers["x-covpath-path"]
    cached = sorted(k.decode() for k in redis_client(stack).hkeys(keys.path(ck)))
    assert cached == ["geojson", "map", "request"]
    for name, f in FORMATS.items():
        r = client.post(f"/v1/paths?format={name}", json=body)
        if name == "intent":  # needs mission.departure: a problem for this format only, cached like a body
            assert r.status_code == 422 and r.json()["field"] == "mission.departure", r.text
            continue
        assert r.status_code == 200 and r.headers["content-type"].startswith(f.media_type.split(";")[0]), name
        assert r.headers["x-covpath-cache"] == "hit" and len(r.content) > 100, name
        assert (name == "geojson") != ("attachment" in r.headers.get("content-disposition", "")), name
        if f.attachment:  # named after what it is, not a hash
            assert f'filename="caastar-lte1800{f.extension}"' in r.headers["content-disposition"], name
        again = client.post(f"/v1/paths?format={name}", json=body)
        if name not in ("wpml",):  # the KMZ stamps its creation time
            assert again.content == r.content, name
    qgc = client.post("/v1/paths?format=plan", json=body).json()
    assert qgc["fileType"] == "Plan" and qgc["groundStation"] == "QGroundControl"
    cmds = [i["command"] for i in qgc["mission"]["items"]]
    assert cmds[:2] == [22, 178] and cmds[-1] == 21 and set(cmds[2:-1]) == {16}
    root = ET.fromstring(client.post("/v1/paths?format=kml", json=body).content)
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    assert root.find(".//k:altitudeMode", ns).text == "absolute"
    assert len(root.findall(".//k:Folder", ns)) == 2


def test_async_path_job(client: httpx.Client, built: dict) -> None:
    start, goal = pair(built, 0.3)
    body = {"map": built["map_id"], "band": "mmw28", "planner": "caastar", "start": start, "goal": goal}
    r = client.post("/v1/paths", json=body, headers={"Prefer": "respond-async"})
    assert r.status_code == 201 and r.headers["location"].startswith("/v1/jobs/")
    assert r.json()["status"] in ("accepted", "running", "successful")
    job = wait_job(client, r.headers["location"])
    assert job["status"] == "successful" and job["progress"] == 100
    assert any(link["rel"].endswith("/results") for link in job["links"])
    res = client.get(r.headers["location"] + "/results")
    assert res.status_code == 200 and res.json()["type"] == "Feature"
    assert client.get(r.headers["location"] + "/results?format=kml").text.startswith("<?xml")
    # a request for another format that goes async links to its result in that format
    start, goal = pair(built, 0.35)
    r = client.post("/v1/paths?format=plan", json={**body, "start": start, "goal": goal},
                    headers={"Prefer": "respond-async"})
    assert r.status_code == 201, r.text
    link = next(lk["href"] for lk in r.json()["links"] if lk["rel"] == "results")
    assert link == r.headers["location"] + "/results?format=plan"
    wait_job(client, r.headers["location"])
    assert client.get(link).json()["fileType"] == "Plan"


def test_batch(client: httpx.Client, built: dict) -> None:
    reqs = []
    for k, f in enumerate((0.1, 0.15, 0.2, 0.25)):
        start, goal = pair(built, f)
        reqs.append({"map": built["map_id"], "band": "lte1800", "planner": PLANNERS[k], "start": start,
                     "goal": goal})
    reqs.append({**reqs[0], "goal": {**reqs[0]["goal"], "agl": 200}})
    r = client.post("/v1/paths/batch", json={"requests": reqs})
    assert r.status_code == 201, r.text
    job = wait_job(client, r.headers["location"])
    assert job["status"] == "successful" and job["processID"] == "plan-batch"
    fc = client.get(r.headers["location"] + "/results").json()
    assert fc["type"] == "FeatureCollection" and len(fc["features"]) == 5
    assert [f["properties"].get("planner") for f in fc["features"][:4]] == PLANNERS[:4]
    bad = fc["features"][4]
    assert bad["geometry"] is None and bad["properties"]["error"]["field"] == "goal.agl"
    assert fc["properties"] == {"planned": 4, "failed": 1}


def test_point_query_xy_and_lonlat(client: httpx.Client, built: dict, store_of) -> None:
    x0, y0, x1, y1 = built["bounds"]["bbox"]
    x, y = x0 + 61.5, y0 + 77.5
    r = client.get(f"/v1/maps/{built['map_id']}/point", params={"band": "lte1800", "x": x, "y": y, "agl": 40})
    assert r.status_code == 200, r.text
    p = r.json()
    cmap = store_of.open_map(built["map_id"])
    col, row = cmap.city.xy_to_grid(x, y)
    ground = float(cmap.city.ground[int(round(float(row))), int(round(float(col)))])
    sinr, _serv = cmap.point("lte1800", float(col), float(row), ground + 40)
    assert p["sinr_db"] == pytest.approx(sinr, abs=1e-3) and p["z_amsl"] == pytest.approx(ground + 40)
    assert p["serving_cell"] in built["cells"] and isinstance(p["feasible"], bool)
    from pyproj import Transformer

    lon, lat = Transformer.from_crs(31370, 4326, always_xy=True).transform(x, y)
    r2 = client.get(f"/v1/maps/{built['map_id']}/point",
                    params={"band": "lte1800", "lon": lon, "lat": lat, "agl": 40})
    assert r2.status_code == 200 and r2.json()["sinr_db"] == pytest.approx(p["sinr_db"])


def test_slice_png(client: httpx.Client, built: dict) -> None:
    r = client.get(f"/v1/maps/{built['map_id']}/slice.png", params={"band": "mmw28", "agl": 30})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    from PIL import Image

    img = Image.open(io.BytesIO(r.content))
    assert img.format == "PNG" and img.size[0] > 400 and img.size[1] > 300


def test_slice_geotiff(client: httpx.Client, built: dict) -> None:
    import rasterio
    from rasterio.io import MemoryFile

    r = client.get(f"/v1/maps/{built['map_id']}/slice.tif", params={"band": "mmw28", "agl": 30})
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/tiff")
    with MemoryFile(r.content) as mem, mem.open() as src:
        assert src.count == 3 and src.descriptions == ("sinr_db", "serving_cell", "outage")
        assert src.crs == rasterio.crs.CRS.from_epsg(31370) and src.tags()["agl"] == "30"
    r = client.get(f"/v1/maps/{built['map_id']}/slice.tif", params={"band": "mmw28", "agl": 30, "amsl": 40})
    assert r.status_code == 422 and r.json()["field"] == "amsl"


def test_profile_at_full_resolution(client: httpx.Client, built: dict) -> None:
    x0, y0, x1, y1 = built["bounds"]["bbox"]
    frm, to = f"{x0 + 10},{y0 + 10}", f"{x1 - 10},{y1 - 10}"
    r = client.get(f"/v1/maps/{built['map_id']}/profile", params={"band": "mmw28", "from": frm, "to": to})
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["samples"] == len(doc["sinr_db"]) == len(doc["ground"])
    assert len(doc["sinr_db"][0]) == doc["levels"]
    r = client.get(f"/v1/maps/{built['map_id']}/profile", params={"band": "mmw28", "from": "1,x", "to": to})
    assert r.status_code == 422 and r.json()["field"] == "from"


def test_web_map_tiles(client: httpx.Client, built: dict, stack) -> None:
    """Tiles over HTTP: the map document says where and from which zoom; a tile is a 256 px PNG, a repeat
    comes from the query cache (no worker round trip), bad tiles are 422 naming the field."""
    import math

    from PIL import Image

    mid, t = built["map_id"], built["tiles"]
    assert t["crs"] == "EPSG:3857" and t["layers"] == ["sinr", "outage", "serving", "hillshade"]
    w, s_, e, n = built["bounds"]["bbox_lonlat"]
    z = t["minzoom"] + 1
    lon, lat = (w + e) / 2, (s_ + n) / 2
    x = int((lon + 180) / 360 * 2**z)
    y = int((1 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2 * 2**z)
    for layer, params in (("sinr", {"band": "mmw28", "agl": 30}), ("hillshade", {})):
        r = client.get(f"/v1/maps/{mid}/tiles/{layer}/{z}/{x}/{y}.png", params=params)
        assert r.status_code == 200 and r.headers["content-type"] == "image/png", r.text
        img = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGBA"))
        assert img.shape == (256, 256, 4) and (img[..., 3] == 255).any(), layer
    cached = keys.query(keys.digest("tile", mid, "sinr", "mmw28", 30.0, z, x, y))
    assert redis_client(stack).exists(cached)  # in the query cache: a repeat is answered from it
    first = client.get(f"/v1/maps/{mid}/tiles/sinr/{z}/{x}/{y}.png", params={"band": "mmw28", "agl": 30})
    assert first.headers["cache-control"] == "max-age=86400"
    for url, params, field in ((f"{z}/{2**z}/{y}", {"band": "mmw28"}, "x"),
                               (f"{z}/{x}/{y}", {}, "band"),
                               (f"{z}/{x}/{y}", {"band": "nope"}, "band"),
                               (f"{t['minzoom'] - 3}/0/0", {"band": "mmw28"}, None),
                               (f"{z}/{x}/{y}", {"band": "mmw28", "agl": 400}, "agl")):
        r = client.get(f"/v1/maps/{mid}/tiles/sinr/{url}.png", params=params)
        if field is None:  # below minzoom, over the map: refused; off the map: an empty tile
            assert r.status_code in (200, 422), r.text
            continue
        assert r.status_code in (404, 422) and r.headers["content-type"] == "application/problem+json", r.text
        assert r.json()["field"] == field, r.json()
    r = client.get(f"/v1/maps/{mid}/tiles/terrain/{z}/{x}/{y}.png")
    assert r.status_code == 422 and r.json()["field"] == "layer"


def test_ogc_processes_discovery_and_execution(client: httpx.Client, built: dict) -> None:
    land = client.get("/v1").json()
    rels = {lk["rel"].rsplit("/", 1)[-1]: lk["href"] for lk in land["links"]}
    assert rels["conformance"] == "/v1/conformance" and rels["processes"] == "/v1/processes"
    assert rels["service-desc"] == "/openapi.json" and rels["job-list"] == "/v1/jobs"
    conf = client.get("/v1/conformance").json()["conformsTo"]
    assert "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/core" in conf
    procs = {p["id"]: p for p in client.get("/v1/processes").json()["processes"]}
    assert sorted(procs) == ["build-map", "plan-batch", "plan-fleet", "plan-path"]
    assert procs["plan-path"]["jobControlOptions"] == ["sync-execute", "async-execute"]
    desc = client.get("/v1/processes/plan-path").json()
    assert desc["inputs"]["band"]["minOccurs"] == 1 and "path" in desc["outputs"]
    assert desc["inputs"]["planner"]["schema"]["enum"][0] == "straight"
    start, goal = pair(built, 0.2)
    inputs = {"map": built["map_id"], "band": "lte1800", "planner": "agl22", "start": start, "goal": goal}
    r = client.post("/v1/processes/plan-path/execution", json={"inputs": inputs})
    assert r.status_code == 200 and r.json()["type"] == "Feature"
    assert r.json() == client.post("/v1/paths", json=inputs).json()  # the same as the route
    fresh = {**inputs, "planner": "caastar", "params": {"c_norm": 1.77}}  # planned by no other test
    r = client.post("/v1/processes/plan-path/execution", json={"inputs": fresh},
                    headers={"Prefer": "respond-async"})
    assert r.status_code == 201 and r.headers["location"].startswith("/v1/jobs/")
    assert wait_job(client, r.headers["location"])["status"] == "successful"
    r = client.post("/v1/processes/build-map/execution", json={"inputs": MAP_REQUEST})
    assert r.status_code == 200 and r.json()["map_id"] == built["map_id"]
    bad = client.post("/v1/processes/plan-path/execution", json={"inputs": {**inputs, "band": 5}})
    assert bad.status_code == 422 and bad.json()["field"].startswith("inputs.band"), bad.json()
    assert client.post("/v1/processes/plan-path/execution", json={"x": 1}).json()["field"] == "inputs"
    nope = client.get("/v1/processes/teleport")
    assert nope.status_code == 404 and nope.json()["field"] == "processID"
    # the job list, a page at a time
    first = client.get("/v1/jobs", params={"limit": 1}).json()
    assert first["numberReturned"] == 1 and first["numberMatched"] >= 2
    nxt = next(lk["href"] for lk in first["links"] if lk["rel"] == "next")
    second = client.get(nxt).json()
    assert second["jobs"][0]["jobID"] != first["jobs"][0]["jobID"]
    assert any(lk["rel"] == "prev" for lk in second["links"])


def test_unfinished_job_results_then_dismiss(client: httpx.Client, built: dict, stack) -> None:
    body = {**MAP_REQUEST, "bands": ["nr3500", "mmw28", "lte1800"], "tile": 8}  # 625 tiles: takes a while
    r = client.post("/v1/maps", json=body)
    assert r.status_code == 201
    loc = r.headers["location"]
    res = client.get(loc + "/results")
    assert res.status_code == 404 and res.headers["content-type"] == "application/problem+json"
    assert res.json()["type"].endswith("/result-not-ready")
    deadline = time.monotonic() + 60
    while client.get(loc).json()["progress"] < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    d = client.delete(loc)
    assert d.status_code == 200 and d.json()["status"] == "dismissed"
    time.sleep(0.5)
    tiles = stats(stack)["tiles"]
    time.sleep(1.0)
    assert stats(stack)["tiles"] - tiles <= 2  # the remaining tiles do nothing
    assert client.get(loc).json()["status"] == "dismissed"
    assert client.get(loc + "/results").json()["type"].endswith("/no-such-job")
    map_id = d.json()["mapID"]
    gone = client.get(f"/v1/maps/{map_id}")  # no build runs: not "still being built"
    assert gone.status_code == 404 and "dismissed" in gone.json()["reason"], gone.text
    again = client.post("/v1/maps", json=body)
    assert again.status_code == 201 and again.headers["location"] != loc
    client.delete(again.headers["location"])


def test_health_ready_metrics_docs(client: httpx.Client, stack) -> None:
    bare = httpx.Client(base_url=stack.base_url)
    assert bare.get("/healthz").json() == {"status": "ok"}
    ready = bare.get("/readyz").json()
    assert ready["status"] == "ready" and ready["checks"]["workers"] >= 1
    m = bare.get("/metrics").text
    assert "covpath_http_requests_total" in m and "covpath_workers_alive 1.0" in m
    assert 'covpath_path_cache_total{result="hit"}' in m
    spec = bare.get("/openapi.json").json()
    assert "/v1/paths" in spec["paths"] and "APIKeyHeader" in json.dumps(spec["components"])
    assert bare.get("/docs").status_code == 200 and "/static/vendor/swagger-ui/" in bare.get("/docs").text


def test_a_queued_build_is_409_not_404(client: httpx.Client, stack, built: dict) -> None:  # noqa: ANN001
    """While no worker has started a build (the worker paused), its map is 409 'queued', not 404."""
    import signal

    w = stack.workers[0]
    w.signal_group(signal.SIGSTOP)
    try:
        r = client.post("/v1/maps", json={**MAP_REQUEST, "bands": ["nr3500"]})
        assert r.status_code == 201, r.text
        mid = r.json()["mapID"]
        got = client.get(f"/v1/maps/{mid}")
        assert got.status_code == 409 and got.json()["code"] == "map-not-ready", got.text
        assert "queued" in got.json()["reason"]
    finally:
        w.signal_group(signal.SIGCONT)
    assert wait_job(client, r.headers["Location"])["status"] == "successful"
    assert client.get(f"/v1/maps/{mid}").status_code == 200
