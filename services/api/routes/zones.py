"""``/v1/zones``: geozone sets (ED-269 JSON, GeoJSON, ASTM F3548 volumes) that path requests name.

A zone set is stored content-addressed, like a city: uploading the same zones again gives the same id
(200). Path requests list zone set ids in ``zones`` and the zones they are authorised for in
``authorisations`` (:mod:`covpath.airspace`). Sets are owned by the key that uploaded them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request, Response

from covpath.city import CONTENT_ID
from covpath.errors import NotFound
from services.api.deps import Services, ServicesDep
from services.api.schemas import PROBLEMS

router = APIRouter()

ZoneSetId = Annotated[str, Path(pattern=f"^{CONTENT_ID}$", description="a zone set's content-addressed id")]


def zone_set_document(zid: str, zs: Any) -> dict[str, Any]:
    """A zone set's summary with its zones as a GeoJSON FeatureCollection (lon/lat)."""
    return {"id": zid, "name": zs.name, "source": zs.source, "zones": len(zs.zones),
            "geojson": zs.to_geojson(),
            "links": [{"rel": "self", "href": f"/v1/zones/{zid}", "type": "application/json"}]}


async def check_zone_sets(svc: Services, ids: tuple[str, ...] | list[str], where: str = "") -> None:
    """:class:`NotFound` naming ``zones[i]`` for an id that is not a stored set the key may see."""
    for i, zid in enumerate(ids):
        if not await svc.in_thread(svc.store.has_zones, zid) or not await svc.owns("zones", zid):
            raise NotFound(f"no zone set {zid!r}; upload one with POST /v1/zones", f"{where}zones[{i}]")


@router.get("", summary="List the zone sets the key may see")
async def list_zone_sets(svc: ServicesDep) -> dict[str, Any]:
    ids = await svc.in_thread(svc.store.list_zones)
    out = []
    for zid in ids:
        if await svc.owns("zones", zid):
            zs = await svc.in_thread(svc.store.get_zones, zid)
            out.append({"id": zid, "name": zs.name, "source": zs.source, "zones": len(zs.zones),
                        "links": [{"rel": "self", "href": f"/v1/zones/{zid}"}]})
    return {"zone_sets": out}


@router.get("/{zone_set_id}", summary="A zone set, its zones as GeoJSON", responses=PROBLEMS)
async def get_zone_set(zone_set_id: ZoneSetId, svc: ServicesDep) -> dict[str, Any]:
    await check_zone_sets(svc, [zone_set_id])
    return zone_set_document(zone_set_id, await svc.in_thread(svc.store.get_zones, zone_set_id))


@router.post(
    "",
    status_code=201,
    summary="Upload a zone set: ED-269 JSON, GeoJSON polygons or ASTM F3548 volumes",
    description=(
        "The body is the file itself (JSON). `format` is detected unless given: an EUROCAE ED-269 "
        "`UASZoneVersion` collection (polygon and circle projections, limits in m or ft, AGL / AMSL / "
        "WGS84 references, `restriction`, `applicability`), a GeoJSON FeatureCollection of Polygons or "
        "MultiPolygons (properties `id`, `name`, `restriction`, `lower_m`, `upper_m`, `reference`, optional "
        "`start`, `end`), or ASTM F3548-21 `Volume4D` lists (an `OperationalIntentDetails`, a constraint, or "
        "a bare list). Every problem of the file is listed in `errors`, each naming the feature and field. "
        "The answer carries the set's content-addressed id: the same zones again give the same id (200)."
    ),
    responses={**PROBLEMS, 200: {"description": "the zone set already existed"}},
    openapi_extra={"requestBody": {"required": True, "content": {
        "application/json": {"schema": {"type": "object"}, "example": {
            "type": "FeatureCollection", "features": [{
                "type": "Feature", "properties": {"id": "hospital", "restriction": "PROHIBITED",
                                                  "lower_m": 0, "upper_m": 120, "reference": "AGL"},
                "geometry": {"type": "Polygon", "coordinates": [[[3.72, 51.05], [3.722, 51.05],
                                                                 [3.722, 51.052], [3.72, 51.05]]]}}]}},
        "application/geo+json": {"schema": {"type": "object"}}}}},
)
async def create_zone_set(
    request: Request,
    response: Response,
    svc: ServicesDep,
    format: Annotated[Literal["geojson", "ed269", "f3548"] | None,
                      Query(description="the file's format (default: detected)")] = None,
    name: Annotated[str, Query(min_length=1, max_length=128)] = "zones",
) -> dict[str, Any]:
    from covpath.airspace.parse import read_zones

    body = await request.body()
    zs = await svc.in_thread(read_zones, body, format, name)
    zid = zs.zone_set_id
    existed = await svc.in_thread(svc.store.has_zones, zid)
    await svc.own("zones", zid)
    if existed:
        response.status_code = 200
        zs = await svc.in_thread(svc.store.get_zones, zid)
    else:
        await svc.in_thread(svc.store.put_zones, zs)
    response.headers["Location"] = f"/v1/zones/{zid}"
    return zone_set_document(zid, zs)
