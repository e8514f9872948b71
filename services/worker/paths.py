"""Path plans: one path, a batch, a fleet, and a format rendered later for a cached path."""

from __future__ import annotations

import json
import time
from typing import Any

from celery import Task

from covpath.errors import CovpathError, InputTooLarge, Unavailable
from services import cache, keys, queue
from services.settings import get_settings
from services.worker.base import R, error_record, task, zone_sets


def plan_and_cache(map_id: str, request: dict[str, Any], cache_key: str,
                   formats: list[str] | tuple[str, ...] = (), render_only: bool = False
                   ) -> tuple[bytes | None, dict | None]:
    """Plan one path and cache it (or its error) under ``cache_key``: its GeoJSON, the other ``formats``
    asked for, and the request itself (fields ``request``, ``map``), so that a later request for another
    format renders it here again (:func:`render_path`) without the API having to know the request.

    Returns ``(geojson bytes, None)`` or ``(None, problem)``. Only :class:`CovpathError` is cached (it
    is a property of the request), except :class:`InputTooLarge` and :class:`Unavailable`, which depend
    on this server (its limits, ``COVPATH_MAX_SEARCH_NODES``; an optional part it lacks) and are only
    returned; other exceptions propagate. A format the map cannot give (a .plan or KML needs a CRS) is
    cached as ``<format>_error`` -- for :data:`~services.cache.TRANSIENT_ERROR_S` only
    (``<format>_error_until``) when the cause is the server's (:class:`Unavailable`), so an error never
    outlives its cause for long.
    Formats are rendered on demand, not all at once: a long ``och`` path's KML alone takes ~90 ms and
    160 KB.
    """
    from covpath.formats import FORMATS
    from covpath.planning import plan
    from covpath.request import PlanRequest

    s = get_settings()
    fields: dict[str, bytes] = {"request": json.dumps(request).encode(), "map": map_id.encode()}
    try:
        req = PlanRequest.model_validate(request)
        cmap = R.hot.get(map_id, req.band)
        path = plan(cmap, req, max_search_nodes=s.max_search_nodes, zone_sets=zone_sets(req.zones))
        gj = FORMATS["geojson"].render(path)
        fields["geojson"] = gj
        for name in formats:
            if name == "geojson" or name not in FORMATS:
                continue
            try:
                fields[name] = FORMATS[name].render(path)
            except CovpathError as e:
                fields[f"{name}_error"] = json.dumps(error_record(e)).encode()
                if isinstance(e, Unavailable):  # this server lacks a part: retried once it may have it
                    fields[f"{name}_error_until"] = f"{time.time() + cache.TRANSIENT_ERROR_S:.0f}".encode()
        err = None
    except (InputTooLarge, Unavailable) as e:
        return None, error_record(e)
    except CovpathError as e:
        err = error_record(e)
        if render_only:  # the path is cached already: only this format fails (e.g. the map is gone)
            fields = {f"{name}_error": json.dumps(err).encode() for name in formats}
        else:
            fields = {"error": json.dumps(err).encode()}
        gj = None
    cache.put(R.cache, keys.path(cache_key), keys.PATHS_INDEX, fields, s.cache_ttl_s, s.cache_max_paths,
              R.budget.bytes(R.cache))
    R.count("plans")
    return gj, err


@task(queue.PLAN_PATH, cpu_s=get_settings().plan_time_limit_s)
def plan_path(self: Task, job_id: str, map_id: str, request: dict[str, Any], cache_key: str,
              formats: list[str] | None = None) -> str:
    """Plan one path (``request``: a :class:`covpath.request.PlanRequest` as JSON) on ``map_id``, with
    its GeoJSON and the ``formats`` asked for."""
    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id)
    _gj, err = plan_and_cache(map_id, request, cache_key, formats or ())
    if err is None:
        jobs.succeed(job_id, result_key=cache_key)
        return "ok"
    jobs.fail(job_id, err)
    return "failed"


