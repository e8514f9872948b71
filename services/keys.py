"""Names of everything covpath keeps in Redis (one place, so the API and the workers agree).

Redis holds only what may be lost: the Celery queues, job records, the path and query caches, worker
heartbeats and counters. Built maps live in the store. Every key here carries a TTL except the
heartbeat set, the counters, the epoch, the owners of cities and maps and their names, so Redis can run with
``maxmemory-policy noeviction``.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

PREFIX = "covpath"

DONE_CHANNEL = f"{PREFIX}:done"
"""Pub/sub channel: the id of every job or query that reached a final state."""

JOBS_INDEX = f"{PREFIX}:jobs"
"""Sorted set of job ids by creation time (for listing)."""

WORKERS = f"{PREFIX}:workers"
"""Sorted set of worker host names by the time of their last heartbeat."""

HEARTBEAT_S = 2.0
"""Seconds between two heartbeats of a worker (each also runs the healers: a few Redis reads)."""

WORKER_FRESH_S = 6.0
"""A worker whose last heartbeat is younger than this (three heartbeats) counts as alive: a SIGKILLed
worker stops counting within 6 s (a worker that shuts down cleanly leaves at once)."""

STATS = f"{PREFIX}:stats"
"""Hash of counters the workers increment (map opens, chunk loads, plans, tiles)."""

BUILDS = f"{PREFIX}:builds"
"""Hash of the running map builds: job id -> JSON ``{"map_id", "tiles"}`` (the heartbeat's watch list)."""

EPOCH = f"{PREFIX}:epoch"
"""When this Redis first saw a covpath worker (no TTL): its absence means Redis lost its data, and the
worker that sets it again resumes the store's unfinished builds
(:func:`services.worker.heal.resume_builds`)."""

READY_PROBE = f"{PREFIX}:ready-probe"
"""Written by ``/readyz`` (TTL 60 s): whether Redis takes writes, as queueing a job needs."""

JOB_PREFIX = f"{PREFIX}:job:"


def job(job_id: str) -> str:
    """Hash of one job record (see :mod:`services.jobs`)."""
    return f"{JOB_PREFIX}{job_id}"


def subscribers(job_id: str) -> str:
    """List of a job's callback subscribers (JSON, :class:`services.callbacks.Subscriber`)."""
    return f"{PREFIX}:subscribers:{job_id}"


def build(map_id: str) -> str:
    """The id of the build job of ``map_id`` (one build per map at a time)."""
    return f"{PREFIX}:build:{map_id}"


WATCH = f"{PREFIX}:watch"
"""Hash of the jobs the heartbeat heals: job id -> JSON ``{"task", "args"}``, the task that does (or
starts) the job's work, written when the job is submitted and dropped once the job is final (a build
leaves it for :data:`BUILDS` once its tiles are enqueued)."""


def job_lease(job_id: str) -> str:
    """Alive while a task of the job ``job_id`` runs: every running task of the job (a plan, a batch, a
    build's first step or any of its tiles) refreshes it (TTL ``build_stall_s``), so the healer tells
    slow work from lost work."""
    return f"{PREFIX}:lease:{job_id}"


def heal_lock(job_id: str) -> str:
    """Lock of the heartbeat that re-enqueues a stalled build's missing tiles (one worker at a time)."""
    return f"{PREFIX}:heal:{job_id}"


def tiles_done(map_id: str) -> str:
    """Set of the tiles of ``map_id`` that are written (``"ti,tj"``); expires with the job TTL."""
    return f"{PREFIX}:tiles:{map_id}"


PATHS_INDEX = f"{PREFIX}:paths"
"""Sorted set of cached path keys by the time they were cached: the path cache's bound (oldest out)."""

QUERIES_INDEX = f"{PREFIX}:queries"
"""Sorted set of cached point/slice query keys by time: the query cache's bound."""


def path(cache_key: str) -> str:
    """Hash of one planned path: fields ``geojson``, ``plan``, ``kml`` (or ``error``)."""
    return f"{PREFIX}:path:{cache_key}"


def path_job(cache_key: str) -> str:
    """The id of the job planning ``cache_key`` (identical concurrent requests share it)."""
    return f"{PREFIX}:pathjob:{cache_key}"


def result(job_id: str) -> str:
    """The result document of a batch or fleet job."""
    return f"{PREFIX}:result:{job_id}"


def fleet_zip(job_id: str, fmt: str) -> str:
    """A fleet job's missions as a ZIP in format ``fmt``."""
    return f"{PREFIX}:result:{job_id}:zip:{fmt}"


def query(query_key: str) -> str:
    """Hash of a point or slice query: fields ``body`` and ``media`` (or ``error``)."""
    return f"{PREFIX}:query:{query_key}"


def digest(*parts: Any) -> str:
    """A stable 24-hex-digit hash of JSON-serialisable ``parts``."""
    blob = json.dumps(parts, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:24]


def rate(client: str, window: int) -> str:
    """Counter of the jobs ``client`` submitted in minute ``window`` (unix time // 60)."""
    return f"{PREFIX}:rate:{client}:{window}"


def idempotency(client: str, token: str) -> str:
    """The job an ``Idempotency-Key`` of ``client`` names (JSON ``{"job", "fingerprint"}``)."""
    return f"{PREFIX}:idem:{client}:{digest(token)}"


def owners(kind: str, ident: str) -> str:
    """Set of the clients that own a ``city``, a ``map`` (asked for it), a ``job`` or ``zones``
    (tenants, :mod:`services.api.deps`)."""
    return f"{PREFIX}:owners:{kind}:{ident}"


def city_names(city_id: str) -> str:
    """Hash of the names the owners of a city gave it: client -> name (a shared city keeps each one's)."""
    return f"{PREFIX}:city-names:{city_id}"


def client_jobs(client: str) -> str:
    """Sorted set (by creation time) of the jobs a client submitted or joined."""
    return f"{PREFIX}:client-jobs:{client}"
