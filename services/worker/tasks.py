"""Celery tasks: map builds (fanned out per tile), path plans, batch plans, point and slice queries.

Each task parses its plain-JSON payload (ids, specs and positions, never arrays), calls the core and
records the outcome: job tasks in the job record (:class:`services.jobs.SyncJobs`), results in the Redis
keys of :mod:`services.keys`. The first argument of every task is the id it reports to (a job id, or a
query key for point/slice queries), so a failure handler can always record the failure.

A map build is ``build_map`` (create the map group and its empty arrays, enqueue one ``build_tile`` per
tile not yet written), then ``build_tile`` x N (each writes its own chunks and counts itself in a Redis
set; progress = written / total), and the tile that completes the set enqueues ``finalize_map``, which
sets the map's ``complete`` flag. Every worker's heartbeat enqueues again the missing tiles of a build
that has written no tile for ``build_stall_s`` (:func:`heal_builds`). A dismissed job's remaining tiles
do nothing. Tiles written by an earlier, dismissed or lost build of the same map are not redone.
"""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import redis
from celery import Task
from celery.exceptions import SoftTimeLimitExceeded
from celery.signals import worker_process_init, worker_ready, worker_shutdown

from covpath.errors import CovpathError, InputTooLarge, MapNotReady, Unavailable
from services import cache, keys, queue
from services.jobs import SyncJobs, status_info
from services.settings import get_settings
from services.worker.app import app

log = logging.getLogger("covpath.worker")

IO_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    redis.exceptions.ConnectionError,
    redis.exceptions.TimeoutError,
)
"""Transient faults (the store's file system or object storage, Redis): retried with backoff."""


# -- process resources (created lazily, after the fork of a prefork pool) ----------------------------
class _Resources:
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._redis: redis.Redis | None = None
        self._cache: redis.Redis | None = None
        self.budget = cache.Budget(get_settings().cache_max_bytes)
        self._store = None
        self._hot = None
        self._jobs: SyncJobs | None = None

    @property
    def redis(self) -> redis.Redis:
        if self._redis is None:
            self._redis = redis.Redis.from_url(get_settings().redis_url, socket_connect_timeout=2,
                                               socket_timeout=10, health_check_interval=30)
        return self._redis

    @property
    def cache(self) -> redis.Redis:
        """The Redis of the path and query caches (the main one unless ``COVPATH_CACHE_REDIS_URL``)."""
        if self._cache is None:
            s = get_settings()
            self._cache = self.redis if s.cache_url == s.redis_url else redis.Redis.from_url(
                s.cache_url, socket_connect_timeout=2, socket_timeout=10, health_check_interval=30)
        return self._cache

    def put(self, key: str, value: bytes, ttl_s: int) -> None:
        """Write a job's result, making room in a full Redis (:func:`services.cache.with_room`)."""
        cache.with_room(self.redis, lambda: self.redis.set(key, value, ex=ttl_s))

    @property
    def jobs(self) -> SyncJobs:
        if self._jobs is None:
            self._jobs = SyncJobs(self.redis, get_settings().job_ttl_s, on_change=notify_subscribers)
        return self._jobs

    @property
    def store(self):  # noqa: ANN201 - covpath.store.Store
        if self._store is None:
            from covpath.store import Store

            s = get_settings()
            self._store = Store(s.store, storage_options=s.store_options or None)
        return self._store

    @property
    def hot(self):  # noqa: ANN201 - HotMaps
        if self._hot is None:
            from services.worker.hot import HotMaps

            self._hot = HotMaps(self.store, get_settings().worker_cache_bytes, on_load=self.count_load)
        return self._hot

    def count_load(self, kind: str) -> None:
        self.count(f"{kind}_loads")

    def count(self, name: str) -> None:
        """Add one to the counter ``name`` of :data:`services.keys.STATS` (best effort: a full or absent
        Redis loses the count, not the task)."""
        with contextlib.suppress(redis.exceptions.RedisError):
            self.redis.hincrby(keys.STATS, name, 1)


R = _Resources()


class CpuTimeExceeded(Exception):  # noqa: N818 - named as Celery's SoftTimeLimitExceeded
    """A task used more CPU time than its limit (:func:`cpu_limit`)."""

    def __init__(self, limit_s: float) -> None:
        super().__init__(f"more than {limit_s:g} s of CPU time")
        self.limit_s = limit_s


STALL_FACTOR = 4.0
"""A task's wall-clock limit is this many times its CPU-time limit, plus :data:`STALL_SLACK_S`."""
STALL_SLACK_S = 60.0


def wall_limit(cpu_s: float) -> float:
    """The wall-clock (soft) time limit of a task whose CPU-time limit is ``cpu_s``: far enough above it
    that only a stalled worker (stopped, starved, a frozen VM) reaches it."""
    return STALL_FACTOR * cpu_s + STALL_SLACK_S


