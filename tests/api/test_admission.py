"""Job admission (services/api/admission.py) against a real Redis at ``maxmemory`` (noeviction): the Celery
producer heals after a refused send, a submission that cannot be queued leaves nothing behind, a full Redis
makes room by dropping the oldest cache entries, and ``/readyz`` is 503 exactly while jobs cannot be
queued."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from fastapi.testclient import TestClient

from services import cache, keys, procs
from services.settings import Settings, get_settings


@pytest.fixture
def env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[redis.Redis, Settings]]:
    port = procs.free_port()
    srv = procs.start_redis(port, tmp_path / "redis")
    url = f"redis://127.0.0.1:{port}/0"
    monkeypatch.setenv("COVPATH_REDIS_URL", url)  # the Celery producer reads the process settings
    get_settings.cache_clear()
    try:
        yield redis.Redis(port=port), Settings(redis_url=url, store=str(tmp_path / "store"), demo_size=200,
                                               demo_sites=2, rate_limit_jobs_per_min=0)
    finally:
        get_settings.cache_clear()
        srv.stop()


def _full(r: redis.Redis, headroom: int = 0) -> None:
    """Cap Redis at its memory in use (+ ``headroom`` bytes): writes that need memory are refused."""
    r.config_set("maxmemory", str(int(r.info("memory")["used_memory"]) + headroom))


def _fill_cache(r: redis.Redis, n: int, size: int = 50_000) -> None:
    for k in range(n):
        cache.put(r, keys.path(f"c{k:03d}"), keys.PATHS_INDEX, {"geojson": "g" * size}, 600, 10**6, 10**9)


def test_a_refused_send_is_503_and_the_next_send_works(env: tuple[redis.Redis, Settings]) -> None:
    # kombu's pooled connection broke on the OOM reply; closing the pool for good made every later send
    # fail ('Acquire on closed pool') until the API restarted
    from services.api.deps import Services
    from services.api.errors import RedisFull

    r, settings = env

    async def main() -> None:
        svc = Services(settings)
        await svc.send("covpath.plan_path", ["warm"])  # the producer's pool exists and is used
        _full(r)
        for _ in range(3):
            with pytest.raises(RedisFull):
                await svc.send("covpath.plan_path", ["x" * 200_000])
        r.config_set("maxmemory", "0")  # memory raised: the very next send is queued, no restart
        await svc.send("covpath.plan_path", ["after"])
        await svc.redis.aclose()

    asyncio.run(main())
    bodies = [json.loads(m) for m in r.lrange("plans", 0, -1)]
    assert len(bodies) == 2


def test_a_submission_that_cannot_be_queued_leaves_nothing_behind(env: tuple[redis.Redis, Settings]) -> None:
    from services.api.deps import Services

    r, settings = env
    claim = keys.path_job("some-path")

    async def main() -> tuple[str, bool]:
        svc = Services(settings)
        _full(r, 64 * 1024)  # room for the job record, not for its 1 MB task
        with pytest.raises(redis.exceptions.OutOfMemoryError):
            await svc.submit("plan-path", "covpath.plan_path", lambda jid: [jid, "p" * 2**20], claim=claim,
                             dedupe_ttl_s=600)
        r.config_set("maxmemory", "0")
        got = await svc.submit("plan-path", "covpath.plan_path", lambda jid: [jid, "small"], claim=claim,
                               dedupe_ttl_s=600)
        await svc.redis.aclose()
        return got

    assert not any(r.scan_iter(f"{keys.JOB_PREFIX}*")) or r.zcard(keys.JOBS_INDEX) == 0
    job_id, created = asyncio.run(main())
    # the retry is a new job, queued: the failed one left no claim to join, no record, no watch entry
    assert created and r.get(claim).decode() == job_id
    assert [k.decode() for k in r.scan_iter(f"{keys.JOB_PREFIX}*")] == [keys.job(job_id)]
    assert r.hkeys(keys.WATCH) == [job_id.encode()] and r.zrange(keys.JOBS_INDEX, 0, -1) == [job_id.encode()]
    assert r.llen("plans") == 1


def test_a_full_redis_makes_room_for_a_job(env: tuple[redis.Redis, Settings]) -> None:
    from services.api.deps import Services

    r, settings = env
    _fill_cache(r, 100)  # 5 MB of cached paths

    async def main() -> tuple[str, bool]:
        svc = Services(settings)
        _full(r)
        got = await svc.submit("plan-path", "covpath.plan_path", lambda jid: [jid, "q" * 200_000])
        await svc.redis.aclose()
        return got

    try:
        job_id, created = asyncio.run(main())
    finally:
        r.config_set("maxmemory", "0")
    assert created and r.llen("plans") == 1 and r.hget(keys.job(job_id), "status") == b"accepted"
    assert 0 < r.zcard(keys.PATHS_INDEX) < 100 and not r.exists(keys.path("c000"))  # the oldest went


def test_readyz_is_503_exactly_while_jobs_cannot_be_queued(env: tuple[redis.Redis, Settings]) -> None:
    from services.api.main import create_app

    r, settings = env
    with TestClient(create_app(settings)) as c:
        r.zadd(keys.WORKERS, {"w@test": time.time() + 3600})  # a worker's heartbeat
        assert c.get("/readyz").status_code == 200
        _fill_cache(r, 4)
        _full(r)
        try:
            ok = c.get("/readyz")  # full, but the cache can make room: jobs can be queued
            assert ok.status_code == 200, ok.text
            assert r.zcard(keys.PATHS_INDEX) < 4
            cache.make_room(r, 10**9)  # nothing left to free
            _full(r, -50_000)
            resp = c.get("/readyz")
            assert resp.status_code == 503 and resp.headers["retry-after"]
            assert resp.json()["field"] == "queue" and "full" in resp.json()["reason"]
            build = c.post("/v1/maps", json={"bands": ["nr3500"]})
            assert build.status_code == 503 and build.headers["retry-after"], build.text
        finally:
            r.config_set("maxmemory", "0")
        assert c.get("/readyz").status_code == 200
