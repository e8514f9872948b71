"""Checking missions planned elsewhere (covpath.airspace.check): covpath's own missions, written in every
mission format and read back, fly as planned; a mission across a zone is caught, with its times."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from covpath.airspace.check import check_route
from covpath.airspace.space import compile_airspace
from covpath.airspace.zones import TimeWindow, Zone, ZoneSet
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.errors import Unavailable
from covpath.formats import FORMATS
from covpath.loaders.missions import read_mission
from covpath.planning import plan
from covpath.request import PlanRequest

T0 = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


@pytest.fixture(scope="module")
def planned(small_map: CoverageMap):  # noqa: ANN201 - PlannedPath
    a, city = small_map.area, small_map.city
    x0, y0 = city.grid_to_xy(a.col0 + 8, a.row0 + 10)
    x1, y1 = city.grid_to_xy(a.col1 - 9, a.row1 - 12)
    req = PlanRequest(band="lte1800", planner="caastar", start={"x": float(x0), "y": float(y0)},
                      goal={"x": float(x1), "y": float(y1)})
    return plan(small_map, req)


@pytest.mark.parametrize("fmt", ["plan", "waypoints", "wpml", "kml", "gpx", "geojson"])
def test_a_planned_mission_flies_as_planned(small_map: CoverageMap, planned, fmt: str) -> None:  # noqa: ANN001
    m = read_mission(FORMATS[fmt].render(planned), "m" + FORMATS[fmt].extension)
    out = check_route(small_map, "lte1800", m)
    got, want = out["metrics"], planned.metrics
    assert out["violations"] == [], out["violations"]  # the planner kept every constraint
    # the autopilot formats add the vertical take-off and landing legs: up to 2 x 30 m more
    extra = float(planned.agl[0] + planned.agl[-1])
    assert want["length_m"] - 2.0 <= got["length_m"] <= want["length_m"] + extra + 2.0
    assert abs(got["mean_sinr_db"] - want["mean_sinr_db"]) < 1.5
    assert out["samples"] >= got["length_m"]  # densified at 1 m
    assert len(out["profile"]["distance_m"]) == len(out["profile"]["sinr_db"])


def _line(small_map: CoverageMap, agl: float, ref: str = "home") -> bytes:
    a, city = small_map.area, small_map.city
    r = (a.row0 + a.row1) / 2
    x, y = city.grid_to_xy(np.array([a.col0 + 5.0, a.col1 - 6.0]), np.array([r, r]))
    lon, lat = to_lonlat(city.meta.crs_epsg, np.asarray(x), np.asarray(y))
    coords = [[float(lon[0]), float(lat[0]), agl], [float(lon[1]), float(lat[1]), agl]]
    return json.dumps({"type": "Feature", "properties": {"altitude_reference": ref},
                       "geometry": {"type": "LineString", "coordinates": coords}}).encode()


def test_a_zone_on_the_way_is_a_violation_span_with_times(small_map: CoverageMap) -> None:
    a, city = small_map.area, small_map.city
    c, r = (a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2
    x, y = (float(v) for v in city.grid_to_xy(c, r))
    ring = ((x - 10, y - 10), (x + 10, y - 10), (x + 10, y + 10), (x - 10, y + 10), (x - 10, y - 10))
    later = TimeWindow(start=T0 + timedelta(hours=1))
    zs = ZoneSet(crs_epsg=city.meta.crs_epsg, zones=(Zone(id="now", polygons=((ring,),)),
                                                    Zone(id="later", polygons=((ring,),), windows=(later,))))
    air = compile_airspace(city, [(zs.zone_set_id, zs)], (), T0, T0 + timedelta(days=1), 0.0)
    m = read_mission(_line(small_map, 60.0, "agl"), "m.geojson")
    out = check_route(small_map, "lte1800", m, airspace=air, departure=T0, speed_mps=5.0)
    geo = [v for v in out["violations"] if v["kind"] == "geozone"]
    assert [v["zone"] for v in geo] == ["now"]  # 'later' is not active while the drone passes
    assert 19 <= geo[0]["length_m"] <= 21 and geo[0]["time"][0].startswith("2026-06-01T10:00")
    t_in = datetime.fromisoformat(geo[0]["time"][0])
    assert abs((t_in - T0).total_seconds() - geo[0]["from"]["distance_m"] / 5.0) < 1.0
    # without a departure every time-limited zone counts
    out = check_route(small_map, "lte1800", m, airspace=air)
    assert sorted(v["zone"] for v in out["violations"] if v["kind"] == "geozone") == ["later", "now"]
    assert out["violation_count"]["geozone"] == 2


def test_constraint_violations_and_bad_altitudes(small_map: CoverageMap, without_geoid: None) -> None:
    low = check_route(small_map, "lte1800", read_mission(_line(small_map, 3.0, "agl"), "m.geojson"))
    kinds = {v["kind"] for v in low["violations"]}
    assert "min_agl" in kinds
    high = check_route(small_map, "lte1800", read_mission(_line(small_map, 150.0, "agl"), "m.geojson"))
    assert {v["kind"] for v in high["violations"]} == {"ceiling"}
    flat = read_mission(_line(small_map, 40.0, "agl").replace(b'"agl"', b'"AGL"'), "m.geojson")
    assert check_route(small_map, "lte1800", flat)["metrics"]["length_m"] > 150
    with pytest.raises(Unavailable) as e:  # ellipsoidal heights need the geoid grid
        check_route(small_map, "lte1800", read_mission(_line(small_map, 80.0, "WGS84"), "m.geojson"))
    assert e.value.field.startswith("points[")
