"""``/healthz`` (the process), ``/readyz`` (Redis, the store, a worker) and ``/metrics``."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from services import keys
from services.api import metrics
from services.api.deps import ServicesDep
from services.api.errors import PROBLEM_JSON

router = APIRouter()


@router.get("/healthz", summary="The API process is alive")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get(
    "/readyz",
    summary="Ready to serve: Redis answers, the store is readable, at least one worker is alive",
    responses={503: {"description": "not ready; the body says which check failed",
                     "content": {PROBLEM_JSON: {}}}},
)
async def readyz(svc: ServicesDep) -> JSONResponse:
    checks: dict[str, Any] = {}
    try:
        await svc.redis.ping()
        checks["redis"] = "ok"
        n = await svc.redis.zcount(keys.WORKERS, time.time() - keys.WORKER_FRESH_S, "+inf")
        checks["workers"] = int(n)
    except Exception as e:  # noqa: BLE001 - any failure is "not ready"
        checks["redis"] = f"unavailable: {type(e).__name__}"
        checks["workers"] = 0
    try:
        await svc.in_thread(svc.store.list_cities)
        checks["store"] = "ok"
    except Exception as e:  # noqa: BLE001
        checks["store"] = f"unavailable: {type(e).__name__}: {e}"
    ready = checks["redis"] == "ok" and checks["store"] == "ok" and checks["workers"] >= 1
    if ready:
        return JSONResponse({"status": "ready", "checks": checks})
    failed = [k for k in ("redis", "store") if checks[k] != "ok"]
    failed += [] if checks["workers"] else ["workers"]
    body = {"type": "urn:covpath:problem:not-ready", "title": "Not ready", "status": 503,
            "detail": f"failing: {', '.join(failed)}", "code": "not-ready", "field": failed[0],
            "reason": str(checks[failed[0]]) if failed[0] != "workers" else "no worker heartbeat",
            "checks": checks}
    return JSONResponse(body, status_code=503, media_type=PROBLEM_JSON, headers={"Retry-After": "1"})


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}}})
async def prometheus(svc: ServicesDep) -> Response:
    body = await metrics.render(svc.redis, svc.settings.queues)
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")
