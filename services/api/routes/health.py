"""``/healthz`` (the process), ``/readyz`` (Redis takes writes, the store, a worker) and ``/metrics``."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from services import keys
from services.api import metrics
from services.api.deps import Services, ServicesDep
from services.api.errors import PROBLEM_JSON
from services.cache import is_full

router = APIRouter()


@router.get("/healthz", summary="The API process is alive")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get(
    "/readyz",
    summary="Ready to serve: Redis answers and takes writes (jobs can be queued), the store is readable, at "
            "least one worker is alive",
    responses={503: {"description": "not ready; the body says which check failed",
                     "content": {PROBLEM_JSON: {}}}},
)
async def readyz(svc: ServicesDep) -> JSONResponse:
    checks: dict[str, Any] = {}
    try:
        await svc.redis.ping()
        checks["redis"] = "ok"
        checks["queue"] = await _writable(svc)
        n = await svc.redis.zcount(keys.WORKERS, time.time() - keys.WORKER_FRESH_S, "+inf")
        checks["workers"] = int(n)
    except Exception as e:  # noqa: BLE001 - any failure is "not ready"
        checks["redis"] = f"unavailable: {type(e).__name__}"
        checks["workers"] = 0
        checks["queue"] = "unavailable"
    try:
        await svc.in_thread(svc.store.list_cities)
        checks["store"] = "ok"
    except Exception as e:  # noqa: BLE001
        checks["store"] = f"unavailable: {type(e).__name__}: {e}"
    ready = all(checks[k] == "ok" for k in ("redis", "queue", "store")) and checks["workers"] >= 1
    if ready:
        return JSONResponse({"status": "ready", "checks": checks})
    failed = [k for k in ("redis", "queue", "store") if checks[k] != "ok"]
    failed += [] if checks["workers"] else ["workers"]
    body = {"type": "urn:covpath:problem:not-ready", "title": "Not ready", "status": 503,
            "detail": f"failing: {', '.join(failed)}", "code": "not-ready", "field": failed[0],
            "reason": str(checks[failed[0]]) if failed[0] != "workers" else "no worker heartbeat",
            "checks": checks}
    return JSONResponse(body, status_code=503, media_type=PROBLEM_JSON, headers={"Retry-After": "1"})


async def _writable(svc: Services) -> str:
    """``"ok"`` when Redis takes a small write now -- as queueing a job needs -- once room is made in a full
    one (:meth:`~services.api.admission.Admission.make_room`, as a submission would); else why not."""
    for attempt in range(2):
        try:
            await svc.redis.set(keys.READY_PROBE, str(time.time()), ex=60)
            return "ok"
        except Exception as e:  # noqa: BLE001 - any refusal means jobs cannot be queued
            if attempt or not is_full(e) or not await svc.make_room():
                return "Redis is full (maxmemory) and refuses writes" if is_full(e) else \
                    f"unavailable: {type(e).__name__}"
    return "unavailable"


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}}})
async def prometheus(svc: ServicesDep) -> Response:
    body = await metrics.render(svc.redis, svc.settings.queues)
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")
