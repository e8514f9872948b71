"""Tests of covpath.loaders.sites: base-station sites from CSV and GeoJSON (docs/design.md 2.1), OpenCelliD
exports, and the sites limit counted as a file is read."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from loaders_support import EPSG, assert_invalid, fc
from pyproj import Transformer

from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders import SitesOptions, load_sites
from covpath.loaders.opencellid import _clusters
from covpath.loaders.sites import check_sites_count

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


def test_sites_columns_by_alias_and_by_mapping() -> None:
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(150_123.25, 169_876.5)
    text = ("Site ID,Longitude,LAT,antenna_height_agl,Azimuth,operator\n"
            f"A1,{lon:.10f},{lat:.10f},30,0;180,Elisa\n")
    sites = load_sites(text, crs_epsg=EPSG)
    assert sites[0].id == "A1" and abs(sites[0].x - 150_123.25) < 0.01 and sites[0].height_agl == 30
    assert [s.azimuth_deg for s in sites[0].sectors] == [0.0, 180.0]
    assert any("ignored column(s) ['operator']" in n for n in sites.notes), sites.notes
    # a CSV whose names are not aliases, mapped explicitly
    text = "tower,east,nrth,ant_h\nT1,150500,169500,42\n"
    with pytest.raises(InvalidInput) as ei:
        load_sites(text, crs_epsg=EPSG)
    reasons = [r for _, r in ei.value.problems]  # "east" and "ant_h" are aliases of x and height
    assert len(reasons) == 2 and "missing column 'id'" in reasons[0] and "missing column 'y'" in reasons[1]
    opts = SitesOptions(columns={"id": "tower", "x": "east", "y": "nrth", "height": "ant_h"})
    (site_,) = load_sites(text, crs_epsg=EPSG, options=opts)
    assert (site_.id, site_.x, site_.y, site_.height_agl) == ("T1", 150500, 169500, 42)
    with pytest.raises(InvalidInput) as ei:
        load_sites(text, crs_epsg=EPSG, options=SitesOptions(columns={"heigth": "ant_h", "x": "nope"}))
    assert ei.value.field == "sites_columns" and len(ei.value.problems) >= 2
    # two columns that both give one field
    with pytest.raises(InvalidInput) as ei:
        load_sites("id,lon,longitude,lat,height\na,4,4,50,20\n", crs_epsg=EPSG)
    assert "choose one" in ei.value.reason


def test_sites_crs_column() -> None:
    # x,y in UTM 31N, the map in Belgian Lambert 72: converted; EPSG:4326 means lon/lat
    to_utm = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:32631", always_xy=True)
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    ux, uy = to_utm.transform(150_500.0, 169_500.0)
    lon, lat = to_ll.transform(150_500.0, 169_500.0)
    for text in (f"id,x,y,height,crs\na,{ux:.4f},{uy:.4f},20,EPSG:32631\n",
                 f"id,x,y,height,crs\na,{lon:.10f},{lat:.10f},20,EPSG:4326\n"):
        (s,) = load_sites(text, crs_epsg=EPSG)
        assert abs(s.x - 150_500) < 0.01 and abs(s.y - 169_500) < 0.01, text
    with pytest.raises(InvalidInput) as ei:
        load_sites(f"id,x,y,height,crs\na,1,2,20,EPSG:32631\nb,1,2,20,EPSG:{EPSG}\n", crs_epsg=EPSG)
    assert ei.value.field == "sites.crs"


def test_every_problem_of_a_sites_file_is_reported_at_once() -> None:
    text = ("id,x,y,height,height_ref,downtilt\n"
            "a,150100,169900,25,agl,10\n"
            "b,150200,zz,30,agl,10\n"        # bad y
            "c,150300,169700,nan,roofs,95\n"  # bad height, reference and tilt
            "a,150400,169600,25,agl,10\n"    # duplicate id
            ",150500,169500,600,agl,10\n"    # no id, too high
            "f,150600,169400\n")             # short row
    with pytest.raises(InvalidInput) as ei:
        load_sites(text, crs_epsg=EPSG)
    got = [(f, r) for f, r in ei.value.problems]
    assert got[0][0] == "sites[5]" and "line 7" in got[0][1]  # the row problems come first
    with pytest.raises(InvalidInput) as ei:
        load_sites(text.rsplit("f,", 1)[0], crs_epsg=EPSG)
    fields = [f for f, _ in ei.value.problems]
    assert fields == ["sites[1].y", "sites[2].height", "sites[2].height_ref", "sites[2].downtilt",
                      "sites[3].id", "sites[4].id"], ei.value.problems
    assert all("line " in r for _, r in ei.value.problems)
    assert "line 3" in ei.value.problems[0][1] and "5 more problem" in ei.value.reason


def _ocid_city() -> tuple[np.ndarray, np.ndarray, tuple]:
    """A 600 m x 600 m city in EPSG:31370 with a 20 m building in its north-west quarter."""
    dsm = np.full((600, 600), 50.0, np.float32)
    dsm[100:200, 100:200] = 70.0
    return dsm, np.full_like(dsm, 50.0), (1.0, 0.0, 150_000.0, 0.0, -1.0, 170_000.0)


def test_opencellid_export_is_filtered_merged_and_given_heights() -> None:
    dsm, ground, t = _ocid_city()
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)

    def row(radio: str, net: int, cell: int, x: float, y: float, samples: int) -> str:
        lon, lat = to_ll.transform(x, y)
        return (f"{radio},206,{net},1001,{cell},0,{lon:.6f},{lat:.6f},500,{samples},1,"
                "1600000000,1700000000,0\n")

    header = "radio,mcc,net,area,cell,unit,lon,lat,range,samples,changeable,created,updated,averageSignal\n"
    rows = [
        row("LTE", 1, 11, 150_150, 169_850, 10),  # three cells of one mast on the roof, 20-35 m apart
        row("LTE", 1, 12, 150_170, 169_850, 30),
        row("NR", 1, 13, 150_160, 169_880, 10),
        row("LTE", 1, 21, 150_450, 169_450, 5),   # a mast on bare ground
        row("GSM", 1, 31, 150_300, 169_300, 5),   # another radio
        row("LTE", 10, 41, 150_300, 169_300, 5),  # another operator
        row("LTE", 1, 51, 160_000, 160_000, 5),   # off the map
    ]
    text = header + "".join(rows)
    with pytest.raises(InvalidInput) as ei:  # two operators: which one?
        load_sites(text, crs_epsg=EPSG, dsm=dsm, ground=ground, transform=t)
    assert ei.value.field == "sites_operator" and "206-1 (5 cells)" in ei.value.reason
    opts = SitesOptions(operator=(206, 1))
    for body in (text, "".join(rows)):  # with and without the header
        sites = load_sites(body, crs_epsg=EPSG, dsm=dsm, ground=ground, transform=t, options=opts)
        assert [s.id for s in sites] == ["206-1-1001-12", "206-1-1001-21"]
        roof, mast = sites
        # sample-weighted mean position: (10*150150 + 30*150170 + 10*150160) / 50
        assert abs(roof.x - 150_164.0) < 0.05 and abs(roof.y - 169_856.0) < 0.05
        assert roof.height_agl == pytest.approx(23.0) and mast.height_agl == pytest.approx(25.0)
        text_notes = " ".join(sites.notes)
        assert "7 cells read" in text_notes and "1 cells outside the DSM dropped" in text_notes
        assert "4 cells -> 2 sites (1 merged" in text_notes
    # a mistake in a row is reported with its line
    with pytest.raises(InvalidInput) as ei:
        load_sites(header + rows[0].replace(",206,", ",x,"), crs_epsg=EPSG, dsm=dsm, ground=ground,
                   transform=t, options=opts)
    assert ei.value.field == "sites[0]" and "line 2" in ei.value.reason


def _traced_peak(fn) -> tuple[object, int]:  # noqa: ANN001
    """What ``fn()`` returns (or the InvalidInput it raises) and the peak of memory traced meanwhile."""
    tracemalloc.start()
    try:
        try:
            out = fn()
        except InvalidInput as exc:
            out = exc
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_sites_past_the_limit_are_refused_as_they_are_read() -> None:
    """100 000 CSV rows or 20 000 GeoJSON features with a limit of 2000: refused at the first site past
    it (a bad row after it is never read), holding little more than the decoded text."""
    rows = "".join(f"s{k},{150_000 + k % 500},{169_500 + k % 400},25\n" for k in range(100_000))
    csv_bytes = ("id,x,y,height\n" + rows + "bad,row\n").encode()
    point = '{"type": "Feature", "properties": {"id": "s%d", "height": 25}, ' \
            '"geometry": {"type": "Point", "coordinates": [4.4, 50.8]}}'
    geojson = ('{"type": "FeatureCollection", "features": [' + ", ".join(point % k for k in range(20_000))
               + "]}").encode()
    for data, reason in ((csv_bytes, "at least 2001 sites (line 2002)"),
                         (geojson, "more than 2000 features")):
        exc, peak = _traced_peak(lambda data=data: load_sites(data, crs_epsg=EPSG, max_sites=2000))
        assert isinstance(exc, InputTooLarge) and exc.field == "sites" and reason in exc.reason, exc
        assert peak < len(data) + 8 * 2**20, (peak, len(data))
        with pytest.raises(InputTooLarge):
            check_sites_count(data, 2000)
    for other in (b"id,x,y,height\na,1,2\n", b"\xff\xfe junk", b'{"type": "Feature"'):
        check_sites_count(other, 10)  # other problems are left to load_sites


def test_city_loaders_count_the_sites_before_their_rasters(tmp_path: Path, monkeypatch) -> None:
    from covpath.loaders import geotiff, load_footprints_city, load_geotiff_city, load_osm_city

    def never(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise AssertionError("the rasters were read before the sites were counted")

    monkeypatch.setattr(geotiff, "_read_geotiff", never)
    too_many = "id,x,y,height\n" + "".join(f"s{k},150100,169900,25\n" for k in range(6))
    square = {"type": "Feature", "properties": {"height": 10},
              "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [9, 0], [9, 9], [0, 9], [0, 0]]]}}
    for call in (lambda: load_geotiff_city(b"junk", sites=too_many.encode(), max_sites=5),
                 lambda: load_osm_city(b"junk", sites=too_many.encode(), max_sites=5),
                 lambda: load_footprints_city(fc(square), sites=too_many, coords="map", max_sites=5)):
        with pytest.raises(InputTooLarge) as ei:
            call()
        assert_invalid(ei, "sites")


def test_opencellid_merge_does_not_list_every_pair() -> None:
    """5000 cells of one network within a 60 m square (some 10^7 pairs within merge_m) merge into
    one site without the list of pairs; on sparse cells the grid method agrees with the list."""
    dsm, ground, t = _ocid_city()
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 60, (5_000, 2)) + (150_300, 169_500)
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(xy[:, 0], xy[:, 1])
    text = "".join(f"LTE,206,1,1001,{k},0,{a:.7f},{b:.7f},500,1,1,0,0,0\n"
                   for k, (a, b) in enumerate(zip(lon, lat, strict=True)))
    sites, peak = _traced_peak(lambda: load_sites(text, crs_epsg=EPSG, dsm=dsm, ground=ground, transform=t))
    assert [s.id for s in sites] == ["206-1-1001-0"] and peak < len(text) + 32 * 2**20, peak
    for n, span in ((2000, 5000.0), (3000, 1500.0)):
        x, y = rng.uniform(0, span, (2, n))
        x[:50], y[:50] = x[50:100], y[50:100]  # duplicates
        listed = _clusters(x, y, 50.0)
        assert np.array_equal(listed, _clusters(x, y, 50.0, max_pairs=-1))
        assert listed[0] == 0 and np.all(np.diff(np.maximum.accumulate(listed)) <= 1)  # in order of first
