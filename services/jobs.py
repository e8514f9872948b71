"""Job records in Redis (OGC API - Processes job lifecycle, after pygeoapi's job manager).

A job is one unit of asynchronous work as a client sees it: a map build (one Celery task to create the
map, one per tile, one to finalize), a path plan or a batch plan. Celery's per-task states cannot
describe a job that spans many tasks, so the record lives in a Redis hash of its own that the API
creates (:class:`AsyncJobs`) and the worker tasks update (:class:`SyncJobs`).

Status set: ``accepted -> running -> successful | failed``, and ``dismissed`` (by a client, at any time;
a dismissed job is never moved to another status). Progress is 0-100. Every transition to a final
status publishes the job id on :data:`services.keys.DONE_CHANNEL`, so waiting API requests wake up.
Transitions are Lua scripts: atomic, and a record that has expired is never half re-created.
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any

from pydantic import BaseModel

from services import cache, keys

FINAL = ("successful", "failed", "dismissed")


class JobStatus(StrEnum):
    accepted = "accepted"
    running = "running"
    successful = "successful"
    failed = "failed"
    dismissed = "dismissed"


class JobRecord(BaseModel):
    """A job as stored (all timestamps ISO 8601, UTC)."""

    id: str
    process: str
    status: JobStatus
    progress: int = 0
    message: str = ""
    created: str
    started: str | None = None
    finished: str | None = None
    updated: str
    map_id: str | None = None
    result_key: str | None = None
    error: dict[str, Any] | None = None
    tiles_total: int | None = None
    tiles_done: int | None = None

    @classmethod
    def from_hash(cls, h: dict[bytes | str, bytes | str]) -> JobRecord:
        d = {(k.decode() if isinstance(k, bytes) else k): (v.decode() if isinstance(v, bytes) else v)
             for k, v in h.items()}
        d.pop("updated_ts", None)
        if "error" in d:
            d["error"] = json.loads(d["error"]) if d["error"] else None
        for k in ("started", "finished", "map_id", "result_key"):
            if d.get(k) == "":
                d[k] = None
        return cls.model_validate(d)


def now_iso() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def new_job_id() -> str:
    return uuid.uuid4().hex


def _fields(**kw: Any) -> list[str]:
    out: list[str] = []
    for k, v in kw.items():
        if v is None:
            continue
        out += [k, json.dumps(v) if isinstance(v, dict) else str(v)]
    return out


# KEYS: dedupe key, new job key, jobs index. ARGV: job id, job ttl, dedupe ttl (0: none), created
# timestamp, stale seconds, job-key prefix, field/value pairs... A job already claimed for the same work
# is returned while it is alive (accepted or running, and updated within `stale` seconds).
_CLAIM = """
local cur = redis.call('GET', KEYS[1])
if cur then
  local h = redis.call('HMGET', ARGV[6] .. cur, 'status', 'updated_ts')
  local st, ts = h[1], tonumber(h[2] or '0')
  if (st == 'accepted' or st == 'running') and (tonumber(ARGV[4]) - ts) < tonumber(ARGV[5]) then
    return {cur, 0}
  end
end
redis.call('HSET', KEYS[2], unpack(ARGV, 7))
redis.call('EXPIRE', KEYS[2], ARGV[2])
if tonumber(ARGV[3]) > 0 then
  redis.call('SET', KEYS[1], ARGV[1], 'EX', ARGV[3])
else
  redis.call('SET', KEYS[1], ARGV[1])
end
redis.call('ZADD', KEYS[3], ARGV[4], ARGV[1])
return {ARGV[1], 1}
"""

# KEYS: job key, done channel. ARGV: job id, publish (0/1), only-if-status ('': any live one), fields...
# Never touches a missing (expired) record, nor a dismissed or already final one.
_UPDATE = """
local st = redis.call('HGET', KEYS[1], 'status')
if not st or st == 'dismissed' or st == 'successful' or st == 'failed' then return 0 end
if ARGV[3] ~= '' and st ~= ARGV[3] then return 0 end
redis.call('HSET', KEYS[1], unpack(ARGV, 4))
if ARGV[2] == '1' then redis.call('PUBLISH', KEYS[2], ARGV[1]) end
return 1
"""

# KEYS: tiles-done set, job key. ARGV: tile, tiles total, updated iso, updated ts, set ttl (s).
_TILE_DONE = """
redis.call('SADD', KEYS[1], ARGV[1])
redis.call('EXPIRE', KEYS[1], tonumber(ARGV[5]))
local n = redis.call('SCARD', KEYS[1])
local st = redis.call('HGET', KEYS[2], 'status')
if st == 'accepted' or st == 'running' then
  local p = math.floor(99 * n / tonumber(ARGV[2]))
  redis.call('HSET', KEYS[2], 'progress', p, 'tiles_done', n, 'updated', ARGV[3], 'updated_ts', ARGV[4])
