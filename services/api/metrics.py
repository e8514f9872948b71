"""Prometheus metrics of the API (``GET /metrics``).

Request counts and latencies by route template and status (a pure ASGI middleware), path-cache hits
and misses, jobs created; and, read from Redis at scrape time, live workers, queue lengths and the
workers' counters (map opens, chunk loads, tiles, plans). With ``COVPATH_API_WORKERS > 1`` each
uvicorn process keeps its own request counters.
"""

from __future__ import annotations

import time

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from services import keys

REGISTRY = CollectorRegistry(auto_describe=True)

REQUESTS = Counter("covpath_http_requests", "HTTP requests", ["method", "route", "status"], registry=REGISTRY)
LATENCY = Histogram(
    "covpath_http_request_seconds", "HTTP request latency", ["route"], registry=REGISTRY,
    buckets=(0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0),
)
PATH_CACHE = Counter("covpath_path_cache", "Path requests by cache outcome", ["result"], registry=REGISTRY)
JOBS_CREATED = Counter("covpath_jobs_created", "Jobs created", ["process"], registry=REGISTRY)
WORKERS = Gauge("covpath_workers_alive", f"Workers with a heartbeat in the last {keys.WORKER_FRESH_S:g} s",
                registry=REGISTRY)
QUEUE = Gauge("covpath_queue_length", "Messages waiting in a Celery queue", ["queue"], registry=REGISTRY)
WORKER_STATS = Gauge("covpath_worker_events", "Worker counters (since Redis started)", ["event"],
                     registry=REGISTRY)
REDIS_UP = Gauge("covpath_redis_up", "1 when Redis answered the scrape", registry=REGISTRY)


def route_template(scope: Scope) -> str:
    """The matched route as a template of the full path (``/v1/maps/{map_id}/point``, ``/v1/cities``), or
    ``unmatched`` when no route matched (a 404 of an unknown path). A router's route only knows its path
    below the router's prefix, so the template is the request path with its parameters put back."""
    if scope.get("route") is None:
        return "unmatched"
    name = scope["path"]
    for key, value in (scope.get("path_params") or {}).items():
        name = name.replace(f"/{value}", f"/{{{key}}}", 1)
    return name


class MetricsMiddleware:
    """Count and time every HTTP request by its route template."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = [500]

        async def send_wrapper(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                status[0] = msg["status"]
            await send(msg)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            name = route_template(scope)
            REQUESTS.labels(scope["method"], name, str(status[0])).inc()
            LATENCY.labels(name).observe(time.perf_counter() - t0)


async def render(redis, queues: list[str]) -> bytes:  # noqa: ANN001 - redis.asyncio.Redis
    """The exposition text, after refreshing the gauges that live in Redis."""
    try:
        now = time.time()
        async with redis.pipeline(transaction=False) as p:
            p.zcount(keys.WORKERS, now - keys.WORKER_FRESH_S, "+inf")
            for q in queues:
                p.llen(q)
            p.hgetall(keys.STATS)
            res = await p.execute()
        WORKERS.set(res[0])
        for q, n in zip(queues, res[1:-1], strict=True):
            QUEUE.labels(q).set(n)
        for k, v in res[-1].items():
            WORKER_STATS.labels(k.decode()).set(float(v))
        REDIS_UP.set(1)
    except Exception:  # noqa: BLE001 - metrics must render while Redis is down
        REDIS_UP.set(0)
    return generate_latest(REGISTRY)
