"""The service's limits for integrators, with a stack of its own: CORS for browser dashboards, new jobs
per minute per key (429), queue-depth backpressure (503), Idempotency-Key on job-creating POSTs, and
tenants (a key sees its own cities, maps and jobs; an admin key sees all)."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from e2e_support import MAP_REQUEST, SMALL, build, pair, started_stack

from services.procs import Stack

KEY_A, KEY_B, KEY_C = "limits-key-a-0123456789", "limits-key-b-0123456789", "limits-key-c-0123456789"
KEY_D, KEY_E, ADMIN = "tenant-key-d-0123456789", "tenant-key-e-0123456789", "admin-key-0123456789ab"
KEYS = (KEY_A, KEY_B, KEY_C, KEY_D, KEY_E)
ORIGIN = "https://fleet.example"
LIMIT = 4


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with started_stack(Path(tmp_path_factory.mktemp("limits")), **SMALL, api_keys=",".join(KEYS),
                       admin_keys=ADMIN, cors_origins=ORIGIN, rate_limit_jobs_per_min=LIMIT,
                       max_queue_depth=3, path_wait_s=10) as s:
        yield s


def client(stack: Stack, key: str) -> httpx.Client:
    return httpx.Client(base_url=stack.base_url, headers={"X-API-Key": key}, timeout=60)


@pytest.fixture(scope="module")
def built(stack: Stack) -> dict:
    with client(stack, KEY_B) as c:
        return build(c, MAP_REQUEST)


def path(built: dict, k: int) -> dict:
    start, goal = pair(built, 0.1 + 0.01 * k)
    return {"map": built["map_id"], "band": "lte1800", "planner": "straight", "start": start, "goal": goal}


def test_cors_preflight_and_simple_requests(stack: Stack) -> None:
    with httpx.Client(base_url=stack.base_url) as bare:
        pre = {"Origin": ORIGIN, "Access-Control-Request-Method": "POST",
               "Access-Control-Request-Headers": "x-api-key,content-type,idempotency-key"}
        r = bare.options("/v1/paths", headers=pre)
        assert r.status_code == 200, r.text  # answered before any key is asked for
        assert r.headers["access-control-allow-origin"] == ORIGIN
        assert "x-api-key" in r.headers["access-control-allow-headers"].lower()
        r = bare.options("/v1/paths", headers={**pre, "Origin": "https://evil.example"})
        assert r.status_code == 400 and "access-control-allow-origin" not in r.headers
        r = bare.get("/v1/cities", headers={"Origin": ORIGIN, "X-API-Key": KEY_A})
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == ORIGIN
        assert "location" in r.headers["access-control-expose-headers"].lower()


def test_new_jobs_per_minute_per_key(stack: Stack, built: dict) -> None:
    if time.time() % 60 > 40:  # the limit counts per wall-clock minute: start with one whole
        time.sleep(61 - time.time() % 60)
    with client(stack, KEY_A) as a, client(stack, KEY_B) as b:
        for k in range(LIMIT):
            r = a.post("/v1/paths", json=path(built, k))
            assert r.status_code in (200, 201), r.text
        r = a.post("/v1/paths", json=path(built, 10))
        assert r.status_code == 429 and r.headers["content-type"] == "application/problem+json"
        assert 1 <= int(r.headers["retry-after"]) <= 60 and r.json()["code"] == "too-many-requests"
        assert a.post("/v1/paths", json=path(built, 0)).status_code in (200, 201)  # a repeat is no new job
        assert b.post("/v1/paths", json=path(built, 11)).status_code in (200, 201)  # another key's own


def test_idempotency_key(stack: Stack, built: dict) -> None:
    with client(stack, KEY_B) as b:
        body = {"requests": [path(built, 20), path(built, 21)]}
        h = {"Idempotency-Key": "fleet-order-4711"}
        first = b.post("/v1/paths/batch", json=body, headers=h)
        assert first.status_code == 201, first.text
        again = b.post("/v1/paths/batch", json=body, headers=h)
        assert again.json()["jobID"] == first.json()["jobID"]
        assert again.headers["location"] == first.headers["location"]
        other = b.post("/v1/paths/batch", json={"requests": [path(built, 22)]}, headers=h)
        assert other.status_code == 422 and other.json()["field"] == "Idempotency-Key"
        new = b.post("/v1/paths/batch", json=body)
        assert new.status_code == 201 and new.json()["jobID"] != first.json()["jobID"]  # no key: a new job
        bad = b.post("/v1/paths/batch", json=body, headers={"Idempotency-Key": "\u00e9t\u00e9".encode()})
        assert bad.status_code == 422 and bad.json()["field"] == "Idempotency-Key"


def test_a_deep_queue_is_503_with_retry_after(stack: Stack, built: dict) -> None:
    w = stack.workers[0]
    w.signal_group(signal.SIGSTOP)  # the worker takes nothing: tasks wait in the queue
    try:
        with client(stack, KEY_C) as b:
            codes = []
            for k in range(30, 36):
                r = b.post("/v1/paths", json=path(built, k), headers={"Prefer": "respond-async"})
                codes.append(r.status_code)
                if r.status_code == 503:
                    assert r.headers["retry-after"] == "5" and "queue" in r.json()["reason"]
                    break
            assert codes[-1] == 503 and set(codes[:-1]) <= {201}, codes
    finally:
        w.signal_group(signal.SIGCONT)


def test_tenants_see_their_own_cities_maps_and_jobs(stack: Stack, tmp_path: Path) -> None:
    import json

    x0, y0 = 104_000.0, 196_000.0
    crs = {"type": "name", "properties": {"name": "EPSG:31370"}}
    blocks = {"type": "FeatureCollection", "crs": crs, "features": [
        {"type": "Feature", "properties": {"height": 15.0}, "geometry": {"type": "Polygon", "coordinates": [[
            [x0 + a + u, y0 + a + v] for u, v in ((0, 0), (20, 0), (20, 20), (0, 20), (0, 0))]]}}
        for a in (10, 70)]}
    sites = f"id,x,y,height\nT1,{x0 + 50:.1f},{y0 + 50:.1f},25\n"
    files = {"footprints": ("b.geojson", json.dumps(blocks)), "sites": ("s.csv", sites)}
    with client(stack, KEY_D) as d, client(stack, KEY_E) as e, client(stack, ADMIN) as admin:
        r = d.post("/v1/cities", files=files, data={"crs_epsg": "31370", "name": "d-private"})
        assert r.status_code == 201, r.text
        cid = r.json()["id"]
        info = build(d, {"city": cid, "bands": ["lte1800"], "tile": 64})
        mid = info["map_id"]
        job = d.get("/v1/jobs").json()["jobs"][0]
        assert job["mapID"] == mid
        # the other key: 404 everywhere, as if none of it existed
        for r in (e.get(f"/v1/cities/{cid}"), e.get(f"/v1/maps/{mid}"), e.get(f"/v1/jobs/{job['jobID']}"),
                  e.delete(f"/v1/jobs/{job['jobID']}"), e.get(f"/v1/ui/maps/{mid}/sites"),
                  e.get(f"/v1/maps/{mid}/point", params={"band": "lte1800", "x": x0 + 12, "y": y0 + 50}),
                  e.post("/v1/maps", json={"city": cid, "bands": ["lte1800"], "tile": 64}),
                  e.post("/v1/paths", json={"map": mid, "band": "lte1800",
                                            "start": {"x": x0 + 12, "y": y0 + 50},
                                            "goal": {"x": x0 + 88, "y": y0 + 50}})):
            assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json", r.text
        assert cid not in [c["id"] for c in e.get("/v1/cities").json()["cities"]]
        assert mid not in [m["map_id"] for m in e.get("/v1/maps").json()["maps"]]
        assert job["jobID"] not in [j["jobID"] for j in e.get("/v1/jobs").json()["jobs"]]
        assert "demo" in [c["name"].split("-")[0] for c in e.get("/v1/cities").json()["cities"]]  # shared
        # the owner and an admin see it all
        assert d.get(f"/v1/maps/{mid}").status_code == 200 and d.get(f"/v1/cities/{cid}").status_code == 200
        mine = d.post("/v1/paths", json={"map": mid, "band": "lte1800", "start": {"x": x0 + 12, "y": y0 + 50},
                                         "goal": {"x": x0 + 88, "y": y0 + 50}})
        assert mine.status_code == 200, mine.text
        assert admin.get(f"/v1/jobs/{job['jobID']}").status_code == 200
        assert mid in [m["map_id"] for m in admin.get("/v1/maps").json()["maps"]]
        every = admin.get("/v1/jobs", params={"limit": 1000}).json()["jobs"]
        assert job["jobID"] in [j["jobID"] for j in every]
        # the same upload by the other key makes it an owner too (content-addressed: one city)
        r = e.post("/v1/cities", files=files, data={"crs_epsg": "31370", "name": "e-copy"})
        assert r.status_code == 200 and r.json()["id"] == cid and r.json()["name"] == "e-copy"
        # ... but each keeps its own name, and sees only the maps it asked for
        assert e.get(f"/v1/cities/{cid}").json()["name"] == "e-copy"
        assert d.get(f"/v1/cities/{cid}").json()["name"] == "d-private"
        assert {c["id"]: c["name"] for c in e.get("/v1/cities").json()["cities"]}[cid] == "e-copy"
        assert e.get(f"/v1/maps/{mid}").status_code == 404
        assert mid not in [m["map_id"] for m in e.get("/v1/maps").json()["maps"]]
        again = e.post("/v1/maps", json={"city": cid, "bands": ["lte1800"], "tile": 64})
        assert again.status_code == 200 and again.json()["city"] == "e-copy"  # built already: at once
        assert e.get(f"/v1/maps/{mid}").status_code == 200
        assert d.get(f"/v1/maps/{mid}").json()["city"] == "d-private"
