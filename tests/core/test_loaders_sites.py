"""Tests of covpath.loaders.sites: base-station sites from CSV and GeoJSON (docs/design.md 2.1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from loaders_support import EPSG, assert_invalid, fc
from pyproj import Transformer

from covpath.errors import InvalidInput
from covpath.loaders import load_sites

SITES_XY = [
    ("A1", 150_123.25, 169_876.5, 30.0),
    ("B-2", 150_900.0, 169_100.75, 25.5),
    ("c.3", 150_500.0, 169_500.0, 40),
]


def test_sites_csv_map_and_lonlat_agree(tmp_path: Path) -> None:
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    xy_csv = "id,x,y,height\n" + "".join(f"{i},{x},{y},{h}\n" for i, x, y, h in SITES_XY)
    ll_rows = []
    for i, x, y, h in SITES_XY:
        lon, lat = to_ll.transform(x, y)
        ll_rows.append(f"{i},{lon:.10f},{lat:.10f},{h}\n")
    ll_path = tmp_path / "sites.csv"
    ll_path.write_text("ID, Lon, Lat, Height\n" + "".join(ll_rows))
    a = load_sites(xy_csv, crs_epsg=EPSG)
    b = load_sites(ll_path, crs_epsg=EPSG)
    assert [s.id for s in a] == [s.id for s in b] == ["A1", "B-2", "c.3"]
    for sa, sb, (_, x, y, h) in zip(a, b, SITES_XY, strict=True):
        assert (sa.x, sa.y, sa.height_agl) == (x, y, h)
        assert abs(sb.x - x) < 0.01 and abs(sb.y - y) < 0.01
        assert sb.height_agl == h
        assert [sec.azimuth_deg for sec in sa.sectors] == [0.0, 120.0, 240.0]
    # a local grid without CRS works for x,y but not for lon/lat
    assert load_sites(xy_csv.encode())[0].x == 150_123.25
    with pytest.raises(InvalidInput) as ei:
        load_sites(ll_path)
    assert_invalid(ei, "crs_epsg")


def test_sites_sectors_and_roof_heights() -> None:
    dsm = np.full((40, 40), 100.0, np.float32)
    dsm[:20, :20] = 124.0  # a 24 m building in the north-west quarter
    ground = np.full_like(dsm, 100.0)
    transform = (1.0, 0.0, 1000.0, 0.0, -1.0, 2000.0)
    text = (
        "id,x,y,height,height_ref,azimuths,downtilt\n"
        "r,1005.5,1994.5,6,roof,30;150;270,8\n"  # on the roof
        "g,1030.5,1970.5,6,roof,,\n"  # roof on bare ground = agl
        "h,1030.5,1970.5,25,,-90;360,4;6\n"
    )
    r, g, h = load_sites(text, dsm=dsm, ground=ground, transform=transform)
    assert r.height_agl == pytest.approx(30.0)
    assert [(s.azimuth_deg, s.downtilt_deg) for s in r.sectors] == [(30, 8), (150, 8), (270, 8)]
    assert g.height_agl == pytest.approx(6.0)
    assert len(g.sectors) == 3
    assert [(s.azimuth_deg, s.downtilt_deg) for s in h.sectors] == [(270, 4), (0, 6)]
    with pytest.raises(InvalidInput) as ei:
        load_sites(text)  # roof without rasters
    assert_invalid(ei, "sites[0].height_ref")
    with pytest.raises(InvalidInput) as ei:
        load_sites(
            "id,x,y,height,height_ref\nr,5000,5000,6,roof\n", dsm=dsm, ground=ground, transform=transform
        )
    assert_invalid(ei, "sites[0]")


def test_sites_geojson_lonlat_and_map() -> None:
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)

    def point(coords, **props):
        return {"type": "Feature", "properties": props, "geometry": {"type": "Point", "coordinates": coords}}

    ll = fc(*(point(list(to_ll.transform(x, y)), id=i, height=h) for i, x, y, h in SITES_XY))
    ll["features"][0]["properties"].update(
        azimuths=[10, 130], downtilt=5, bands={"n78": {"tx_power_dbm": 43}}
    )
    sites = load_sites(json.dumps(ll).encode(), crs_epsg=EPSG)
    for s, (i, x, y, _h) in zip(sites, SITES_XY, strict=True):
        assert s.id == i
        assert abs(s.x - x) < 0.01 and abs(s.y - y) < 0.01
    assert [sec.azimuth_deg for sec in sites[0].sectors] == [10.0, 130.0]
    assert sites[0].bands["n78"].tx_power_dbm == 43
    crs = {"type": "name", "properties": {"name": f"EPSG:{EPSG}"}}
    in_map = fc(*(point([x, y], id=i, height=h) for i, x, y, h in SITES_XY), crs=crs)
    assert [(s.x, s.y) for s in load_sites(json.dumps(in_map), crs_epsg=EPSG)] == [
        (x, y) for _, x, y, _ in SITES_XY
    ]
    plain = fc(point([5.0, 7.0], id="local", height=20))
    assert load_sites(json.dumps(plain), coords="map")[0].x == 5.0
    with pytest.raises(InvalidInput) as ei:
        load_sites(json.dumps(plain))  # lon/lat by default, no CRS to convert to
    assert_invalid(ei, "crs_epsg")
    with pytest.raises(InvalidInput) as ei:
        load_sites(json.dumps(in_map), crs_epsg=EPSG, coords="lonlat")
    assert_invalid(ei, "coords")


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("id,x,height\na,1,20\n", "sites"),  # missing y
        ("id,x,y\na,1,2\n", "sites"),  # missing height
        ("id,x,y,height,colour\na,1,2,20,red\n", "sites"),  # unknown column
        ("id,x,y,lon,lat,height\na,1,2,3,4,20\n", "sites"),  # both positions
        ("id,x,y,height\n", "sites"),  # no sites
        ("", "sites"),
        ("id,x,y,height\na,1,2,20\nb,1,zz,20\n", "sites[1].y"),
        ("id,x,y,height\na,1,2,20\nb,1,2,nan\n", "sites[1].height"),
        ("id,x,y,height\na,1,2,20\nb,1,2,600\n", "sites[1].height"),  # above Site's 500 m
        ("id,x,y,height\na,1,2,20\nb,1,2,20\na,3,4,20\n", "sites[2].id"),
        ("id,x,y,height\nbad id!,1,2,20\n", "sites[0].id"),
        ("id,x,y,height\n,1,2,20\n", "sites[0].id"),
        ("id,x,y,height\na,1,2\n", "sites[0]"),
        ("id,x,y,height,height_ref\na,1,2,20,amsl\n", "sites[0].height_ref"),
        ("id,x,y,height,azimuths,downtilt\na,1,2,20,0;120,1;2;3\n", "sites[0].downtilt"),
        ("id,x,y,height,downtilt\na,1,2,20,95\n", "sites[0].downtilt"),
        ("id,x,y,height,azimuths\na,1,2,20,north\n", "sites[0].azimuths"),
        ("id,lon,lat,height\na,200,2,20\n", "sites[0].lon"),
        ('{"type": "FeatureCollection", "features": [}', "sites"),
        ('{"type": "FeatureCollection", "features": []}', "sites.features"),
        (
            '{"type": "FeatureCollection", "features": [{"type": "Feature",'
            ' "properties": {"id": "a", "height": 3},'
            ' "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}]}',
            "sites[0].geometry",
        ),
        (
            '{"type": "FeatureCollection", "features": [{"type": "Feature",'
            ' "properties": {"id": "a", "height": 3, "colour": 1},'
            ' "geometry": {"type": "Point", "coordinates": [4, 50]}}]}',
            "sites[0].properties",
        ),
    ],
)
def test_bad_sites(text: str, field: str) -> None:
    with pytest.raises(InvalidInput) as ei:
        load_sites(text.encode(), crs_epsg=EPSG)
    assert_invalid(ei, field)


def test_sites_file_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidInput) as ei:
        load_sites(tmp_path / "nope.csv")
    assert_invalid(ei, "sites")
    with pytest.raises(InvalidInput) as ei:
        load_sites(b"\xff\xfe\x00garbage")
    assert_invalid(ei, "sites")
    with pytest.raises(InvalidInput) as ei:
        load_sites("id,x,y,height\na,1,2,20\n", crs_epsg=999_999)
    assert_invalid(ei, "crs_epsg")
    with pytest.raises(InvalidInput) as ei:
        load_sites("id,x,y,height\na,1,2,20\n", fmt="xml")  # type: ignore[arg-type]
    assert_invalid(ei, "fmt")


def test_sites_over_the_limit_are_refused() -> None:
    from covpath.errors import InputTooLarge

    text = "id,x,y,height\n" + "".join(f"s{k},{104100 + k},196400,25\n" for k in range(6))
    assert len(load_sites(text, max_sites=6)) == 6
    with pytest.raises(InputTooLarge) as e:
        load_sites(text, max_sites=5)
    assert e.value.field == "sites" and "6 sites" in e.value.reason
