"""Point queries (covpath.query): the voxel's SINR, serving cell, outage and feasibility, and errors."""

from __future__ import annotations

import numpy as np
import pytest

from covpath.coverage import CoverageMap
from covpath.errors import OutsideArea
from covpath.metrics import OUTAGE_DB
from covpath.query import point
from covpath.request import Position


def test_point_is_the_voxel_of_the_volume(small_map: CoverageMap) -> None:
    a, city = small_map.area, small_map.city
    sinr, serving = small_map.volume("nr3500")
    h = city.dsm - city.ground
    rows, cols = np.nonzero(h[a.row0 : a.row1, a.col0 : a.col1] > 5.0)  # a roof: inside at 2 m AGL
    roof = (int(rows[0]), int(cols[0]))
    for (r, c), agl in (((10, 20), 60.0), ((57, 33), 15.0), (roof, 2.0)):
        x, y = city.grid_to_xy(a.col0 + c, a.row0 + r)
        got = point(small_map, "nr3500", Position(x=float(x), y=float(y)), agl)
        z = float(city.ground[a.row0 + r, a.col0 + c]) + agl
        k = int(round(z - small_map.z0))
        want = float(sinr[r, c, k])
        assert got["z_amsl"] == pytest.approx(z) and got["agl"] == agl
        if np.isnan(want):
            assert got["inside_obstacle"] and got["sinr_db"] is None and got["outage"] is None
            assert not got["feasible"]
            continue
        assert got["sinr_db"] == pytest.approx(want, abs=1e-3)
        assert got["serving_cell"] == small_map.cells[int(serving[r, c, k])]
        assert got["outage"] == (want <= OUTAGE_DB) and not got["inside_obstacle"]
    assert point(small_map, "nr3500", Position(x=float(x), y=float(y)), 2.0)["inside_obstacle"]


def test_point_outside_the_area_names_the_field(small_map: CoverageMap) -> None:
    with pytest.raises(OutsideArea) as e:
        point(small_map, "nr3500", Position(x=0.0, y=0.0), 30.0)
    assert e.value.field == "position"
