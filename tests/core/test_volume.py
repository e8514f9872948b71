"""SINR volumes: the fast kernel against the float64 model (docs/design.md 2.5, 2.6)."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covpath.antennas import AntennaModel
from covpath.bands import DEFAULT_BANDS, BandConfig
from covpath.city import Area, City, CityMeta, Site
from covpath.demo import demo_city
from covpath.los import horizon_heights
from covpath.propagation import path_loss_db
from covpath.volume import FarField, MapSpec, TileContext, VolumeGrid, compute_tile, noise_mw, sinr_reference

BANDS = tuple(DEFAULT_BANDS.values())
# calibrated bands of the log-distance family that share powers (the same exponents and NLoS - LoS intercept)
_CAL35 = BandConfig(id="cal35", fc_ghz=3.5, bandwidth_mhz=100, tx_power_dbm=53, model="log_distance",
                    pl0_los_db=40.0, n_los=2.5, pl0_nlos_db=60.0, n_nlos=1.5)
_CAL18 = _CAL35.model_copy(update={"id": "cal18", "fc_ghz": 1.8, "pl0_los_db": 35.0, "pl0_nlos_db": 55.0})


@pytest.fixture(scope="module")
def city() -> City:
    return demo_city(240, n_sites=4, seed=5)


@pytest.mark.parametrize("kind", ["omni", "sector3"])
def test_kernel_matches_float64(city: City, kind: str) -> None:
    spec = MapSpec(
        city_id=city.city_id, bands=BANDS, area=city.meta.area, antenna=AntennaModel(kind=kind), tile=32,
        far_field=None,
    )
    grid = VolumeGrid.for_city(city, spec)
    hor = horizon_heights(city)
    rng = np.random.default_rng(0)
    errs, agree = [], []
    for tile in [grid.tiles()[0], grid.tiles()[-1], grid.tiles()[len(grid.tiles()) // 2]]:
        r0, r1, c0, c1 = grid.tile_bounds(tile)
        sinr, serv = compute_tile(city, spec, grid, tile)
        assert sinr.shape == (len(BANDS), grid.nz, r1 - r0, c1 - c0)
        rr = rng.integers(r0, r1, 150)
        cc = rng.integers(c0, c1, 150)
        ref, ref_serv = sinr_reference(city, spec, grid, hor, rr, cc)
        got = sinr[:, :, rr - r0, cc - c0]
        assert np.array_equal(np.isnan(ref), np.isnan(got)), "NaN exactly inside the surface"
        ok = np.isfinite(ref)
        errs.append(np.abs(ref[ok] - got[ok]).max())
        agree.append(np.mean(ref_serv[ok] == serv[:, :, rr - r0, cc - c0][ok]))
    assert max(errs) <= 0.05, f"max error {max(errs):.4f} dB"
    assert min(agree) >= 0.999


def test_nan_inside_surface(city: City) -> None:
    spec = MapSpec(city_id=city.city_id, bands=BANDS[:1], area=city.meta.area, tile=32)
    grid = VolumeGrid.for_city(city, spec)
    tile = grid.tiles()[5]
    r0, r1, c0, c1 = grid.tile_bounds(tile)
    sinr, serv = compute_tile(city, spec, grid, tile)
    a = city.meta.area
    top = city.dsm[a.row0 + r0 : a.row0 + r1, a.col0 + c0 : a.col0 + c1]
    inside = grid.z[:, None, None] < top[None]
    assert np.array_equal(np.isnan(sinr[0]), inside)
    assert (serv[0][inside] == -1).all() and (serv[0][~inside] >= 0).all()


def test_single_site_is_snr_by_hand() -> None:
    # one site, flat empty city: no interference, SINR = P_rx / N computed from the formulas by hand
    n = 60
    dsm = np.zeros((n, n), np.float32)
    meta = CityMeta(
        name="one",
        shape=(n, n),
        area=Area(row0=0, row1=n, col0=0, col1=n),
        sites=(Site(id="a", x=10.5, y=-10.5, height_agl=25.0),),
    )
    city = City(meta, dsm, dsm.copy())
    band = DEFAULT_BANDS["lte1800"]
    spec = MapSpec(city_id=city.city_id, bands=(band,), area=meta.area, tile=64)
    grid = VolumeGrid.for_city(city, spec)
    sinr, _ = compute_tile(city, spec, grid, (0, 0))
    # voxel at col 50, row 40, z = 60 m: d2D = 50, dz = 35, UMa-AV LoS
    d3 = math.sqrt(40**2 + 30**2 + 35**2)
    pl = 28.0 + 22.0 * math.log10(d3) + 20.0 * math.log10(1.8)
    assert pl == pytest.approx(float(path_loss_db(band, 50.0, -35.0, 60.0, 25.0, True)))
    expected = 46.0 - pl - band.noise_dbm
    assert float(sinr[0, 60, 40, 50]) == pytest.approx(expected, abs=0.01)
    assert 10 * math.log10(noise_mw(band)) == pytest.approx(band.noise_dbm)


def test_disabled_band_override(city: City) -> None:
    from covpath.city import BandOverride

    sites = list(city.meta.sites)
    sites[0] = sites[0].model_copy(update={"bands": {"lte1800": BandOverride(enabled=False)}})
    off = City(city.meta.model_copy(update={"sites": tuple(sites)}), city.dsm, city.ground)
    spec = MapSpec(city_id=off.city_id, bands=BANDS[:1], area=off.meta.area, tile=32)
    grid = VolumeGrid.for_city(off, spec)
    tile = grid.tiles()[3]
    r0, r1, c0, c1 = grid.tile_bounds(tile)
    _, serv = compute_tile(off, spec, grid, tile)
    assert not (serv == 0).any()


def test_map_id_is_content_addressed(city: City) -> None:
    a = MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area)
    b = MapSpec.model_validate_json(a.model_dump_json())
    assert a.map_id == b.map_id
    c = MapSpec(
        city_id=city.city_id, bands=(BANDS[0].model_copy(update={"tx_power_dbm": 43.0}),), area=a.area
    )
    assert c.map_id != a.map_id


def _assembled(c: City, spec: MapSpec) -> tuple[np.ndarray, np.ndarray]:
    grid = VolumeGrid.for_city(c, spec)
    ctx = TileContext(c, spec, grid)
    sinr = np.empty((len(spec.bands), *grid.shape), np.float32)
    serv = np.empty(sinr.shape, np.int16)
    for tile in grid.tiles():
        r0, r1, c0, c1 = grid.tile_bounds(tile)
        sinr[:, :, r0:r1, c0:c1], serv[:, :, r0:r1, c0:c1] = ctx.compute(tile)
    return sinr, serv


def test_tiles_of_whole_chunks_name_one_map_of_the_same_bits(spread: City) -> None:
    # a tile of 128 columns or a multiple only changes the build's tasks: same bits, same id; a tile
    # under 128 is also the chunk edge (other near / far cells): another map
    ff = FarField(radius_m=100.0, min_near=2)  # far cells in every chunk
    specs = [MapSpec(city_id=spread.city_id, bands=BANDS, area=spread.meta.area, tile=t, far_field=ff)
             for t in (128, 256)]
    grids = [VolumeGrid.for_city(spread, s) for s in specs]
    ctx = TileContext(spread, specs[0], grids[0])
    assert all(len(ctx.split_sites(ctx._tile_pixels(t))[1]) for t in grids[0].tiles())
    assert specs[0].map_id == specs[1].map_id == specs[0].model_copy(update={"tile": 512}).map_id
    assert specs[0].model_copy(update={"tile": 64}).map_id != specs[0].map_id
    assert len(grids[0].tiles()) > len(grids[1].tiles())
    (sa, va), (sb, vb) = (_assembled(spread, s) for s in specs)
    assert np.array_equal(sa.view(np.uint32), sb.view(np.uint32)) and np.array_equal(va, vb)


def test_partial_tiles_of_odd_size_match_float64(city: City) -> None:
    # a tile width that is not a multiple of the vector width, and the partial last tiles
    spec = MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area, tile=37)
    grid = VolumeGrid.for_city(city, spec)
    hor = horizon_heights(city)
    for tile in (grid.tiles()[0], grid.tiles()[-1]):
        r0, r1, c0, c1 = grid.tile_bounds(tile)
        sinr, serv = compute_tile(city, spec, grid, tile)
        assert sinr.dtype == np.float32 and serv.dtype == np.int16 and sinr.flags.c_contiguous
        rr, cc = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
        ref, _ = sinr_reference(city, spec, grid, hor, rr.ravel(), cc.ravel())
        got = sinr[:, :, rr.ravel() - r0, cc.ravel() - c0]
        assert np.array_equal(np.isnan(ref), np.isnan(got))
        ok = np.isfinite(ref)
        assert np.abs(ref[ok] - got[ok]).max() <= 1e-3


def test_band_sharing_rules(city: City) -> None:
    bands = list(BANDS)

    def rep_of(bs: list, c: City = city) -> list[int]:
        spec = MapSpec(city_id=c.city_id, bands=tuple(bs), area=c.meta.area, tile=32)
        grid = VolumeGrid.for_city(c, spec)
        tile = grid.tiles()[1]
        r0, r1, c0, c1 = grid.tile_bounds(tile)
        hor = horizon_heights(c)
        sinr, _ = compute_tile(c, spec, grid, tile)
        rr, cc = np.arange(r0, r1), np.arange(c0, c1)[: r1 - r0]
        ref, _ = sinr_reference(c, spec, grid, hor, rr, cc)
        got = sinr[:, :, rr - r0, cc - c0]
        ok = np.isfinite(ref)
        assert np.abs(ref[ok] - got[ok]).max() <= 1e-3
        return list(TileContext(c, spec, grid).rep)

    # nr3500 is lte1800 times a constant: derived from its sums; mmw28 has its own exponents
    assert rep_of(bands) == [0, 0, 2]
    # another close-in band with other exponents is not shared either
    other = bands[2].model_copy(update={"id": "mmw39", "fc_ghz": 39.0, "n_nlos": 3.0})
    assert rep_of([*bands, other]) == [0, 0, 2, 3]
    # calibrated bands: shared when the exponents and the NLoS - LoS intercept agree; the kernel still
    # matches the float64 model with the NLoS bound at work (60 + 15 log10 d is below the LoS loss 40 + 25
    # log10 d beyond 100 m, where NLoS takes the LoS loss)
    cal, cal2 = _CAL35, _CAL18
    cal3 = cal2.model_copy(update={"id": "cal19", "pl0_nlos_db": 56.0})
    assert rep_of([cal, cal2, cal3]) == [0, 0, 2]


def test_breakpoint_region_near_the_ground() -> None:
    # a low antenna far away puts voxels near the ground beyond the 38.901 breakpoint, where the two
    # uma bands stop being constant multiples of each other: the kernel computes them separately there
    n = 400
    yy, xx = np.mgrid[0:n, 0:n]
    ground = (2.0 * np.sin(xx / 90.0) + 1.5 * np.cos(yy / 70.0)).astype(np.float32)
    dsm = ground.copy()
    dsm[200:215, 120:170] += 15.0
    meta = CityMeta(
        name="bp",
        shape=(n, n),
        area=Area(row0=0, row1=n, col0=0, col1=n),
        sites=(
            Site(id="a", x=10.5, y=-200.5, height_agl=3.0),
            Site(id="b", x=380.5, y=-30.5, height_agl=25.0),
        ),
    )
    c = City(meta, dsm, ground)
    spec = MapSpec(city_id=c.city_id, bands=BANDS, area=meta.area, tile=64)
    grid = VolumeGrid.for_city(c, spec)
    hor = horizon_heights(c)
    tile = (3, 5)
    r0, r1, c0, c1 = grid.tile_bounds(tile)
    sinr, _ = compute_tile(c, spec, grid, tile)
    rr, cc = np.meshgrid(np.arange(r0, r1, 3), np.arange(c0, c1, 3), indexing="ij")
    ref, _ = sinr_reference(c, spec, grid, hor, rr.ravel(), cc.ravel())
    got = sinr[:, :, rr.ravel() - r0, cc.ravel() - c0]
    low = (grid.z[:, None] - c.ground[rr.ravel(), cc.ravel()][None]) < 6.0
    err = np.abs(ref - got)
    assert np.nanmax(err) <= 1e-3
    assert np.nanmax(err[:, low]) <= 1e-3


def _pair(c: City, ff: FarField, kind: str = "omni", bands: tuple = BANDS, tile: int = 64) -> tuple:
    exact = MapSpec(city_id=c.city_id, bands=bands, area=c.meta.area, antenna=AntennaModel(kind=kind),
                    tile=tile, far_field=None)
    approx = exact.model_copy(update={"far_field": ff})
    grid = VolumeGrid.for_city(c, exact)
    return TileContext(c, exact, grid), TileContext(c, approx, grid), grid


@pytest.fixture(scope="module")
def spread() -> City:
    return demo_city(480, n_sites=7, seed=3)


@pytest.mark.parametrize("kind", ["omni", "sector3"])
def test_far_field_with_1_m_blocks_is_the_exact_model(spread: City, kind: str) -> None:
    # far cells with their power at every pixel (block_m = 1) and every voxel's own LoS: the far kernel
    # must then reproduce the exact computation (up to float32 summation order), serving cell included
    ex, ap, grid = _pair(spread, FarField(radius_m=60.0, block_m=1, max_block_m=1, min_near=1), kind)
    tiles = grid.tiles()
    n_far = 0
    for tile in (tiles[0], tiles[len(tiles) // 2], tiles[-1]):
        near, far, _ = ap.split_sites(ap._tile_pixels(tile))
        n_far += len(far)
        se, ve = ex.compute(tile)
        sa, va = ap.compute(tile)
        assert np.array_equal(np.isnan(se), np.isnan(sa))
        ok = np.isfinite(se)
        assert np.abs(se[ok] - sa[ok]).max() <= 2e-3
        assert np.mean(ve[ok] == va[ok]) >= 0.9999
    assert n_far >= 10, "the test must exercise far cells"


def test_far_field_error_against_the_exact_model(spread: City) -> None:
    # 8 m blocks and a radius that leaves most cells far: powers at block centres only; the bar is the
    # city-scale error budget (median 0.01, p99 0.1, max 1 dB, serving cell 99.9 %)
    ex, ap, grid = _pair(spread, FarField(radius_m=200.0, block_m=8, min_near=2), bands=BANDS[1:2])
    errs, same = [], []
    assert sum(len(ap.split_sites(ap._tile_pixels(t))[1]) for t in grid.tiles()) >= 50
    for tile in grid.tiles():
        se, ve = ex.compute(tile)
        sa, va = ap.compute(tile)
        ok = np.isfinite(se)
        errs.append(np.abs(se[ok] - sa[ok]))
        same.append(ve[ok] == va[ok])
    err = np.concatenate(errs)
    assert np.median(err) <= 0.01 and np.percentile(err, 99) <= 0.1 and err.max() <= 1.0
    assert np.mean(np.concatenate(same)) >= 0.999


@pytest.mark.parametrize("pair", ["uma", "log_distance"])
def test_a_band_that_takes_its_representatives_far_sums_is_the_band_computed_alone(spread: City,
                                                                                  pair: str) -> None:
    # nr3500 shares lte1800's powers: where every column of a chunk is above 22.5 m its far field is
    # lte1800's times a constant and is not computed (a shared log-distance band: at every level); it
    # must be the band's own far field, computed alone. 10 dBm per cell, so that the noise weighs in the
    # SINR as much as the interference does (each band's own noise, not its representative's)
    bands = tuple(b.model_copy(update={"tx_power_dbm": 10.0})
                  for b in (BANDS[:2] if pair == "uma" else (_CAL35, _CAL18)))
    ff = FarField(radius_m=200.0, block_m=8, min_near=2)
    both = MapSpec(city_id=spread.city_id, bands=bands, area=spread.meta.area, tile=64, far_field=ff)
    grid = VolumeGrid.for_city(spread, both)
    cb = TileContext(spread, both, grid)
    ca = TileContext(spread, both.model_copy(update={"bands": bands[1:]}), grid)
    ks = cb._far_share_levels(float(spread.ground.max()))
    assert list(cb.rep) == [0, 0] and ks[0] == grid.nz
    assert (0 < ks[1] < grid.nz) if pair == "uma" else ks[1] == 0
    assert list(ca._far_share_levels(0.0)) == [grid.nz]
    n_far = 0
    for tile in grid.tiles()[::3]:
        n_far += len(cb.split_sites(cb._tile_pixels(tile))[1])
        sb, vb = cb.compute(tile)
        sa, va = ca.compute(tile)
        ok = np.isfinite(sa[0])
        assert np.array_equal(ok, np.isfinite(sb[1]))
        assert np.abs(sb[1][ok] - sa[0][ok]).max() <= 1e-3
        assert np.mean(vb[1][ok] == va[0][ok]) >= 0.9999
    assert n_far >= 20, "the test must exercise far cells"


def test_far_blocks_on_a_slope_take_each_columns_model_at_the_22_5_m_switch(spread: City) -> None:
    # ground rising 0.1 m per m: an 8 m block spans 0.8 m of ground, so most blocks have columns on both
    # sides of the switch between TR 38.901 and TR 36.777 (a step of ~6 dB in NLoS) at some level; there
    # each column must take its own model (evaluated with the block centre's, it was off by 2.3 dB here)
    ramp = (np.arange(spread.dsm.shape[1], dtype=np.float32) * np.float32(0.1))[None, :]
    city = City(spread.meta, spread.dsm + ramp, spread.ground + ramp)
    ex, ap, grid = _pair(city, FarField(radius_m=200.0, block_m=8, min_near=2), bands=BANDS[1:2])
    errs = []
    for tile in grid.tiles():
        se, _ = ex.compute(tile)
        sa, _ = ap.compute(tile)
        r0, r1, c0, c1 = ap._tile_pixels(tile)
        agl = grid.z[:, None, None] - city.ground[r0:r1, c0:c1][None]
        at = np.isfinite(se[0]) & (np.abs(agl - 22.5) <= 1.5)
        errs.append(np.abs(se[0] - sa[0])[at])
    err = np.concatenate(errs)
    assert len(err) > 10**5
    assert np.percentile(err, 99) <= 0.1 and err.max() <= 1.0


def test_coarse_tier_is_close_above_the_roofs(spread: City) -> None:
    ex, ap, grid = _pair(spread, FarField(radius_m=60.0, block_m=4, min_near=1, coarse_radius_m=150.0),
                         bands=BANDS[1:2])
    tile = grid.tiles()[4]
    assert len(ap.split_sites(ap._tile_pixels(tile))[2]) > 0, "the test must exercise coarse cells"
    se, _ = ex.compute(tile)
    sa, _ = ap.compute(tile)
    r0, r1, c0, c1 = ap._tile_pixels(tile)
    agl = grid.z[:, None, None] - spread.ground[r0:r1, c0:c1][None]
    high = np.isfinite(se[0]) & (agl >= 40.0)
    assert np.percentile(np.abs(se[0][high] - sa[0][high]), 99) <= 0.5


def test_a_single_uma_band_takes_the_breakpoint() -> None:
    # no band shares the representative's sums: the kernel must still use the 38.901 breakpoint formula
    n = 400
    ground = np.zeros((n, n), np.float32)
    meta = CityMeta(name="bp1", shape=(n, n), area=Area(row0=0, row1=n, col0=0, col1=n),
                    sites=(Site(id="a", x=10.5, y=-200.5, height_agl=3.0),))
    c = City(meta, ground.copy(), ground)
    spec = MapSpec(city_id=c.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=meta.area, tile=64,
                   far_field=None)
    grid = VolumeGrid.for_city(c, spec)
    tile = (3, 5)
    r0, r1, c0, c1 = grid.tile_bounds(tile)
    sinr, _ = compute_tile(c, spec, grid, tile)
    rr, cc = np.meshgrid(np.arange(r0, r1, 4), np.arange(c0, c1, 4), indexing="ij")
    ref, _ = sinr_reference(c, spec, grid, horizon_heights(c), rr.ravel(), cc.ravel())
    got = sinr[:, :, rr.ravel() - r0, cc.ravel() - c0]
    assert np.nanmax(np.abs(ref - got)) <= 1e-3


def test_tiles_are_whole_chunks(city: City) -> None:
    with pytest.raises(ValueError, match="multiple"):
        MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area, tile=200)
    spec = MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area, tile=256)
    assert VolumeGrid.for_city(city, spec).chunk == 128


@pytest.mark.parametrize("res", [2, 5])
def test_coarse_columns_by_hand(res: int) -> None:
    # one site over a flat city: the SNR of a res x res m column is the formula at the column's centre
    n = 60
    dsm = np.zeros((n, n), np.float32)
    dsm[20:23, 31:34] = 15.0  # a 3 m block: the columns it touches keep its top (conservative)
    meta = CityMeta(name="one", shape=(n, n), area=Area(row0=0, row1=n, col0=0, col1=n),
                    sites=(Site(id="a", x=10.5, y=-10.5, height_agl=25.0),))
    city = City(meta, dsm, np.zeros_like(dsm))
    band = DEFAULT_BANDS["lte1800"]
    spec = MapSpec(city_id=city.city_id, bands=(band,), area=meta.area, tile=64, resolution_m=res)
    grid = VolumeGrid.for_city(city, spec)
    assert grid.shape == (grid.nz, -(-n // res), -(-n // res))
    sinr, _ = compute_tile(city, spec, grid, (0, 0))
    i, j = 40 // res, 50 // res
    row, col = i * res + (res - 1) / 2, j * res + (res - 1) / 2
    d3 = math.sqrt((col - 10) ** 2 + (row - 10) ** 2 + 35.0**2)
    pl = 28.0 + 22.0 * math.log10(d3) + 20.0 * math.log10(1.8)
    assert float(sinr[0, 60, i, j]) == pytest.approx(46.0 - pl - band.noise_dbm, abs=0.01)
    for r in range(20 // res, 22 // res + 1):
        for c in range(31 // res, 33 // res + 1):
            assert np.isnan(sinr[0, :15, r, c]).all() and np.isfinite(sinr[0, 15:, r, c]).all()
    with pytest.raises(ValueError, match="multiple of resolution_m"):
        MapSpec(city_id=city.city_id, bands=(band,), area=Area(row0=1, row1=n, col0=0, col1=n),
                resolution_m=2)


def test_coarse_map_is_close_to_the_1_m_map_above_the_roofs(city: City) -> None:
    one = MapSpec(city_id=city.city_id, bands=BANDS[1:2], area=city.meta.area, tile=64)
    two = one.model_copy(update={"resolution_m": 2})
    g1, g2 = VolumeGrid.for_city(city, one), VolumeGrid.for_city(city, two)
    s1, _ = TileContext(city, one, g1).compute((0, 0))
    s2, _ = TileContext(city, two, g2).compute((0, 0))
    a = city.meta.area
    agl = g1.z[:, None, None] - city.ground[a.row0 : a.row0 + 64, a.col0 : a.col0 + 64][None]
    up = s1[0][:, 0:64:2, 0:64:2]  # the pixel at each 2 m column's first corner, 0.7 m from its centre
    high = (agl[:, 0:64:2, 0:64:2] >= 40.0) & np.isfinite(up)
    diff = np.abs(up - s2[0][:, :32, :32])[high]
    assert np.median(diff) <= 0.2


def test_map_cost_limits_name_the_field() -> None:
    from covpath.antennas import AntennaModel
    from covpath.bands import DEFAULT_BANDS
    from covpath.city import Area
    from covpath.errors import InputTooLarge
    from covpath.volume import MAX_CELLS, check_map_cost

    area = Area(row0=0, row1=1000, col0=0, col1=1000)
    spec = MapSpec(city_id="0" * 16, bands=tuple(DEFAULT_BANDS.values()), area=area)
    check_map_cost(spec, 19, max_cells=19, max_voxels=3 * 10**6 * 121)  # exactly at both limits
    with pytest.raises(InputTooLarge) as e:
        check_map_cost(spec, 20, max_cells=19)
    assert e.value.field == "city"
    sector = spec.model_copy(update={"antenna": AntennaModel(kind="sector3")})
    with pytest.raises(InputTooLarge) as e:
        check_map_cost(sector, 7, max_cells=20)
    assert e.value.field == "antenna" and "21 cells" in e.value.reason
    with pytest.raises(InputTooLarge) as e:
        check_map_cost(spec, 19, max_voxels=3 * 10**6 * 121 - 1)
    assert e.value.field == "area" and "resolution_m" in e.value.reason
    coarse = spec.model_copy(update={"resolution_m": 5, "area": Area(row0=0, row1=1000, col0=0, col1=1000)})
    check_map_cost(coarse, 19, max_voxels=3 * 200 * 200 * 121)
    with pytest.raises(InputTooLarge):  # the int16 serving array holds at most MAX_CELLS cells
        check_map_cost(sector, MAX_CELLS // 3 + 1, max_cells=10**6)


def _tile_digest() -> str:
    """sha256 of the float32 SINR and serving cells of two tiles of a city with near and far cells, for
    omni and sector3, far field and exact (every SINR kernel runs)."""
    import hashlib

    city = demo_city(700, n_sites=8, seed=3)
    h = hashlib.sha256()
    for kind in ("omni", "sector3"):
        for far in (FarField(radius_m=150.0), None):
            spec = MapSpec(city_id=city.city_id, bands=BANDS, area=city.meta.area, tile=128,
                           antenna=AntennaModel(kind=kind), far_field=far)
            grid = VolumeGrid.for_city(city, spec)
            ctx = TileContext(city, spec, grid)
            for tile in (grid.tiles()[0], grid.tiles()[-1]):
                sinr, serv = ctx.compute(tile)
                h.update(np.ascontiguousarray(sinr).tobytes())
                h.update(np.ascontiguousarray(serv).tobytes())
    return h.hexdigest()


def test_bits_do_not_depend_on_whether_the_kernels_were_compiled_or_loaded(
    fresh_compile: subprocess.Popen | None, tmp_path: Path,
) -> None:
    """A content-addressed map must not depend on the JIT cache (model version 4): a process that loaded
    the kernels from numba's cache and one that compiled them give the same bits. Whichever this process
    did, a second process does the other. The one that compiles afresh (an empty cache) was started when
    the suite was collected (tests/conftest.py), so that its compiling overlaps the other tests."""
    from covpath import _kernels

    here = _tile_digest()
    compiled_here = any(k.stats.cache_misses for k in (_kernels.sinr_tile, _kernels.far_tile))
    if compiled_here or fresh_compile is None:  # compiled here: load there (or no process was started)
        env = dict(os.environ)
        if not compiled_here:
            env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
        code = "from test_volume import _tile_digest; print(_tile_digest())"
        r = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent, env=env,
                           capture_output=True, text=True, timeout=600)
        out, err, rc = r.stdout, r.stderr, r.returncode
    else:
        out, err = fresh_compile.communicate(timeout=600)
        rc = fresh_compile.returncode
    assert rc == 0, err[-2000:]
    assert out.strip().splitlines()[-1] == here, ("compiled here" if compiled_here else "loaded here")
