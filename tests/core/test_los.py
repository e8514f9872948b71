"""Horizon maps against hand-made cases and exact 1 m ray marching (docs/design.md 2.2)."""

import numpy as np
import pytest

from covpath.city import Area, City, CityMeta, Site
from covpath.demo import demo_city
from covpath.los import horizon_heights, horizon_heights_raymarch, los_agreement


def _flat_city(dsm: np.ndarray, sites: list[Site]) -> City:
    rows, cols = dsm.shape
    meta = CityMeta(
        name="t", shape=(rows, cols), area=Area(row0=0, row1=rows, col0=0, col1=cols), sites=tuple(sites)
    )
    return City(meta, dsm, np.zeros_like(dsm))


def test_single_wall_by_hand() -> None:
    # site at col 2, row 10, antenna 20 m; a 30 m wall along col 12; flat ground at 0
    dsm = np.zeros((21, 40), np.float32)
    dsm[:, 12] = 30.0
    site = Site(id="a", x=2.5, y=-10.5, height_agl=20.0)
    h = horizon_heights(_flat_city(dsm, [site]))[0]
    # behind the wall on the site's row: H = 20 + D * (30 - 20) / 10
    for col in (13, 20, 39):
        assert h[10, col] == pytest.approx(20.0 + (col - 2) * 1.0, abs=1e-4)
    # in front of the wall nothing blocks (the antenna is above the flat ground)
    assert (h[10, 3:12] < 0.0).all()


def test_no_obstacles_everything_visible() -> None:
    dsm = np.zeros((30, 30), np.float32)
    h = horizon_heights(_flat_city(dsm, [Site(id="a", x=15.5, y=-15.5, height_agl=10.0)]))[0]
    assert (h <= 0.0).all()


def test_los_monotone_in_height() -> None:
    city = demo_city(240, n_sites=2, seed=3)
    h = horizon_heights(city)
    z = np.arange(0, 140, dtype=np.float32)
    los = z[:, None, None] >= h[0][None]
    # once LoS, LoS above: no column has a LoS voxel below an NLoS voxel
    assert not (los[:-1] & ~los[1:]).any()


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_agreement_with_ray_marching(seed: int) -> None:
    city = demo_city(260, n_sites=3, seed=seed)
    a = city.meta.area
    fast = horizon_heights(city)
    exact = horizon_heights_raymarch(city, step=1.0)
    z = np.arange(np.floor(city.ground.min()), city.ground.max() + 121, dtype=np.float32)
    share = los_agreement(fast, exact, city.dsm[a.row0 : a.row1, a.col0 : a.col1], z)
    assert share >= 0.995, f"LoS agreement {share:.4%} below the 99.5 % bar"


def test_site_cell_and_neighbours_see_everything() -> None:
    city = demo_city(200, n_sites=2, seed=6)
    full = Area(row0=0, row1=200, col0=0, col1=200)
    fast = horizon_heights(city, full)
    ref = horizon_heights_raymarch(city, full)
    for k, (c, r, _z) in enumerate(city.site_grid()):
        ri, ci = int(round(r)), int(round(c))
        assert (fast[k, ri - 1 : ri + 2, ci - 1 : ci + 2] <= -1e29).all()
        assert (ref[k, ri - 1 : ri + 2, ci - 1 : ci + 2] <= -1e29).all()


def test_agreement_fractional_sites_whole_dsm() -> None:
    base = demo_city(240, n_sites=3, seed=9)
    sites = tuple(s.model_copy(update={"x": s.x + 0.37, "y": s.y - 0.21}) for s in base.meta.sites)
    full = Area(row0=0, row1=240, col0=0, col1=240)
    city = City(base.meta.model_copy(update={"sites": sites, "area": full}), base.dsm, base.ground)
    z = np.arange(np.floor(city.ground.min()), city.ground.max() + 121, dtype=np.float32)
    share = los_agreement(horizon_heights(city), horizon_heights_raymarch(city), city.dsm, z)
    assert share >= 0.995


def test_a_box_gives_the_bits_of_the_whole_area() -> None:
    # tiles compute their own horizons: the ray tree of a site does not depend on the box it serves
    city = demo_city(360, n_sites=5, seed=4)
    a = city.meta.area
    whole = horizon_heights(city)
    from covpath import _kernels

    boxes = ((a.row0, a.col0, 37, 64), (a.row0 + 100, a.col0 + 150, 64, 29), (a.row1 - 8, a.col1 - 8, 8, 8))
    for r0, c0, h, w in boxes:
        box = _kernels.horizon_maps(city.dsm, city.site_grid(), r0, r0 + h, c0, c0 + w)
        assert np.array_equal(box, whole[:, r0 - a.row0 : r0 - a.row0 + h, c0 - a.col0 : c0 - a.col0 + w])