@contextlib.contextmanager
def cpu_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`CpuTimeExceeded` in the block once this process has used ``seconds`` of CPU time
    in it (``ITIMER_PROF``: user + system time of all its threads, counted by the kernel, so a stopped
    or starved process is not charged). Outside the main thread (a thread pool) no limit is set: signal
    handlers run in the main thread only. The exception is raised between Python bytecodes, so a long
    numba kernel finishes its call first."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expired(signum: int, frame: Any) -> None:  # noqa: ARG001, ANN401 - signal handler signature
        raise CpuTimeExceeded(float(seconds))

    previous = signal.signal(signal.SIGPROF, expired)
    signal.setitimer(signal.ITIMER_PROF, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0.0)
        signal.signal(signal.SIGPROF, previous)


def error_record(exc: BaseException) -> dict[str, Any]:
    """The JSON error a job or cache entry records (the API turns ``code`` into a status).

    A task over its CPU-time limit (:class:`CpuTimeExceeded`) is an :class:`InputTooLarge` (413): the
    request costs more than this server allows. A task over its wall-clock limit without having used its
    CPU time (``SoftTimeLimitExceeded``: the worker was stopped or starved) is 503, to be retried: not the
    request's fault."""
    if isinstance(exc, CpuTimeExceeded):
        exc = InputTooLarge(f"the work needed more than this server's limit of {exc.limit_s:g} s of CPU "
                            "time: a shorter line, a narrower corridor or a larger lattice", "params")
    if isinstance(exc, SoftTimeLimitExceeded):
        return {"code": "service-unavailable", "field": None,
                "reason": "the worker stalled (it was stopped or starved of CPU past the task's wall-clock "
                          "limit); retry", "detail": "wall-clock limit reached"}
    if isinstance(exc, CovpathError):
        return {"code": exc.code, "field": exc.field, "reason": exc.reason, "detail": str(exc)}
    if isinstance(exc, redis.exceptions.RedisError):  # down, or full and refusing writes: retry later
        return {"code": "service-unavailable", "field": None,
                "reason": f"Redis could not store the result ({type(exc).__name__}); retry shortly",
                "detail": str(exc)[:300]}
    return {"code": "internal-error", "field": None, "reason": f"{type(exc).__name__}: {exc}",
            "detail": "the worker failed; see its log"}


