"""The national CRS matrix of covpath.loaders.geotiff: GeoTIFFs written by rasterio in 12 national
projected CRSs (and compound and US-feet variants) import, build, plan, and give lon/lat back.

rasterio identifies the CRS (its PROJ database may be newer than pyproj's, whose identification of
EPSG:3067 and 3879 failed); pyproj converts lon/lat. The test checks both sides agree on the positions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.warp
from pyproj import CRS
from rasterio.transform import Affine

from covpath.bands import DEFAULT_BANDS
from covpath.crs import from_lonlat, to_lonlat
from covpath.errors import InvalidInput
from covpath.formats import render
from covpath.loaders import load_geotiff_city
from covpath.planning import plan
from covpath.request import PlanRequest
from covpath.store import Store
from covpath.volume import MapSpec

NATIONAL = [3067, 3879, 2056, 27700, 25832, 31370, 32635, 28992, 2154, 3035, 26918, 5514]
"""Finland (TM35FIN, GK25), Switzerland (LV95), Great Britain (BNG), ETRS89 / UTM 32N, Belgium (Lambert
72), WGS 84 / UTM 35N, the Netherlands (RD New), France (Lambert 93), Europe (LAEA), NAD83 / UTM 18N,
Czechia (S-JTSK Krovak East North)."""

SIZE = 140  # m, the test city's edge


def _centre(epsg: int) -> tuple[float, float]:
    """A lon/lat well inside the CRS's area of use."""
    a = CRS.from_epsg(epsg).area_of_use
    return (a.west + a.east) / 2, (a.south + a.north) / 2


def _write_city(path: Path, crs: str, epsg: int) -> tuple[float, float]:
    """A 140 m city around the CRS's centre: ground at 40 m, two buildings; returns its top-left."""
    lon, lat = _centre(epsg)
    x, y = from_lonlat(epsg, lon, lat)
    x0, y0 = math.floor(float(x)), math.floor(float(y))
    dsm = np.full((SIZE, SIZE), 40.0, np.float32)
    dsm[30:50, 60:90] = 62.0
    dsm[90:110, 20:45] = 55.0
    with rasterio.open(path, "w", driver="GTiff", width=SIZE, height=SIZE, count=1, dtype="float32",
                       crs=crs, transform=Affine(1, 0, x0, 0, -1, y0)) as dst:
        dst.write(dsm, 1)
    return x0, y0


@pytest.mark.parametrize("crs", [f"EPSG:{c}" for c in NATIONAL] + ["EPSG:3067+5717", "EPSG:2056+5728"])
def test_national_crs_round_trip(tmp_path: Path, crs: str) -> None:
    epsg = int(crs.split("+")[0].split(":")[1])
    x0, y0 = _write_city(tmp_path / "dsm.tif", crs, epsg)
    # the two PROJ databases agree on the projection itself (to 1 mm)
    rx, ry = rasterio.warp.transform("EPSG:4326", f"EPSG:{epsg}", [_centre(epsg)[0]], [_centre(epsg)[1]])
    px, py = from_lonlat(epsg, *_centre(epsg))
    assert abs(rx[0] - float(px)) < 1e-3 and abs(ry[0] - float(py)) < 1e-3
    lon1, lat1 = to_lonlat(epsg, np.array([x0 + 70.5, x0 + 10.5]), np.array([y0 - 70.5, y0 - 130.5]))
    sites = "id,lon,lat,height\n" + "".join(
        f"s{k},{lo:.9f},{la:.9f},30\n" for k, (lo, la) in enumerate(zip(lon1, lat1, strict=True)))
    city = load_geotiff_city(tmp_path / "dsm.tif", sites=sites, name="crs")
    assert city.meta.crs_epsg == epsg
    assert city.meta.vertical_crs == ("EPSG:" + crs.split("+")[1] if "+" in crs else None)
    assert abs(city.meta.sites[0].x - (x0 + 70.5)) < 0.01 and abs(city.meta.sites[0].y - (y0 - 70.5)) < 0.01

    store = Store(str(tmp_path / "store"))
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=city.meta.area, top_agl=40)
    cmap = store.open_map(store.build_map(city, spec))
    # a start and a goal given in lon/lat, 0.5 m off the voxel centres, come back in lon/lat
    start, goal = (x0 + 10.0, y0 - 20.0), (x0 + 120.0, y0 - 125.0)
    (slon, glon), (slat, glat) = to_lonlat(epsg, np.array([start[0], goal[0]]), np.array([start[1], goal[1]]))
    req = PlanRequest(band="nr3500", planner="straight", start={"lon": slon, "lat": slat, "agl": 20},
                      goal={"lon": glon, "lat": glat, "agl": 20})
    doc = json.loads(render(plan(cmap, req), "geojson"))
    coords = doc["geometry"]["coordinates"]
    for (lon, lat, *_), want in ((coords[0], start), (coords[-1], goal)):
        x, y = from_lonlat(epsg, lon, lat)
        assert math.hypot(float(x) - want[0], float(y) - want[1]) < 0.5, (crs, x, y, want)


@pytest.mark.parametrize("crs", ["EPSG:2263", "EPSG:6539", "EPSG:32631+6360"])
def test_feet_are_refused_with_how_to_convert(tmp_path: Path, crs: str) -> None:
    epsg = int(crs.split("+")[0].split(":")[1])
    lon, lat = (-73.9, 40.75) if epsg != 32631 else (3.0, 45.0)
    x, y = from_lonlat(epsg, lon, lat)
    path = tmp_path / "dsm.tif"
    with rasterio.open(path, "w", driver="GTiff", width=50, height=50, count=1, dtype="float32", crs=crs,
                       transform=Affine(3, 0, float(x), 0, -3, float(y))) as dst:
        dst.write(np.full((50, 50), 30.0, np.float32), 1)
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(path, sites="id,x,y,height\na,0,0,20\n")
    assert ei.value.field == "dsm"
    if epsg == 32631:  # metric horizontal, vertical in feet
        assert "vertical CRS" in ei.value.reason
    else:
        assert "gdalwarp -t_srs EPSG:32618" in ei.value.reason, ei.value.reason  # New York: UTM 18N
        assert "0.3048006" in ei.value.reason
