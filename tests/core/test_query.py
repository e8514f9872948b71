"""Point queries (covpath.query): the voxel's SINR, serving cell, outage and feasibility, and errors."""

from __future__ import annotations

import json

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


def test_section_is_the_full_resolution_profile(small_map) -> None:  # noqa: ANN001
    from covpath.query import section

    a = small_map.area
    c, f = small_map.city.meta.transform[2], small_map.city.meta.transform[5]
    start = Position(x=c + a.col0 + 5.5, y=f - a.row0 - 5.5)
    goal = Position(x=c + a.col1 - 5.5, y=f - a.row1 + 5.5)
    doc = section(small_map, "nr3500", start, goal)
    n, nz = doc["samples"], doc["levels"]
    length = float(np.hypot(goal.x - start.x, goal.y - start.y))
    assert abs((n - 1) * doc["step_m"] - length) < 0.05 and 0.9 < doc["step_m"] <= 1.01
    assert len(doc["sinr_db"]) == n and len(doc["sinr_db"][0]) == nz and len(doc["serving"][0]) == nz
    assert doc["x"][0] == start.x and doc["y"][-1] == goal.y and doc["lon"] is not None
    assert all(s >= g - 1e-6 for s, g in zip(doc["surface"], doc["ground"], strict=True))
    assert all(fl >= s for fl, s in zip(doc["floor"], doc["surface"], strict=True))
    json.dumps(doc)  # plain JSON
    for i in (0, n // 3, n - 1):  # every sample's column is the point query's
        k = 30
        z = doc["z0"] + k
        ans = point(small_map, "nr3500", Position(x=doc["x"][i], y=doc["y"][i]), z - doc["ground"][i])
        if ans["sinr_db"] is None:
            assert doc["sinr_db"][i][k] is None
        else:
            assert abs(doc["sinr_db"][i][k] - ans["sinr_db"]) <= 0.006
