"""Geozones on a map's grid (covpath.airspace.space): what every planner is kept out of, checked with
the zones' exact shapes (shapely), not with the rasterised masks the planners use."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from covpath.airspace.space import compile_airspace
from covpath.airspace.zones import TimeWindow, Zone, ZoneSet
from covpath.city import City
from covpath.coverage import CoverageMap
from covpath.errors import InfeasiblePosition, NoFeasiblePath
from covpath.planners import PLANNERS
from covpath.planning import plan
from covpath.request import PlanRequest

T0 = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


def square(city: City, col: float, row: float, half: float) -> tuple:
    """A closed ring (map CRS) of the square of half-side ``half`` m centred on grid ``(col, row)``."""
    x, y = (float(v) for v in city.grid_to_xy(col, row))
    return ((x - half, y - half), (x + half, y - half), (x + half, y + half), (x - half, y + half),
            (x - half, y - half))


def zone_set(city: City, *zones: Zone) -> tuple[str, ZoneSet]:
    zs = ZoneSet(crs_epsg=city.meta.crs_epsg, zones=zones)
    return zs.zone_set_id, zs


def box(city: City, zid: str, col: float, row: float, half: float, **kw) -> Zone:
    return Zone(id=zid, polygons=((square(city, col, row, half),),), **kw)


def ends(cmap: CoverageMap) -> tuple[dict, dict]:
    a = cmap.area
    r = (a.row0 + a.row1) / 2
    x0, y0 = cmap.city.grid_to_xy(a.col0 + 8, r)
    x1, y1 = cmap.city.grid_to_xy(a.col1 - 9, r)
    return {"x": float(x0), "y": float(y0)}, {"x": float(x1), "y": float(y1)}


def centre(cmap: CoverageMap) -> tuple[float, float]:
    a = cmap.area
    return (a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2


def test_apply_removes_the_zone_from_each_column(small_map: CoverageMap) -> None:
    city = small_map.city
    c, r = centre(small_map)
    low = box(city, "low", c, r, 5, lower_m=0, upper_m=40)  # ground to 40 m AGL: fly above it
    sid, zs = zone_set(city, low)
    air = compile_airspace(city, [(sid, zs)], buffer_m=0.0)
    g = float(city.ground[int(r), int(c)])
    f, ce, closed = air.apply(np.array([c]), np.array([r]), np.array([g + 10.0]), np.array([g + 120.0]))
    assert f[0] > g + 40 and f[0] < g + 40.01 and ce[0] == pytest.approx(g + 120) and closed[0] == -1
    high = box(city, "high", c, r, 5, lower_m=60, upper_m=500)  # above 60 m: fly below it
    air = compile_airspace(city, [zone_set(city, high)], buffer_m=0.0)
    f, ce, _ = air.apply(np.array([c]), np.array([r]), np.array([g + 10.0]), np.array([g + 120.0]))
    assert f[0] == pytest.approx(g + 10) and g + 59.99 < ce[0] < g + 60
    full = box(city, "full", c, r, 5)
    air = compile_airspace(city, [zone_set(city, full)], buffer_m=0.0)
    f, ce, closed = air.apply(np.array([c, c + 30]), np.array([r, r]), np.full(2, g + 10.0),
                              np.full(2, g + 120))
    assert f[0] > ce[0] and closed[0] == 0 and closed[1] == -1 and f[1] == pytest.approx(g + 10)


def test_which_zones_count(small_map: CoverageMap) -> None:
    city = small_map.city
    c, r = centre(small_map)
    zones = (box(city, "p", c, r, 5), box(city, "auth", c, r, 5, restriction="REQ_AUTHORISATION"),
             box(city, "info", c, r, 5, restriction="NO_RESTRICTION"),
             box(city, "later", c, r, 5, windows=(TimeWindow(start=T0 + timedelta(hours=2)),)),
             box(city, "daily", c, r, 5, windows=(TimeWindow(days=("MON",), daily_start="09:00",
                                                               daily_end="11:00"),)))
    sets = [zone_set(city, *zones)]
    # 2026-06-01 is a Monday: 'daily' is active at 10:00 UTC; 'later' starts at 12:00
    air = compile_airspace(city, sets, authorised=["auth"], t0=T0, t1=T0 + timedelta(minutes=10))
    assert [pz.zone.id for pz in air.zones] == ["p", "daily"]
    assert dict((z.id, why) for z, why in air.ignored) == {
        "auth": "authorised", "info": "informative (NO_RESTRICTION)", "later": "not active during the flight"}
    # without times, every time-limited zone counts (conservative)
    assert [pz.zone.id for pz in compile_airspace(city, sets).zones] == ["p", "auth", "later", "daily"]


def test_buffer_and_mask_cover_the_exact_shape(small_map: CoverageMap) -> None:
    city = small_map.city
    c, r = centre(small_map)
    centre_xy = tuple(float(v) for v in city.grid_to_xy(c, r))
    circle = Zone(id="c", circle={"center": centre_xy, "radius_m": 20.0})
    air = compile_airspace(city, [zone_set(city, circle)], buffer_m=10.0)
    pz = air.zones[0]
    rng = np.random.default_rng(1)
    pts = np.stack([c + rng.uniform(-40, 40, 5000), r + rng.uniform(-40, 40, 5000)], axis=1)
    hit, _lo, _up = pz.at(pts[:, 0], pts[:, 1])
    d = np.hypot(pts[:, 0] - c, pts[:, 1] - r)
    assert hit[d <= 30.0].all()  # inside radius + buffer: always in a marked pixel
    assert not hit[d > 30.0 + 1.5].any()  # a touched pixel reaches at most a pixel's diagonal further


@pytest.mark.parametrize("planner", list(PLANNERS))
def test_every_planner_routes_around_a_zone_on_the_line(small_map: CoverageMap, planner: str) -> None:
    city = small_map.city
    c, r = centre(small_map)
    sid, zs = zone_set(city, box(city, "wall", c, r, 25))
    start, goal = ends(small_map)
    req = PlanRequest(band="nr3500", planner=planner, start=start, goal=goal, zones=(sid,))
    p = plan(small_map, req, zone_sets=[(sid, zs)])
    air = p.metrics["airspace"]
    assert air["violations"] == 0 and air["zones"] == [f"{sid}/wall"] and air["route"]
    assert air["track_length_m"] > air["direct_length_m"]
    # an independent check: no node inside the zone's square plus its buffer (shapely on map x/y)
    from shapely.geometry import Polygon

    sq = Polygon(square(city, c, r, 25)).buffer(10.0 - 1e-6)
    import shapely

    assert not shapely.contains_xy(sq, p.x, p.y).any()
    if p.mission is not None:  # the mission's straight legs too, at 0.5 m
        nodes = p.mission.nodes
        for i, j in zip(nodes[:-1], nodes[1:], strict=True):
            t = np.linspace(0, 1, int(np.hypot(p.x[j] - p.x[i], p.y[j] - p.y[i]) * 2) + 2)
            xs, ys = p.x[i] + t * (p.x[j] - p.x[i]), p.y[i] + t * (p.y[j] - p.y[i])
            assert not shapely.contains_xy(sq, xs, ys).any()


def test_without_zones_on_the_line_the_path_is_todays(small_map: CoverageMap) -> None:
    city = small_map.city
    a = small_map.area
    sid, zs = zone_set(city, box(city, "aside", a.col0 + 20, a.row0 + 15, 5))
    start, goal = ends(small_map)
    for planner in ("caastar", "caa3d", "och"):
        base = plan(small_map, PlanRequest(band="lte1800", planner=planner, start=start, goal=goal))
        req = PlanRequest(band="lte1800", planner=planner, start=start, goal=goal, zones=(sid,))
        got = plan(small_map, req, zone_sets=[(sid, zs)])
        if planner != "caa3d":  # the 3D corridor reaches the zone: caa3d may differ, only there
            np.testing.assert_array_equal(base.x, got.x)
            np.testing.assert_array_equal(base.amsl, got.amsl)
            assert base.metrics["mean_sinr_db"] == got.metrics["mean_sinr_db"]
        assert got.metrics["airspace"]["route"] == []


def test_endpoint_in_a_zone_and_no_route_name_the_zone(small_map: CoverageMap) -> None:
    city = small_map.city
    start, goal = ends(small_map)
    sc, sr = (float(v) for v in city.xy_to_grid(start["x"], start["y"]))
    sid, zs = zone_set(city, box(city, "home", sc, sr, 3, name="prison"))
    with pytest.raises(InfeasiblePosition, match="'home' \\(prison\\)") as e:
        plan(small_map, PlanRequest(band="lte1800", start=start, goal=goal, zones=(sid,)),
             zone_sets=[(sid, zs)])
    assert e.value.field == "start"
    a = small_map.area
    c = (a.col0 + a.col1) / 2
    ny, nx = city.dsm.shape
    x0, y0 = (float(v) for v in city.grid_to_xy(c - 2, ny + 5))
    x1, y1 = (float(v) for v in city.grid_to_xy(c + 2, -5))
    wall = ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))  # across the whole map
    sid, zs = zone_set(city, Zone(id="wall", polygons=((wall,),)))
    with pytest.raises(NoFeasiblePath, match="no route around geozone 'wall'"):
        plan(small_map, PlanRequest(band="lte1800", start=start, goal=goal, zones=(sid,)),
             zone_sets=[(sid, zs)])


def test_a_given_route_is_followed(small_map: CoverageMap) -> None:
    city = small_map.city
    start, goal = ends(small_map)
    a = small_map.area
    vx, vy = (float(v) for v in city.grid_to_xy((a.col0 + a.col1) / 2, a.row0 + 20))
    for planner in ("caastar", "caa3d"):
        p = plan(small_map, PlanRequest(band="lte1800", planner=planner, start=start, goal=goal,
                                        route=({"x": vx, "y": vy},)))
        assert p.metrics["airspace"]["route"] == [[round(vx, 2), round(vy, 2)]]
        if planner == "caastar":  # on the route's profile: passes through the route point
            assert np.min(np.hypot(p.x - vx, p.y - vy)) < 1.0


def test_level_rasters_with_zones_keep_only_levels_outside_them(small_map: CoverageMap) -> None:
    from covpath.planning import level_rasters

    city = small_map.city
    c, r = centre(small_map)
    zones = (box(city, "a", c, r, 20, lower_m=0, upper_m=35),
             box(city, "b", c + 30, r, 15, lower_m=50, upper_m=500),
             box(city, "m", c - 40, r + 20, 10, lower_m=30, upper_m=45))
    air = compile_airspace(city, [zone_set(city, *zones)], buffer_m=5.0)
    _g, lo, hi = level_rasters(small_map, airspace=air)
    a = small_map.area
    z = small_map.z
    rows, cols = np.mgrid[a.row0:a.row1, a.col0:a.col1]
    _g2, _s, f, ce = small_map.column_limits(cols.ravel().astype(float), rows.ravel().astype(float),
                                             airspace=air)
    lo_x = np.searchsorted(z, f, side="left").reshape(lo.shape)
    hi_x = (np.searchsorted(z, ce, side="right") - 1).reshape(lo.shape)
    open_ = lo <= hi
    assert np.all(lo_x[open_] <= lo[open_]) and np.all(hi[open_] <= hi_x[open_])  # a subset of the exact
    open_x = lo_x <= hi_x
    assert not (open_ & ~open_x).any() and (open_ == open_x).mean() > 0.999
    assert (lo[open_] == lo_x[open_]).mean() > 0.999 and (hi[open_] == hi_x[open_]).mean() > 0.999
    for k in np.flatnonzero(open_.ravel())[::97]:  # no kept level inside a zone (exact shapes)
        i, j = divmod(int(k), lo.shape[1])
        levels = z[lo[i, j] : hi[i, j] + 1]
        at = (np.full(levels.shape, cols[i, j], float), np.full(levels.shape, rows[i, j], float))
        assert not air.violations(*at, levels)
