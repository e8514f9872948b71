"""Tests of covpath.loaders: GeoTIFF, footprints and sites inputs, ground estimation (DESIGN 2.1)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from rasterio.transform import Affine

from covpath.city import MAX_HOLE_SHARE, Area, City, Site
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders import (
    estimate_ground,
    ground_method,
    load_footprints_city,
    load_geotiff_city,
    load_sites,
)

EPSG = 31370  # Belgian Lambert 72, metres
X0, Y0 = 150_000.0, 170_000.0  # top-left corner of the test rasters


def write_tif(
    path: Path,
    arr: np.ndarray,
    *,
    transform: Affine | None = None,
    crs: str | None = f"EPSG:{EPSG}",
    nodata: float | None = None,
) -> Path:
    arr = np.asarray(arr)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=arr.shape[0],
        width=arr.shape[1],
        count=1,
        dtype=arr.dtype,
        crs=crs,
        transform=transform if transform is not None else Affine(1, 0, X0, 0, -1, Y0),
        nodata=nodata,
    ) as dst:
        dst.write(arr, 1)
    return path


def site(x: float = X0 + 20.5, y: float = Y0 - 20.5, sid: str = "s1") -> Site:
    return Site(id=sid, x=x, y=y, height_agl=25.0)


def surface(rows: int = 60, cols: int = 80, seed: int = 0) -> np.ndarray:
    """A small DSM: flat ground at 100 m with a few boxes."""
    rng = np.random.default_rng(seed)
    dsm = np.full((rows, cols), 100.0, dtype=np.float32)
    for _ in range(4):
        r, c = rng.integers(0, rows - 10), rng.integers(0, cols - 10)
        dsm[r : r + 8, c : c + 8] = 100.0 + rng.uniform(10, 30)
    return dsm


def assert_invalid(exc_info: pytest.ExceptionInfo, field: str) -> None:
    assert exc_info.value.field == field, (exc_info.value.field, exc_info.value.reason)
    assert exc_info.value.reason


# ---------------------------------------------------------------------------------------------------
# GeoTIFF
# ---------------------------------------------------------------------------------------------------
def test_geotiff_round_trip(tmp_path: Path) -> None:
    dsm = surface()
    path = write_tif(tmp_path / "dsm.tif", dsm)
    city = load_geotiff_city(path, sites=[site()], name="roundtrip")
    assert isinstance(city, City)
    assert city.meta.crs_epsg == EPSG
    assert city.meta.transform == (1.0, 0.0, X0, 0.0, -1.0, Y0)
    assert city.meta.shape == dsm.shape
    np.testing.assert_array_equal(city.dsm, dsm)
    assert (city.ground <= city.dsm).all()
    np.testing.assert_allclose(city.ground, 100.0, atol=1e-4)  # flat terrain recovered exactly
    assert city.meta.ground_source == ground_method(151) == "estimated:opening-151m"
    assert city.meta.area == Area(row0=0, row1=60, col0=0, col1=80)  # too small for the margin
    # bytes and str paths give the same city
    assert load_geotiff_city(path.read_bytes(), sites=[site()]).city_id == city.city_id
    assert load_geotiff_city(str(path), sites=[site()]).city_id == city.city_id


def test_geotiff_with_dtm_and_utm(tmp_path: Path) -> None:
    t = Affine(1, 0, 500_000, 0, -1, 5_600_000)
    dsm = surface() + 5
    dtm = np.full(dsm.shape, 104.0, np.float32)
    dtm[0, 0] = 200.0  # above the DSM there: clipped
    p_dsm = write_tif(tmp_path / "dsm.tif", dsm, transform=t, crs="EPSG:32631")
    p_dtm = write_tif(tmp_path / "dtm.tif", dtm, transform=t, crs="EPSG:32631")
    city = load_geotiff_city(p_dsm, dtm=p_dtm, sites=[Site(id="a", x=500_010, y=5_599_990, height_agl=30)])
    assert city.meta.crs_epsg == 32631
    assert city.meta.ground_source == "dtm"
    assert city.ground[0, 0] == city.dsm[0, 0]
    np.testing.assert_array_equal(city.ground.ravel()[1:], 104.0)


def test_dtm_coarser_is_resampled_to_the_dsm_grid(tmp_path: Path) -> None:
    dsm = np.full((40, 40), 120.0, np.float32)
    # a 2 m DTM of a plane z = 100 + 0.1 x, over a larger extent than the DSM
    cols = np.arange(30)
    x = X0 - 10 + 2 * (cols + 0.5)
    dtm = np.tile(100.0 + 0.1 * (x - X0), (30, 1)).astype(np.float32)
    p_dsm = write_tif(tmp_path / "dsm.tif", dsm)
    p_dtm = write_tif(tmp_path / "dtm.tif", dtm, transform=Affine(2, 0, X0 - 10, 0, -2, Y0 + 10))
    city = load_geotiff_city(p_dsm, dtm=p_dtm, sites=[site()])
    want = 100.0 + 0.1 * (np.arange(40) + 0.5)
    np.testing.assert_allclose(city.ground[5], want, atol=1e-3)


def test_half_metre_dsm_is_reduced_with_max(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    fine = (100 + 20 * rng.random((60, 90))).astype(np.float32)
    path = write_tif(tmp_path / "fine.tif", fine, transform=Affine(0.5, 0, X0, 0, -0.5, Y0))
    city = load_geotiff_city(path, sites=[site(X0 + 10, Y0 - 10)])
    assert city.meta.shape == (30, 45)
    assert city.meta.transform == (1.0, 0.0, X0, 0.0, -1.0, Y0)
    np.testing.assert_array_equal(city.dsm, fine.reshape(30, 2, 45, 2).max(axis=(1, 3)))


def test_odd_half_metre_extent_is_truncated_to_whole_metres(tmp_path: Path) -> None:
    fine = np.full((21, 31), 50.0, np.float32)  # 10.5 m x 15.5 m
    path = write_tif(tmp_path / "fine.tif", fine, transform=Affine(0.5, 0, X0, 0, -0.5, Y0))
    city = load_geotiff_city(path, sites=[site(X0 + 5, Y0 - 5)])
    assert city.meta.shape == (10, 15)
    np.testing.assert_array_equal(city.dsm, 50.0)


def test_two_metre_dsm_is_interpolated_bilinearly(tmp_path: Path) -> None:
    rows, cols = 25, 30
    r, c = np.mgrid[0:rows, 0:cols]
    x, y = X0 + 2 * (c + 0.5), Y0 - 2 * (r + 0.5)
    coarse = (100 + 0.1 * (x - X0) + 0.05 * (Y0 - y)).astype(np.float32)
    path = write_tif(tmp_path / "coarse.tif", coarse, transform=Affine(2, 0, X0, 0, -2, Y0))
    city = load_geotiff_city(path, sites=[site()])
    assert city.meta.shape == (50, 60)
    assert city.meta.transform == (1.0, 0.0, X0, 0.0, -1.0, Y0)
    r1, c1 = np.mgrid[0:50, 0:60]
    want = 100 + 0.1 * (c1 + 0.5) + 0.05 * (r1 + 0.5)
    inner = (slice(1, -1), slice(1, -1))  # the outer half pixel is extended, not extrapolated
    np.testing.assert_allclose(city.dsm[inner], want[inner], atol=1e-3)
    assert np.abs(city.dsm - want).max() < 0.08  # half a metre of slope (0.1 + 0.05) at the corners


def test_south_up_raster_is_flipped(tmp_path: Path) -> None:
    dsm = surface()
    t = Affine(1, 0, X0, 0, 1, Y0 - dsm.shape[0])  # row 0 is the southern edge
    path = write_tif(tmp_path / "south.tif", dsm[::-1].copy(), transform=t)
    city = load_geotiff_city(path, sites=[site()])
    assert city.meta.transform == (1.0, 0.0, X0, 0.0, -1.0, Y0)
    np.testing.assert_array_equal(city.dsm, dsm)


def test_small_holes_are_filled_from_the_nearest_pixel(tmp_path: Path) -> None:
    dsm = np.full((100, 100), 100.0, np.float32)
    dsm[:, 50:] = 130.0
    holes = dsm.copy()
    holes[10, 10] = np.nan  # NaN hole
    holes[60:63, 80:83] = -9999.0  # nodata hole
    assert (np.isnan(holes).sum() + (holes == -9999).sum()) / holes.size <= MAX_HOLE_SHARE
    path = write_tif(tmp_path / "holes.tif", holes, nodata=-9999.0)
    city = load_geotiff_city(path, sites=[site()])
    np.testing.assert_array_equal(city.dsm, dsm)


def test_too_many_holes_are_rejected(tmp_path: Path) -> None:
    dsm = np.full((100, 100), 100.0, np.float32)
    dsm[:11, :10] = np.nan  # 1.1 %
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(write_tif(tmp_path / "holes.tif", dsm), sites=[site()])
    assert_invalid(ei, "dsm")
    assert "1.10%" in ei.value.reason
    dtm = np.full((100, 100), 90.0, np.float32)
    dtm[:20] = -1.0
    p_dtm = write_tif(tmp_path / "dtm.tif", dtm, nodata=-1.0)
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(write_tif(tmp_path / "ok.tif", surface(100, 100)), dtm=p_dtm, sites=[site()])
    assert_invalid(ei, "dtm")


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda p: p.write_text("not a raster") and p, "GeoTIFF"),
        (lambda p: p.parent / "missing.tif", "no such file"),
        (lambda p: b"\x00\x01 not a tiff", "GeoTIFF"),
        (lambda p: b"", "empty"),
        (lambda p: write_tif(p, surface(), crs=None), "no CRS"),
        (
            lambda p: write_tif(p, surface(), crs="EPSG:4326", transform=Affine(1e-5, 0, 4, 0, -1e-5, 50)),
            "degrees",
        ),
        (lambda p: write_tif(p, surface(), crs="EPSG:2263"), "not metres"),  # US survey feet
        (lambda p: write_tif(p, surface(), transform=Affine(1, 0, X0, 0, -2, Y0)), "non-square"),
        (lambda p: write_tif(p, surface(), transform=Affine(1, 0.1, X0, 0.1, -1, Y0)), "rotated"),
        (
            lambda p: write_tif(p, surface(), crs="+proj=tmerc +lat_0=0 +lon_0=3.3 +k=1 +x_0=1e5 +units=m"),
            "EPSG",
        ),
    ],
)
def test_bad_dsm(tmp_path: Path, make, reason: str) -> None:
    data = make(tmp_path / "bad.tif")
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(data, sites=[site()])
    assert_invalid(ei, "dsm")
    assert reason in ei.value.reason, ei.value.reason
    assert not isinstance(ei.value, InputTooLarge)


def vrt_of(p: Path) -> bytes:
    src = write_tif(p.with_suffix(".src.tif"), surface()).resolve()
    return (
        '<VRTDataset rasterXSize="80" rasterYSize="60"><VRTRasterBand dataType="Float32" band="1">'
        f"<SimpleSource><SourceFilename>{src}</SourceFilename><SourceBand>1</SourceBand></SimpleSource>"
        "</VRTRasterBand></VRTDataset>"
    ).encode()


def test_only_geotiff_is_opened(tmp_path: Path) -> None:
    """A VRT (which could make GDAL read other files on the server) is refused, as bytes or as a path."""
    vrt = vrt_of(tmp_path / "x.vrt")
    (tmp_path / "x.vrt").write_bytes(vrt)
    for data in (vrt, tmp_path / "x.vrt"):
        with pytest.raises(InvalidInput) as ei:
            load_geotiff_city(data, sites=[site()])
        assert_invalid(ei, "dsm")
        assert "not recognized" in ei.value.reason


def test_compound_crs_uses_the_horizontal_epsg(tmp_path: Path) -> None:
    city = load_geotiff_city(write_tif(tmp_path / "c.tif", surface(), crs="EPSG:31370+5710"), sites=[site()])
    assert city.meta.crs_epsg == EPSG
    feet = write_tif(tmp_path / "f.tif", surface(), crs="EPSG:32631+6360")  # NAVD88 height in US feet
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(feet, sites=[site()])
    assert_invalid(ei, "dsm")


def test_dsm_too_large(tmp_path: Path) -> None:
    path = write_tif(tmp_path / "dsm.tif", surface())  # 4800 pixels
    with pytest.raises(InputTooLarge) as ei:
        load_geotiff_city(path, sites=[site()], max_pixels=4000)
    assert_invalid(ei, "dsm")
    # a 2 m DSM of 4800 pixels is 19 200 pixels at 1 m
    coarse = write_tif(tmp_path / "coarse.tif", surface(), transform=Affine(2, 0, X0, 0, -2, Y0))
    with pytest.raises(InputTooLarge) as ei:
        load_geotiff_city(coarse, sites=[site()], max_pixels=10_000)
    assert_invalid(ei, "dsm")


def test_bad_dtm(tmp_path: Path) -> None:
    p_dsm = write_tif(tmp_path / "dsm.tif", surface())
    other_crs = write_tif(tmp_path / "utm.tif", surface(), crs="EPSG:32631")
    small = write_tif(tmp_path / "small.tif", surface(30, 30))
    for dtm, reason in ((other_crs, "differs"), (small, "does not cover"), (b"junk", "GeoTIFF")):
        with pytest.raises(InvalidInput) as ei:
            load_geotiff_city(p_dsm, dtm=dtm, sites=[site()])
        assert_invalid(ei, "dtm")
        assert reason in ei.value.reason


def test_geotiff_site_checks_stay_in_city(tmp_path: Path) -> None:
    path = write_tif(tmp_path / "dsm.tif", surface())
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(path, sites=[site(), site(X0 - 100, Y0, "far")])
    assert_invalid(ei, "sites[1]")
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(path, sites=[])
    assert_invalid(ei, "sites")
    with pytest.raises(InvalidInput) as ei:
        load_geotiff_city(path, sites=[site()], name="")
    assert_invalid(ei, "name")


def test_geotiff_with_sites_file_resolves_roof_heights(tmp_path: Path) -> None:
    dsm = np.full((50, 50), 100.0, np.float32)
    dsm[10:20, 10:20] = 130.0
    path = write_tif(tmp_path / "dsm.tif", dsm)
    csv_text = f"id,x,y,height,height_ref\nroof,{X0 + 15},{Y0 - 15},5,roof\nmast,{X0 + 40},{Y0 - 40},25,agl\n"
    city = load_geotiff_city(path, sites=csv_text.encode())
    roof, mast = city.meta.sites
    assert roof.height_agl == pytest.approx(35.0, abs=1e-3)
    assert mast.height_agl == 25.0
    np.testing.assert_allclose(city.site_grid()[:, 2], [135.0, 125.0], atol=1e-3)


# ---------------------------------------------------------------------------------------------------
# Ground estimation
# ---------------------------------------------------------------------------------------------------
def synthetic_city(n: int = 1500, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gentle slope + undulation, one box of 20-80 m and 10-40 m in each 100 m cell (random place)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    terrain = 60 + 0.01 * xx + 0.005 * yy + 2.0 * np.sin(xx / 300) * np.cos(yy / 400)
    dsm = terrain.copy()
    occupied = np.zeros((n, n), bool)
    for r0 in range(0, n, 100):
        for c0 in range(0, n, 100):
            h, w = rng.integers(20, 81, 2)
            r, c = r0 + rng.integers(0, 101 - h), c0 + rng.integers(0, 101 - w)
            top = terrain[r : r + h, c : c + w].max() + rng.uniform(10, 40)  # flat roof
            dsm[r : r + h, c : c + w] = top
            occupied[r : r + h, c : c + w] = True
    return dsm.astype(np.float32), terrain.astype(np.float32), occupied


def test_estimate_ground_accuracy_and_speed() -> None:
    dsm, terrain, occupied = synthetic_city()
    t0 = time.perf_counter()
    ground = estimate_ground(dsm)
    elapsed = time.perf_counter() - t0
    assert ground.dtype == np.float32 and ground.shape == dsm.shape
    assert (ground <= dsm).all()
    err = np.abs(ground.astype(np.float64) - terrain)
    # measured: median 0.000 m, p95 0.057 m (0.096 m under buildings), max 0.50 m, 0.3 s
    assert np.median(err) < 0.05
    assert np.percentile(err, 95) < 0.2
    assert np.percentile(err[occupied], 95) < 0.3
    assert err.max() < 1.0
    assert elapsed < 2.0, elapsed


def test_estimate_ground_removes_buildings_cut_by_the_map_corner() -> None:
    dsm, terrain, _ = synthetic_city(400, seed=3)
    dsm[:90, :90] = terrain[:90, :90].max() + 30  # a 90 m block in the corner
    err = np.abs(estimate_ground(dsm) - terrain)
    assert err[:90, :90].max() < 2.0  # measured 1.1 m


def test_estimate_ground_edge_cases() -> None:
    flat = np.full((5, 7), 3.0, np.float32)
    np.testing.assert_array_equal(estimate_ground(flat), flat)
    with pytest.raises(InvalidInput) as ei:
        estimate_ground(np.array([[1.0, np.nan]]))
    assert_invalid(ei, "dsm")
    with pytest.raises(InvalidInput) as ei:
        estimate_ground(np.zeros(5))
    assert_invalid(ei, "dsm")
    with pytest.raises(InvalidInput) as ei:
        estimate_ground(flat, window_m=1)
    assert_invalid(ei, "window_m")


# ---------------------------------------------------------------------------------------------------
# Footprints
# ---------------------------------------------------------------------------------------------------
def feature(coords: list, **props) -> dict:
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [coords]}}


def square(x: float, y: float, side: float) -> list:
    return [[x, y], [x + side, y], [x + side, y + side], [x, y + side], [x, y]]


def fc(*features: dict, **extra) -> dict:
    return {"type": "FeatureCollection", "features": list(features), **extra}


def test_footprint_rasterised_to_exact_pixels() -> None:
    doc = fc(feature(square(1000, 2000, 20), height=15))
    s = Site(id="a", x=1010, y=2010, height_agl=30)
    city = load_footprints_city(doc, sites=[s], coords="map", crs_epsg=EPSG)
    # default bounds: footprint +- 250 m, whole metres
    assert city.meta.transform == (1.0, 0.0, 750.0, 0.0, -1.0, 2270.0)
    assert city.meta.shape == (520, 520)
    assert city.meta.area == Area(row0=250, row1=270, col0=250, col1=270)
    assert city.meta.ground_source == "footprints"
    assert city.meta.crs_epsg == EPSG
    building = city.dsm > 0
    assert building.sum() == 400
    np.testing.assert_array_equal(city.dsm[building], 15.0)
    np.testing.assert_array_equal(city.dsm[250:270, 250:270], 15.0)
    np.testing.assert_array_equal(city.ground, 0.0)


def test_footprint_levels_overlap_multipolygon_and_terrain() -> None:
    multi = {
        "type": "Feature",
        "properties": {"height": "9 m"},
        "geometry": {"type": "MultiPolygon", "coordinates": [[square(10, 10, 10)], [square(40, 10, 10)]]},
    }
    doc = fc(
        feature(square(10, 40, 10), **{"building:levels": 4}),  # 12 m
        feature(square(10, 40, 5), height=30),  # overlaps the first: the tallest wins
        multi,
    )
    terrain = np.full((80, 70), 50.0, np.float32)
    terrain[:, 35:] = 52.0
    city = load_footprints_city(
        json.dumps(doc),
        sites=[Site(id="a", x=1, y=1, height_agl=20)],
        terrain=terrain,
        bounds=(0, 0, 70, 80),
        coords="map",
    )
    nds = city.dsm - city.ground
    assert (nds == 12).sum() == 100 - 25
    assert (nds == 30).sum() == 25
    assert (nds == 9).sum() == 200
    np.testing.assert_array_equal(city.ground, terrain)
    assert city.meta.crs_epsg is None
    # x in [40, 50), y in [10, 20) -> rows 60..69, cols 40..49, on the 52 m terrain
    np.testing.assert_array_equal(city.dsm[60:70, 40:50], 61.0)


def test_footprints_in_lonlat_are_projected(tmp_path: Path) -> None:
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    ring = [list(to_ll.transform(x, y)) for x, y in square(150_000, 170_000, 20)]
    path = tmp_path / "b.geojson"
    path.write_text(json.dumps(fc(feature(ring, height=15))))
    city = load_footprints_city(
        path, sites=[Site(id="a", x=150_010, y=170_010, height_agl=30)], crs_epsg=EPSG
    )
    assert abs((city.dsm > 0).sum() - 400) <= 2  # the projected square is not exactly axis-aligned
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(path, sites=[site()])
    assert_invalid(ei, "crs_epsg")


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (b"{not json", "footprints"),
        ('{"type": "Feature"}', "footprints"),
        ({"type": "FeatureCollection", "features": []}, "footprints.features"),
        (fc(feature(square(0, 0, 10))), "footprints.features[0].properties.height"),
        (fc(feature(square(0, 0, 10), height="tall")), "footprints.features[0].properties.height"),
        (fc(feature(square(0, 0, 10), height=-3)), "footprints.features[0].properties.height"),
        (
            fc(feature(square(0, 0, 10), height=5), feature(square(0, 0, 10), **{"building:levels": "x"})),
            "footprints.features[1].properties.building:levels",
        ),
        (
            fc(
                {
                    "type": "Feature",
                    "properties": {"height": 5},
                    "geometry": {"type": "Point", "coordinates": [0, 0]},
                }
            ),
            "footprints.features[0].geometry",
        ),
        (
            fc(
                {
                    "type": "Feature",
                    "properties": {"height": 5},
                    "geometry": {"type": "Polygon", "coordinates": 7},
                }
            ),
            "footprints.features[0].geometry",
        ),
        (
            fc({"type": "Feature", "properties": {"height": 5}, "geometry": None}),
            "footprints.features[0].geometry",
        ),
        (
            fc(
                feature(square(0, 0, 10), height=5), crs={"type": "name", "properties": {"name": "EPSG:3035"}}
            ),
            "footprints.crs",
        ),
    ],
)
def test_bad_footprints(doc, field: str) -> None:
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=[Site(id="a", x=1, y=1, height_agl=20)], coords="map")
    assert_invalid(ei, field)


def test_footprint_parameter_errors() -> None:
    doc = fc(feature(square(0, 0, 10), height=5))
    s = [Site(id="a", x=1, y=1, height_agl=20)]
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", terrain=np.zeros((10, 10)))
    assert_invalid(ei, "bounds")
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", terrain=np.zeros((10, 10)), bounds=(0, 0, 20, 20))
    assert_invalid(ei, "terrain")
    with pytest.raises(InputTooLarge) as ei:
        load_footprints_city(doc, sites=s, coords="map", max_pixels=1000)
    assert_invalid(ei, "bounds")
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", bounds=(100, 100, 200, 200))
    assert_invalid(ei, "footprints")  # no footprint on the grid
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", crs_epsg=4326)
    assert_invalid(ei, "crs_epsg")


# ---------------------------------------------------------------------------------------------------
# Sites
# ---------------------------------------------------------------------------------------------------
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


def test_estimate_ground_on_the_demo_city() -> None:
    # the demo city's true terrain is known: measure the DTM-less estimate against it
    from covpath.demo import demo_city

    city = demo_city()
    err = np.abs(estimate_ground(city.dsm) - city.ground)
    # measured: median 0.000 m, 95th percentile 0.016 m, 99th 0.064 m, max 0.22 m
    assert float(np.median(err)) < 0.05
    assert float(np.percentile(err, 95)) < 0.1
    assert float(np.percentile(err, 99)) < 0.3
    assert float(err.max()) < 0.5
