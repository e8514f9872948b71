"""The heartbeat of every worker and its healers, and the set-up of its pool processes.

Every ``HEARTBEAT_S`` a worker records itself in :data:`services.keys.WORKERS` and runs the healers:
:func:`resume_builds` (Redis lost its data: the store's unfinished builds start again), :func:`heal_builds`
(a build with no tile written and no tile being computed for ``build_stall_s``: its missing tiles are
enqueued again) and :func:`heal_jobs` (a started job whose worker died: its task is sent again). A job's
running tasks keep its lease (:func:`services.worker.base.job_lease`), so slow work is told from lost work.
"""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import os
import socket
import threading
import time
from typing import Any

import redis
from celery.signals import worker_process_init, worker_ready, worker_shutdown

from services import keys, queue
from services.jobs import SyncJobs
from services.settings import get_settings
from services.worker.app import app
from services.worker.base import R
from services.worker.builds import build_map, build_tile, finalize_map

log = logging.getLogger("covpath.worker")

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
