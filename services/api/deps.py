"""What the endpoints depend on, as ``Annotated`` aliases (after titiler and full-stack-fastapi-template).

:class:`Services` holds one process's clients -- Redis, the job manager, the Celery producer, the done
waiter, the store -- and the small in-memory caches of immutable things (the metadata of complete maps,
city metadata, the demo city's id). Store calls are blocking, so they run in the thread pool.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

import redis.asyncio as aioredis
from fastapi import Depends, Header, Request, Security
from fastapi.security import APIKeyHeader
from kombu.exceptions import OperationalError as KombuOperationalError
from starlette.concurrency import run_in_threadpool

from covpath.errors import InvalidInput, MapNotReady, NotFound
from services import cache, keys, queue
from services.api.errors import (
    IdempotencyKeyReused,
    InvalidApiKey,
    MissingApiKey,
    RedisFull,
    ServiceUnavailable,
    TooManyRequests,
)
from services.api.metrics import JOBS_CREATED
from services.api.waiter import DoneWaiter
from services.callbacks import Subscriber, check_subscriber, deliveries
from services.jobs import AsyncJobs, status_info
from services.queue import make_app
from services.settings import Settings

T = TypeVar("T")
API_KEY_HEADER = "X-API-Key"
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


class _Lru(OrderedDict):
    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size

    def put(self, k: str, v: Any) -> Any:
        self[k] = v
        self.move_to_end(k)
        while len(self) > self.size:
            self.popitem(last=False)
        return v


class Services:
    """Per-process clients and caches of the API."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.redis = aioredis.Redis.from_url(
            settings.redis_url, socket_connect_timeout=1.0, socket_timeout=3.0, max_connections=256,
            health_check_interval=10,
        )
        self.cache = self.redis if settings.cache_url == settings.redis_url else aioredis.Redis.from_url(
            settings.cache_url, socket_connect_timeout=1.0, socket_timeout=3.0, max_connections=256,
            health_check_interval=10)
        """The Redis of the path and query caches (:mod:`services.cache`)."""
        self.jobs = AsyncJobs(self.redis, settings.job_ttl_s, stale_s=settings.visibility_timeout_s)
        self.celery = make_app()
        self.waiter = DoneWaiter(settings.redis_url)
        self._store = None
        self._demo: str | None = None
        self._demo_lock = asyncio.Lock()
        self.imports = asyncio.Semaphore(1)
        """City imports run one at a time per API process: a legal 25 Mpx DSM holds ~0.9 GB while its
        ground is estimated, so concurrent uploads queue instead of adding up."""
        self.map_infos: _Lru = _Lru(256)
        self.city_metas: _Lru = _Lru(256)

    async def start(self) -> None:
        await self.waiter.start()

    async def stop(self) -> None:
        await self.waiter.stop()
        if self.cache is not self.redis:
            await self.cache.aclose()
        await self.redis.aclose()

    # -- store -------------------------------------------------------------------------------------
    @property
    def store(self):  # noqa: ANN201 - covpath.store.Store
        if self._store is None:
            from covpath.store import Store

            self._store = Store(self.settings.store, storage_options=self.settings.store_options or None)
        return self._store

    async def in_thread(self, fn: Callable[..., T], *args: Any, **kw: Any) -> T:
        """Run blocking ``fn`` (store, loaders) in the thread pool."""
        return await run_in_threadpool(fn, *args, **kw)

    # -- tenants: a key owns the cities it uploads and the jobs it submits -----------------------------
    async def owns(self, kind: str, ident: str) -> bool:
        """Whether the request's tenant may see a ``city`` or ``job`` (always without tenants, and for the
        built-in demo city and admin keys)."""
        t = TENANT.get()
        if t is None or not t.scoped:
            return True
        if kind == "city" and ident == await self.demo_city_id():
            return True
        return bool(await self.redis.sismember(keys.owners(kind, ident), t.client))

    async def owns_map(self, map_id: str, city_id: str) -> bool:
        """Whether the request's tenant may see the map ``map_id`` of ``city_id``: it may see the city and
        it asked for the map (``POST /v1/maps``; a map of the built-in demo city, or one that nobody is
        recorded as having asked for, goes with its city). Two tenants that upload the same bytes share
        one content-addressed city, but each sees only the maps it asked for."""
        if not await self.owns("city", city_id):
            return False
        t = TENANT.get()
        if t is None or not t.scoped or city_id == await self.demo_city_id():
            return True
        owners = keys.owners("map", map_id)
        return bool(await self.redis.sismember(owners, t.client)) or not await self.redis.exists(owners)

    async def name_city(self, city_id: str, name: str) -> None:
        """Record the request's tenant's own name of a city, its first upload's (a shared content-addressed
        city keeps each owner's name; :meth:`city_name`)."""
        t = TENANT.get()
        if t is not None:
            await self.redis.hsetnx(keys.city_names(city_id), t.client, name)

    async def city_name(self, city_id: str, stored: str) -> str:
        """The name the request's tenant gave the city, else ``stored`` (the first upload's)."""
        t = TENANT.get()
        if t is None:
            return stored
        try:
            name = await self.redis.hget(keys.city_names(city_id), t.client)
        except aioredis.RedisError:  # Redis away: the stored name (what the store alone can tell)
            return stored
        return name.decode() if name is not None else stored

    async def own(self, kind: str, ident: str) -> None:
        """Record the request's tenant as an owner of a ``city`` or a ``job``."""
        t = TENANT.get()
        if t is None:
            return
        async with self.redis.pipeline(transaction=False) as p:
            p.sadd(keys.owners(kind, ident), t.client)
            if kind == "job":
                p.expire(keys.owners(kind, ident), self.settings.job_ttl_s)
                p.zadd(keys.client_jobs(t.client), {ident: time.time()})
                p.expire(keys.client_jobs(t.client), self.settings.job_ttl_s)
            await p.execute()

    async def leave_shared_job(self, job_id: str) -> bool:
        """For a scoped tenant whose job other tenants joined (identical work, one job): drop this tenant
        from it and say so (True), instead of dismissing it for everyone."""
        t = TENANT.get()
        if t is None or not t.scoped:
            return False
        owners = keys.owners("job", job_id)
        if int(await self.redis.scard(owners)) <= 1:
            return False
        await self.redis.srem(owners, t.client)
        await self.redis.zrem(keys.client_jobs(t.client), job_id)
        return True

    @staticmethod
    def scoped() -> bool:
        """Whether the request's tenant sees only its own cities and jobs."""
        t = TENANT.get()
        return t is not None and t.scoped

    def jobs_index(self) -> str:
        """The job index the request's tenant lists: its own, or every job."""
        t = TENANT.get()
        return keys.client_jobs(t.client) if t is not None and t.scoped else keys.JOBS_INDEX

    # -- cities ------------------------------------------------------------------------------------
    async def demo_city_id(self) -> str:
        """The id of the built-in demo city (generated and stored on first use)."""
        if self._demo is None:
            async with self._demo_lock:
                if self._demo is None:
                    s = self.settings

                    def make() -> str:
                        from covpath.demo import demo_city

                        city = demo_city(s.demo_size, n_sites=s.demo_sites)
                        self.city_metas.put(city.city_id, city.meta)
                        return self.store.put_city(city)

                    self._demo = await self.in_thread(make)
        return self._demo

    async def city_id(self, ref: str) -> str:
        """``demo`` or a stored city id the tenant may see -> the city id (``NotFound`` otherwise, the same
        answer for another tenant's city as for none)."""
        if ref == "demo":
            return await self.demo_city_id()
        if (ref not in self.city_metas and not await self.in_thread(self.store.has_city, ref)) or \
                not await self.owns("city", ref):
            raise NotFound(f"no city {ref!r}; create one with POST /v1/cities", "city")
        return ref

    async def city_meta(self, city_id: str):  # noqa: ANN201 - CityMeta
        meta = self.city_metas.get(city_id)
        if meta is None:
            city = await self.in_thread(self.store.get_city, city_id)
            meta = self.city_metas.put(city_id, city.meta)
        return meta

    # -- maps ----------------------------------------------------------------------------------------
    async def map_state(self, map_id: str) -> str:
        if map_id in self.map_infos:
            return "complete"
        return await self.in_thread(self.store.map_state, map_id)

    async def map_info(self, map_id: str) -> dict[str, Any]:
        """Metadata of a complete map the tenant may see (its city's); cached: a complete map never
        changes. A map of another tenant's city is ``NotFound``, as a missing one."""
        info = await self._map_info(map_id)
        if not await self.owns_map(map_id, info["city_id"]):
            raise NotFound(f"no map {map_id!r}", "map")
        name = await self.city_name(info["city_id"], info["city"])
        return info if name == info["city"] else {**info, "city": name}

    async def _map_info(self, map_id: str) -> dict[str, Any]:
        info = self.map_infos.get(map_id)
        if info is not None:
            return info
        state = await self.in_thread(self.store.map_state, map_id)
        if state == "missing":
            if await self._build_is_live(map_id, unknown=False):  # queued: no worker has created it yet
                raise MapNotReady(f"map {map_id!r} is queued to be built", "map")
            raise NotFound(f"no map {map_id!r}", "map")
        if state != "complete":
            if not await self._build_is_live(map_id):
                raise NotFound(f"map {map_id!r} is not built: its build was dismissed or stopped; POST "
                               "/v1/maps with the same request resumes it (written tiles are kept)", "map")
            raise MapNotReady(f"map {map_id!r} is still being built", "map")
        from services.api.views import map_document

        info = await self.in_thread(lambda: map_document(self.store.open_map(map_id)))
        return self.map_infos.put(map_id, info)

    async def _build_is_live(self, map_id: str, unknown: bool = True) -> bool:
        """Whether a build job of ``map_id`` is accepted or running (``unknown`` when Redis cannot tell)."""
        try:
            job_id = await self.redis.get(keys.build(map_id))
            if job_id is None:
                return False
            status = await self.redis.hget(keys.job(job_id.decode()), "status")
        except aioredis.RedisError:
            return unknown
        return status is not None and status.decode() in ("accepted", "running")

    # -- queue ---------------------------------------------------------------------------------------
    async def send(self, name: str, args: list[Any]) -> None:
        """Enqueue task ``name`` (routed to its queue by :mod:`services.queue`). Any failure to publish
        is a 503 (:class:`RedisFull` when Redis refused it for memory). The Celery producer's pools are
        then dropped and re-made at the next send (:meth:`_new_producer`), never closed for good: kombu
        leaves a pooled connection broken by an ``OOM`` reply, and a pool closed by ``force_close_all``
        stays closed (every later send failed until a restart)."""
        try:
            await run_in_threadpool(self.celery.send_task, name, args=args)
        except Exception as e:  # noqa: BLE001 - Redis down, full (OOM reply), or a broken pooled connection
            self._new_producer()
            if cache.is_full(e):
                raise RedisFull("Redis is full (maxmemory) and refused the task; retry shortly") from e
            if isinstance(e, KombuOperationalError | OSError):
                raise ServiceUnavailable(f"cannot queue the task: {e}") from e
            raise ServiceUnavailable(f"cannot queue the task ({type(e).__name__}); retry shortly") from e

    def _new_producer(self) -> None:
        """Drop the Celery producer -- its app, connection and producer pools -- for a new one: the next
        send connects afresh (a pooled kombu connection that got an ``OOM`` reply is not reusable)."""
        from kombu import pools

        old, self.celery = self.celery, make_app()
        with contextlib.suppress(Exception):
            pools.reset()  # closes every pooled connection of this process and forgets the pools
        with contextlib.suppress(Exception):
            old.close()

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
            await self._forget_script(keys=[keys.job(job_id), keys.JOBS_INDEX, keys.WATCH, claim or "",
                                            keys.owners("job", job_id), keys.subscribers(job_id),
                                            keys.DONE_CHANNEL],
                                      args=[job_id, 1 if claim else 0])
            t = TENANT.get()
            if t is not None:
                await self.redis.zrem(keys.client_jobs(t.client), job_id)
        except aioredis.RedisError as e:  # Redis away: the job record goes with it, or expires
            log.warning("job %s was not queued and could not be deleted: %s", job_id, e)

    @property
    def _forget_script(self):  # noqa: ANN202 - redis.asyncio Script
        if self.__dict__.get("_forget_lua") is None:
            self.__dict__["_forget_lua"] = self.redis.register_script(_FORGET)
        return self.__dict__["_forget_lua"]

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


