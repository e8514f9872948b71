"""Bad inputs over HTTP: each gets its 4xx as RFC 9457 problem+json naming the field and the reason."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import pytest
from e2e_support import API_KEY, geotiff, pair, sites_csv, wait_job

Case = Callable[[dict[str, Any], Any], tuple[str, str, dict[str, Any]]]


def assert_problem(r: httpx.Response, status: int, field: str | None) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    p = r.json()
    assert p["status"] == status and p["title"] and p["type"] and p["reason"] and p["detail"]
    if field is not None:
        assert p["field"] == field, p
    return p


def path_body(info: dict[str, Any], **over: Any) -> dict[str, Any]:
    start, goal = pair(info, 0.1)
    return {"map": info["map_id"], "band": "lte1800", "planner": "caastar", "start": start, "goal": goal,
            **over}


def building_xy(city) -> tuple[float, float]:  # noqa: ANN001
    """Map x/y of a pixel inside the area under a roof at least 12 m above ground."""
    a = city.meta.area
    h = (city.dsm - city.ground)[a.row0 + 5 : a.row1 - 5, a.col0 + 5 : a.col1 - 5]
    r, c = np.argwhere(h > 12)[len(np.argwhere(h > 12)) // 2]
    x, y = city.grid_to_xy(a.col0 + 5 + c, a.row0 + 5 + r)
    return float(x), float(y)


def open_ground_xy(city) -> tuple[float, float]:  # noqa: ANN001
    a = city.meta.area
    g = city.dsm - city.ground
    for r in range(a.row0 + 20, a.row1 - 20):
        for c in range(a.col0 + 20, a.col1 - 20):
            if (g[r - 6 : r + 7, c - 6 : c + 7] < 0.1).all():
                x, y = city.grid_to_xy(c, r)
                return float(x), float(y)
    raise AssertionError("no open ground")


PATH_CASES: list[tuple[str, Callable, int, str | None]] = [
    ("unknown band", lambda i, c: path_body(i, band="lte900"), 404, "band"),
    ("unknown planner", lambda i, c: path_body(i, planner="dijkstra"), 422, "planner"),
    ("unknown map", lambda i, c: path_body(i, map="0123456789abcdef"), 404, "map"),
    ("malformed map id", lambda i, c: path_body(i, map="../etc/passwd"), 422, "map"),
    ("start outside the map", lambda i, c: path_body(i, start={"x": 0.0, "y": 0.0}), 422, "start"),
    ("goal outside the map (lon/lat)", lambda i, c: path_body(i, goal={"lon": 4.5, "lat": 50.9}), 422,
     "goal"),
    ("start inside a building",
     lambda i, c: path_body(i, start={"x": building_xy(c)[0], "y": building_xy(c)[1], "agl": 3}), 422,
     "start.agl"),
    ("altitude above the ceiling", lambda i, c: path_body(i, goal={**pair(i, 0.1)[1], "agl": 130}), 422,
     "goal.agl"),
    ("below the minimum height",
     lambda i, c: path_body(i, start={"x": open_ground_xy(c)[0], "y": open_ground_xy(c)[1], "agl": 4}), 422,
     "start.agl"),
    ("x/y and lon/lat together",
     lambda i, c: path_body(i, start={"x": 1.0, "y": 2.0, "lon": 3.7, "lat": 51.0}), 422, "start.lon"),
    ("missing goal", lambda i, c: {k: v for k, v in path_body(i).items() if k != "goal"}, 422, "goal"),
    ("bad planner parameter", lambda i, c: path_body(i, params={"c_norm": -1}), 422, "params.c_norm"),
    ("caa3d lattice too coarse", lambda i, c: path_body(i, planner="caa3d", params={"lattice_m": 9}), 422,
     "params.lattice_m"),
    ("unknown field", lambda i, c: path_body(i, speed=12), 422, "speed"),
    ("non-finite coordinate", lambda i, c: path_body(i, start={"x": "nan", "y": 1.0}), 422, "start.x"),
]


@pytest.mark.parametrize(("name", "make", "status", "field"), PATH_CASES, ids=[c[0] for c in PATH_CASES])
def test_bad_path_requests(client: httpx.Client, built: dict, demo_small, name: str, make: Callable,
                           status: int, field: str | None) -> None:
    r = client.post("/v1/paths", json=make(built, demo_small))
    p = assert_problem(r, status, field)
    if status == 422 and name.startswith(("start", "goal", "altitude", "below")):
        # a worker's answer: cached, so the repeat is the same problem without a worker round trip
        assert client.post("/v1/paths", json=make(built, demo_small)).json() == p


def test_malformed_json(client: httpx.Client) -> None:
    r = client.post("/v1/paths", content=b'{"map": "0123456789abcdef", "band": ',
                    headers={"Content-Type": "application/json"})
    assert_problem(r, 400, "body")


def test_bad_format(client: httpx.Client, built: dict) -> None:
    assert_problem(client.post("/v1/paths?format=dxf", json=path_body(built)), 422, "format")


MAP_CASES = [
    ("unknown band", {"bands": ["lte900"]}, 404, "bands"),
    ("unknown city", {"city": "0123456789abcdef"}, 404, "city"),
    ("area outside the city", {"area": [0, 0, 100, 100]}, 422, "area"),
    ("bad antenna", {"antenna": "dipole"}, 422, "antenna"),
    ("duplicate bands", {"bands": ["lte1800", "lte1800"]}, 422, "bands"),
    ("volume top too low", {"top_agl": 5}, 422, "top_agl"),
]


@pytest.mark.parametrize(("name", "body", "status", "field"), MAP_CASES, ids=[c[0] for c in MAP_CASES])
def test_bad_map_requests(client: httpx.Client, name: str, body: dict, status: int, field: str) -> None:
    assert_problem(client.post("/v1/maps", json={"city": "demo", **body}), status, field)


def test_bad_point_and_slice_queries(client: httpx.Client, built: dict) -> None:
    mid = built["map_id"]
    assert_problem(client.get(f"/v1/maps/{mid}/point", params={"band": "lte1800", "x": 0, "y": 0, "agl": 30}),
                   422, "position")
    assert_problem(client.get(f"/v1/maps/{mid}/point", params={"x": 0, "y": 0}), 422, "band")
    assert_problem(client.get(f"/v1/maps/{mid}/point", params={"band": "lte1800", "x": 0}), 422, "y")
    assert_problem(client.get(f"/v1/maps/{mid}/slice.png", params={"band": "mmw28", "agl": 300}), 422, "agl")
    assert_problem(client.get(f"/v1/maps/{mid}/slice.png", params={"band": "nr3500"}), 404, "band")
    assert_problem(client.get("/v1/maps/0123456789abcdef"), 404, "map")


def _dsm_files(city, dsm=None, sites=None) -> dict:  # noqa: ANN001
    c, f = city.meta.transform[2], city.meta.transform[5]
    return {"dsm": ("dsm.tif", geotiff(city.dsm if dsm is None else dsm, c, f), "image/tiff"),
            "sites": ("sites.csv", sites if sites is not None else sites_csv(city.meta.sites), "text/csv")}


def test_non_geotiff_upload(client: httpx.Client, demo_small) -> None:
    files = _dsm_files(demo_small)
    files["dsm"] = ("dsm.tif", b"this is not a GeoTIFF at all" * 10, "image/tiff")
    assert_problem(client.post("/v1/cities", files=files), 422, "dsm")


def test_oversized_upload(client: httpx.Client, demo_small) -> None:
    files = _dsm_files(demo_small)
    files["dtm"] = ("dtm.tif", b"\0" * (3 * 1024 * 1024), "image/tiff")  # the limit is 2 MiB
    assert_problem(client.post("/v1/cities", files=files), 413, "body")


def test_oversized_json_body(client: httpx.Client, built: dict) -> None:
    body = path_body(built, params={"pad": "x" * 300_000})
    assert_problem(client.post("/v1/paths", json=body), 413, "body")


def test_dsm_with_nans(client: httpx.Client, demo_small) -> None:
    dsm = demo_small.dsm.copy()
    dsm[100:140, 100:140] = np.nan  # 1.8 % holes: more than the 1 % a loader fills
    assert_problem(client.post("/v1/cities", files=_dsm_files(demo_small, dsm=dsm)), 422, "dsm")


def test_sites_outside_the_map(client: httpx.Client, demo_small) -> None:
    sites = b"id,x,y,height\nfar,0,0,25\n"
    p = assert_problem(client.post("/v1/cities", files=_dsm_files(demo_small, sites=sites)), 422, None)
    assert p["field"].startswith("sites[0]")


def test_dsm_and_footprints_together(client: httpx.Client, demo_small) -> None:
    files = {**_dsm_files(demo_small), "footprints": ("f.geojson", b"{}", "application/geo+json")}
    assert_problem(client.post("/v1/cities", files=files), 422, "dsm")


def test_missing_and_wrong_api_key(stack) -> None:
    with httpx.Client(base_url=stack.base_url) as bare:
        assert_problem(bare.get("/v1/cities"), 401, "X-API-Key")
        assert_problem(bare.get("/v1/cities", headers={"X-API-Key": "wrong-key-but-long-enough"}), 403,
                       "X-API-Key")
        assert bare.get("/v1/cities", headers={"X-API-Key": API_KEY}).status_code == 200
        assert bare.get("/healthz").status_code == 200  # operations need no key


def test_unknown_job_and_route(client: httpx.Client) -> None:
    p = assert_problem(client.get(f"/v1/jobs/{'0' * 32}"), 404, "jobId")
    assert p["type"].endswith("/no-such-job")
    assert_problem(client.delete(f"/v1/jobs/{'0' * 32}"), 404, "jobId")
    assert_problem(client.get("/v1/jobs/nope"), 422, "job_id")  # not a job id at all
    assert_problem(client.get("/v1/nothing-here"), 404, None)


def test_batch_too_large_and_unknown_map(client: httpx.Client, built: dict) -> None:
    too_many = {"requests": [path_body(built)] * 51}
    assert_problem(client.post("/v1/paths/batch", json=too_many), 413, "requests")
    # unknown map or band: that request's Feature is the error, the rest of the batch is planned
    bad = [path_body(built), path_body(built, map="0123456789abcdef"), path_body(built, band="lte900")]
    r = client.post("/v1/paths/batch", json={"requests": bad})
    assert r.status_code == 201, r.text
    assert wait_job(client, r.headers["location"])["status"] == "successful"
    fc = client.get(r.headers["location"] + "/results").json()
    assert fc["properties"] == {"planned": 1, "failed": 2}
    assert fc["features"][0]["geometry"]["type"] == "LineString"
    errors = [f["properties"]["error"] for f in fc["features"][1:]]
    assert [(e["code"], e["field"]) for e in errors] == [("not-found", "map"), ("not-found", "band")]
    assert all(f["geometry"] is None for f in fc["features"][1:])
    assert_problem(client.post("/v1/paths/batch", json={"requests": []}), 422, "requests")