end
return n
"""

# KEYS: job key, done channel. ARGV: job id, finished iso, ts. Dismiss anything not already dismissed.
_DISMISS = """
local st = redis.call('HGET', KEYS[1], 'status')
if not st then return 0 end
if st ~= 'dismissed' then
  redis.call('HSET', KEYS[1], 'status', 'dismissed', 'message', 'dismissed by a client',
             'finished', ARGV[2], 'updated', ARGV[2], 'updated_ts', ARGV[3])
  redis.call('PUBLISH', KEYS[2], ARGV[1])
end
return 1
"""


def _record_fields(job_id: str, process: str, map_id: str | None, message: str) -> tuple[float, list[str]]:
    ts = time.time()
    iso = now_iso()
    return ts, _fields(id=job_id, process=process, status="accepted", progress=0, message=message,
                       created=iso, updated=iso, updated_ts=f"{ts:.3f}", map_id=map_id)


def _claim_call(dedupe_key: str, process: str, map_id: str | None, dedupe_ttl_s: int, message: str,
                job_ttl_s: int, stale_s: int) -> dict[str, list[Any]]:
    """The keys and arguments of :data:`_CLAIM` for a new job."""
    job_id = new_job_id()
    ts, fields = _record_fields(job_id, process, map_id, message)
    return {"keys": [dedupe_key, keys.job(job_id), keys.JOBS_INDEX],
            "args": [job_id, job_ttl_s, dedupe_ttl_s, f"{ts:.3f}", stale_s, keys.JOB_PREFIX, *fields]}


def _claimed(reply: list[Any]) -> tuple[str, bool]:
    cur, created = reply
    return (cur.decode() if isinstance(cur, bytes) else cur), bool(created)


class AsyncJobs:
    """The API's side: create, read, list and dismiss jobs (``redis.asyncio``)."""

    def __init__(self, redis: Any, job_ttl_s: int, stale_s: int) -> None:
        self.r = redis
        self.job_ttl_s = job_ttl_s
        self.stale_s = stale_s
        self._claim = redis.register_script(_CLAIM)
        self._dismiss = redis.register_script(_DISMISS)

    async def claim(
        self, dedupe_key: str, process: str, *, map_id: str | None = None, dedupe_ttl_s: int = 0,
        message: str = "",
    ) -> tuple[str, bool]:
        """The live job doing the work named ``dedupe_key``, or a new one: ``(job_id, created)``."""
        return _claimed(await self._claim(**_claim_call(dedupe_key, process, map_id, dedupe_ttl_s, message,
                                                         self.job_ttl_s, self.stale_s)))

    async def add(self, process: str, *, map_id: str | None = None, message: str = "") -> str:
        """A new job (no de-duplication)."""
        job_id = new_job_id()
        ts, fields = _record_fields(job_id, process, map_id, message)
        async with self.r.pipeline(transaction=True) as p:
            p.hset(keys.job(job_id), mapping=dict(zip(fields[::2], fields[1::2], strict=True)))
            p.expire(keys.job(job_id), self.job_ttl_s)
            p.zadd(keys.JOBS_INDEX, {job_id: ts})
            await p.execute()
        return job_id

    async def get(self, job_id: str) -> JobRecord | None:
        h = await self.r.hgetall(keys.job(job_id))
        return JobRecord.from_hash(h) if h else None

    async def fail(self, job_id: str, error: dict[str, Any]) -> None:
        """Mark a job failed from the API side (e.g. when its task could not be queued)."""
        iso = now_iso()
        async with self.r.pipeline(transaction=True) as p:
            p.hset(keys.job(job_id), mapping={
                "status": "failed", "error": json.dumps(error), "finished": iso, "updated": iso,
                "message": error.get("detail", "failed")})
            p.publish(keys.DONE_CHANNEL, job_id)
            await p.execute()

    async def count(self, index: str = keys.JOBS_INDEX) -> int:
        """Jobs in ``index`` (expired ones included until a listing drops them)."""
        return int(await self.r.zcard(index))

    async def list(self, limit: int = 100, offset: int = 0, index: str = keys.JOBS_INDEX) -> list[JobRecord]:
        """The most recent jobs of ``index`` (all jobs, or a client's: :func:`services.keys.client_jobs`),
        newest first, from the ``offset`` th (expired records are dropped from the index)."""
        ids = await self.r.zrevrange(index, offset, offset + limit - 1)
        if not ids:
            return []
        async with self.r.pipeline(transaction=False) as p:
            for i in ids:
                p.hgetall(keys.job(i.decode()))
            hashes = await p.execute()
        gone = [i for i, h in zip(ids, hashes, strict=True) if not h]
        if gone:
            await self.r.zrem(index, *gone)
        return [JobRecord.from_hash(h) for h in hashes if h]

    async def dismiss(self, job_id: str) -> bool:
        """Dismiss a job (False when there is no such job)."""
        ts = time.time()
        return bool(await self._dismiss(keys=[keys.job(job_id), keys.DONE_CHANNEL],
                                        args=[job_id, now_iso(), f"{ts:.3f}"]))


