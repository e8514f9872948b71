"""``/v1/fleets``: plan many missions at once, deconflicted in 4D against each other and other operators'
ASTM F3548 intents (:mod:`covpath.fleet`); a job, whose result is the fleet document, with each
mission's path, departure, F3548 intent and price, and its missions as ZIPs of a mission format."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse, Response
from pydantic import Field

from covpath.errors import NotFound
from covpath.fleet.model import FleetRequest
from covpath.formats import FORMATS
from services import keys, queue
from services.api.deps import ServicesDep
from services.api.limits import array_limit, check_array_length
from services.api.routes.paths import _check_map
from services.api.routes.zones import check_zone_sets
from services.api.schemas import PROBLEMS, SUBSCRIBER_DOC, MapId, PathFormat
from services.api.tenancy import CallerDep
from services.callbacks import Subscriber
from services.jobs import status_info

router = APIRouter()

MISSION_FORMATS = [f for f in FORMATS if f not in ("csv",)]


class FleetBody(FleetRequest):
    """A fleet job on a map: :class:`covpath.fleet.model.FleetRequest` plus ``map``, the mission formats
    to zip (``zips``) and the job's ``subscriber``."""

    map: MapId
    zips: Annotated[list[PathFormat], Field(max_length=8)] = Field(default_factory=lambda: ["plan"])
    previous: Annotated[str | None, Field(pattern=r"^[0-9a-f]{32}$",
                                          description="a fleet job to re-plan from")] = None
    subscriber: Subscriber | None = Field(None, description=SUBSCRIBER_DOC)

    def fleet(self) -> dict[str, Any]:
        """The fleet request as the worker plans it (JSON)."""
        return self.model_dump(mode="json", exclude={"map", "zips", "previous", "subscriber"})


@router.post(
    "",
    status_code=201,
    summary="Plan a fleet: many missions deconflicted in 4D, each with its F3548 operational intent",
    description=(
        "`missions`: each an `id`, `start`, `goal`, a departure window `earliest` .. `latest`, a `priority` "
        "(higher first), `speed_mps`, `planner` and `params`, an optional `route` and the `vehicle` profile. "
        "`zones` and `authorisations` as for a path; `intents`: other operators' operational intents "
        "(F3548 `OperationalIntentDetails`, or bare `Volume4D` lists); `separation`: the lateral, "
        "vertical and time buffers of every intent; `max_uavs_per_cell` in `slot_s` slots. Missions are "
        "planned by priority, each first alone, then delayed inside its window, then re-routed around "
        "the flights active meanwhile; the answer is a job whose result (`GET /v1/jobs/{id}/results`) "
        "holds every mission's path, departure, intent, price against flying alone, or why it cannot "
        "fly, plus the cell load and a final conflict check. `previous`: the job of an earlier run of "
        "this fleet: missions whose flight still fits keep it."
    ),
    responses={**PROBLEMS, 201: {"description": "the fleet job (OGC statusInfo)"}},
    dependencies=[array_limit("plan-fleet")],
)
async def plan_fleet(body: FleetBody, svc: ServicesDep, caller: CallerDep) -> JSONResponse:
    check_array_length({"missions": body.missions}, "plan-fleet", svc.settings)
    await _check_map(svc, body.map, body.band)
    await check_zone_sets(svc, body.zones)
    if body.previous is not None and (not await svc.owns("job", body.previous)
                                      or await svc.jobs.get(body.previous) is None):
        raise NotFound(f"no fleet job {body.previous!r}", "previous")
    req = body.fleet()
    zips = list(dict.fromkeys(body.zips))
    job_id, _ = await svc.submit("plan-fleet", queue.PLAN_FLEET,
                                 lambda jid: [jid, body.map, req, zips, body.previous],
                                 map_id=body.map, message=f"{len(body.missions)} missions",
                                 subscriber=body.subscriber, caller=caller,
                                 fingerprint=keys.digest(body.map, req, body.zips))
    job = await svc.jobs.get(job_id)
    return JSONResponse(status_info(job), status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})


@router.get(
    "/{job_id}/missions.zip",
    summary="A fleet job's missions in one mission format, zipped (one file a mission)",
    response_class=Response,
    responses={**PROBLEMS, 200: {"content": {"application/zip": {}}, "description": "the ZIP"}},
)
async def fleet_missions(
    job_id: Annotated[str, Path(pattern=r"^[0-9a-f]{32}$")], svc: ServicesDep,
    format: Annotated[PathFormat, Query(description="a format the job was asked to zip (`zips`)")] = "plan",
) -> Response:
    job = await svc.jobs.get(job_id)
    if job is None or job.process != "plan-fleet" or not await svc.owns("job", job_id):
        raise NotFound(f"no fleet job {job_id!r}", "job_id")
    body = await svc.redis.get(keys.fleet_zip(job_id, format))
    if body is None:
        raise NotFound(f"no {format} ZIP for job {job_id} (not finished, not asked for in `zips`, or "
                       "expired)", "format")
    name = f"fleet-{job_id[:8]}-{format}.zip"
    return Response(body, media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})
