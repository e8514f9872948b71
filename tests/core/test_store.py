"""The zarr store: ids, idempotent tiles, complete flag, read API (docs/design.md 3)."""

import numba as nb
import numpy as np
import pytest
import zarr

from covpath import _kernels
from covpath.bands import DEFAULT_BANDS
from covpath.city import City
from covpath.demo import demo_city
from covpath.errors import MapNotReady, NotFound, OutsideArea
from covpath.los import horizon_heights
from covpath.metrics import OUTAGE_DB
from covpath.store import Store
from covpath.volume import MapSpec, TileContext, VolumeGrid, sinr_reference

BANDS = tuple(DEFAULT_BANDS.values())


@pytest.fixture(scope="module")
def city() -> City:
    return demo_city(220, n_sites=3, seed=11)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, city: City) -> tuple[Store, MapSpec]:
    store = Store(str(tmp_path_factory.mktemp("store")))
    store.put_city(city)
    spec = MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area, tile=32)
    store.build_map(city, spec)
    return store, spec


def test_city_round_trip(built, city: City) -> None:
    store, _ = built
    back = store.get_city(city.city_id)
    assert back.city_id == city.city_id
    assert np.array_equal(back.dsm, city.dsm) and back.meta == city.meta
    with pytest.raises(NotFound):
        store.get_city("0123456789abcdef")


def test_layout_and_attributes(built, city: City) -> None:
    store, spec = built
    g = zarr.open_group(store.url + f"/maps/{spec.map_id}", mode="r")
    assert g.attrs["complete"] is True
    grid = VolumeGrid.for_city(city, spec)
    for b in BANDS:
        assert g[f"{b.id}/sinr"].shape == grid.shape
        assert g[f"{b.id}/sinr"].chunks == (grid.nz, 32, 32)
        assert g[f"{b.id}/serving"].shape == grid.shape
    assert "horizon" not in g  # horizons are computed inside each tile, never stored
    for key in ("transform", "crs_epsg", "z0", "dz", "area", "spec", "model_version", "timings"):
        assert key in g.attrs


def test_stored_volume_within_0_05_db_of_float64(built, city: City) -> None:
    store, spec = built
    m = store.open_map(spec.map_id)
    grid = VolumeGrid.for_city(city, spec)
    hor = horizon_heights(city)
    rng = np.random.default_rng(1)
    ny, nx = city.meta.area.shape
    rr, cc = rng.integers(0, ny, 300), rng.integers(0, nx, 300)
    ref, ref_serv = sinr_reference(city, spec, grid, hor, rr, cc)
    for b, band in enumerate(BANDS):
        sinr, serv = m.volume(band.id)
        got = sinr[rr, cc].T.astype(np.float64)
        assert np.array_equal(np.isnan(got), np.isnan(ref[b]))
        ok = np.isfinite(ref[b])
        assert np.abs(got[ok] - ref[b][ok]).max() <= 0.05
        assert np.mean(serv[rr, cc].T[ok] == ref_serv[b][ok]) >= 0.999


