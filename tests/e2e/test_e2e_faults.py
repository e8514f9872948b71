"""Faults: a worker SIGKILLed mid-build, Redis stopped and restarted (also mid-build), 20 identical
concurrent builds."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
import redis
from e2e_support import SMALL, build, pair, redis_client, wait_job

from covpath.bands import resolve_bands
from covpath.demo import demo_city
from covpath.store import Store
from covpath.volume import MapSpec
from services import keys
from services.procs import Stack, free_port, start_redis

KILL_MAP = {"city": "demo", "bands": ["lte1800", "nr3500", "mmw28"], "tile": 16}  # 169 tiles


def same_volumes(a: Store, b: Store, map_id: str) -> None:
    ga, gb = a.root[f"maps/{map_id}"], b.root[f"maps/{map_id}"]
    for band in ("lte1800", "nr3500", "mmw28"):
        for name in ("sinr", "serving", "stats"):
            va, vb = ga[f"{band}/{name}"][...], gb[f"{band}/{name}"][...]
            assert np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"), (band, name)


@pytest.mark.parametrize("lost", [False, True], ids=["restored", "message-lost"])
def test_worker_killed_mid_build_then_restarted(tmp_path: Path, lost: bool) -> None:
    # restored: the dead worker's reserved tile comes back after the visibility timeout; message-lost: a
    # queued tile and the record of reserved messages vanish too (what a kill between BRPOP and that
    # record leaves), so only the heartbeat's healer (build_stall_s, 8 s here against 30 s by default) can
    # finish the build
    stack = Stack(tmp_path / "kill", workers=1, visibility_timeout_s=5, path_wait_s=30,
                  build_stall_s=8 if lost else 30, **SMALL)
    try:
        stack.start()
        c = httpx.Client(base_url=stack.base_url, timeout=30)
        r = c.post("/v1/maps", json=KILL_MAP)
        assert r.status_code == 201
        loc = r.headers["location"]
        deadline = time.monotonic() + 180  # a fresh clone compiles the numba kernels first
        while (c.get(loc).json().get("tiles") or {}).get("done", 0) < 20:
            assert time.monotonic() < deadline, "the build did not progress"
            time.sleep(0.01)
        stack.workers[0].kill()  # SIGKILL to the worker and its pool, mid-tile
        if lost:  # the next tile taken by a worker that dies at once, and the reserved records with it
            rc = redis_client(stack)
            assert rc.rpop("builds") is not None  # kombu's queue list: the worker BRPOPs its right end
            rc.delete("unacked", "unacked_index")
        mid = c.get(loc).json()
        assert mid["status"] == "running" and mid["progress"] < 100, mid
        time.sleep(0.5)
        assert c.get(loc).json()["progress"] == mid["progress"]  # nothing runs any more
        stack.start_worker()
        job = wait_job(c, loc, timeout=120)
        assert job["status"] == "successful", job
        assert job["tiles"]["done"] == job["tiles"]["total"] == 169
        if lost:  # healed, not restored
            assert "missing tiles again" in stack.workers[-1].tail(200)
        map_id = job["mapID"]
        # the map equals a clean in-process build
        city = demo_city(SMALL["demo_size"], n_sites=SMALL["demo_sites"])
        clean = Store(str(tmp_path / "clean"))
        spec = MapSpec(city_id=city.city_id, bands=resolve_bands(KILL_MAP["bands"]), area=city.meta.area,
                       tile=16)
        assert spec.map_id == map_id
        clean.build_map(city, spec)
        same_volumes(Store(stack.store), clean, map_id)
    except Exception:
        print(stack.logs())
        raise
    finally:
        stack.stop()


def test_redis_restart_503_then_recovers(tmp_path: Path) -> None:
    # the caches live in a Redis of their own (COVPATH_CACHE_REDIS_URL), as in deploy/docker-compose.yml
    cache_port = free_port()
    cache_redis = start_redis(cache_port, tmp_path / "cache-redis")
    stack = Stack(tmp_path / "redis", workers=1, path_wait_s=30,
                  cache_redis_url=f"redis://127.0.0.1:{cache_port}/0", **SMALL)
    try:
        stack.start()
        c = httpx.Client(base_url=stack.base_url, timeout=30)
        info = build(c, {"city": "demo", "bands": ["lte1800"], "tile": 64})
        mid = info["map_id"]
        start, goal = pair(info)
        body = {"map": mid, "band": "lte1800", "planner": "caastar", "start": start, "goal": goal}
        assert c.post("/v1/paths", json=body).status_code == 200
        stack.redis.stop()
        assert c.post("/v1/paths", json=body).status_code == 200  # served by the cache's own Redis
        for call in (lambda: c.post("/v1/paths", json={**body, "planner": "och"}),
                     lambda: c.get("/v1/jobs"),
                     lambda: c.get("/readyz")):
            r = call()
            assert r.status_code == 503, r.text
            assert r.headers["content-type"] == "application/problem+json" and r.headers["retry-after"]
        assert c.get("/v1/maps/" + mid).status_code == 200  # a built map is served from the store
        assert c.get("/metrics").status_code == 200
        stack.start_redis()  # a fresh, empty Redis on the same port
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, c.get("/readyz").text
            time.sleep(0.2)
        assert c.get("/v1/maps/" + mid).json()["map_id"] == mid
        again = c.post("/v1/maps", json={"city": "demo", "bands": ["lte1800"], "tile": 64})
        assert again.status_code == 200 and again.json()["map_id"] == mid
        r = c.post("/v1/paths", json=body)  # the cache lives in its own Redis: it survived
        assert r.status_code == 200 and r.headers["x-covpath-cache"] == "hit"
        och = c.post("/v1/paths", json={**body, "planner": "och"})  # planned by the reconnected worker
        assert och.status_code == 200 and och.headers["x-covpath-cache"] == "miss"
        cached = redis.Redis(port=cache_port)
        assert cached.zcard(keys.PATHS_INDEX) == 2 and not redis_client(stack).exists(keys.PATHS_INDEX)
        # a Redis restart mid-build (no persistence): the job, its queued tiles and their count are gone;
        # a worker resumes the build from the store, and the map completes without the client asking again
        r = c.post("/v1/maps", json={"city": "demo", "bands": ["nr3500"], "tile": 16})
        assert r.status_code == 201
        loc, new_map = r.headers["location"], r.json()["mapID"]
        deadline = time.monotonic() + 120
        while (c.get(loc).json().get("tiles") or {}).get("done", 0) < 5:
            assert time.monotonic() < deadline, "the build did not progress"
            time.sleep(0.01)
        stack.redis.stop()
        stack.start_redis()
        deadline = time.monotonic() + 120
        while (got := c.get(f"/v1/maps/{new_map}")).status_code != 200:
            assert got.status_code in (404, 409, 503), got.text
            assert time.monotonic() < deadline, got.text
            time.sleep(0.2)
        assert c.get(loc).status_code == 404  # the old job went with Redis
        assert "resumed as job" in stack.workers[0].tail(400)
    except Exception:
        print(stack.logs())
        raise
    finally:
        stack.stop()
        cache_redis.stop()


@pytest.mark.parametrize("n", [20])
def test_concurrent_identical_builds_start_one(client: httpx.Client, stack, n: int) -> None:
    body = {"city": "demo", "bands": ["nr3500"], "tile": 40}
    r0 = redis_client(stack)
    tiles_before = int(r0.hget(keys.STATS, "tiles") or 0)

    def post(_: int) -> httpx.Response:
        return client.post("/v1/maps", json=body)

    with ThreadPoolExecutor(n) as pool:
        answers = list(pool.map(post, range(n)))
    created = [a for a in answers if a.status_code == 201]
    assert created and all(a.status_code in (200, 201) for a in answers)
    assert len({a.json()["jobID"] for a in created}) == 1
    job = wait_job(client, created[0].headers["location"])
    assert job["status"] == "successful"
    assert int(r0.hget(keys.STATS, "tiles")) - tiles_before == job["tiles"]["total"] == 25  # built once
    builds = [j for j in client.get("/v1/jobs").json()["jobs"] if j.get("mapID") == job["mapID"]]
    assert len(builds) == 1


def test_worker_killed_mid_batch_the_batch_is_healed(tmp_path: Path) -> None:
    # the visibility timeout is an hour: only the heartbeat's healer (build_stall_s = 5 s here) can bring
    # the batch back, and it resumes: the paths planned before the kill come from the cache
    stack = Stack(tmp_path / "batch", workers=1, build_stall_s=5, path_wait_s=30, **SMALL)
    try:
        stack.start()
        c = httpx.Client(base_url=stack.base_url, timeout=30)
        info = build(c, {"city": "demo", "bands": ["lte1800"], "tile": 64})
        reqs = []
        for k in range(40):  # 1 m caa3d searches: long enough to be killed in the middle
            start, goal = pair(info, 0.05 + 0.02 * (k % 20))
            reqs.append({"map": info["map_id"], "band": "lte1800", "planner": "caa3d", "start": start,
                         "goal": goal, "params": {"lattice_m": 1, "corridor_width_m": 60 + k}})
        r = c.post("/v1/paths/batch", json={"requests": reqs})
        assert r.status_code == 201, r.text
        loc = r.headers["location"]
        deadline = time.monotonic() + 120
        while c.get(loc).json()["progress"] < 10:
            assert time.monotonic() < deadline, c.get(loc).json()
            time.sleep(0.02)
        stack.workers[0].kill()  # SIGKILL, mid-batch
        mid = c.get(loc).json()
        assert mid["status"] == "running" and mid["progress"] < 100, mid
        t_kill = time.monotonic()
        while c.get("/readyz").status_code == 200:  # the dead worker stops counting within 6 s
            assert time.monotonic() - t_kill < 8, "readyz still counts the killed worker"
            time.sleep(0.2)
        stack.start_worker()
        job = wait_job(c, loc, timeout=120)
        assert job["status"] == "successful", job
        assert time.monotonic() - t_kill < 60  # healed well before the hour of the visibility timeout
        assert "sending its task again" in stack.workers[-1].tail(200)
        fc = c.get(loc + "/results").json()
        assert fc["properties"]["planned"] == 40 and all(f["geometry"] for f in fc["features"])
    except Exception:
        print(stack.logs())
        raise
    finally:
        stack.stop()