@dataclass(frozen=True)
class Tenant:
    """Who is asking: ``client`` (a hash of the API key), and whether the request is ``scoped`` to that
    client's own cities, maps and jobs (API keys configured and the key not an admin key)."""

    client: str
    scoped: bool


TENANT: ContextVar[Tenant | None] = ContextVar("covpath_tenant", default=None)
"""The tenant of the request being served (set by :func:`require_api_key`)."""


def client_of_key(key: str) -> str:
    return "key:" + hashlib.sha256(key.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Caller:
    """Who submits a job: ``client`` (a hash of the API key, or the client address without keys) and the
    ``Idempotency-Key`` it sent, if any."""

    client: str
    idempotency_key: str | None = None


async def get_services(request: Request) -> Services:  # async: no thread-pool hop per request
    return request.app.state.services


IDEMPOTENCY_DOC = "repeat a POST safely: the same key gives the same job (for 24 h)"
IDEMPOTENCY_PATTERN = r"^[ -~]*[!-~][ -~]*$"
"""1-255 printable ASCII characters, not all spaces (as :func:`caller_of` checks)."""
IDEMPOTENCY_PARAM = {"name": "Idempotency-Key", "in": "header", "required": False,
                     "description": IDEMPOTENCY_DOC,
                     "schema": {"type": "string", "minLength": 1, "maxLength": 255,
                                "pattern": IDEMPOTENCY_PATTERN}}
"""The header's OpenAPI parameter, for routes that read it with :func:`caller_of` (no dependency cost)."""


def caller_of(request: Request) -> Caller:
    """The :class:`Caller` of a request: its key's client and its ``Idempotency-Key`` header, checked."""
    t = TENANT.get()  # set when keys are configured: any other X-API-Key would be a free new identity
    client = t.client if t is not None else "ip:" + (request.client.host if request.client else "unknown")
    token = request.headers.get("Idempotency-Key")
    if token is not None and not (token.isascii() and token.isprintable() and token.strip()
                                  and len(token) <= 255):
        raise InvalidInput("must be 1-255 printable ASCII characters", "Idempotency-Key")
    return Caller(client, token)


async def get_caller(
    request: Request,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", description=IDEMPOTENCY_DOC,
                                                  json_schema_extra={"minLength": 1, "maxLength": 255,
                                                                     "pattern": IDEMPOTENCY_PATTERN})] = None,
) -> Caller:
    return caller_of(request)


CallerDep = Annotated[Caller, Depends(get_caller)]


ServicesDep = Annotated[Services, Depends(get_services)]

_api_key = APIKeyHeader(name=API_KEY_HEADER, auto_error=False,
                        description="required when the server is configured with COVPATH_API_KEYS")


async def require_api_key(request: Request, key: Annotated[str | None, Security(_api_key)] = None) -> None:
    """Refuse the request unless it carries a configured API key (no-op when none are configured), and
    set the request's :data:`TENANT`."""
    settings = request.app.state.services.settings
    accepted = settings.api_keys
    if not accepted:
        TENANT.set(None)
        return
    if not key:
        raise MissingApiKey(f"send a key in the {API_KEY_HEADER} header", API_KEY_HEADER)
    admin = any(hmac.compare_digest(key.encode(), k.encode()) for k in settings.admin_keys)
    if not admin and not any(hmac.compare_digest(key.encode(), k.encode()) for k in accepted):
        raise InvalidApiKey("the key is not one of the configured keys", API_KEY_HEADER)
    TENANT.set(Tenant(client_of_key(key), scoped=not admin))
