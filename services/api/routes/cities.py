"""``/v1/cities``: the built-in ``demo`` and uploaded cities (DSM GeoTIFF or footprints, plus sites)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, Form, Path, Response, UploadFile

from covpath.crs import lonlat_box
from covpath.errors import InvalidInput
from services.api.deps import ServicesDep
from services.api.schemas import PROBLEMS, CityRef
from services.api.views import city_document

router = APIRouter()


@router.get("", summary="List the cities (the built-in demo first) the key may see: the demo and its own")
async def list_cities(svc: ServicesDep) -> dict[str, Any]:
    demo = await svc.demo_city_id()
    ids = await svc.in_thread(svc.store.list_cities)
    out = []
    for cid in [demo, *(i for i in ids if i != demo)]:
        if not await svc.owns("city", cid):  # another tenant's
            continue
        meta = await svc.city_meta(cid)
        out.append({"id": cid, "name": await svc.city_name(cid, meta.name), "builtin": cid == demo,
                    "sites": len(meta.sites), "links": [{"rel": "self", "href": f"/v1/cities/{cid}"}]})
    return {"cities": out}


@router.get("/{city_id}", summary="A city's metadata ('demo' is an alias of the built-in city)",
            responses=PROBLEMS)
async def get_city(city_id: Annotated[CityRef, Path()], svc: ServicesDep) -> dict[str, Any]:
    demo = await svc.demo_city_id()
    cid = await svc.city_id(city_id)
    meta = await svc.city_meta(cid)
    return city_document(cid, meta, builtin=cid == demo, name=await svc.city_name(cid, meta.name))


async def _read(f: UploadFile | None) -> bytes | None:
    return None if f is None else await f.read()


@router.post(
    "",
    status_code=201,
    summary="Create a city from a DSM GeoTIFF (optional DTM), footprints or OpenStreetMap, plus sites",
    description=(
        "Multipart form. Give exactly one of `dsm` (GeoTIFF, any EPSG projected CRS in metres), "
        "`footprints` (GeoJSON polygons with `height` or `building:levels`; lon/lat unless the document "
        "names its CRS, converted to `crs_epsg`) or `osm` (an OpenStreetMap extract, .osm.pbf or .osm: its "
        "buildings, heights from tags, levels or a default per type, cut to `bbox`, in `crs_epsg` or the "
        "local UTM zone). `sites` is CSV (columns `id`, `x,y` or `lon,lat`, `height`, optional `height_ref`, "
        "`azimuths`, `downtilt`, `crs`, or their aliases; `sites_columns` maps others), GeoJSON points or "
        "an OpenCelliD export (`sites_radios`, `sites_operator`, `sites_merge_m`). Every problem of a "
        "sites file is listed in `errors`. The answer carries the city's content-addressed id and `notes` "
        "on what the import did: uploading the same inputs again gives the same id (200)."
    ),
    responses={**PROBLEMS, 200: {"description": "the city already existed"}},
)
async def create_city(
    svc: ServicesDep,
    response: Response,
    sites: Annotated[UploadFile, File(description="sites: CSV, GeoJSON or OpenCelliD CSV")],
    dsm: Annotated[UploadFile | None, File(description="surface model, GeoTIFF")] = None,
    dtm: Annotated[UploadFile | None, File(description="terrain model, GeoTIFF (optional)")] = None,
    footprints: Annotated[UploadFile | None, File(description="building footprints, GeoJSON")] = None,
    osm: Annotated[UploadFile | None, File(description="OpenStreetMap extract (.osm.pbf, .osm)")] = None,
    name: Annotated[str, Form(min_length=1, max_length=128)] = "city",
    crs_epsg: Annotated[int | None, Form(description="map CRS for footprints or osm (EPSG code)")] = None,
    bbox: Annotated[str | None, Form(description="osm: LON0,LAT0,LON1,LAT1 to cut", max_length=200)] = None,
    sites_format: Annotated[Literal["csv", "geojson", "opencellid"] | None, Form()] = None,
    sites_columns: Annotated[str | None, Form(description="CSV columns by field: id=name,height=ant_h",
                                              max_length=1000)] = None,
    sites_radios: Annotated[str | None, Form(description="OpenCelliD radios (LTE,NR)",
                                             max_length=100)] = None,
    sites_operator: Annotated[str | None, Form(description="OpenCelliD MCC-NET", max_length=20)] = None,
    sites_merge_m: Annotated[float | None, Form(description="OpenCelliD merge distance, m (50)")] = None,
) -> dict[str, Any]:
    from covpath.loaders import load_footprints_city, load_geotiff_city, load_osm_city, sites_options

    if sum(f is not None for f in (dsm, footprints, osm)) != 1:
        raise InvalidInput("give exactly one of 'dsm' (GeoTIFF), 'footprints' (GeoJSON) or 'osm'", "dsm")
    if dtm is not None and dsm is None and osm is None:
        raise InvalidInput("a DTM goes with a DSM or an OSM extract", "dtm")
    if bbox is not None and osm is None:
        raise InvalidInput("applies to an OSM extract only", "bbox")
    lim = svc.settings
    sites_b = await _read(sites)
    opts = sites_options(sites_format or _sites_format(sites.filename), sites_columns, sites_radios,
                         sites_operator, sites_merge_m)
    common = {"sites": sites_b, "name": name, "sites_options": opts, "max_pixels": lim.max_dsm_pixels,
              "max_sites": lim.max_sites}
    async with svc.imports:  # one import at a time in this process (memory; deps.Services.imports)
        if dsm is not None:
            dsm_b, dtm_b = await _read(dsm), await _read(dtm)
            city = await svc.in_thread(load_geotiff_city, dsm_b, dtm=dtm_b, **common)
        elif osm is not None:
            box = lonlat_box(bbox, "bbox") if bbox and bbox.strip() else None
            city = await svc.in_thread(load_osm_city, await _read(osm), bbox=box, crs_epsg=crs_epsg,
                                       dtm=await _read(dtm),
                                       max_decompressed_bytes=lim.max_decompressed_bytes, **common)
        else:
            fp_b = await _read(footprints)
            city = await svc.in_thread(load_footprints_city, fp_b, crs_epsg=crs_epsg, **common)
    existed = await svc.in_thread(svc.store.has_city, city.city_id)
    response.headers["Location"] = f"/v1/cities/{city.city_id}"
    await svc.own("city", city.city_id)  # the same inputs uploaded by two keys: both own the city
    await svc.name_city(city.city_id, name)  # ... and each keeps its own name for it
    if existed:  # the same inputs: the stored city (under this key's name, with tenants)
        response.status_code = 200
        meta = await svc.city_meta(city.city_id)
        return city_document(city.city_id, meta, name=await svc.city_name(city.city_id, meta.name))
    cid = await svc.in_thread(svc.store.put_city, city)
    svc.city_metas.put(cid, city.meta)
    return city_document(cid, city.meta)


def _sites_format(filename: str | None) -> str | None:
    name = (filename or "").lower()
    if name.endswith((".geojson", ".json")):
        return "geojson"
    return None  # from the content: GeoJSON, OpenCelliD or CSV