def test_float16_bits_are_numpys_for_every_kind_of_float32() -> None:
    # the writer converts in numba (_kernels.encode_sinr, by hardware where the CPU can): normal, subnormal
    # and overflowing halves, infinities and quiet NaN payloads must come out as numpy's astype gives them
    # (every 251st pattern); a signalling NaN may come out quietened, but a NaN of the same sign
    pats = np.arange(0, 2**32 - 4096 * 251, 251, dtype=np.uint64).astype(np.uint32)
    x = pats[: len(pats) // 4096 * 4096].view(np.float32).reshape(-1, 64, 64)
    bits, _ = _kernels.encode_sinr(x, np.zeros((64, 64), np.int64), -6.0)
    with np.errstate(over="ignore"):
        want = x.astype(np.float16).view(np.uint16)
    u = x.view(np.uint32)
    snan = ((u & 0x7F800000) == 0x7F800000) & ((u & 0x007FFFFF) != 0) & ((u & 0x00400000) == 0)
    assert snan.sum() > 1000
    assert np.array_equal(bits[~snan], want[~snan])
    got = bits[snan]
    assert np.all(((got & 0x7C00) == 0x7C00) & ((got & 0x03FF) != 0))  # NaN
    assert np.array_equal(got >> 15, want[snan] >> 15)  # its sign


@nb.njit(cache=False)
def _integer_halves(u: np.ndarray) -> np.ndarray:
    out = np.empty(u.shape, np.uint16)
    for i in range(u.size):
        out[i] = _kernels._half_bits(u[i])
    return out


def test_the_integer_float16_conversion_is_numpys_for_every_pattern_it_is_given() -> None:
    # the writer's conversion where the CPU has none (_kernels._HW_HALF false): bit for bit numpy's,
    # signalling NaNs included (every 251st float32 pattern)
    u = np.arange(0, 2**32, 251, dtype=np.uint64).astype(np.uint32)
    with np.errstate(over="ignore"):
        assert np.array_equal(_integer_halves(u), u.view(np.float32).astype(np.float16).view(np.uint16))


def test_stored_bits_and_height_sums_are_those_of_the_computed_volume(built, city: City) -> None:
    store, spec = built
    g = zarr.open_group(store.url + f"/maps/{spec.map_id}", mode="r")
    grid = VolumeGrid.for_city(city, spec)
    ctx = TileContext(city, spec, grid)
    for tile in grid.tiles()[::7]:
        r0, r1, c0, c1 = grid.tile_bounds(tile)
        sinr, _ = ctx.compute(tile)
        agl = np.rint(grid.z[:, None, None] - ctx.area_ground((r0, r1, c0, c1))[None]).astype(np.int64)
        for b, band in enumerate(BANDS):
            stored = g[f"{band.id}/sinr"][:, r0:r1, c0:c1]
            assert np.array_equal(stored.view(np.uint16), sinr[b].astype(np.float16).view(np.uint16))
            ok = np.isfinite(sinr[b]) & (agl >= 0) & (agl < grid.nz)
            h = agl[ok]
            want_n = np.bincount(h, minlength=grid.nz)
            want_s = np.bincount(h, weights=sinr[b][ok].astype(np.float64), minlength=grid.nz)
            want_o = np.bincount(h[sinr[b][ok] <= OUTAGE_DB], minlength=grid.nz)
            st = g[f"{band.id}/stats"][grid.tiles().index(tile)]
            assert np.array_equal(st[:, 1], want_n) and np.array_equal(st[:, 2], want_o)
            assert np.allclose(st[:, 0], want_s, rtol=1e-12, atol=1e-9)


def test_rebuild_is_a_no_op(built, city: City) -> None:
    store, spec = built
    before = dict(store.open_map(spec.map_id).attrs)
    assert store.build_map(city, spec) == spec.map_id
    assert dict(store.open_map(spec.map_id).attrs) == before


def test_tiles_in_any_order_give_the_same_map(built, city: City, tmp_path) -> None:
    store, spec = built
    other = Store(str(tmp_path / "s2"))
    other.create_map(city, spec)
    tiles = other.tiles(spec.map_id)
    with pytest.raises(MapNotReady):
        other.open_map(spec.map_id)
    for t in reversed(tiles[1:]):
        other.build_tile(spec.map_id, t)
    with pytest.raises(MapNotReady):  # one tile missing: finalize refuses
        other.finalize(spec.map_id)
    other.build_tile(spec.map_id, tiles[0])
    other.build_tile(spec.map_id, tiles[3])  # a repeated tile is harmless
    other.finalize(spec.map_id)
    a, b = store.open_map(spec.map_id), other.open_map(spec.map_id)
    for band in a.bands:
        sa, va = a.volume(band)
        sb, vb = b.volume(band)
        assert np.array_equal(sa, sb, equal_nan=True) and np.array_equal(va, vb)


def test_read_api(built, city: City) -> None:
    store, spec = built
    m = store.open_map(spec.map_id)
    a = city.meta.area
    sinr, serv = m.volume("nr3500")
    col, row = a.col0 + 40, a.row0 + 50
    z = float(city.ground[row, col]) + 60.0
    k = int(round(z - m.z0))
    s, c = m.point("nr3500", col, row, z)
    assert s == pytest.approx(float(sinr[50, 40, k])) and c == int(serv[50, 40, k])
    p = m.profile("nr3500", (a.col0 + 5.0, a.row0 + 5.0), (a.col1 - 6.0, a.row1 - 9.0))
    assert p.sinr.shape == (p.n, m.nz) and p.step == pytest.approx(1.0, abs=0.01)
    assert np.array_equal(p.sinr[0], sinr[5, 5], equal_nan=True)
    assert (p.floor >= p.ground + 10.0 - 1e-4).all() and (p.floor >= p.surface + 3.0 - 1e-4).all()
    sl = m.horizontal_slice("nr3500", 30.0)
    assert sl.shape == a.shape
    hs = m.height_summary("nr3500")
    assert any(h["agl"] == 30.0 for h in hs)
    with pytest.raises(OutsideArea):
        m.point("nr3500", a.col0 - 5, row, z)
    with pytest.raises(NotFound):
        m.volume("lte900")
    with pytest.raises(NotFound):
        store.open_map("ffffffffffffffff")


def test_a_2_m_map_reads_by_its_columns(tmp_path, city: City) -> None:
    store = Store(str(tmp_path))
    spec = MapSpec(city_id=city.city_id, bands=BANDS[:1], area=city.meta.area, tile=32, resolution_m=2)
    store.build_map(city, spec)
    m = store.open_map(spec.map_id)
    a = city.meta.area
    assert m.group[f"{BANDS[0].id}/sinr"].shape == (m.nz, -(-a.shape[0] // 2), -(-a.shape[1] // 2))
    assert m.info()["grid"]["resolution_m"] == 2
    col, row = a.col0 + 41, a.row0 + 51  # both pixels of a 2 m column read the same voxel column
    z = float(city.ground[row, col]) + 60.0
    assert m.point(BANDS[0].id, col, row, z) == m.point(BANDS[0].id, col - 1, row - 1, z)
    p = m.profile(BANDS[0].id, (a.col0 + 5.0, a.row0 + 5.0), (a.col1 - 6.0, a.row1 - 9.0))
    assert p.sinr.shape == (p.n, m.nz)
    assert m.horizontal_slice(BANDS[0].id, 30.0).shape == (-(-a.shape[0] // 2), -(-a.shape[1] // 2))
    assert len(m.height_summary(BANDS[0].id)) > 100


def test_the_store_opens_as_labelled_georeferenced_datasets(small_store, small_city) -> None:  # noqa: ANN001
    """xarray opens a band group as ``sinr(z, y, x)`` in dB with map-CRS x/y, AMSL z and a CF grid
    mapping; a voxel read through it is the one ``/point`` answers (``covpath.query.point``)."""
    import xarray as xr
    from pyproj import CRS

    from covpath.bands import DEFAULT_BANDS
    from covpath.query import point
    from covpath.request import Position
    from covpath.volume import MapSpec

    spec = MapSpec(city_id=small_city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=small_city.meta.area)
    cmap = small_store.open_map(spec.map_id)
    root = small_store.root.store
    ds = xr.open_zarr(root, group=f"maps/{spec.map_id}/nr3500", consolidated=False)
    assert ds.sinr.dims == ("z", "y", "x") and ds.serving.dims == ("z", "y", "x")
    assert ds.sinr.attrs["units"] == "dB" and ds.x.attrs["units"] == "m" and ds.z.attrs["positive"] == "up"
    assert CRS.from_wkt(ds.spatial_ref.attrs["crs_wkt"]).to_epsg() == small_city.meta.crs_epsg == 31370
    assert ds.sinr.attrs["grid_mapping"] == "spatial_ref"
    a = small_city.meta.area
    c, f = small_city.meta.transform[2], small_city.meta.transform[5]
    assert ds.sizes["x"] == a.col1 - a.col0 and float(ds.x[0]) == c + a.col0 + 0.5
    assert float(ds.y[0]) == f - a.row0 - 0.5 and np.all(np.diff(ds.z) == 1.0)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        i, j, k = (int(rng.integers(0, ds.sizes[d])) for d in ("x", "y", "z"))
        x, y, z = float(ds.x[i]), float(ds.y[j]), float(ds.z[k])
        ground = float(small_city.ground[a.row0 + j, a.col0 + i])
        if z - ground < 0 or z - ground > 500:
            continue
        answer = point(cmap, "nr3500", Position(x=x, y=y), z - ground)
        v = float(ds.sinr.sel(x=x, y=y, z=z))
        if answer["sinr_db"] is None:
            assert np.isnan(v)
        else:
            assert abs(v - answer["sinr_db"]) <= 6e-4, (x, y, z, v, answer)
            assert cmap.cells[int(ds.serving.sel(x=x, y=y, z=z))] == answer["serving_cell"]
            checked += 1
    assert checked >= 10
    # the map's and the city's rasters are labelled too
    m = xr.open_zarr(root, group=f"maps/{spec.map_id}", consolidated=False)
    assert m.dsm.dims == ("y", "x") and m.sizes["x"] == small_city.dsm.shape[1]
    city = xr.open_zarr(root, group=f"cities/{small_city.city_id}", consolidated=False)
    assert np.array_equal(city.dsm.values, small_city.dsm)