class CovpathTask(Task):
    """Base task: late acks, retries with exponential backoff and jitter on I/O faults only.

    ``reports`` says where a final failure is recorded: ``"job"`` (the first argument is a job id) or
    ``"query"`` (a query key).
    """

    acks_late = True
    reject_on_worker_lost = True
    autoretry_for = IO_ERRORS
    dont_autoretry_for = (CovpathError,)
    retry_backoff = 1
    retry_backoff_max = 60
    retry_jitter = True
    reports = "job"

    max_retries = get_settings().task_max_retries
    cpu_time_limit: float | None = None
    """CPU seconds the task may use (:func:`cpu_limit`); its ``soft_time_limit`` (wall clock) is
    :func:`wall_limit` of it."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        with cpu_limit(self.cpu_time_limit):
            if self.reports != "job" or not args:
                return super().__call__(*args, **kwargs)
            with job_lease(R.redis, str(args[0]), get_settings().build_stall_s):
                return super().__call__(*args, **kwargs)

    def on_failure(self, exc: BaseException, task_id: str, args: tuple, kwargs: dict, einfo: Any) -> None:
        if not args:
            return
        try:
            if self.reports == "job":
                R.jobs.fail(str(args[0]), error_record(exc))
            else:
                _store_query(str(args[0]), error=error_record(exc))
        except Exception:  # noqa: BLE001 - Redis itself may be what failed
            log.exception("could not record the failure of %s", self.name)


def _task(name: str, reports: str = "job", cpu_s: float | None = None, **kw: Any):  # noqa: ANN202
    """A :class:`CovpathTask`; ``cpu_s``: its CPU-time limit (and a wall-clock one above it)."""
    if cpu_s is not None:
        kw.update(cpu_time_limit=cpu_s, soft_time_limit=wall_limit(cpu_s))
    return app.task(name=name, base=CovpathTask, bind=True, reports=reports, **kw)


# -- map builds ----------------------------------------------------------------------------------------
@_task(queue.BUILD_MAP)
def build_map(self: Task, job_id: str, spec: dict[str, Any]) -> str:
    """Create the map of ``spec`` (rasters, empty arrays; horizons come per tile), enqueue missing tiles."""
    from covpath.volume import MapSpec

    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id, message="creating the map")
    try:
        spec_ = MapSpec.model_validate(spec)
        map_id = spec_.map_id
        store = R.store
        state = store.map_state(map_id)
        if state == "complete":
            jobs.succeed(job_id, result_key=map_id, message="the map was already built")
            return map_id
        if state == "missing":  # no chunk of an earlier attempt survives: forget its tiles
            R.redis.delete(keys.tiles_done(map_id))
        city = store.get_city(spec_.city_id)
        store.create_map(city, spec_)
        tiles = store.tiles(map_id)
    except CovpathError as e:
        jobs.fail(job_id, error_record(e))
        return "failed"
    # tiles written by an earlier attempt: as Redis counted them, and as the store shows them (Redis may
    # have lost its count, which the last tile compares with the total)
    done = {m.decode() for m in R.redis.smembers(keys.tiles_done(map_id))}
    lost = {f"{a},{b}" for a, b in store.written_tiles(map_id)} - done
    if lost:
        with R.redis.pipeline(transaction=False) as p:
            p.sadd(keys.tiles_done(map_id), *lost)
            p.expire(keys.tiles_done(map_id), get_settings().job_ttl_s)
            p.execute()
        done |= lost
    todo = [t for t in tiles if f"{t[0]},{t[1]}" not in done]
    jobs.start(job_id, tiles_total=len(tiles), tiles_done=len(tiles) - len(todo),
               progress=int(99 * (len(tiles) - len(todo)) / len(tiles)), message="computing tiles")
    watch = {"map_id": map_id, "tiles": [[int(a), int(b)] for a, b in tiles]}
    with R.redis.pipeline(transaction=True) as p:  # from here on heal_builds watches the tiles
        p.hset(keys.BUILDS, job_id, json.dumps(watch))
        p.hdel(keys.WATCH, job_id)
        p.execute()
    if not todo:
        finalize_map.delay(job_id, map_id)
    for ti, tj in todo:
        build_tile.delay(job_id, map_id, int(ti), int(tj), len(tiles))
    return map_id


@_task(queue.BUILD_TILE)
def build_tile(self: Task, job_id: str, map_id: str, ti: int, tj: int, total: int) -> str:
    """Compute and write one tile of every band of ``map_id`` (idempotent)."""
    if not R.jobs.is_live(job_id):
        return "skipped"
    try:
        R.store.build_tile(map_id, (ti, tj))
    except CovpathError as e:
        R.jobs.fail(job_id, error_record(e))
        return "failed"
    n = R.jobs.tile_done(job_id, map_id, (ti, tj), total)
    R.count("tiles")
    if n >= total:
        finalize_map.delay(job_id, map_id)
    return f"{n}/{total}"


@_task(queue.FINALIZE_MAP)
def finalize_map(self: Task, job_id: str, map_id: str) -> str:
    """Set the map's ``complete`` flag once every chunk is written; the job is then successful."""
    store = R.store
    if store.map_state(map_id) != "complete":
        try:
            store.finalize(map_id, {"tiles_s": _build_seconds(job_id)})
        except MapNotReady as e:
            # A duplicate count (a redelivered tile) can run finalize before the last chunk lands; the
            # real last tile enqueues finalize again, so this one only records nothing.
            if self.request.retries < 3:
                raise self.retry(countdown=2.0, exc=e) from e
            R.jobs.fail(job_id, error_record(e))
            return "failed"
    R.jobs.succeed(job_id, result_key=map_id, message="map built")
    R.redis.delete(keys.tiles_done(map_id))
    R.redis.hdel(keys.BUILDS, job_id)
    return map_id


