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
    for k in range(7):
        deleted = cache.put(r, keys.path(f"p{k}"), keys.PATHS_INDEX, {"geojson": f"{k}" * 100}, 60, 4)
        assert deleted == (1 if k >= 4 else 0)
    assert r.zcard(keys.PATHS_INDEX) == 4
    assert [r.exists(keys.path(f"p{k}")) for k in range(7)] == [0, 0, 0, 1, 1, 1, 1]
    assert 0 < r.ttl(keys.path("p6")) <= 60 and r.hget(keys.path("p6"), "geojson") == b"6" * 100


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
