"""Who is asking, and what they may see: API keys and tenants, callers and their Idempotency-Keys, and
the ownership of cities, maps, jobs and zone sets (:class:`Tenancy`, a part of
:class:`services.api.deps.Services`).

With ``COVPATH_API_KEYS`` set every key is a tenant: it sees the built-in demo city and its maps, its own
uploaded cities, the maps it asked for and its own jobs; another tenant's are answered as if they did not
exist (404). Admin keys see everything. Owners are Redis sets (:func:`services.keys.owners`).
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Awaitable, Callable
from contextvars import ContextVar
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import redis.asyncio as aioredis
from fastapi import Depends, Header, Request, Security
from fastapi.security import APIKeyHeader

from covpath.errors import InvalidInput
from services import keys
from services.api.errors import InvalidApiKey, MissingApiKey

if TYPE_CHECKING:
    from services.settings import Settings

API_KEY_HEADER = "X-API-Key"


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


class Tenancy:
    """The ownership side of :class:`services.api.deps.Services` (it provides ``redis``, ``settings`` and
    ``demo_city_id``)."""

    redis: Any
    settings: Settings
    demo_city_id: Callable[[], Awaitable[str]]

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
