"""``/v1/routes``: check a mission planned elsewhere against a map's coverage, its flight constraints and
geozones (:mod:`covpath.airspace.check`).

The API reads the mission file (:func:`covpath.loaders.missions.read_mission`, in a thread) and sends
its waypoints as JSON to a worker, which flies them through the map; the answer is cached under a
digest of the map, band, waypoints and options, as point and profile queries are.
"""

from __future__ import annotations

import dataclasses
from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, UploadFile
from fastapi.responses import Response
from pydantic import AwareDatetime, TypeAdapter, ValidationError

from covpath.errors import CovpathError, InvalidInput
from services import keys, queue
from services.api.deps import ServicesDep
from services.api.routes.maps import answer_query, band_info
from services.api.routes.zones import check_zone_sets
from services.api.schemas import PROBLEMS, MapId

router = APIRouter()

_CONTENT_ID = TypeAdapter(MapId)


def _ids(text: str | None, field: str) -> list[str]:
    out = [t.strip() for t in (text or "").split(",") if t.strip()]
    if field == "zones":
        for i, z in enumerate(out):
            try:
                _CONTENT_ID.validate_python(z)
            except ValidationError:
                raise InvalidInput(f"{z!r} is not a zone set id (16 hex digits)", f"zones[{i}]") from None
    return out


def _in_file(field: str | None) -> str:
    """A place the mission loader names (``points[3].alt``, a KMZ member) as a field of the form: under
    ``file``."""
    return "file" if not field or field == "file" else f"file.{field}"


async def _mission_query(svc: ServicesDep, file: UploadFile, map: str, band: str, format: str | None,
                         zones: str | None, authorisations: str | None, departure: datetime | None,
                         speed_mps: float, zone_buffer_m: float, task: str, kind: str,
                         extra: dict | None = None) -> Response:
    """Read the mission in a thread, then answer from the cache or a worker (``task``)."""
    from covpath.loaders.missions import read_mission

    try:
        map_id = _CONTENT_ID.validate_python(map)
    except ValidationError:
        raise InvalidInput(f"{map!r} is not a map id (16 hex digits)", "map") from None
    zone_ids = _ids(zones, "zones")
    auth = _ids(authorisations, "authorisations")
    await band_info(svc, map_id, band)
    await check_zone_sets(svc, zone_ids)
    data = await file.read()
    try:
        mission = await svc.in_thread(read_mission, data, file.filename, format)
    except CovpathError as e:  # the loader names places in the file: under the form field that holds it
        raise type(e)(e.reason, _in_file(e.field),
                      tuple((_in_file(f), r) for f, r in e.problems)) from None
    body = {"format": mission.format, "speed_mps": mission.speed_mps, "notes": list(mission.notes),
            "points": [dataclasses.asdict(p) for p in mission.points]}
    opts = {"zones": zone_ids, "authorisations": auth, "speed_mps": speed_mps, "zone_buffer_m": zone_buffer_m,
            "departure": departure.isoformat() if isinstance(departure, datetime) else None, **(extra or {})}
    qk = keys.digest(kind, map_id, band, body, opts)
    return await answer_query(svc, qk, task, [map_id, band, body, opts])


MissionFile = Annotated[UploadFile, File(description="the mission: .plan, .waypoints, .kmz, .kml, .gpx, "
                                                    "GeoJSON")]
MapForm = Annotated[str, Form(description="the map's id")]
BandForm = Annotated[str, Form(max_length=32)]
FormatForm = Annotated[Literal["qgc", "ardupilot", "wpml", "kml", "gpx", "geojson"] | None,
                       Form(description="the file's format (default: detected)")]
ZonesForm = Annotated[str | None, Form(max_length=400, description="zone set ids, comma-separated")]
AuthForm = Annotated[str | None, Form(max_length=4000, description="authorised zone ids, comma-separated")]
DepartureForm = Annotated[AwareDatetime | None, Form(description="take-off time, RFC 3339")]
SpeedForm = Annotated[float, Form(gt=0.0, le=50.0, description="cruise speed when the file sets none, m/s")]


