"""Worker tasks in process against a real Redis server and a real store (Celery in eager mode), the
reliability configuration, and the bounded LRU of hot volumes."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import redis

from covpath.bands import resolve_bands
from covpath.demo import demo_city
from covpath.errors import CovpathError
from covpath.store import Store
from covpath.volume import MapSpec
from services import keys, procs
from services.settings import get_settings
from services.worker import base, builds, heal, paths, queries  # noqa: F401 - registers their tasks


@pytest.fixture(scope="module")
def worker_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    root = tmp_path_factory.mktemp("worker")
    port = procs.free_port()
    server = procs.start_redis(port, root / "redis")
    mp = pytest.MonkeyPatch()
    mp.setenv("COVPATH_REDIS_URL", f"redis://127.0.0.1:{port}/0")
    mp.setenv("COVPATH_STORE", str(root / "store"))
    get_settings.cache_clear()
    from services.worker import base
    from services.worker.app import app

    base.R.reset()
    app.conf.task_always_eager = True
    app.conf.task_eager_propagates = True
    try:
        yield {"redis": redis.Redis(port=port), "store": Store(str(root / "store"))}
    finally:
        app.conf.task_always_eager = False
        base.R.reset()
        mp.undo()
        get_settings.cache_clear()
        server.stop()


def new_job(r: redis.Redis, process: str = "build-map") -> str:
    from services.jobs import new_job_id, now_iso

    jid = new_job_id()
    r.hset(keys.job(jid), mapping={"id": jid, "process": process, "status": "accepted", "progress": 0,
                                   "created": now_iso(), "updated": now_iso()})
    return jid


def test_reliability_configuration() -> None:

    from services.worker.app import app

    c = app.conf
    assert c.task_acks_late and c.task_reject_on_worker_lost and c.worker_prefetch_multiplier == 1
    vt = c.broker_transport_options["visibility_timeout"]
    assert vt >= 600 and c.broker_transport_options["unacked_restore_interval"] < vt
    for t in (builds.build_map, builds.build_tile, builds.finalize_map, paths.plan_path, paths.plan_batch):
        assert t.acks_late and t.reject_on_worker_lost
        assert OSError in t.autoretry_for and redis.exceptions.ConnectionError in t.autoretry_for
        assert CovpathError in t.dont_autoretry_for and not issubclass(CovpathError, t.autoretry_for)
        assert t.retry_backoff and t.retry_jitter and t.retry_backoff_max == 60
    assert c.task_routes["covpath.build_tile"]["queue"] == "builds" and c.task_default_queue == "plans"
    assert "covpath.finalize_map" not in c.task_routes  # a short task: never behind other builds' tiles
    assert c.task_serializer == "json" and c.accept_content == ["json"]


def test_build_map_task_fans_out_and_finalizes(worker_env: dict) -> None:
    r, store = worker_env["redis"], worker_env["store"]
    city = demo_city(200, n_sites=2, seed=3)
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["lte1800"]), area=city.meta.area, tile=32)
    payload = [new_job(r), spec.model_dump(mode="json")]
    assert json.loads(json.dumps(payload)) == payload  # plain JSON: ids and specs, no arrays
    builds.build_map.delay(*payload)
    job = {k.decode(): v.decode() for k, v in r.hgetall(keys.job(payload[0])).items()}
    assert job["status"] == "successful" and job["progress"] == "100" and job["tiles_done"] == "25"
    assert store.map_state(spec.map_id) == "complete"
    assert not r.exists(keys.tiles_done(spec.map_id)) and not r.hexists(keys.BUILDS, payload[0])


def test_a_stalled_build_gets_its_missing_tiles_again(worker_env: dict) -> None:
    # a tile message lost for good (a worker killed between taking it and recording it): the heartbeat's
    # healer enqueues the missing tile once the build has written nothing for build_stall_s
    r, store = worker_env["redis"], worker_env["store"]
    city = demo_city(200, n_sites=2, seed=4)
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["lte1800"]), area=city.meta.area, tile=64)
    store.create_map(city, spec)
    tiles = [(int(a), int(b)) for a, b in store.tiles(spec.map_id)]
    jid = new_job(r)
    base.R.jobs.start(jid, tiles_total=len(tiles), message="computing tiles")
    r.hset(keys.BUILDS, jid, json.dumps({"map_id": spec.map_id, "tiles": [list(t) for t in tiles]}))
    for ti, tj in tiles[:-1]:  # every tile but the last: its message was lost
        builds.build_tile.delay(jid, spec.map_id, ti, tj, len(tiles))
    assert r.hget(keys.job(jid), "status") == b"running" and store.map_state(spec.map_id) != "complete"
    ttl = r.ttl(keys.tiles_done(spec.map_id))  # the written-tiles set of an unfinished build expires
    assert 0 < ttl <= base.get_settings().job_ttl_s
    assert heal.heal_builds(r, stall_s=30) == 0  # written just now: not stalled
    r.hset(keys.job(jid), "updated_ts", f"{time.time() - 31:.3f}")
    with base.job_lease(r, jid, stall_s=1.5):  # a slow tile in progress holds the build's lease
        time.sleep(1.2)  # ... refreshed every 0.5 s, so it outlives its 1 s TTL
        assert r.exists(keys.job_lease(jid)) and heal.heal_builds(r, stall_s=30) == 0
    r.delete(keys.job_lease(jid))  # the lease lapses (its worker died, or no tile runs any more)
    assert heal.heal_builds(r, stall_s=30) == 1
    assert r.hget(keys.job(jid), "status") == b"successful" and store.map_state(spec.map_id) == "complete"
    assert not r.hexists(keys.BUILDS, jid)
    # a build that is no longer live leaves the watch list without any work
    gone = new_job(r)
    r.hset(keys.job(gone), "status", "dismissed")
    r.hset(keys.BUILDS, gone, json.dumps({"map_id": spec.map_id, "tiles": [list(t) for t in tiles]}))
    assert heal.heal_builds(r, stall_s=30) == 0 and not r.hexists(keys.BUILDS, gone)


def test_builds_are_resumed_from_the_store_after_redis_lost_them(worker_env: dict) -> None:
    # Redis restarted without persistence: the job record, the queued tiles and the count of written
    # tiles are gone; the store still has the map, half written, and knows which tiles are complete
    r, store = worker_env["redis"], worker_env["store"]
    city = demo_city(200, n_sites=2, seed=6)
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["lte1800", "nr3500"]), area=city.meta.area,
                   tile=64)
    store.create_map(city, spec)
    tiles = store.tiles(spec.map_id)
    for t in tiles[:3]:
        store.build_tile(spec.map_id, t)
    assert store.written_tiles(spec.map_id) == {tuple(t) for t in tiles[:3]} and len(tiles) > 3
    dropped = MapSpec(city_id=city.city_id, bands=resolve_bands(["mmw28"]), area=city.meta.area, tile=64)
    store.create_map(city, dropped)
    store.abandon(dropped.map_id)  # its job was dismissed: not resumed
    r.set(keys.EPOCH, "1")  # this Redis has been serving the workers all along: nothing to resume
    assert heal.resume_builds(r) == 0 and store.map_state(spec.map_id) == "building"
    r.flushdb()  # ... until it loses everything
    before = store.written_tiles(spec.map_id)
    assert heal.resume_builds(r) == 1
    assert store.map_state(spec.map_id) == "complete" and store.map_state(dropped.map_id) == "building"
    job_id = r.get(keys.build(spec.map_id)).decode()
    assert r.hget(keys.job(job_id), "status") == b"successful"
    assert int(r.hget(keys.STATS, "tiles")) == len(tiles) - len(before)  # only the missing tiles computed
    assert heal.resume_builds(r) == 0


def test_invalid_input_fails_the_job_without_retry(worker_env: dict) -> None:
    r = worker_env["redis"]
    spec = MapSpec(city_id="0123456789abcdef", bands=resolve_bands(["lte1800"]),
                   area={"row0": 0, "row1": 10, "col0": 0, "col1": 10})
    jid = new_job(r)
    result = builds.build_map.apply([jid, spec.model_dump(mode="json")])
    assert result.get() == "failed" and result.state == "SUCCESS"  # recorded, not raised: no retry
    err = json.loads(r.hget(keys.job(jid), "error"))
    assert err["code"] == "not-found" and err["field"] == "city"
    assert r.hget(keys.job(jid), "status") == b"failed"


def test_dismissed_job_does_nothing(worker_env: dict) -> None:
    r = worker_env["redis"]
    jid = new_job(r)
    r.hset(keys.job(jid), "status", "dismissed")
    assert builds.build_tile.apply([jid, "0123456789abcdef", 0, 0, 1]).get() == "skipped"


def test_hot_maps_lru(tmp_path: Path) -> None:
    from services.worker.hot import HotMaps

    store = Store(str(tmp_path))
    ids = []
    for seed in (1, 2):
        city = demo_city(160, n_sites=2, seed=seed)
        store.put_city(city)
        spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["mmw28"]), area=city.meta.area, tile=64)
        ids.append(store.build_map(city, spec))
    loads: list[str] = []
    one = store.open_map(ids[0])
    a = one.area
    rows, cols = np.meshgrid(np.arange(a.shape[0]), np.arange(a.shape[1]), indexing="ij")
    one.columns("mmw28", rows.ravel(), cols.ravel())  # every chunk: 2 x 2 of 64 columns
    assert one.loads == 4
    hot = HotMaps(store, max_bytes=int(one.nbytes * 1.5), on_load=loads.append)
    m = hot.get(ids[0], "mmw28")
    m.columns("mmw28", rows.ravel(), cols.ravel())
    hot.get(ids[0], "mmw28").columns("mmw28", rows.ravel(), cols.ravel())
    assert loads == ["map"] + ["chunk"] * 4  # the repeat touches no zarr
    hot.get(ids[1], "mmw28").columns("mmw28", rows.ravel(), cols.ravel())
    assert ids[0] not in hot and ids[1] in hot and hot.nbytes <= hot.max_bytes
    hot.get(ids[1], "mmw28")
    assert loads == ["map"] + ["chunk"] * 4 + ["map"] + ["chunk"] * 4


def test_time_limits_count_cpu_time_and_a_stall_is_retryable() -> None:
    from celery.exceptions import SoftTimeLimitExceeded

    from services.api.errors import CODE_STATUS
    from services.worker.app import app
    from services.worker.base import CpuTimeExceeded, cpu_limit, error_record, wall_limit

    rec = error_record(CpuTimeExceeded(60.0))
    assert rec["code"] == "input-too-large" and rec["field"] == "params" and "CPU time" in rec["reason"]
    assert CODE_STATUS[rec["code"]][0] == 413
    stalled = error_record(SoftTimeLimitExceeded())  # the wall clock ran out: the worker stalled
    assert CODE_STATUS[stalled["code"]][0] == 503 and "retry" in stalled["reason"]
    with cpu_limit(0.2):  # waiting uses no CPU time: no limit reached
        time.sleep(0.5)
    spun = 0
    with pytest.raises(CpuTimeExceeded), cpu_limit(0.2):
        while True:
            spun += sum(range(1000))
    with cpu_limit(0.05):  # the timer is disarmed on leaving the block
        pass
    time.sleep(0.01)
    t0 = time.process_time()
    while time.process_time() - t0 < 0.1:
        spun += 1
    tasks = {n: app.tasks[n] for n in ("covpath.plan_path", "covpath.plan_batch", "covpath.query_point",
                                       "covpath.render_slice")}
    cpu = {n: t.cpu_time_limit for n, t in tasks.items()}
    assert cpu["covpath.plan_path"] == cpu["covpath.query_point"] == cpu["covpath.render_slice"] == 60.0
    assert cpu["covpath.plan_batch"] == 1800.0
    assert all(t.soft_time_limit == wall_limit(cpu[n]) > 2 * cpu[n] for n, t in tasks.items())


def test_a_job_whose_worker_died_is_sent_again(worker_env: dict) -> None:
    # a build killed during its first step (creating the map), before any tile was enqueued: only its
    # watch entry knows it; the heartbeat sends build_map again once the job shows no sign of life
    r, store = worker_env["redis"], worker_env["store"]
    city = demo_city(200, n_sites=2, seed=5)
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["lte1800"]), area=city.meta.area, tile=64)
    jid = new_job(r)
    watch = {"task": "covpath.build_map", "args": [jid, spec.model_dump(mode="json")]}
    r.hset(keys.WATCH, jid, json.dumps(watch))
    assert heal.heal_jobs(r, stall_s=30) == 0  # accepted: waiting in its queue, not lost
    base.R.jobs.start(jid, message="creating the map")  # a worker took it ... and died
    assert heal.heal_jobs(r, stall_s=30) == 0  # updated just now
    r.hset(keys.job(jid), "updated_ts", f"{time.time() - 31:.3f}")
    r.set(keys.job_lease(jid), "1", ex=5)  # ... but a task of it still runs somewhere: slow, not lost
    assert heal.heal_jobs(r, stall_s=30) == 0
    r.delete(keys.job_lease(jid))
    assert heal.heal_jobs(r, stall_s=30) == 1
    assert r.hget(keys.job(jid), "status") == b"successful" and store.map_state(spec.map_id) == "complete"
    assert heal.heal_jobs(r, stall_s=30) == 0 and not r.hexists(keys.WATCH, jid)  # final: unwatched


def test_a_redis_failure_is_recorded_as_503_not_500() -> None:
    from services.api.errors import CODE_STATUS
    from services.worker.base import error_record

    full = redis.exceptions.OutOfMemoryError("command not allowed when used memory > 'maxmemory'")
    rec = error_record(full)
    assert CODE_STATUS[rec["code"]][0] == 503 and "retry" in rec["reason"]
    assert CODE_STATUS[error_record(RuntimeError("bug"))["code"]][0] == 500
