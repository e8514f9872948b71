"""Tests of covpath.loaders.geotiff: GeoTIFF DSM/DTM inputs, resampling and their CRS (docs/design.md 2.1);
the size limits checked from the header and the copies made while decoding."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import rasterio
from loaders_support import EPSG, X0, Y0, assert_invalid, site
from rasterio.transform import Affine

from covpath.city import MAX_HOLE_SHARE, Area, City, Site
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders import geotiff, ground_method, load_geotiff_city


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


def surface(rows: int = 60, cols: int = 80, seed: int = 0) -> np.ndarray:
    """A small DSM: flat ground at 100 m with a few boxes."""
    rng = np.random.default_rng(seed)
    dsm = np.full((rows, cols), 100.0, dtype=np.float32)
    for _ in range(4):
        r, c = rng.integers(0, rows - 10), rng.integers(0, cols - 10)
        dsm[r : r + 8, c : c + 8] = 100.0 + rng.uniform(10, 30)
    return dsm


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


def test_sizes_are_checked_from_the_header_before_decoding(tmp_path: Path, monkeypatch) -> None:
    """A sparse 40 000 x 40 000 GeoTIFF (1.6 Gpx in a few hundred KB: no tile written) is refused from its
    header, as a DSM and as a DTM, before any pixel of either is decoded."""
    big = tmp_path / "big.tif"
    with rasterio.open(big, "w", driver="GTiff", height=40_000, width=40_000, count=1, dtype="float32",
                       crs=f"EPSG:{EPSG}", transform=Affine(1, 0, X0, 0, -1, Y0), tiled=True,
                       compress="deflate", sparse_ok=True):
        pass
    assert big.stat().st_size < 2**20
    small = write_tif(tmp_path / "dsm.tif", surface())

    def no_decoding(src):  # noqa: ANN001, ANN202
        raise AssertionError("decoded")

    monkeypatch.setattr(geotiff, "_decode", no_decoding)
    for dsm, dtm, field in ((big.read_bytes(), None, "dsm"), (small, big, "dtm")):
        tracemalloc.start()
        try:
            with pytest.raises(InputTooLarge) as ei:
                load_geotiff_city(dsm, dtm=dtm, sites=[site()])
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert_invalid(ei, field)
        assert "40000 x 40000" in ei.value.reason and peak < 8 * 2**20, peak


def test_blocks_decoded_for_band_one_are_limited(tmp_path: Path, monkeypatch) -> None:
    """Reading band 1 decodes whole blocks, and every band of a block when they are interleaved by pixel:
    those values are held to 2 x max_pixels (+ BLOCK_SLACK, 0 here)."""
    monkeypatch.setattr(geotiff, "BLOCK_SLACK", 0)
    arr = np.stack([surface(64, 64)] * 3)
    for interleave, ok in (("pixel", False), ("band", True)):
        path = tmp_path / f"{interleave}.tif"
        with rasterio.open(path, "w", driver="GTiff", height=64, width=64, count=3, dtype="float32",
                           crs=f"EPSG:{EPSG}", transform=Affine(1, 0, X0, 0, -1, Y0),
                           interleave=interleave) as dst:
            dst.write(arr)
        if ok:
            city = load_geotiff_city(path, sites=[site()], max_pixels=4096)
            np.testing.assert_array_equal(city.dsm, arr[0])
        else:
            with pytest.raises(InputTooLarge) as ei:
                load_geotiff_city(path, sites=[site()], max_pixels=4096)
            assert_invalid(ei, "dsm")
            assert "3 bands interleaved by pixel" in ei.value.reason
    path = tmp_path / "tile.tif"  # a 40 x 40 raster in one 512 x 512 tile
    with rasterio.open(path, "w", driver="GTiff", height=40, width=40, count=1, dtype="float32",
                       crs=f"EPSG:{EPSG}", transform=Affine(1, 0, X0, 0, -1, Y0), tiled=True,
                       blockxsize=512, blockysize=512) as dst:
        dst.write(surface(40, 40), 1)
    with pytest.raises(InputTooLarge) as ei:
        load_geotiff_city(path, sites=[site()], max_pixels=10_000)
    assert_invalid(ei, "dsm")
    assert "blocks of 512 x 512" in ei.value.reason


def _traced_peak(fn) -> tuple[object, int]:  # noqa: ANN001
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_decoding_makes_no_needless_copies(tmp_path: Path) -> None:
    """A float32 band is used as GDAL decodes it; another type or scale/offset tags add the float32 copy,
    converted by rows (values as ``(band as float64) * scale + offset`` rounded to float32); flips are
    in place."""
    rows, cols = 1200, 1000
    dsm = surface(rows, cols)
    data = write_tif(tmp_path / "f32.tif", dsm).read_bytes()
    raster, peak = _traced_peak(lambda: geotiff._read_geotiff(data, "dsm", 25_000_000))
    np.testing.assert_array_equal(raster.values, dsm)
    assert peak < 1.3 * dsm.nbytes, peak / dsm.nbytes
    counts = np.random.default_rng(3).integers(-30000, 30000, (rows, cols)).astype(np.int16)
    with rasterio.open(tmp_path / "i16.tif", "w", driver="GTiff", height=rows, width=cols, count=1,
                       dtype="int16", crs=f"EPSG:{EPSG}", transform=Affine(-1, 0, X0 + cols, 0, 1, Y0 - rows),
                       nodata=-32768) as dst:  # east-to-west and south-up, heights in cm
        dst.write(counts, 1)
        dst.scales, dst.offsets = (0.01,), (100.0,)
    raster, peak = _traced_peak(lambda: geotiff._read_geotiff(tmp_path / "i16.tif", "dsm", 25_000_000))
    want = (counts.astype(np.float64) * 0.01 + 100.0).astype(np.float32)[::-1, ::-1]
    np.testing.assert_array_equal(raster.values, want)
    assert raster.transform == Affine(1, 0, X0, 0, -1, Y0)
    assert peak < 2.8 * dsm.nbytes, peak / dsm.nbytes  # int16 band, float32 raster, float64 rows