@router.post(
    "/check",
    summary="Check a mission planned elsewhere: coverage, outage spans, constraint and zone violations",
    description=(
        "Multipart form: `file` is the mission (QGroundControl `.plan`, ArduPilot `.waypoints`, DJI WPML "
        "`.kmz`, KML LineString, GPX, or a GeoJSON LineString with heights; `format` overrides the "
        "detection), `map` and `band` the coverage to check it on, optional `zones` (comma-separated zone "
        "set ids), `authorisations` (zone ids), `departure` (RFC 3339: time-limited zones count when "
        "active as the drone passes) and `speed_mps` (when the file sets none). Each format's altitudes "
        "keep their meaning (relative to home, above ground, AMSL, ellipsoidal). The answer: the same "
        "`metrics` as a planned path plus `outage_spans` with positions, every `violation` as a span "
        "(`surface`, `min_agl`, `guard`, `ceiling`, `outside`, `geozone` with its id and times), the "
        "flown `track` as GeoJSON and a `profile`."
    ),
    responses=PROBLEMS,
)
async def check_route(
    svc: ServicesDep, file: MissionFile, map: MapForm, band: BandForm, format: FormatForm = None,
    zones: ZonesForm = None, authorisations: AuthForm = None, departure: DepartureForm = None,
    speed_mps: SpeedForm = 10.0,
    zone_buffer_m: Annotated[float, Form(ge=0.0, le=500.0, description="buffer counted as inside a zone, m")]
    = 0.0,
) -> Response:
    return await _mission_query(svc, file, map, band, format, zones, authorisations, departure, speed_mps,
                                zone_buffer_m, queue.CHECK_ROUTE, "route-check")


@router.post(
    "/repair",
    summary="Repair a mission planned elsewhere: re-plan only its failing spans, in the format it came in",
    description=(
        "The form of `/v1/routes/check`, plus `planner` (`caa3d` by default, or another registered planner), "
        "`corridor_m` (the width caa3d searches around the original track) and `margin_m` (how far before "
        "and after a failing stretch the re-planned span starts and ends). Spans in outage or in violation "
        "are re-planned between fixed ends, along the original track, with the zones as hard limits (their "
        "lateral buffer `zone_buffer_m`, 10 m by default); the rest of the mission is kept. The answer: "
        "`before` and `after` (metrics and violation counts), `spans`, `changed_share` (of the track "
        "length), the repaired `check`, and `mission`: the repaired file, base64, in the input's format."
    ),
    responses=PROBLEMS,
)
async def repair_route(
    svc: ServicesDep, file: MissionFile, map: MapForm, band: BandForm, format: FormatForm = None,
    zones: ZonesForm = None, authorisations: AuthForm = None, departure: DepartureForm = None,
    speed_mps: SpeedForm = 10.0,
    zone_buffer_m: Annotated[float, Form(ge=0.0, le=500.0, description="lateral buffer around zones, m")]
    = 10.0,
    planner: Annotated[str, Form(max_length=32, description="the planner of the spans")] = "caa3d",
    corridor_m: Annotated[float, Form(ge=10.0, le=1000.0, description="caa3d's corridor, m")] = 120.0,
    margin_m: Annotated[float, Form(ge=0.0, le=500.0, description="margin around a failing stretch, m")]
    = 30.0,
) -> Response:
    from covpath.planners import PLANNERS

    if planner not in PLANNERS:
        raise InvalidInput(f"unknown planner {planner!r}; the planners are {list(PLANNERS)}", "planner")
    return await _mission_query(svc, file, map, band, format, zones, authorisations, departure, speed_mps,
                                zone_buffer_m, queue.REPAIR_ROUTE, "route-repair",
                                {"planner": planner, "corridor_m": corridor_m, "margin_m": margin_m})
