"""``/v1/maps``: build a map (a job), its metadata, point queries, slice images and GeoTIFFs."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any

import pydantic
from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse, Response

from covpath.errors import InvalidInput, NotFound
from covpath.request import Position
from covpath.specs import map_spec
from covpath.tiles import MAX_ZOOM, Layer, check_tile
from covpath.volume import check_map_cost
from services import keys, queue
from services.api.deps import Services, ServicesDep
from services.api.errors import ServiceUnavailable, problem_from_record
from services.api.schemas import PROBLEMS, MapId, MapRequest
from services.api.tenancy import CallerDep
from services.jobs import status_info

router = APIRouter()
AglQuery = Annotated[float, Query(ge=0.0, le=500.0, allow_inf_nan=False, description="m above ground")]


@router.post(
    "",
    summary="Build a map (201 + job), or get it when it is already built (200)",
    description=(
        "The map id is a content address of the city, bands, antennas, area and grid: the same request "
        "always names the same map. A new build answers **201** with `Location: /v1/jobs/{id}`; "
        "concurrent identical requests get the same job (one build). When the map is complete the answer "
        "is **200** with its metadata."
    ),
    status_code=201,
    responses={**PROBLEMS, 200: {"description": "the map exists: its metadata"},
               201: {"description": "a build job (OGC statusInfo)"}},
)
async def build_map(body: MapRequest, svc: ServicesDep, caller: CallerDep) -> JSONResponse:
    cid = await svc.city_id(body.city)
    meta = await svc.city_meta(cid)
    spec = map_spec(cid, meta, body.bands, body.antenna, body.top_agl, body.exact, body.resolution_m,
                    area=body.area, area_lonlat=body.area_lonlat, tile=body.tile)
    check_map_cost(spec, len(meta.sites), svc.settings.max_cells, svc.settings.max_map_voxels)
    map_id = spec.map_id
    await svc.own("map", map_id)  # a tenant sees the maps it asked for (tenancy.Tenancy.owns_map)
    if await svc.map_state(map_id) == "complete":
        info = await svc.map_info(map_id)
        return JSONResponse(info, status_code=200, headers={"Content-Location": f"/v1/maps/{map_id}"})
    spec_json = spec.model_dump(mode="json")
    job_id, _ = await svc.submit("build-map", queue.BUILD_MAP, lambda jid: [jid, spec_json],
                                 claim=keys.build(map_id), dedupe_ttl_s=svc.settings.job_ttl_s, map_id=map_id,
                                 subscriber=body.subscriber, caller=caller, fingerprint=map_id)
    job = await svc.jobs.get(job_id)
    if job is None:  # expired between the claim and now: practically never
        raise ServiceUnavailable("the job record vanished; retry")
    return JSONResponse(status_info(job), status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})


@router.get("", summary="List the complete maps")
async def list_maps(svc: ServicesDep) -> dict[str, Any]:
    ids = await svc.in_thread(svc.store.list_maps)
    out = []
    for mid in ids:
        if await svc.map_state(mid) != "complete":
            continue
        try:
            info = await svc.map_info(mid)
        except NotFound:  # a map of another tenant's city
            continue
        out.append({"map_id": mid, "city_id": info["city_id"], "city": info["city"],
                    "bands": [b["id"] for b in info["bands"]], "antenna": info["antenna"]["kind"],
                    "links": [{"rel": "self", "href": f"/v1/maps/{mid}"}]})
    return {"maps": out}


@router.get("/{map_id}", summary="A map's metadata: bands, bounds, grid, per-height SINR and outage",
            responses=PROBLEMS)
async def get_map(map_id: MapId, svc: ServicesDep) -> dict[str, Any]:
    return await svc.map_info(map_id)


async def band_info(svc: Services, map_id: str, band: str) -> dict[str, Any]:
    info = await svc.map_info(map_id)
    bands = [b["id"] for b in info["bands"]]
    if band not in bands:
        raise NotFound(f"map {map_id} has no band {band!r}; it has {bands}", "band")
    return info


def _below_top(info: dict[str, Any], agl: float) -> None:
    """Refuse a height above the map's top (``info``: the map's metadata)."""
    top = info["vertical"]["top_agl"]
    if agl > top:
        raise InvalidInput(f"{agl:g} m is above the map's top of {top:g} m above ground", "agl")


async def answer_query(svc: Services, qk: str, task: str, args: list[Any]) -> Response:
    """Answer a point/slice query from the cache, or from a worker within ``query_wait_s``."""
    h = await svc.cache.hgetall(keys.query(qk))
    if not h:
        await svc.send(task, [qk, *args])

        async def ready() -> bool:
            return bool(await svc.cache.exists(keys.query(qk)))

        if not await svc.waiter.wait(qk, svc.settings.query_wait_s, ready):
            raise ServiceUnavailable(f"no worker answered within {svc.settings.query_wait_s:g} s")
        h = await svc.cache.hgetall(keys.query(qk))
    if b"error" in h:
        return problem_from_record(json.loads(h[b"error"]))
    return Response(h[b"body"], media_type=h[b"media"].decode(), headers={"Cache-Control": "max-age=86400"})


@router.get(
    "/{map_id}/point",
    summary="SINR, serving cell and flight feasibility at one point",
    description="Give `x`, `y` (the map's CRS) or `lon`, `lat` (WGS 84), and the height above ground `agl`.",
    responses=PROBLEMS,
)
async def point(
    map_id: MapId,
    svc: ServicesDep,
    band: Annotated[str, Query(max_length=32)],
    x: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    y: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    lon: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    lat: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    agl: AglQuery = 30.0,
) -> Response:
    pos = Position.model_validate({"x": x, "y": y, "lon": lon, "lat": lat})
    _below_top(await band_info(svc, map_id, band), agl)
    p = pos.model_dump(exclude_none=True)
    return await answer_query(svc, keys.digest("point", map_id, band, p, agl), queue.QUERY_POINT,
                        [map_id, band, p, agl])


@router.get(
    "/{map_id}/profile",
    summary="The vertical section along a line at full resolution: terrain, limits, SINR per 1 m",
    description=(
        "`from` and `to` as `X,Y` in the map's CRS (or `LON,LAT` with `lonlat=true`). One sample per ~1 m: "
        "its position, ground, surface, guard floor and ceiling, and per 1 m level from `z0` the SINR (dB, "
        "null inside the surface) and the serving cell (index into `cells`, -1 inside)."
    ),
    responses=PROBLEMS,
)
async def profile(
    map_id: MapId,
    svc: ServicesDep,
    band: Annotated[str, Query(max_length=32)],
    start: Annotated[str, Query(alias="from", max_length=64, description="X,Y or LON,LAT")],
    goal: Annotated[str, Query(alias="to", max_length=64, description="X,Y or LON,LAT")],
    lonlat: bool = False,
) -> Response:
    ends = []
    for text, name in ((start, "from"), (goal, "to")):
        try:
            u, v = (float(t) for t in text.split(","))
        except ValueError:
            raise InvalidInput(f"{text!r} is not two comma-separated numbers", name) from None
        if not (math.isfinite(u) and math.isfinite(v)):
            raise InvalidInput("must be finite", name)
        p = {"lon": u, "lat": v} if lonlat else {"x": u, "y": v}
        try:
            ends.append(Position.model_validate(p).model_dump(exclude_none=True))
        except pydantic.ValidationError as exc:
            raise InvalidInput(exc.errors()[0].get("msg", "invalid position"), name) from None
    await band_info(svc, map_id, band)
    return await answer_query(svc, keys.digest("profile", map_id, band, *ends), queue.QUERY_PROFILE,
                        [map_id, band, *ends])


@router.get(
    "/{map_id}/slice.png",
    summary="A horizontal slice of SINR at a height above ground, as PNG with a colour bar",
    response_class=Response,
    responses={**PROBLEMS, 200: {"content": {"image/png": {}}, "description": "the image"}},
)
async def slice_png(
    map_id: MapId,
    svc: ServicesDep,
    band: Annotated[str, Query(max_length=32)],
    agl: AglQuery = 30.0,
) -> Response:
    _below_top(await band_info(svc, map_id, band), agl)
    return await answer_query(svc, keys.digest("slice", map_id, band, agl), queue.RENDER_SLICE,
                        [map_id, band, agl])


@router.get(
    "/{map_id}/slice.tif",
    summary="A horizontal slice as a Cloud-Optimized GeoTIFF: SINR (dB), serving cell, outage",
    description=(
        "At `agl` m above the ground of each voxel column, or at the altitude `amsl` (the map's vertical "
        "datum). Three float32 bands (`sinr_db`, `serving_cell`: index into the `cells` tag, `outage`: 1 "
        "where SINR <= -6 dB), NaN inside buildings and the ground, georeferenced in the map CRS."
    ),
    response_class=Response,
    responses={**PROBLEMS, 200: {"content": {"image/tiff": {}}, "description": "the GeoTIFF"}},
)
async def slice_tif(
    map_id: MapId,
    svc: ServicesDep,
    band: Annotated[str, Query(max_length=32)],
    agl: Annotated[float | None, Query(ge=0.0, le=500.0, allow_inf_nan=False,
                                       description="m above ground")] = None,
    amsl: Annotated[float | None, Query(ge=-1000.0, le=10000.0, allow_inf_nan=False,
                                        description="m, the map's vertical datum")] = None,
) -> Response:
    if agl is not None and amsl is not None:
        raise InvalidInput("give agl or amsl, not both", "amsl")
    if agl is None and amsl is None:
        agl = 30.0
    info = await band_info(svc, map_id, band)
    if agl is not None:
        _below_top(info, agl)
    return await answer_query(svc, keys.digest("slice.tif", map_id, band, agl, amsl), queue.RENDER_SLICE,
                        [map_id, band, agl, "tif", amsl])


@router.get(
    "/{map_id}/tiles/{layer}/{z}/{x}/{y}.png",
    summary="Web map tiles (XYZ, Web Mercator, 256 px PNG) of a slice or of the city's relief",
    description=(
        "`sinr` (viridis over -10..30 dB), `outage` (red where SINR <= -6 dB) and `serving` (one colour "
        "per cell) at `agl` m above ground, for `band`; `hillshade`: the relief of the city's DSM, a "
        "basemap that needs no network. Transparent inside buildings and outside the map. A data tile "
        "may read at most 64 chunks of the map: below the map's `tiles.minzoom` it is refused (zoom in)."
    ),
    response_class=Response,
    responses={**PROBLEMS, 200: {"content": {"image/png": {}}, "description": "the tile"}},
)
async def tile(
    map_id: MapId,
    layer: Layer,
    svc: ServicesDep,
    z: Annotated[int, Path(ge=0, le=MAX_ZOOM)],
    x: Annotated[int, Path(ge=0)],
    y: Annotated[int, Path(ge=0)],
    band: Annotated[str | None, Query(max_length=32, description="all layers but hillshade")] = None,
    agl: AglQuery = 30.0,
) -> Response:
    check_tile(z, x, y)
    if layer == "hillshade":
        band, agl = None, 0.0
        await svc.map_info(map_id)
    else:
        if band is None:
            raise InvalidInput(f"the {layer!r} layer needs a band", "band")
        _below_top(await band_info(svc, map_id, band), agl)
    return await answer_query(svc, keys.digest("tile", map_id, layer, band, agl, z, x, y), queue.RENDER_TILE,
                        [map_id, layer, z, x, y, band, agl])
