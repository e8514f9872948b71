"""Tests of covpath.loaders.ground: estimating the bare terrain under a DSM (docs/design.md 2.1)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from loaders_support import assert_invalid

from covpath.errors import InvalidInput
from covpath.loaders import estimate_ground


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