@task(queue.PLAN_BATCH, cpu_s=get_settings().batch_time_limit_s)
def plan_batch(self: Task, job_id: str, items: list[dict[str, Any]]) -> str:
    """Plan many paths; the result is a FeatureCollection (one Feature per item, in order).

    ``items``: ``{"map": id, "request": PlanRequest JSON, "cache_key": key}``, with ``"error"`` (a problem
    record) for an item the API found unplannable (unknown map or band). Cached items are not planned
    again; an item that fails is a Feature with ``geometry: null`` and ``properties.error``.
    """
    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id, message=f"planning {len(items)} paths")
    s = get_settings()
    features: list[bytes] = []
    n_ok = 0
    step = max(1, len(items) // 20)
    for k, item in enumerate(items):
        if item.get("error"):
            gj, err = None, item["error"]
        else:
            cached = R.cache.hmget(keys.path(item["cache_key"]), ["geojson", "error"])
            gj, err = cached[0], (json.loads(cached[1]) if cached[1] else None)
        if gj is None and err is None:
            gj, err = plan_and_cache(item["map"], item["request"], item["cache_key"])
        if gj is not None:
            n_ok += 1
            features.append(gj)
        else:
            features.append(json.dumps({"type": "Feature", "geometry": None,
                                        "properties": {"index": k, "error": err}}).encode())
        if (k + 1) % step == 0 and not jobs.progress(job_id, int(100 * (k + 1) / len(items))):
            return "skipped"  # dismissed (or expired) meanwhile
    body = (b'{"type":"FeatureCollection","properties":{"planned":%d,"failed":%d},"features":[' % (
        n_ok, len(items) - n_ok) + b",".join(features) + b"]}")
    R.put(keys.result(job_id), body, s.job_ttl_s)
    jobs.succeed(job_id, result_key=job_id, message=f"{n_ok} of {len(items)} paths planned")
    return "ok"


_FLEETS: dict[str, Any] = {}
"""The last fleet results this worker planned, by job id (re-planning from one reuses its flights)."""


@task(queue.PLAN_FLEET, cpu_s=get_settings().batch_time_limit_s)
def plan_fleet(self: Task, job_id: str, map_id: str, request: dict[str, Any], zips: list[str],
               previous: str | None = None) -> str:
    """Deconflict a fleet (:func:`covpath.fleet.plan_fleet`); the result is the fleet document
    (:func:`covpath.fleet.output.fleet_document`), and a ZIP of its missions per format of ``zips``. With
    ``previous`` (an earlier fleet job this worker planned), missions whose flight still fits keep it; a
    job planned by another worker, or forgotten, is planned afresh."""
    from covpath.fleet import FleetRequest
    from covpath.fleet import plan_fleet as deconflict
    from covpath.fleet.output import fleet_document, missions_zip

    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    req = FleetRequest.model_validate(request)
    jobs.start(job_id, message=f"planning {len(req.missions)} missions")
    s = get_settings()
    try:
        cmap = R.hot.get(map_id, req.band)
        last = [0]

        def progress(done: int, total: int) -> None:
            pct = int(100 * done / total)
            if pct >= last[0] + 5:
                last[0] = pct
                jobs.progress(job_id, pct)

        res = deconflict(cmap, req, zone_sets(req.zones), _FLEETS.get(previous or ""), progress)
        doc = fleet_document(cmap, res)
        for fmt in zips:
            R.put(keys.fleet_zip(job_id, fmt), missions_zip(res, fmt), s.job_ttl_s)
    except CovpathError as e:
        jobs.fail(job_id, error_record(e))
        return "failed"
    _FLEETS[job_id] = res
    while len(_FLEETS) > 8:
        _FLEETS.pop(next(iter(_FLEETS)))
    R.put(keys.result(job_id), json.dumps(doc).encode(), s.job_ttl_s)
    sm = doc["summary"]
    jobs.succeed(job_id, result_key=job_id, message=f"{sm['planned']} of {sm['missions']} missions planned, "
                                                     f"{sm['conflicts']} conflicts")
    return "ok"


@task(queue.RENDER_PATH, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_path(self: Task, done_key: str, cache_key: str, fmt: str) -> str:
    """Add format ``fmt`` to the cached path ``cache_key``: plan its stored request again (paths are pure
    functions of map and request) and render it; publishes ``done_key`` when the field is written."""
    h = R.cache.hmget(keys.path(cache_key), ["request", "map", fmt, f"{fmt}_error", f"{fmt}_error_until"])
    if h[0] is not None and h[2] is None and (h[3] is None or cache.error_expired(h[4])):
        plan_and_cache(h[1].decode(), json.loads(h[0]), cache_key, (fmt,), render_only=True)
    R.redis.publish(keys.DONE_CHANNEL, done_key)
    return "ok"
