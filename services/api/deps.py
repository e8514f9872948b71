"""What the endpoints depend on, as ``Annotated`` aliases (after titiler and full-stack-fastapi-template).

:class:`Services` holds one process's clients -- Redis (and the cache's), the job manager, the Celery
producer, the done waiter, the store -- and the small in-memory caches of immutable things (the metadata
of complete maps, city metadata, the demo city's id), and looks cities and maps up. Store calls are
blocking, so they run in the thread pool. Who may see what is :mod:`services.api.tenancy`'s part of it
(:class:`~services.api.tenancy.Tenancy`); creating and queueing jobs :mod:`services.api.admission`'s
(:class:`~services.api.admission.Admission`).
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import redis.asyncio as aioredis
from fastapi import Depends, Request
from starlette.concurrency import run_in_threadpool

from covpath import specs
from covpath.errors import MapNotReady, NotFound
from services import keys
from services.api.admission import Admission
from services.api.tenancy import Tenancy
from services.api.waiter import DoneWaiter
from services.jobs import AsyncJobs
from services.queue import make_app
from services.settings import Settings

T = TypeVar("T")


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


class Services(Tenancy, Admission):
    """Per-process clients and caches of the API, with the tenancy and job-admission parts."""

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
        if ref == specs.DEMO:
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


async def get_services(request: Request) -> Services:  # async: no thread-pool hop per request
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]

