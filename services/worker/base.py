"""What every covpath task shares: the process's resources (Redis, the store, hot maps, job records), the
task base class (late acks, I/O retries, the job lease, CPU-time limits), the errors it records, and the
two ways a task reports: job transitions (with their callbacks) and query answers.

The tasks themselves are one module per job kind: :mod:`services.worker.builds` (maps, fanned out per
tile), :mod:`services.worker.paths` (paths, batches, fleets), :mod:`services.worker.queries` (points,
sections, slices, tiles, route checks and repairs), :mod:`services.worker.deliveries` (callbacks); the
heartbeat and its healers are :mod:`services.worker.heal`. Each task parses its plain-JSON payload (ids,
specs and positions, never arrays), calls the core and records the outcome: job tasks in the job record
(:class:`services.jobs.SyncJobs`), results in the Redis keys of :mod:`services.keys`. The first argument
of every task is the id it reports to (a job id, or a query key for point/slice queries), so a failure
handler can always record the failure.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import threading
from collections.abc import Iterator
from typing import Any

import redis
from celery import Task
from celery.exceptions import SoftTimeLimitExceeded

from covpath.errors import CovpathError, InputTooLarge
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
                store_query(str(args[0]), error=error_record(exc))
        except Exception:  # noqa: BLE001 - Redis itself may be what failed
            log.exception("could not record the failure of %s", self.name)


def task(name: str, reports: str = "job", cpu_s: float | None = None, **kw: Any):  # noqa: ANN202
    """A :class:`CovpathTask`; ``cpu_s``: its CPU-time limit (and a wall-clock one above it)."""
    if cpu_s is not None:
        kw.update(cpu_time_limit=cpu_s, soft_time_limit=wall_limit(cpu_s))
    return app.task(name=name, base=CovpathTask, bind=True, reports=reports, **kw)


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


def store_query(query_key: str, body: bytes | None = None, media: str = "",
                 error: dict | None = None) -> None:
    s = get_settings()
    fields = {"body": body, "media": media} if error is None else {"error": json.dumps(error)}
    cache.put(R.cache, keys.query(query_key), keys.QUERIES_INDEX, fields, s.cache_ttl_s, s.cache_max_queries,
              R.budget.bytes(R.cache))
    R.redis.publish(keys.DONE_CHANNEL, query_key)


def notify_subscribers(job_id: str, status: str) -> None:
    """Queue one callback delivery per subscriber of ``job_id`` that wants ``status``."""
    from services.callbacks import deliveries

    subs = R.redis.lrange(keys.subscribers(job_id), 0, -1)
    job = R.jobs.record(job_id) if subs else None
    if job is None:
        return
    for args in deliveries([json.loads(v) for v in subs], status, status_info(job)):
        app.send_task(queue.DELIVER_CALLBACK, args=list(args), queue=queue.QUEUE_PLANS)
