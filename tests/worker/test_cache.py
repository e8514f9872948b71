"""The bounded path and query caches (services.cache) on a real Redis server, and Redis at maxmemory:
the API answers 503 problem+json (never 500) while Redis refuses writes, and recovers when it frees."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from fastapi.testclient import TestClient

from services import cache, keys, procs
from services.settings import Settings, get_settings


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[int, Path]]:
    root = tmp_path_factory.mktemp("cache")
    port = procs.free_port()
    srv = procs.start_redis(port, root / "redis")
    try:
        yield port, root
    finally:
        srv.stop()


def test_the_cache_keeps_the_newest_entries(server: tuple[int, Path]) -> None:
    r = redis.Redis(port=server[0])
    r.flushdb()
    for k in range(7):
        deleted = cache.put(r, keys.path(f"p{k}"), keys.PATHS_INDEX, {"geojson": f"{k}" * 100}, 60, 4, 10**9)
        assert deleted == (1 if k >= 4 else 0)
    assert r.zcard(keys.PATHS_INDEX) == 4
    assert [r.exists(keys.path(f"p{k}")) for k in range(7)] == [0, 0, 0, 1, 1, 1, 1]
    assert 0 < r.ttl(keys.path("p6")) <= 60 and r.hget(keys.path("p6"), "geojson") == b"6" * 100
    one = cache.entry_bytes(keys.path("p6"), {"geojson": "6" * 100})
    assert int(r.get(cache.total(keys.PATHS_INDEX))) == 4 * one  # the byte count follows the deletions
    assert r.hlen(cache.sizes(keys.PATHS_INDEX)) == 4


def test_the_cache_is_bounded_by_bytes(server: tuple[int, Path]) -> None:
    r = redis.Redis(port=server[0])
    r.flushdb()
    body = {"geojson": "x" * 10_000}
    one = cache.entry_bytes(keys.path("q00"), body)
    for k in range(20):
        cache.put(r, keys.path(f"q{k:02d}"), keys.PATHS_INDEX, body, 60, 10**6, 5 * one)
        assert int(r.get(cache.total(keys.PATHS_INDEX))) <= 5 * one
    kept = [k.decode() for k in r.zrange(keys.PATHS_INDEX, 0, -1)]
    assert kept == [keys.path(f"q{k}") for k in range(15, 20)]
    assert sum(r.exists(keys.path(f"q{k:02d}")) for k in range(20)) == 5


def test_a_full_redis_makes_room_by_dropping_the_oldest_entries(server: tuple[int, Path]) -> None:
    r = redis.Redis(port=server[0])
    r.flushdb()
    body = {"geojson": "y" * 50_000}
    for k in range(100):  # 5 MB of cache
        cache.put(r, keys.path(f"f{k:02d}"), keys.PATHS_INDEX, body, 60, 10**6, 10**9)
    r.config_set("maxmemory", str(int(r.info("memory")["used_memory"])))
    try:
        with pytest.raises(redis.exceptions.OutOfMemoryError):
            r.set("covpath:probe", "z" * 100_000)  # full indeed
        # a new entry: room is made (the oldest entries go), then it is written
        cache.put(r, keys.path("new"), keys.PATHS_INDEX, body, 60, 10**6, 10**9)
        assert r.hget(keys.path("new"), "geojson") == body["geojson"].encode()
        assert not r.exists(keys.path("f00")) and r.exists(keys.path("f99"))
        # any other write, the same way
        assert cache.with_room(r, lambda: r.set("covpath:probe", "z" * 100_000)) is True
        left = r.zcard(keys.PATHS_INDEX)
        assert 0 < left < 100
        assert int(r.get(cache.total(keys.PATHS_INDEX))) == left * cache.entry_bytes(keys.path("f00"), body)
        # with nothing left to free, the refusal reaches the caller
        cache.make_room(r, 10**9)
        assert r.zcard(keys.PATHS_INDEX) == 0
        with pytest.raises(redis.exceptions.OutOfMemoryError):
            cache.with_room(r, lambda: r.set("covpath:probe2", "z" * 10**7))
    finally:
        r.config_set("maxmemory", "0")


def test_the_budget_is_a_share_of_maxmemory(server: tuple[int, Path]) -> None:
    r = redis.Redis(port=server[0])
    assert cache.Budget(12345).bytes(r) == 12345
    r.config_set("maxmemory", str(64 << 20))
    try:
        assert cache.Budget().bytes(r) == int((64 << 20) * cache.BUDGET_SHARE)
    finally:
        r.config_set("maxmemory", "0")
    assert cache.Budget().bytes(r) == cache.BUDGET_UNLIMITED


def test_redis_full_is_503_and_recovers(server: tuple[int, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    port, root = server
    r = redis.Redis(port=port)
    monkeypatch.setenv("COVPATH_REDIS_URL", f"redis://127.0.0.1:{port}/0")  # the Celery producer's too
    get_settings.cache_clear()
    settings = Settings(redis_url=f"redis://127.0.0.1:{port}/0", store=str(root / "store"), demo_size=200,
                        demo_sites=2)
    from services.api.main import create_app

    with TestClient(create_app(settings)) as c:
        assert c.get("/v1/cities/demo").status_code == 200  # the demo city is stored (store only)
        used = int(r.info("memory")["used_memory"])
        r.config_set("maxmemory", str(used))  # full: every write that needs memory is refused
        try:
            resp = c.post("/v1/maps", json={"bands": ["nr3500"]})
            assert resp.status_code == 503, resp.text
            assert resp.headers["content-type"] == "application/problem+json"
            assert resp.headers["retry-after"] == "1" and "full" in resp.json()["reason"]
            assert c.get("/v1/cities/demo").status_code == 200  # reads still work
        finally:
            r.config_set("maxmemory", "0")
        resp = c.post("/v1/maps", json={"bands": ["nr3500"]})  # memory freed: the same request works
        assert resp.status_code == 201, resp.text
    get_settings.cache_clear()


def test_a_full_redis_does_not_stop_a_worker_taking_and_acking_messages(server: tuple[int, Path]) -> None:
    # kombu records a taken message as unacknowledged and acknowledges it in a transaction; a full Redis
    # refused both and the worker exited (services.queue patches both; see bench/redis_full.py)
    from kombu import Connection

    import services.queue  # noqa: F401 - installs the patches, as the worker's app does

    port = server[0]
    r = redis.Redis(port=port)
    with Connection(f"redis://127.0.0.1:{port}/1") as conn:
        q = conn.SimpleQueue("covpath-full-test")
        q.put({"n": 1})
        r.config_set("maxmemory", str(int(r.info("memory")["used_memory"])))
        try:
            with pytest.raises(redis.exceptions.OutOfMemoryError):
                r.set("covpath:probe", "x" * 1000)  # Redis is full indeed
            msg = q.get(timeout=5)
            assert msg.payload == {"n": 1}
            msg.ack()
        finally:
            r.config_set("maxmemory", "0")
        q.close()
