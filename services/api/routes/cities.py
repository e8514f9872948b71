"""``/v1/cities``: the built-in ``demo`` and uploaded cities (DSM GeoTIFF or footprints, plus sites)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Path, Response, UploadFile

from covpath.errors import InvalidInput
from services.api.deps import ServicesDep
from services.api.schemas import PROBLEMS, CityRef
from services.api.views import city_document

router = APIRouter()


@router.get("", summary="List the cities (the built-in demo first)")
async def list_cities(svc: ServicesDep) -> dict[str, Any]:
    demo = await svc.demo_city_id()
    ids = await svc.in_thread(svc.store.list_cities)
    out = []
    for cid in [demo, *(i for i in ids if i != demo)]:
        meta = await svc.city_meta(cid)
        out.append({"id": cid, "name": meta.name, "builtin": cid == demo, "sites": len(meta.sites),
                    "links": [{"rel": "self", "href": f"/v1/cities/{cid}"}]})
    return {"cities": out}


@router.get("/{city_id}", summary="A city's metadata ('demo' is an alias of the built-in city)",
            responses=PROBLEMS)
async def get_city(city_id: Annotated[CityRef, Path()], svc: ServicesDep) -> dict[str, Any]:
    demo = await svc.demo_city_id()
    cid = await svc.city_id(city_id)
    return city_document(cid, await svc.city_meta(cid), builtin=cid == demo)


async def _read(f: UploadFile | None) -> bytes | None:
    return None if f is None else await f.read()


@router.post(
    "",
    status_code=201,
    summary="Create a city from a DSM GeoTIFF (optional DTM) or building footprints, plus sites",
    description=(
        "Multipart form. Give exactly one of `dsm` (GeoTIFF, projected metric CRS with an EPSG code) or "
        "`footprints` (GeoJSON polygons with `height` or `building:levels`; lon/lat unless the document "
        "names its CRS, converted to `crs_epsg`). `sites` is CSV (`id,x,y,height[,height_ref,azimuths,"
        "downtilt]` or `lon,lat` instead of `x,y`) or GeoJSON points. The answer carries the city's "
        "content-addressed id: uploading the same inputs again gives the same id (200)."
    ),
    responses={**PROBLEMS, 200: {"description": "the city already existed"}},
)
async def create_city(
    svc: ServicesDep,
    response: Response,
    sites: Annotated[UploadFile, File(description="sites, CSV or GeoJSON")],
    dsm: Annotated[UploadFile | None, File(description="surface model, GeoTIFF")] = None,
    dtm: Annotated[UploadFile | None, File(description="terrain model, GeoTIFF (optional)")] = None,
    footprints: Annotated[UploadFile | None, File(description="building footprints, GeoJSON")] = None,
    name: Annotated[str, Form(min_length=1, max_length=128)] = "city",
    crs_epsg: Annotated[int | None, Form(description="map CRS for footprints (EPSG code)")] = None,
) -> dict[str, Any]:
    from covpath.loaders import load_footprints_city, load_geotiff_city

    if (dsm is None) == (footprints is None):
        raise InvalidInput("give exactly one of 'dsm' (GeoTIFF) or 'footprints' (GeoJSON)", "dsm")
    if dtm is not None and dsm is None:
        raise InvalidInput("a DTM goes with a DSM", "dtm")
    lim = svc.settings
    sites_b = await _read(sites)
    sites_fmt = _sites_format(sites.filename, sites_b)
    if dsm is not None:
        dsm_b, dtm_b = await _read(dsm), await _read(dtm)
        city = await svc.in_thread(load_geotiff_city, dsm_b, sites=sites_b, dtm=dtm_b, name=name,
                                   sites_format=sites_fmt, max_pixels=lim.max_dsm_pixels,
                                   max_sites=lim.max_sites)
    else:
        fp_b = await _read(footprints)
        city = await svc.in_thread(load_footprints_city, fp_b, sites=sites_b, crs_epsg=crs_epsg, name=name,
                                   sites_format=sites_fmt, max_pixels=lim.max_dsm_pixels,
                                   max_sites=lim.max_sites)
    existed = await svc.in_thread(svc.store.has_city, city.city_id)
    response.headers["Location"] = f"/v1/cities/{city.city_id}"
    if existed:  # the same inputs: the stored city, as it is (its name is the first upload's)
        response.status_code = 200
        return city_document(city.city_id, await svc.city_meta(city.city_id))
    cid = await svc.in_thread(svc.store.put_city, city)
    svc.city_metas.put(cid, city.meta)
    return city_document(cid, city.meta)


def _sites_format(filename: str | None, data: bytes | None) -> str:
    name = (filename or "").lower()
    if name.endswith((".geojson", ".json")):
        return "geojson"
    if name.endswith((".csv", ".txt")):
        return "csv"
    return "geojson" if (data or b"").lstrip().startswith(b"{") else "csv"
