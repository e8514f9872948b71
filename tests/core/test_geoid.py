"""Tests of covpath.geoid: EGM96 undulations from PROJ's grid, against PROJ itself and published values."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest

from covpath import geoid


def test_undulation_agrees_with_proj_and_published_values(with_geoid: str) -> None:
    assert geoid.undulation(0.0, 0.0) == pytest.approx(17.16, abs=0.01)  # EGM96 at (0, 0): 17.16 m
    rng = np.random.default_rng(3)
    lon = rng.uniform(-180, 180, 200)
    lat = rng.uniform(-89, 89, 200)
    pyproj.datadir.append_data_dir(with_geoid)
    t = pyproj.Transformer.from_crs("EPSG:9707", "EPSG:4979", always_xy=True)  # WGS 84 + EGM96 height
    _, _, h = t.transform(lon, lat, np.zeros_like(lon))
    np.testing.assert_allclose(geoid.undulation(lon, lat), h, atol=1e-3)
    assert geoid.undulation(-180.0, 0.0) == pytest.approx(geoid.undulation(180.0, 0.0))
    brussels = geoid.ellipsoidal([4.35], [50.85], [10.0])
    np.testing.assert_allclose(brussels, 10.0 + geoid.undulation(4.35, 50.85))


def test_the_packaged_grid_is_the_gtx_grid_to_half_a_centimetre(with_geoid: str,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    gtx = geoid.available()
    assert gtx is not None and gtx.name == geoid.GRID_NAME
    monkeypatch.setattr(geoid, "_candidates", lambda: [geoid.PACKAGED])
    assert geoid.available() == geoid.PACKAGED
    packed, at = geoid._grid(str(geoid.PACKAGED))
    full, at_gtx = geoid._grid(str(gtx))
    assert at == at_gtx and packed.shape == full.shape == (721, 1440)
    assert np.abs(packed - full).max() <= 0.005 + 1e-9


def test_the_packaged_grid_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(geoid, "_candidates", lambda: [geoid.PACKAGED])  # a machine without PROJ's data
    assert geoid.undulation(0.0, 0.0) == pytest.approx(17.16, abs=0.01)  # EGM96 at (0, 0): 17.16 m
    assert geoid.undulation(4.35, 50.85) == pytest.approx(45.6, abs=0.3)  # Brussels: ~45.6 m


def test_without_the_grid(without_geoid: None) -> None:
    assert geoid.available() is None
    with pytest.raises(FileNotFoundError, match="proj-data"):
        geoid.undulation(0.0, 0.0)
