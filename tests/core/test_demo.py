"""The built-in demo city (docs/design.md 2.1)."""

import hashlib

import numpy as np
import pytest

from covpath.demo import demo_city


@pytest.fixture(scope="module")
def demo():
    return demo_city()


def test_deterministic_bytes(demo) -> None:
    again = demo_city()
    assert hashlib.sha256(demo.dsm.tobytes()).digest() == hashlib.sha256(again.dsm.tobytes()).digest()
    assert demo.city_id == again.city_id
    assert demo_city(seed=8).city_id != demo.city_id


def test_shape_area_sites(demo) -> None:
    assert demo.dsm.shape == (1500, 1500)
    a = demo.meta.area
    assert (a.row0, a.row1, a.col0, a.col1) == (250, 1250, 250, 1250)
    assert len(demo.meta.sites) == 19
    assert demo.meta.crs_epsg == 31370


def test_site_layout(demo) -> None:
    sg = demo.site_grid()
    d = np.hypot(sg[:, None, 0] - sg[None, :, 0], sg[:, None, 1] - sg[None, :, 1])
    d[np.eye(len(sg), dtype=bool)] = np.inf
    # Poisson disc at >= 150 m, then each site moves <= 30 m to the tallest roof nearby
    assert d.min() >= 150.0 - 2 * 30.0 * np.sqrt(2)
    for (c, r, z), site in zip(sg, demo.meta.sites, strict=True):
        roof = float(demo.dsm[int(round(r)), int(round(c))])
        ground = float(demo.ground[int(round(r)), int(round(c))])
        assert z >= roof + 4.0 - 1e-3, f"{site.id} antenna less than 4 m above its roof"
        assert z - ground >= 20.0 - 1e-3


def test_buildings_and_terrain(demo) -> None:
    h = demo.dsm - demo.ground
    built = h[h > 0.5]
    assert 0.25 < built.size / h.size < 0.6
    share_6_30 = np.mean((built >= 6.0 - 1e-3) & (built <= 30.0 + 1e-3))
    assert share_6_30 > 0.95
    assert 40.0 <= built.max() <= 80.0
    relief = float(demo.ground.max() - demo.ground.min())
    assert 1.0 < relief < 10.0