class SyncJobs:
    """The worker's side: state transitions and progress (``redis`` client, synchronous). A Redis too full
    for a transition gets room made first (:func:`services.cache.with_room`): a finished job is never
    left ``running`` because the cache filled Redis."""

    def __init__(self, redis: Any, job_ttl_s: int,
                 on_change: Callable[[str, str], None] | None = None) -> None:
        self.r = redis
        self.job_ttl_s = job_ttl_s
        self.on_change = on_change
        """Called with ``(job_id, status)`` after a job starts running, succeeds or fails (callbacks)."""
        self._update = redis.register_script(_UPDATE)
        self._tile_done = redis.register_script(_TILE_DONE)
        self._claim = redis.register_script(_CLAIM)

    def claim(self, dedupe_key: str, process: str, *, map_id: str | None = None, dedupe_ttl_s: int = 0,
              message: str = "", stale_s: int = 3600) -> tuple[str, bool]:
        """As :meth:`AsyncJobs.claim`, for a job a worker starts itself (a build resumed after a loss of
        Redis)."""
        return _claimed(self._claim(**_claim_call(dedupe_key, process, map_id, dedupe_ttl_s, message,
                                                  self.job_ttl_s, stale_s)))

    def _changed(self, job_id: str, status: str) -> None:
        if self.on_change is not None:
            self.on_change(job_id, status)

    def status(self, job_id: str) -> str | None:
        st = self.r.hget(keys.job(job_id), "status")
        return st.decode() if st is not None else None

    def is_live(self, job_id: str) -> bool:
        """False when the job is dismissed, final or gone: its remaining tasks should do nothing."""
        return self.status(job_id) in ("accepted", "running")

    def _set(self, job_id: str, publish: bool, only_if: str = "", **fields: Any) -> bool:
        ts = time.time()
        args = [job_id, "1" if publish else "0", only_if,
                *_fields(updated=now_iso(), updated_ts=f"{ts:.3f}", **fields)]
        return bool(cache.with_room(self.r, lambda: self._update(keys=[keys.job(job_id), keys.DONE_CHANNEL],
                                                                 args=args)))

    def start(self, job_id: str, **fields: Any) -> bool:
        """accepted -> running (keeps the first start time when a task is redelivered)."""
        if self._set(job_id, False, "accepted", status="running", started=now_iso(), **fields):
            self._changed(job_id, "running")
            return True
        return self._set(job_id, False, "running", **fields)

    def progress(self, job_id: str, progress: int, message: str = "") -> bool:
        return self._set(job_id, False, "", progress=int(progress), message=message or None)

    def succeed(self, job_id: str, result_key: str | None = None, message: str = "") -> bool:
        done = self._set(job_id, True, "", status="successful", progress=100, finished=now_iso(),
                         result_key=result_key, message=message or "done")
        if done:
            self._changed(job_id, "successful")
        return done

    def fail(self, job_id: str, error: dict[str, Any]) -> bool:
        done = self._set(job_id, True, "", status="failed", finished=now_iso(), error=error,
                         message=error.get("detail", "failed"))
        if done:
            self._changed(job_id, "failed")
        return done

    def record(self, job_id: str) -> JobRecord | None:
        """The job's record (``None`` when it has expired)."""
        h = self.r.hgetall(keys.job(job_id))
        return JobRecord.from_hash(h) if h else None

    def tile_done(self, job_id: str, map_id: str, tile: tuple[int, int], total: int) -> int:
        """Record a written tile; returns how many tiles of the map are written. The set of written tiles
        lives as long as a job record (it is deleted when the map is finalized)."""
        ts = time.time()
        return int(cache.with_room(self.r, lambda: self._tile_done(
            keys=[keys.tiles_done(map_id), keys.job(job_id)],
            args=[f"{tile[0]},{tile[1]}", total, now_iso(), f"{ts:.3f}", self.job_ttl_s])))


PROCESS_TITLES = {
    "build-map": "Build a 3D SINR coverage map",
    "plan-path": "Plan one coverage-aware UAV path",
    "plan-batch": "Plan a batch of paths",
    "plan-fleet": "Plan a fleet: many missions deconflicted in 4D",
}


def status_info(job: JobRecord) -> dict[str, Any]:
    """OGC API - Processes ``statusInfo`` of a job (plus ``mapID``, ``error`` and tile counts)."""
    href = f"/v1/jobs/{job.id}"
    links = [{"href": href, "rel": "self", "type": "application/json", "title": "this job"}]
    if job.status == "successful":
        links.append({"href": f"{href}/results", "rel": "http://www.opengis.net/def/rel/ogc/1.0/results",
                      "type": "application/json", "title": "results"})
    if job.map_id:
        links.append({"href": f"/v1/maps/{job.map_id}", "rel": "related", "type": "application/json",
                      "title": "the map"})
    doc: dict[str, Any] = {
        "jobID": job.id,
        "processID": job.process,
        "type": "process",
        "status": job.status.value,
        "message": job.message or PROCESS_TITLES.get(job.process, ""),
        "progress": job.progress,
        "created": job.created,
        "started": job.started,
        "finished": job.finished,
        "updated": job.updated,
        "links": links,
    }
    if job.map_id:
        doc["mapID"] = job.map_id
    if job.tiles_total is not None:
        doc["tiles"] = {"total": job.tiles_total, "done": job.tiles_done or 0}
    if job.error:
        doc["error"] = job.error
    return doc
