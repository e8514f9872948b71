"""``/v1/jobs``: OGC API - Processes job status, results and dismissal."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse, Response

from covpath.errors import NotFound
from services import keys
from services.api.deps import ServicesDep
from services.api.errors import NoSuchJob, ResultNotReady, problem_from_record
from services.api.routes.paths import cached_path
from services.api.schemas import PROBLEMS, FormatQuery, JobId
from services.api.views import path_response
from services.jobs import JobRecord, status_info

router = APIRouter()
JobIdPath = Annotated[JobId, Path()]


async def _job(svc: ServicesDep, job_id: str) -> JobRecord:
    job = await svc.jobs.get(job_id)
    if job is None or not await svc.owns("job", job_id):  # another tenant's job: as if there were none
        raise NoSuchJob(f"no job {job_id!r} (it may have expired)", "jobId")
    return job


@router.get("", summary="The most recent jobs, newest first, a page at a time (OGC job list)")
async def list_jobs(
    svc: ServicesDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="jobs per page")] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9, description="jobs to skip (newest first)")] = 0,
) -> dict[str, Any]:
    index = svc.jobs_index()  # the key's own jobs (all of them for an admin key, or without keys)
    total = await svc.jobs.count(index)
    jobs = await svc.jobs.list(limit, offset, index)
    page = f"/v1/jobs?limit={limit}&offset={{}}"
    links = [{"rel": "self", "href": page.format(offset), "type": "application/json"}]
    if offset + len(jobs) < total:
        links.append({"rel": "next", "href": page.format(offset + limit), "type": "application/json"})
    if offset > 0:
        links.append({"rel": "prev", "href": page.format(max(0, offset - limit)), "type": "application/json"})
    return {"jobs": [status_info(j) for j in jobs], "numberMatched": total, "numberReturned": len(jobs),
            "links": links}


@router.get("/{job_id}", summary="A job's status (OGC statusInfo)", responses=PROBLEMS)
async def get_job(job_id: JobIdPath, svc: ServicesDep) -> dict[str, Any]:
    return status_info(await _job(svc, job_id))


@router.get(
    "/{job_id}/results",
    summary="A job's result: the map, the path (in `format`) or the batch's FeatureCollection",
    description="404 with type `.../result-not-ready` while the job is accepted or running.",
    response_class=Response,
    responses=PROBLEMS,
)
async def get_results(job_id: JobIdPath, svc: ServicesDep, format: FormatQuery = "geojson") -> Response:
    job = await _job(svc, job_id)
    if job.status in ("accepted", "running"):
        raise ResultNotReady(f"job {job_id} is {job.status.value} ({job.progress} %)", "jobId")
    if job.status == "dismissed":
        raise NoSuchJob(f"job {job_id} was dismissed", "jobId")
    if job.status == "failed":
        return problem_from_record(job.error or {"code": "internal-error"}, instance=f"/v1/jobs/{job_id}")
    if job.process == "build-map":
        return JSONResponse(await svc.map_info(job.map_id or ""))
    if job.process == "plan-path":
        ck = job.result_key or ""
        h = await cached_path(svc, ck, format)
        if h is None:
            raise NotFound("the result has expired from the cache; request the path again", "jobId")
        return h if isinstance(h, Response) else path_response(h, format, ck, "hit")
    body = await svc.redis.get(keys.result(job_id))
    if body is None:
        raise NotFound("the result has expired; submit the job again", "jobId")
    media = "application/json" if job.process == "plan-fleet" else "application/geo+json"
    return Response(body, media_type=media)


@router.delete("/{job_id}", summary="Dismiss a job (a running build stops after its current tiles)",
               responses=PROBLEMS)
async def dismiss_job(job_id: JobIdPath, svc: ServicesDep) -> dict[str, Any]:
    job = await _job(svc, job_id)
    if await svc.leave_shared_job(job_id):  # other tenants still wait for it: only this key lets go
        doc = status_info(job)
        doc["message"] = "left the job: other clients still wait for it, so it goes on"
        return doc
    await svc.jobs.dismiss(job_id)
    if job.process == "build-map" and job.map_id:
        # a later request for the same map starts a new build (which keeps the tiles already written)
        cur = await svc.redis.get(keys.build(job.map_id))
        if cur is not None and cur.decode() == job_id:
            await svc.redis.delete(keys.build(job.map_id))
        await svc.in_thread(svc.store.abandon, job.map_id)  # not resumed after a loss of Redis
    return status_info(await _job(svc, job_id))
