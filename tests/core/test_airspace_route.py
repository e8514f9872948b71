"""The 2D route around closed columns (covpath.airspace.route) on hand-made level rasters."""

from __future__ import annotations

import numpy as np
import pytest

from covpath.airspace.route import cell_rasters, route_around
from covpath.errors import NoFeasiblePath
from covpath.profile import sample_polyline


def _open(ny: int = 120, nx: int = 160) -> tuple[np.ndarray, np.ndarray]:
    return np.full((ny, nx), 10, np.int16), np.full((ny, nx), 100, np.int16)


def _samples_open(lo: np.ndarray, hi: np.ndarray, pts: list[tuple[float, float]]) -> bool:
    cols, rows, _ = sample_polyline(pts)
    ri, ci = np.rint(rows).astype(int), np.rint(cols).astype(int)
    return bool(np.all(lo[ri, ci] <= hi[ri, ci]))


def test_cells_take_the_intersection_of_their_pixels() -> None:
    lo, hi = _open(8, 8)
    lo[1, 1], hi[6, 7] = 50, 40
    cl, ch = cell_rasters(lo, hi, 4)
    assert cl.tolist() == [[50, 10], [10, 10]] and ch.tolist() == [[100, 100], [100, 40]]
    cl, ch = cell_rasters(lo[:7, :6], hi[:7, :6], 4)  # edge cells from their real pixels only
    assert cl.shape == (2, 2) and ch[1, 1] == 100


def test_a_straight_open_line_is_one_segment() -> None:
    lo, hi = _open()
    assert route_around(lo, hi, (0, 0), (5.0, 60.0), (150.0, 60.0)) == [(5.0, 60.0), (150.0, 60.0)]


def test_the_route_goes_around_a_wall_and_keeps_every_sample_open() -> None:
    lo, hi = _open()
    lo[10:120, 70:90] = 200  # a wall from the bottom edge up to row 10
    pts = route_around(lo, hi, (0, 0), (5.0, 100.0), (150.0, 100.0))
    assert pts[0] == (5.0, 100.0) and pts[-1] == (150.0, 100.0) and len(pts) >= 3
    assert _samples_open(lo, hi, pts)
    assert min(p[1] for p in pts) < 10  # over the wall's end
    length = sum(np.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts[:-1], pts[1:], strict=True))
    assert length < 1.1 * (np.hypot(70, 95) + 20 + np.hypot(60, 95))  # near the shortest way round


def test_origin_offsets_and_height_steps() -> None:
    lo, hi = _open()
    lo[:, 70:90] = 101  # closed everywhere ...
    lo[50:60, 70:90] = 60  # ... but a gate, whose band overlaps its neighbours'
    pts = route_around(lo, hi, (1000, 2000), (2005.0, 1020.0), (2150.0, 1100.0))
    local = [(c - 2000, r - 1000) for c, r in pts]
    assert _samples_open(lo, hi, local)
    lo[50:60, 70:90], hi[50:60, 70:90] = 60, 60  # a 1-level gate next to 10..100: still overlapping
    route_around(lo, hi, (0, 0), (5.0, 20.0), (150.0, 100.0))


def test_no_route_raises() -> None:
    lo, hi = _open()
    lo[:, 70:74] = 200
    with pytest.raises(NoFeasiblePath, match="no ground track"):
        route_around(lo, hi, (0, 0), (5.0, 20.0), (150.0, 100.0))
