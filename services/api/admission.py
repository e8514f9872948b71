"""Job admission: a job is created, or joined, and its task queued -- or refused with a reason
(:class:`Admission`, a part of :class:`services.api.deps.Services`).

Before a job: the ``Idempotency-Key`` (the same key names the same job), the subscriber's URIs, the queue's
depth (``COVPATH_MAX_QUEUE_DEPTH``: 503 + ``Retry-After``) and the caller's jobs per minute
(``COVPATH_RATE_LIMIT_JOBS_PER_MIN``: 429). Then the job record (or the live job already doing the same
work, through a claim), its watch entry for the heartbeat's healers, and the task. A task that cannot be
queued leaves nothing behind; a full Redis gets room made first (``services/cache.py``); the Celery
producer is re-made after any failure, never closed for good.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

import redis.asyncio as aioredis
from kombu.exceptions import OperationalError as KombuOperationalError
from starlette.concurrency import run_in_threadpool

from services import cache, keys, queue
from services.api.errors import IdempotencyKeyReused, RedisFull, ServiceUnavailable, TooManyRequests
from services.api.metrics import JOBS_CREATED
from services.api.tenancy import TENANT, Caller
from services.callbacks import Subscriber, check_subscriber, deliveries
from services.jobs import status_info
from services.queue import make_app

if TYPE_CHECKING:
    from services.jobs import AsyncJobs
    from services.settings import Settings

log = logging.getLogger("covpath.api")

# KEYS: job, jobs index, watch, claim ('' when none), job owners, subscribers, done channel.
# ARGV: job id, whether there is a claim. DEL first: a full Redis accepts a script that frees memory.
_FORGET = """
redis.call('DEL', KEYS[1], KEYS[5], KEYS[6])
redis.call('ZREM', KEYS[2], ARGV[1])
redis.call('HDEL', KEYS[3], ARGV[1])
if ARGV[2] == '1' and redis.call('GET', KEYS[4]) == ARGV[1] then redis.call('DEL', KEYS[4]) end
redis.call('PUBLISH', KEYS[7], ARGV[1])
return 1
"""


class Admission:
    """The job side of :class:`services.api.deps.Services` (it provides ``redis``, ``settings``, ``jobs``,
    ``celery``, ``own`` and ``in_thread``)."""

    redis: Any
    settings: Settings
    jobs: AsyncJobs
    celery: Any
    own: Callable[[str, str], Awaitable[None]]
    in_thread: Callable[..., Awaitable[Any]]

    async def send(self, name: str, args: list[Any]) -> None:
        """Enqueue task ``name`` (routed to its queue by :mod:`services.queue`). Any failure to publish
        is a 503 (:class:`RedisFull` when Redis refused it for memory). The Celery producer's pools are
        then dropped and re-made (:meth:`_new_producer`), never closed for good: kombu leaves a pooled
        connection broken by an ``OOM`` reply, and a pool closed by ``force_close_all`` stays closed
        (every later send failed until a restart). A send that fails on such a broken connection
        (kombu's ``AttributeError``, not Redis' answer) is tried once more on the new producer."""
        for attempt in range(2):
            try:
                await run_in_threadpool(self.celery.send_task, name, args=args)
                return
            except Exception as e:  # noqa: BLE001 - Redis down, full (OOM reply), or a broken connection
                self._new_producer()
                if cache.is_full(e):
                    raise RedisFull("Redis is full (maxmemory) and refused the task; retry shortly") from e
                if isinstance(e, KombuOperationalError | OSError):
                    raise ServiceUnavailable(f"cannot queue the task: {e}") from e
                if attempt:
                    raise ServiceUnavailable(f"cannot queue the task ({type(e).__name__}); retry "
                                             "shortly") from e
                log.warning("sending %s failed on a broken producer (%s); trying a new one", name, e)

    def _new_producer(self) -> None:
        """Drop the Celery producer -- its app, connection and producer pools -- for a new one: the next
        send connects afresh (a pooled kombu connection that got an ``OOM`` reply is not reusable). The
        old pools are closed before the new app exists, so nothing of the new one can be among them."""
        from kombu import pools

        old = self.celery
        with contextlib.suppress(Exception):
            pools.reset()  # closes every pooled connection of this process and forgets the pools
        with contextlib.suppress(Exception):
            old.close()
        self.celery = make_app()

    async def make_room(self) -> int:
        """Delete the oldest cache entries of the main Redis to make room for a refused write
        (:func:`services.cache.make_room`); returns how many went."""
        try:
            n, freed = await cache.make_room(self.redis)
        except aioredis.RedisError:
            return 0
        if n:
            log.warning("Redis is full: %d cache entries (%d bytes) deleted to make room", n, freed)
        return int(n)

    async def submit(
        self, process: str, task: str, args: Callable[[str], list[Any]], *, claim: str | None = None,
        dedupe_ttl_s: int = 0, map_id: str | None = None, message: str = "",
        subscriber: Subscriber | None = None, caller: Caller | None = None, fingerprint: str = "",
    ) -> tuple[str, bool]:
        """Create the job of ``process`` and queue ``task`` with ``args(job_id)``: ``(job_id, created)``.

        With ``claim`` (a key naming the work) the live job already doing it is returned instead
        (``created`` False, nothing queued). The job is put on the heartbeat's watch list
        (:data:`services.keys.WATCH`), so a worker that dies running it does not leave it hanging. A
        ``subscriber``'s URIs are checked first (422 naming the field) and it is attached to the job, new
        or joined (:mod:`services.callbacks`).

        **No job left behind.** When the task cannot be queued, everything the submission wrote (the job
        record, its claim, watch entry, owners and subscribers) is deleted -- with deletions only, which a
        full Redis accepts -- and :class:`ServiceUnavailable` raised, so a retry starts afresh. A Redis
        too full for the submission gets room made (:meth:`make_room`: the oldest cache entries go) and the
        submission is tried once more before the 503.

        For a ``caller``: the ``Idempotency-Key`` it sent names the job of its first request (the same
        key with another ``fingerprint`` of the request is a 422); then the queue's depth
        (``COVPATH_MAX_QUEUE_DEPTH``, else 503 + ``Retry-After``) and the caller's jobs per minute
        (``COVPATH_RATE_LIMIT_JOBS_PER_MIN``, else 429 + ``Retry-After``) are checked.
        """
        idem = None
        if caller is not None and caller.idempotency_key:
            idem = keys.idempotency(caller.client, caller.idempotency_key)
            got = await self.redis.get(idem)
            if got is not None:
                rec = json.loads(got)
                if rec["fingerprint"] != fingerprint:
                    raise IdempotencyKeyReused("this Idempotency-Key was sent with another request "
                                               f"(job {rec['job']}); use a new key", "Idempotency-Key")
                if await self.jobs.get(rec["job"]) is not None:
                    return rec["job"], False
        if subscriber is not None:
            await self.in_thread(check_subscriber, subscriber, self.settings.callback_allow_private)
        for attempt in range(2):
            try:
                await self._admit(task, caller)
                job_id, created = await self._create(process, task, args, claim, dedupe_ttl_s, map_id,
                                                     message, subscriber)
                break
            except Exception as e:
                if attempt or not cache.is_full(e) or not await self.make_room():
                    raise
        if idem is not None:  # the key names the job once the job is sure to run (best effort when full)
            try:
                await self.redis.set(idem, json.dumps({"job": job_id, "fingerprint": fingerprint}),
                                     ex=self.settings.idempotency_ttl_s, nx=True)
            except aioredis.RedisError as e:
                log.warning("job %s is queued, but its Idempotency-Key could not be recorded: %s", job_id, e)
        return job_id, created

    async def _create(
        self, process: str, task: str, args: Callable[[str], list[Any]], claim: str | None, dedupe_ttl_s: int,
        map_id: str | None, message: str, subscriber: Subscriber | None,
    ) -> tuple[str, bool]:
        """The job of :meth:`submit`, created (or joined through ``claim``) and its task queued; on any
        failure once the job exists, :meth:`_forget` it and raise."""
        if claim is None:
            job_id, created = await self.jobs.add(process, map_id=map_id, message=message), True
        else:
            job_id, created = await self.jobs.claim(claim, process, map_id=map_id, dedupe_ttl_s=dedupe_ttl_s,
                                                    message=message)
        try:
            await self.own("job", job_id)
            if subscriber is not None:
                await self._subscribe(job_id, subscriber)
            if not created:
                return job_id, False
            payload = args(job_id)
            # watched by the workers' heartbeat: sent again if a worker dies while running it
            await self.redis.hset(keys.WATCH, job_id, json.dumps({"task": task, "args": payload}))
            await self.send(task, payload)
        except BaseException:
            if created:
                await self._forget(job_id, claim)
            raise
        JOBS_CREATED.labels(process).inc()
        return job_id, True

    async def _forget(self, job_id: str, claim: str | None) -> None:
        """Delete a job whose task was never queued, and everything naming it (deletions only, which a
        full Redis accepts); waiters that joined it are woken and find it gone (503, retry)."""
        try:
            forget = self.redis.register_script(_FORGET)  # rare: a job that could not be queued
            await forget(keys=[keys.job(job_id), keys.JOBS_INDEX, keys.WATCH, claim or "",
                               keys.owners("job", job_id), keys.subscribers(job_id), keys.DONE_CHANNEL],
                         args=[job_id, 1 if claim else 0])
            t = TENANT.get()
            if t is not None:
                await self.redis.zrem(keys.client_jobs(t.client), job_id)
        except aioredis.RedisError as e:  # Redis away: the job record goes with it, or expires
            log.warning("job %s was not queued and could not be deleted: %s", job_id, e)

    async def _admit(self, task: str, caller: Caller | None) -> None:
        """Backpressure and the per-client rate limit of new jobs (see :meth:`submit`)."""
        s = self.settings
        if s.max_queue_depth:
            name = queue.ROUTES.get(task, {}).get("queue", queue.QUEUE_PLANS)
            depth = int(await self.redis.llen(name))
            if depth >= s.max_queue_depth:
                raise ServiceUnavailable(f"{depth} tasks are waiting in the {name} queue (the limit is "
                                         f"{s.max_queue_depth}); retry later", retry_after=5)
        if caller is not None and s.rate_limit_jobs_per_min:
            now = time.time()
            window = int(now // 60)
            key = keys.rate(caller.client, window)
            async with self.redis.pipeline(transaction=True) as p:
                p.incr(key)
                p.expire(key, 120)
                n, _ = await p.execute()
            if int(n) > s.rate_limit_jobs_per_min:
                raise TooManyRequests(f"more than {s.rate_limit_jobs_per_min} new jobs in a minute from this "
                                      "client", "X-API-Key", retry_after=60 * (window + 1) - now)

    async def _subscribe(self, job_id: str, subscriber: Subscriber) -> None:
        key = keys.subscribers(job_id)
        await self.redis.rpush(key, subscriber.model_dump_json(exclude_none=True))
        await self.redis.expire(key, self.settings.job_ttl_s)
        job = await self.jobs.get(job_id)  # a joined job may have ended meanwhile: call it now
        if job is not None and job.status in ("successful", "failed"):
            for args in deliveries([subscriber.model_dump(exclude_none=True)], job.status, status_info(job)):
                await self.send(queue.DELIVER_CALLBACK, list(args))