@contextlib.contextmanager
def job_lease(client: redis.Redis, job_id: str, stall_s: float) -> Iterator[None]:
    """Keep the job's lease (:func:`services.keys.job_lease`) alive while the block runs: refreshed
    every ``stall_s / 3`` seconds with a TTL of ``stall_s``, so a task slower than ``stall_s`` (a cold
    worker's first tile compiles its kernels for ~40 s) is not taken for a lost one, and a worker killed
    mid-task lets it lapse within ``stall_s``. Every job task runs inside it (:class:`CovpathTask`)."""
    key, ttl = keys.job_lease(job_id), max(1, int(stall_s))
    stop = threading.Event()

    def refresh() -> None:
        while True:
            with contextlib.suppress(redis.exceptions.RedisError):
                client.set(key, "1", ex=ttl)
            if stop.wait(max(0.5, stall_s / 3)):
                return

    t = threading.Thread(target=refresh, name="covpath-lease", daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()


def _lost(client: redis.Redis, watch: str, job_id: str, stall_s: float, started_only: bool) -> bool:
    """Whether the job ``job_id`` of the watch list ``watch`` lost its worker and this caller heals it:
    live (``running``, or also ``accepted`` unless ``started_only``), no update and no lease
    (:func:`job_lease`) for ``stall_s`` seconds, and the heal lock taken (one worker heals a job per
    ``stall_s``). A job that is no longer live leaves the watch list."""
    status, updated = client.hmget(keys.job(job_id), "status", "updated_ts")
    state = status.decode() if status is not None else None
    if state not in ("accepted", "running"):
        client.hdel(watch, job_id)
        return False
    if started_only and state != "running":
        return False
    if updated is not None and time.time() - float(updated) < stall_s:
        return False
    if client.exists(keys.job_lease(job_id)):  # a task of it runs: slow, not lost
        return False
    return bool(client.set(keys.heal_lock(job_id), "1", nx=True, ex=max(1, int(stall_s))))


def heal_builds(client: redis.Redis, stall_s: float) -> int:
    """Enqueue again the missing tiles of every running build with no tile written for ``stall_s``
    seconds and no tile being computed (its lease lapsed; :func:`job_lease`), or its ``finalize_map``
    when none is missing; forget builds that are no longer live.
    Returns how many tiles it enqueued.

    A worker that dies holding a tile gives it back only after the visibility timeout (1 h by default),
    and a worker killed between taking a message from Redis and recording it as unacknowledged loses it
    for good (the Redis transport's gap). Tiles are idempotent, so a duplicate costs only compute. Run by
    every worker's heartbeat; a lock makes one worker heal a build per ``stall_s``."""
    n = 0
    for raw_id, raw in client.hgetall(keys.BUILDS).items():
        job_id = raw_id.decode()
        if not _lost(client, keys.BUILDS, job_id, stall_s, started_only=False):
            continue
        build = json.loads(raw)
        done = {m.decode() for m in client.smembers(keys.tiles_done(build["map_id"]))}
        todo = [(a, b) for a, b in build["tiles"] if f"{a},{b}" not in done]
        log.warning("build %s of map %s: no tile written for %.0f s, enqueueing its %d missing tiles again",
                    job_id, build["map_id"], stall_s, len(todo))
        for a, b in todo:
            build_tile.delay(job_id, build["map_id"], a, b, len(build["tiles"]))
        if not todo:
            finalize_map.delay(job_id, build["map_id"])
        n += len(todo)
    return n


def heal_jobs(client: redis.Redis, stall_s: float) -> int:
    """Send again the task of every watched job (:data:`services.keys.WATCH`) that a worker started
    (status ``running``) but that has had no sign of life for ``stall_s`` seconds: no update and no lease
    (:func:`job_lease`), i.e. its worker died. A job still ``accepted`` waits in its queue and is left
    alone; a final or vanished one leaves the watch list. Tasks are idempotent and a batch skips the
    paths already cached, so a healed batch resumes rather than restarts. Returns how many it sent."""
    n = 0
    for raw_id, raw in client.hgetall(keys.WATCH).items():
        job_id = raw_id.decode()
        if not _lost(client, keys.WATCH, job_id, stall_s, started_only=True):
            continue
        w = json.loads(raw)
        log.warning("job %s (%s): its worker stopped for %.0f s; sending its task again", job_id, w["task"],
                    stall_s)
        app.tasks[w["task"]].apply_async(args=w["args"])
        n += 1
    return n


def resume_builds(client: redis.Redis) -> int:
    """Resume the store's unfinished builds when Redis holds no record of them: Redis restarted without
    persistence (or was flushed, or is new) and took the job records, queued tiles and counts with it.

    Such a Redis has no :data:`services.keys.EPOCH`; the first heartbeat that sets it (one worker, ``SET
    NX``) starts a build job for every created, unfinished map of the store that was not abandoned
    (dismissed; :meth:`covpath.store.Store.abandon`) and has no build job, as ``POST /v1/maps`` would:
    ``build_map`` then computes only the tiles the store lacks (:meth:`~covpath.store.Store.written_tiles`).
    The client's old job id is gone with Redis; the map completes without a retry. Returns how many builds
    it resumed."""
    if not client.set(keys.EPOCH, f"{time.time():.3f}", nx=True):
        return 0
    s = get_settings()
    jobs = SyncJobs(client, s.job_ttl_s)
    n = 0
    for map_id, spec in R.store.unfinished_maps():
        job_id, created = jobs.claim(keys.build(map_id), "build-map", map_id=map_id, dedupe_ttl_s=s.job_ttl_s,
                                     message="resumed: Redis lost its record of this build",
                                     stale_s=s.visibility_timeout_s)
        if not created:
            continue
        client.hset(keys.WATCH, job_id, json.dumps({"task": queue.BUILD_MAP, "args": [job_id, spec]}))
        build_map.apply_async(args=[job_id, spec])
        log.warning("Redis holds no record of the build of map %s: resumed as job %s", map_id, job_id)
        n += 1
    return n


def _build_seconds(job_id: str) -> float:
    """Seconds since the job started (0 when unknown)."""
    from datetime import UTC, datetime

    started = R.redis.hget(keys.job(job_id), "started")
    if not started:
        return 0.0
    t0 = datetime.strptime(started.decode(), "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC).timestamp()
    return round(time.time() - t0, 3)


# -- paths ---------------------------------------------------------------------------------------------
_ZONES: dict[str, Any] = {}


def zone_sets(ids: tuple[str, ...] | list[str]) -> list[tuple[str, Any]]:
    """``(id, ZoneSet)`` of the stored zone sets ``ids`` (read once per process: a set never changes);
    a missing one raises :class:`~covpath.errors.NotFound` (field ``zones``)."""
    out = []
    for z in ids:
        zs = _ZONES.get(z)
        if zs is None:
            zs = R.store.get_zones(z)
            if len(_ZONES) > 256:
                _ZONES.clear()
            _ZONES[z] = zs
        out.append((z, zs))
    return out


def plan_and_cache(map_id: str, request: dict[str, Any], cache_key: str,
                   formats: list[str] | tuple[str, ...] = (), render_only: bool = False
                   ) -> tuple[bytes | None, dict | None]:
    """Plan one path and cache it (or its error) under ``cache_key``: its GeoJSON, the other ``formats``
    asked for, and the request itself (fields ``request``, ``map``), so that a later request for another
    format renders it here again (:func:`render_path`) without the API having to know the request.

    Returns ``(geojson bytes, None)`` or ``(None, problem)``. Only :class:`CovpathError` is cached (it
    is a property of the request), except :class:`InputTooLarge` and :class:`Unavailable`, which depend
    on this server (its limits, ``COVPATH_MAX_SEARCH_NODES``; an optional part it lacks) and are only
    returned; other exceptions propagate. A format the map cannot give (a .plan or KML needs a CRS) is
    cached as ``<format>_error`` -- for :data:`~services.cache.TRANSIENT_ERROR_S` only
    (``<format>_error_until``) when the cause is the server's (:class:`Unavailable`), so an error never
    outlives its cause for long.
    Formats are rendered on demand, not all at once: a long ``och`` path's KML alone takes ~90 ms and
    160 KB.
    """
    from covpath.formats import FORMATS
    from covpath.planning import plan
    from covpath.request import PlanRequest

    s = get_settings()
    fields: dict[str, bytes] = {"request": json.dumps(request).encode(), "map": map_id.encode()}
    try:
        req = PlanRequest.model_validate(request)
        cmap = R.hot.get(map_id, req.band)
        path = plan(cmap, req, max_search_nodes=s.max_search_nodes, zone_sets=zone_sets(req.zones))
        gj = FORMATS["geojson"].render(path)
        fields["geojson"] = gj
        for name in formats:
            if name == "geojson" or name not in FORMATS:
                continue
            try:
                fields[name] = FORMATS[name].render(path)
            except CovpathError as e:
                fields[f"{name}_error"] = json.dumps(error_record(e)).encode()
                if isinstance(e, Unavailable):  # this server lacks a part: retried once it may have it
                    fields[f"{name}_error_until"] = f"{time.time() + cache.TRANSIENT_ERROR_S:.0f}".encode()
        err = None
    except (InputTooLarge, Unavailable) as e:
        return None, error_record(e)
    except CovpathError as e:
        err = error_record(e)
        if render_only:  # the path is cached already: only this format fails (e.g. the map is gone)
            fields = {f"{name}_error": json.dumps(err).encode() for name in formats}
        else:
            fields = {"error": json.dumps(err).encode()}
        gj = None
    cache.put(R.cache, keys.path(cache_key), keys.PATHS_INDEX, fields, s.cache_ttl_s, s.cache_max_paths,
              R.budget.bytes(R.cache))
    R.count("plans")
    return gj, err


@_task(queue.PLAN_PATH, cpu_s=get_settings().plan_time_limit_s)
def plan_path(self: Task, job_id: str, map_id: str, request: dict[str, Any], cache_key: str,
              formats: list[str] | None = None) -> str:
    """Plan one path (``request``: a :class:`covpath.request.PlanRequest` as JSON) on ``map_id``, with
    its GeoJSON and the ``formats`` asked for."""
    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id)
    _gj, err = plan_and_cache(map_id, request, cache_key, formats or ())
    if err is None:
        jobs.succeed(job_id, result_key=cache_key)
        return "ok"
    jobs.fail(job_id, err)
    return "failed"


@_task(queue.PLAN_BATCH, cpu_s=get_settings().batch_time_limit_s)
def plan_batch(self: Task, job_id: str, items: list[dict[str, Any]]) -> str:
    """Plan many paths; the result is a FeatureCollection (one Feature per item, in order).

    ``items``: ``{"map": id, "request": PlanRequest JSON, "cache_key": key}``, with ``"error"`` (a problem
    record) for an item the API found unplannable (unknown map or band). Cached items are not planned
    again; an item that fails is a Feature with ``geometry: null`` and ``properties.error``.
    """
    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id, message=f"planning {len(items)} paths")
    s = get_settings()
    features: list[bytes] = []
    n_ok = 0
    step = max(1, len(items) // 20)
    for k, item in enumerate(items):
        if item.get("error"):
            gj, err = None, item["error"]
        else:
            cached = R.cache.hmget(keys.path(item["cache_key"]), ["geojson", "error"])
            gj, err = cached[0], (json.loads(cached[1]) if cached[1] else None)
        if gj is None and err is None:
            gj, err = plan_and_cache(item["map"], item["request"], item["cache_key"])
        if gj is not None:
            n_ok += 1
            features.append(gj)
        else:
            features.append(json.dumps({"type": "Feature", "geometry": None,
                                        "properties": {"index": k, "error": err}}).encode())
        if (k + 1) % step == 0 and not jobs.progress(job_id, int(100 * (k + 1) / len(items))):
            return "skipped"  # dismissed (or expired) meanwhile
    body = (b'{"type":"FeatureCollection","properties":{"planned":%d,"failed":%d},"features":[' % (
        n_ok, len(items) - n_ok) + b",".join(features) + b"]}")
    R.put(keys.result(job_id), body, s.job_ttl_s)
    jobs.succeed(job_id, result_key=job_id, message=f"{n_ok} of {len(items)} paths planned")
    return "ok"


_FLEETS: dict[str, Any] = {}
"""The last fleet results this worker planned, by job id (re-planning from one reuses its flights)."""


@_task(queue.PLAN_FLEET, cpu_s=get_settings().batch_time_limit_s)
def plan_fleet(self: Task, job_id: str, map_id: str, request: dict[str, Any], zips: list[str],
               previous: str | None = None) -> str:
    """Deconflict a fleet (:func:`covpath.fleet.plan_fleet`); the result is the fleet document
    (:func:`covpath.fleet.output.fleet_document`), and a ZIP of its missions per format of ``zips``. With
    ``previous`` (an earlier fleet job this worker planned), missions whose flight still fits keep it; a
    job planned by another worker, or forgotten, is planned afresh."""
    from covpath.fleet import FleetRequest
    from covpath.fleet import plan_fleet as deconflict
    from covpath.fleet.output import fleet_document, missions_zip

    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    req = FleetRequest.model_validate(request)
    jobs.start(job_id, message=f"planning {len(req.missions)} missions")
    s = get_settings()
    try:
        cmap = R.hot.get(map_id, req.band)
        last = [0]

        def progress(done: int, total: int) -> None:
            pct = int(100 * done / total)
            if pct >= last[0] + 5:
                last[0] = pct
                jobs.progress(job_id, pct)

        res = deconflict(cmap, req, zone_sets(req.zones), _FLEETS.get(previous or ""), progress)
        doc = fleet_document(cmap, res)
        for fmt in zips:
            R.put(keys.fleet_zip(job_id, fmt), missions_zip(res, fmt), s.job_ttl_s)
    except CovpathError as e:
        jobs.fail(job_id, error_record(e))
        return "failed"
    _FLEETS[job_id] = res
    while len(_FLEETS) > 8:
        _FLEETS.pop(next(iter(_FLEETS)))
    R.put(keys.result(job_id), json.dumps(doc).encode(), s.job_ttl_s)
    sm = doc["summary"]
    jobs.succeed(job_id, result_key=job_id, message=f"{sm['planned']} of {sm['missions']} missions planned, "
                                                     f"{sm['conflicts']} conflicts")
    return "ok"


@_task(queue.RENDER_PATH, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_path(self: Task, done_key: str, cache_key: str, fmt: str) -> str:
    """Add format ``fmt`` to the cached path ``cache_key``: plan its stored request again (paths are pure
    functions of map and request) and render it; publishes ``done_key`` when the field is written."""
    h = R.cache.hmget(keys.path(cache_key), ["request", "map", fmt, f"{fmt}_error", f"{fmt}_error_until"])
    if h[0] is not None and h[2] is None and (h[3] is None or cache.error_expired(h[4])):
        plan_and_cache(h[1].decode(), json.loads(h[0]), cache_key, (fmt,), render_only=True)
    R.redis.publish(keys.DONE_CHANNEL, done_key)
    return "ok"


# -- job callbacks (services/callbacks.py) ----------------------------------------------------------------
def notify_subscribers(job_id: str, status: str) -> None:
    """Queue one callback delivery per subscriber of ``job_id`` that wants ``status``."""
    from services.callbacks import deliveries

    subs = R.redis.lrange(keys.subscribers(job_id), 0, -1)
    job = R.jobs.record(job_id) if subs else None
    if job is None:
        return
    for args in deliveries([json.loads(v) for v in subs], status, status_info(job)):
        deliver_callback.apply_async(list(args), queue=queue.QUEUE_PLANS)


@app.task(name=queue.DELIVER_CALLBACK, bind=True, acks_late=True, ignore_result=True)
def deliver_callback(self: Task, uri: str, body: str, headers: dict[str, str]) -> str:
    """POST one callback (:func:`services.callbacks.deliver`), retried with backoff until delivered."""
    from services.callbacks import deliver

    s = get_settings()
    outcome, why = deliver(uri, body.encode(), headers, s.callback_secret, s.callback_timeout_s,
                           s.callback_allow_private)
    if outcome == "retry":
        n = self.request.retries
        if n >= s.callback_retries:
            log.warning("callback %s to %s given up after %d tries: %s", headers.get("X-Covpath-Event"), uri,
                        n + 1, why)
            return "given up"
        raise self.retry(countdown=min(300, 2**n), max_retries=s.callback_retries)
    if outcome == "refused":
        log.warning("callback to %s refused: %s", uri, why)
    R.count(f"callbacks_{outcome}")
    return outcome


# -- point and slice queries ---------------------------------------------------------------------------
def _store_query(query_key: str, body: bytes | None = None, media: str = "",
                 error: dict | None = None) -> None:
    s = get_settings()
    fields = {"body": body, "media": media} if error is None else {"error": json.dumps(error)}
    cache.put(R.cache, keys.query(query_key), keys.QUERIES_INDEX, fields, s.cache_ttl_s, s.cache_max_queries,
              R.budget.bytes(R.cache))
    R.redis.publish(keys.DONE_CHANNEL, query_key)


@_task(queue.QUERY_POINT, reports="query", cpu_s=get_settings().plan_time_limit_s)
def query_point(self: Task, query_key: str, map_id: str, band: str, position: dict[str, float],
                agl: float) -> str:
    """SINR, serving cell and flight feasibility at one voxel (:func:`covpath.query.point`)."""
    from covpath.query import point
    from covpath.request import Position

    try:
        body = point(R.hot.get(map_id, band), band, Position.model_validate(position), agl)
        _store_query(query_key, json.dumps(body).encode(), "application/json")
    except CovpathError as e:
        _store_query(query_key, error=error_record(e))
    return "ok"


@_task(queue.QUERY_PROFILE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def query_profile(self: Task, query_key: str, map_id: str, band: str, start: dict[str, float],
                  goal: dict[str, float]) -> str:
    """The full-resolution vertical section along a line (:func:`covpath.query.section`)."""
    from covpath.query import section
    from covpath.request import Position

    try:
        body = section(R.hot.get(map_id, band), band, Position.model_validate(start),
                       Position.model_validate(goal))
        _store_query(query_key, json.dumps(body).encode(), "application/json")
    except CovpathError as e:
        _store_query(query_key, error=error_record(e))
    return "ok"


def _mission(body: dict[str, Any]) -> Any:  # noqa: ANN401 - covpath.loaders.missions.Mission
    from covpath.loaders.missions import Mission, MissionPoint

    return Mission(format=body["format"], points=tuple(MissionPoint(**p) for p in body["points"]), home=None,
                   speed_mps=body.get("speed_mps"), notes=tuple(body.get("notes", ())))


def _answer_json(query_key: str, compute: Callable[[], Any]) -> str:
    """Store ``compute()`` as the JSON answer of a query, or its domain error."""
    try:
        _store_query(query_key, json.dumps(compute()).encode(), "application/json")
    except CovpathError as e:
        _store_query(query_key, error=error_record(e))
    return "ok"


@_task(queue.CHECK_ROUTE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def check_route(self: Task, query_key: str, map_id: str, band: str, mission: dict[str, Any],
                options: dict[str, Any]) -> str:
    """A mission planned elsewhere flown through the map (:func:`covpath.airspace.check.check_route`):
    ``mission`` its waypoints as JSON, ``options`` zone sets, authorisations, departure, speed."""
    from datetime import datetime, timedelta

    from covpath.airspace.check import check_route as check
    from covpath.airspace.space import compile_airspace

    def compute() -> dict[str, Any]:
        cmap = R.hot.get(map_id, band)
        dep = datetime.fromisoformat(options["departure"]) if options.get("departure") else None
        airspace = None
        if options.get("zones"):
            later = None if dep is None else dep + timedelta(days=2)
            sets, auth = zone_sets(options["zones"]), options.get("authorisations", ())
            buffer = float(options.get("zone_buffer_m", 0.0))
            airspace = compile_airspace(cmap.city, sets, auth, dep, later, buffer)
        return check(cmap, band, _mission(mission), airspace=airspace, departure=dep,
                     speed_mps=float(options["speed_mps"]))

    return _answer_json(query_key, compute)


@_task(queue.REPAIR_ROUTE, reports="query", cpu_s=get_settings().batch_time_limit_s)
def repair_route(self: Task, query_key: str, map_id: str, band: str, mission: dict[str, Any],
                 options: dict[str, Any]) -> str:
    """A mission planned elsewhere with its failing spans re-planned (:func:`covpath.airspace.repair`)."""
    from datetime import datetime

    from covpath.airspace.repair import repair_route as repair

    def compute() -> dict[str, Any]:
        dep = datetime.fromisoformat(options["departure"]) if options.get("departure") else None
        return repair(R.hot.get(map_id, band), band, _mission(mission), zone_sets(options.get("zones", ())),
                      options.get("authorisations", ()), dep, float(options["speed_mps"]),
                      options.get("planner", "caa3d"), float(options.get("corridor_m", 120.0)),
                      float(options.get("margin_m", 30.0)), float(options.get("zone_buffer_m", 10.0)))

    return _answer_json(query_key, compute)


@_task(queue.RENDER_SLICE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_slice(self: Task, query_key: str, map_id: str, band: str, agl: float | None, fmt: str = "png",
                 amsl: float | None = None) -> str:
    """``band``'s SINR at ``agl`` m above ground: a PNG with a colour bar, or (``fmt="tif"``) a
    Cloud-Optimized GeoTIFF of SINR, serving cell and outage, at ``agl`` or the altitude ``amsl``."""
    from covpath.exports import slice_geotiff
    from covpath.plots import slice_png

    try:
        cmap = R.hot.get(map_id, band)
        if fmt == "tif":
            body = slice_geotiff(cmap, band, agl=None if agl is None else float(agl),
                                 amsl=None if amsl is None else float(amsl))
            _store_query(query_key, body, "image/tiff; application=geotiff; profile=cloud-optimized")
        else:
            _store_query(query_key, slice_png(cmap, band, float(agl)), "image/png")
    except CovpathError as e:
        _store_query(query_key, error=error_record(e))
    return "ok"


@_task(queue.RENDER_TILE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_tile(self: Task, query_key: str, map_id: str, layer: str, z: int, x: int, y: int,
                band: str | None, agl: float) -> str:
    """A web map tile (PNG, Web Mercator) of a map's layer (:func:`covpath.tiles.render_tile`)."""
    from covpath.tiles import render_tile as render

    try:
        cmap = R.hot.get(map_id, band)
        _store_query(query_key, render(cmap, layer, int(z), int(x), int(y), band, float(agl)), "image/png")
    except CovpathError as e:
        _store_query(query_key, error=error_record(e))
    return "ok"


# -- process set-up and heartbeats ---------------------------------------------------------------------
def _limit_threads() -> None:
    """Numba threads per process for tiles and plans (``COVPATH_WORKER_THREADS``, default 1): N workers
    then scale N-fold instead of competing for the same cores."""
    import numba

    n = min(get_settings().worker_threads, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(n)


@worker_process_init.connect
def _child_init(**_: Any) -> None:
    # Connections and file handles of the parent are not fork-safe. Threads are limited here, in the
    # pool process, never in the parent: a parent that started OpenMP threads cannot fork safely.
    R.reset()
    _limit_threads()
    # every object imported so far (numba, scipy, zarr, pydantic: ~1e6) leaves the collector's reach, so
    # a full collection during a plan walks only what the plans made (garbage collected first, not pinned)
    gc.collect()
    gc.freeze()


_beat_stop = threading.Event()


@worker_ready.connect
def _start_heartbeat(sender: Any = None, **_: Any) -> None:
    name = getattr(sender, "hostname", None) or f"celery@{socket.gethostname()}:{os.getpid()}"
    client = redis.Redis.from_url(get_settings().redis_url, socket_connect_timeout=2, socket_timeout=5)

    stall_s = get_settings().build_stall_s

    def beat() -> None:
        while not _beat_stop.is_set():
            # Redis down: readiness shows it; beat again when it is back
            with contextlib.suppress(redis.exceptions.RedisError):
                client.zadd(keys.WORKERS, {name: time.time()})
            try:
                resume_builds(client)
                heal_builds(client, stall_s)
                heal_jobs(client, stall_s)
            except Exception:  # noqa: BLE001 - the heartbeat must outlive any fault of the healer
                log.exception("healing stalled jobs failed; trying again at the next heartbeat")
            _beat_stop.wait(keys.HEARTBEAT_S)
        with contextlib.suppress(redis.exceptions.RedisError):
            client.zrem(keys.WORKERS, name)

    threading.Thread(target=beat, name="covpath-heartbeat", daemon=True).start()


@worker_shutdown.connect
def _stop_heartbeat(**_: Any) -> None:
    _beat_stop.set()
