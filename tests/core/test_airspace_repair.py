"""Repair of missions planned elsewhere (covpath.airspace.repair): only the failing spans change, the
zones are left, the file comes back in its own format."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest

from covpath.airspace.repair import OUTPUT_FORMAT, repair_route
from covpath.airspace.zones import Zone, ZoneSet
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.formats import FORMATS
from covpath.loaders.missions import read_mission
from covpath.planning import plan
from covpath.request import PlanRequest


def _setup(small_map: CoverageMap) -> tuple[bytes, list[tuple[str, ZoneSet]], np.ndarray]:
    a, city = small_map.area, small_map.city
    r = (a.row0 + a.row1) / 2
    x, y = city.grid_to_xy(np.array([a.col0 + 8.0, a.col1 - 9.0]), np.array([r, r]))
    lon, lat = to_lonlat(city.meta.crs_epsg, np.asarray(x), np.asarray(y))
    cx, cy = float(np.mean(x)), float(np.mean(y))
    h = 12.0
    ring = ((cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h), (cx - h, cy - h))
    zs = ZoneSet(crs_epsg=city.meta.crs_epsg, zones=(Zone(id="h", polygons=((ring,),)),))
    coords = [[float(lon[0]), float(lat[0]), 45.0], [float(lon[1]), float(lat[1]), 45.0]]
    line = json.dumps({"type": "Feature", "properties": {"altitude_reference": "AGL"},
                       "geometry": {"type": "LineString", "coordinates": coords}}).encode()
    return line, [(zs.zone_set_id, zs)], np.array(ring)


@pytest.mark.parametrize("planner", ["caa3d", "caastar"])
def test_a_zone_crossing_is_repaired_and_the_rest_kept(small_map: CoverageMap, planner: str) -> None:
    line, sets, ring = _setup(small_map)
    m = read_mission(line, "m.geojson")
    out = repair_route(small_map, "lte1800", m, sets, planner=planner, corridor_m=80.0, margin_m=20.0)
    assert out["before"]["violations"]["geozone"] == 1
    assert out["after"]["violations"]["geozone"] == 0, out["spans"]
    assert [s["result"] for s in out["spans"]] == ["re-planned"]
    assert 0 < out["changed_share"] < 0.8
    assert out["after"]["length_m"] > out["before"]["length_m"]  # around the zone
    back = read_mission(base64.b64decode(out["mission"]["base64"]), out["mission"]["filename"])
    assert back.format == "geojson" and len(back.points) > 2
    # the ends are kept where they were
    assert back.points[0].lon == pytest.approx(m.points[0].lon, abs=1e-6)
    assert back.points[-1].lat == pytest.approx(m.points[-1].lat, abs=1e-6)


def test_a_clean_mission_comes_back_unchanged(small_map: CoverageMap) -> None:
    a, city = small_map.area, small_map.city
    x0, y0 = city.grid_to_xy(a.col0 + 8, a.row0 + 10)
    x1, y1 = city.grid_to_xy(a.col1 - 9, a.row1 - 12)
    req = PlanRequest(band="lte1800", planner="caastar", start={"x": float(x0), "y": float(y0)},
                      goal={"x": float(x1), "y": float(y1)})
    p = plan(small_map, req)
    for fmt in ("plan", "waypoints", "wpml"):
        m = read_mission(FORMATS[fmt].render(p), "m" + FORMATS[fmt].extension)
        out = repair_route(small_map, "lte1800", m)
        if out["before"]["outage_spans"] == 0 and not sum(out["before"]["violations"].values()):
            assert out["spans"] == [] and out["changed_share"] == 0
        assert out["mission"]["format"] == OUTPUT_FORMAT[m.format]
        back = read_mission(base64.b64decode(out["mission"]["base64"]), out["mission"]["filename"])
        assert back.format == m.format
        assert abs(out["after"]["length_m"] - out["before"]["length_m"]) < 0.05 * out["before"]["length_m"]
