"""Planning on built maps: requests, validation errors, per-node data, outputs (docs/design.md 2.7-2.9, 4)."""

from __future__ import annotations

import json
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pyproj import Transformer

from covpath.bands import DEFAULT_BANDS
from covpath.city import Area, City, CityMeta, Site
from covpath.coverage import CoverageMap
from covpath.errors import InfeasiblePosition, InvalidInput, NoFeasiblePath, NotFound, OutsideArea
from covpath.formats import geojson
from covpath.path import PlannedPath
from covpath.planners import PLANNERS, check_passable, feasible_band
from covpath.planning import plan
from covpath.profile import FlightConstraints
from covpath.request import PlanRequest, Position
from covpath.store import Store
from covpath.volume import MapSpec

PLANNER_NAMES = ("straight", "agl22", "och", "caastar")


# -- helpers -------------------------------------------------------------------------------------------------
def open_pixels(cmap: CoverageMap, margin: int = 4) -> np.ndarray:
    """(k, 2) grid (col, row) of area pixels with no building within ``margin`` m."""
    a = cmap.area
    h = (cmap.city.dsm - cmap.city.ground)[a.row0 : a.row1, a.col0 : a.col1] > 0.5
    from scipy.ndimage import binary_dilation

    near = binary_dilation(h, iterations=margin)
    rr, cc = np.nonzero(~near)
    return np.stack([cc + a.col0, rr + a.row0], axis=1).astype(float)


def xy(cmap: CoverageMap, col: float, row: float) -> dict[str, float]:
    x, y = cmap.city.grid_to_xy(col, row)
    return {"x": float(x), "y": float(y)}


@pytest.fixture(scope="module")
def ends(small_map: CoverageMap) -> tuple[dict[str, float], dict[str, float]]:
    """Two open positions far apart (in the map CRS)."""
    pix = open_pixels(small_map)
    a = small_map.area
    i = np.argmin(np.hypot(pix[:, 0] - a.col0, pix[:, 1] - a.row0))
    j = np.argmin(np.hypot(pix[:, 0] - a.col1, pix[:, 1] - a.row1))
    return xy(small_map, *pix[i]), xy(small_map, *pix[j])


def request(start: dict, goal: dict, planner: str = "caastar", **kw) -> PlanRequest:
    return PlanRequest(band=kw.pop("band", "nr3500"), planner=planner, start=start, goal=goal, **kw)


# -- requests ------------------------------------------------------------------------------------------------
def test_position_forms_and_errors() -> None:
    assert Position(x=1.0, y=2.0).agl is None
    assert Position(lon=3.7, lat=51.0, agl=30.0).z is None
    cases = [({"x": 1.0}, "start.y"), ({"lat": 51.0}, "start.lon"), ({}, "start.x"),
             ({"x": 1.0, "y": 2.0, "lon": 3.0, "lat": 4.0}, "start.lon"),
             ({"x": 1.0, "y": 2.0, "agl": 10.0, "z": 30.0}, "start.z"),
             ({"lon": 200.0, "lat": 4.0}, "start.lon"), ({"x": float("inf"), "y": 0.0}, "start.x"),
             ({"x": 1.0, "y": 2.0, "agl": -1.0}, "start.agl")]
    for pos, field in cases:
        with pytest.raises(InvalidInput) as e:
            PlanRequest.parse({"band": "nr3500", "start": pos, "goal": {"x": 0.0, "y": 0.0}})
        assert e.value.field == field, pos


def test_request_params_are_validated_and_normalised() -> None:
    a = request({"x": 0.0, "y": 0.0}, {"x": 5.0, "y": 5.0})
    b = request({"x": 0.0, "y": 0.0}, {"x": 5.0, "y": 5.0},
                params={"c_norm": 1.5, "sinr_threshold_db": -3, "allow_backward": False})
    assert a.params == b.params == {"sinr_threshold_db": -3.0, "c_norm": 1.5, "allow_backward": False}
    assert a.cache_key("m1") == b.cache_key("m1")
    with pytest.raises(InvalidInput) as e:
        PlanRequest.parse({"band": "nr3500", "start": {"x": 0, "y": 0}, "goal": {"x": 1, "y": 1},
                           "params": {"c_norm": 0}})
    assert e.value.field == "params.c_norm"
    with pytest.raises(InvalidInput) as e:
        PlanRequest.parse({"band": "nr3500", "planner": "och", "start": {"x": 0, "y": 0},
                           "goal": {"x": 1, "y": 1}, "params": {"c_norm": 2}})
    assert e.value.field == "params.c_norm"  # och has no parameters
    with pytest.raises(InvalidInput) as e:
        PlanRequest.parse({"band": "nr3500", "planner": "dijkstra", "start": {"x": 0, "y": 0},
                           "goal": {"x": 1, "y": 1}})
    assert e.value.field == "planner"


def test_request_json_round_trip_and_cache_key() -> None:
    req = request({"lon": 3.71, "lat": 51.07, "agl": 25.0}, {"x": 104_500.0, "y": 196_000.0, "z": 40.0},
                  params={"allow_backward": True}, constraints=FlightConstraints(ceiling_agl=100.0))
    again = PlanRequest.parse(req.model_dump_json())
    assert again == req and again.cache_key("m") == req.cache_key("m")
    assert isinstance(again.planner_params.allow_backward, bool) and again.planner_params.allow_backward
    keys = {
        req.cache_key("m"),
        req.cache_key("other-map"),
        req.model_copy(update={"band": "lte1800"}).cache_key("m"),
        PlanRequest.parse({**req.model_dump(), "params": {}}).cache_key("m"),
        PlanRequest.parse({**req.model_dump(), "goal": {"x": 104_500.0, "y": 196_001.0}}).cache_key("m"),
        PlanRequest.parse({**req.model_dump(), "constraints": {}}).cache_key("m"),
        PlanRequest.parse({**req.model_dump(), "planner": "och", "params": {}}).cache_key("m"),
    }
    assert len(keys) == 7


# -- plan() --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("planner", PLANNER_NAMES)
def test_plan_on_a_built_map(small_map: CoverageMap, ends, planner: str) -> None:
    start, goal = ends
    p = plan(small_map, request(start, goal, planner))
    assert isinstance(p, PlannedPath) and p.planner == planner and p.band == "nr3500"
    m = p.n_nodes
    for arr in (p.x, p.y, p.lon, p.lat, p.amsl, p.agl, p.sinr_db, p.serving, p.sample, p.level):
        assert arr.shape == (m,)
    assert (p.x[0], p.y[0]) == pytest.approx((start["x"], start["y"]))
    assert (p.x[-1], p.y[-1]) == pytest.approx((goal["x"], goal["y"]))
    # default altitude: the lowest feasible one at both ends
    for k, pos in ((0, start), (-1, goal)):
        col, row = small_map.city.xy_to_grid(pos["x"], pos["y"])
        _, _, floor, _ = small_map.column_limits(np.array([col]), np.array([row]))
        assert floor[0] <= p.amsl[k] < floor[0] + 1
    # per-node data agree with the map
    for k in np.linspace(0, m - 1, 7).astype(int):
        col, row = small_map.city.xy_to_grid(p.x[k], p.y[k])
        s, c = small_map.point("nr3500", float(col), float(row), float(p.amsl[k]))
        assert p.sinr_db[k] == pytest.approx(s, abs=1e-6) and p.serving[k] == c
        ground = small_map.city.ground[int(np.rint(row)), int(np.rint(col))]
        assert p.amsl[k] - p.agl[k] == pytest.approx(ground, abs=1e-4)
    assert set(p.serving_cell) <= set(small_map.attrs["cells"])
    back = Transformer.from_crs("EPSG:4326", f"EPSG:{small_map.city.meta.crs_epsg}", always_xy=True)
    bx, by = back.transform(p.lon, p.lat)
    assert np.allclose(bx, p.x, atol=1e-3) and np.allclose(by, p.y, atol=1e-3)
    met = p.metrics
    assert met["n_nodes"] == m and met["length_m"] > 0
    assert met["mean_sinr_db"] == pytest.approx(float(np.mean(p.sinr_db.astype(float))))
    if planner == "straight":
        assert met["length_normalised"] == 1.0
    else:  # may be a little below 1: diagonal climbs are shorter than the straight path's vertical ones
        assert met["length_normalised"] >= 0.9
    json.dumps(geojson.feature(p))


def test_lonlat_and_altitudes(small_map: CoverageMap, ends) -> None:
    start, goal = ends
    to_ll = Transformer.from_crs(f"EPSG:{small_map.city.meta.crs_epsg}", "EPSG:4326", always_xy=True)
    lon0, lat0 = to_ll.transform(start["x"], start["y"])
    lon1, lat1 = to_ll.transform(goal["x"], goal["y"])
    a = plan(small_map, request(start, goal))
    b = plan(small_map, request({"lon": lon0, "lat": lat0}, {"lon": lon1, "lat": lat1}))
    assert small_map.locate(Position(lon=lon0, lat=lat0), "start") == pytest.approx(
        small_map.locate(Position(**start), "start"), abs=1e-3)
    assert (b.x[0], b.y[0], b.x[-1], b.y[-1]) == pytest.approx(
        (start["x"], start["y"], goal["x"], goal["y"]), abs=1e-3)
    assert b.metrics["length_m"] == pytest.approx(a.metrics["length_m"], rel=0.02)
    c = plan(small_map, request({**start, "agl": 40.0}, {**goal, "agl": 25.0}, "straight"))
    assert c.agl[0] == pytest.approx(40.0, abs=0.5) and c.agl[-1] == pytest.approx(25.0, abs=0.5)
    z = float(a.amsl[0]) + 7.0
    d = plan(small_map, request({**start, "z": z}, goal, "agl22"))
    assert d.amsl[0] == pytest.approx(z, abs=0.5)


def test_position_errors_name_the_field_and_the_reason(small_map: CoverageMap, ends) -> None:
    start, goal = ends
    x0, y0 = small_map.city.grid_to_xy(small_map.area.col0, small_map.area.row0)
    cases = [
        ({"x": float(x0) - 20.0, "y": float(y0)}, goal, OutsideArea, "start", "outside the map's area"),
        (start, {"x": float(x0), "y": float(y0) + 30.0}, OutsideArea, "goal", "outside the map's area"),
        ({**start, "agl": 200.0}, goal, InfeasiblePosition, "start.agl", "above the ceiling"),
        ({**start, "agl": 4.0}, goal, InfeasiblePosition, "start.agl", "below the minimum"),
        (start, {**goal, "z": -50.0}, InfeasiblePosition, "goal.z", "below the ground"),
    ]
    # a building: inside it, and just above its roof (in the guard zone)
    a = small_map.area
    h = small_map.city.dsm - small_map.city.ground
    rr, cc = np.nonzero(h[a.row0 + 5 : a.row1 - 5, a.col0 + 5 : a.col1 - 5] > 12.0)
    r, c = rr[len(rr) // 2] + a.row0 + 5, cc[len(cc) // 2] + a.col0 + 5
    roof = float(small_map.city.dsm[r, c])
    on_roof = xy(small_map, c, r)
    cases += [
        ({**on_roof, "z": roof - 2.0}, goal, InfeasiblePosition, "start.z", "inside a building"),
        (start, {**on_roof, "z": roof + 1.0}, InfeasiblePosition, "goal.z", "guard zone"),
    ]
    for s, g, err, field, reason in cases:
        with pytest.raises(err) as e:
            plan(small_map, request(s, g))
        assert e.value.field == field and reason in e.value.reason, (field, e.value)
    # the lowest feasible altitude over the roof is fine: above the roof's guard zone
    p = plan(small_map, request(on_roof, goal, "straight"))
    assert p.amsl[0] >= roof + 3.0
    with pytest.raises(NotFound) as e:
        plan(small_map, request(start, goal, band="wifi24"))
    assert e.value.field == "band"


def test_no_feasible_path_is_an_error_not_an_empty_path(small_map: CoverageMap) -> None:
    low = FlightConstraints(ceiling_agl=14.0)  # any building above 1 m blocks
    pix = open_pixels(small_map)
    rng = np.random.default_rng(0)
    for _ in range(200):
        i, j = rng.integers(0, len(pix), 2)
        req = request(xy(small_map, *pix[i]), xy(small_map, *pix[j]), constraints=low)
        col0, row0 = pix[i]
        col1, row1 = pix[j]
        prof = small_map.profile("nr3500", (col0, row0), (col1, row1), low)
        try:
            check_passable(prof, *feasible_band(prof))
        except NoFeasiblePath:
            break
    else:
        pytest.fail("no blocked line found")
    for planner in PLANNER_NAMES:
        with pytest.raises(NoFeasiblePath, match="no feasible altitude"):
            plan(small_map, request(req.start, req.goal, planner, constraints=low))


# -- outputs -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planned(small_map: CoverageMap, ends) -> PlannedPath:
    return plan(small_map, request(*ends, "och"))


def test_waypoints_describe_the_same_flight(planned: PlannedPath) -> None:
    w = planned.waypoints()
    assert w[0] == 0 and w[-1] == planned.n_nodes - 1 and len(w) < planned.n_nodes
    # every node lies on the segment between the waypoints around it
    for a, b in zip(w[:-1], w[1:], strict=True):
        t = np.linspace(0.0, 1.0, b - a + 1)
        for arr in (planned.sample, planned.level):
            assert np.allclose(arr[a : b + 1], arr[a] + t * (arr[b] - arr[a]))


def test_geojson_heights_above_the_ellipsoid(planned: PlannedPath, with_geoid: str) -> None:
    """With the EGM96 grid, coordinate heights are ellipsoidal as RFC 7946 says: AMSL + N (here ~45.5 m
    at Ghent)."""
    from covpath import geoid

    g = json.loads(json.dumps(geojson.feature(planned)))
    coords = np.array(g["geometry"]["coordinates"])
    n = geoid.undulation(planned.lon, planned.lat)
    assert n.min() > 40 and n.max() < 50
    assert np.allclose(coords[:, 2], planned.amsl + n, atol=0.01)
    pr = g["properties"]
    assert pr["vertical_reference"] == "WGS 84 ellipsoid" and "EGM96" in pr["vertical_reference_note"]
    assert np.allclose(pr["amsl"], planned.amsl, atol=0.01) and "crs" not in pr


def test_geojson(planned: PlannedPath, without_geoid: None) -> None:
    g = json.loads(json.dumps(geojson.feature(planned)))
    assert g["type"] == "Feature" and g["geometry"]["type"] == "LineString"
    coords = np.array(g["geometry"]["coordinates"])
    assert coords.shape == (planned.n_nodes, 3)
    assert np.allclose(coords[:, 0], planned.lon, atol=1e-7)
    assert np.allclose(coords[:, 2], planned.amsl, atol=0.01)
    pr = g["properties"]
    assert pr["vertical_reference"] == "AMSL" and "crs" not in pr and pr["map_crs"] == "EPSG:31370"
    assert pr["mission"]["items"] == len(planned.mission_nodes())
    for key in ("agl", "amsl", "sinr_db", "serving_cell"):
        assert len(pr[key]) == planned.n_nodes
    assert np.allclose(np.array(pr["amsl"]) - np.array(pr["agl"]), planned.amsl - planned.agl, atol=0.02)
    assert pr["metrics"] == planned.metrics and pr["band"] == "nr3500" and pr["planner"] == "och"
    assert pr["map_id"] == planned.map_id


# -- properties on random small cities -----------------------------------------------------------------------
def tiny_city(seed: int) -> City:
    rng = np.random.default_rng(seed)
    n = 56
    yy, xx = np.mgrid[0:n, 0:n]
    ground = (5.0 + 0.04 * xx + 0.03 * yy + rng.uniform(-0.3, 0.3)).astype(np.float32)
    dsm = ground.copy()
    for _ in range(int(rng.integers(2, 9))):
        r, c = rng.integers(0, n - 4, 2)
        dsm[r : r + rng.integers(3, 14), c : c + rng.integers(3, 14)] += rng.uniform(4.0, 70.0)
    x0, y0 = 104_000.0, 196_500.0
    sites = tuple(
        Site(id=f"S{k}", x=x0 + float(rng.uniform(3, n - 3)), y=y0 - float(rng.uniform(3, n - 3)),
             height_agl=float(rng.uniform(20, 40)))
        for k in range(int(rng.integers(1, 4)))
    )
    meta = CityMeta(name="tiny", crs_epsg=31370, transform=(1.0, 0.0, x0, 0.0, -1.0, y0), shape=(n, n),
                    sites=sites, area=Area(row0=0, row1=n, col0=0, col1=n))
    return City(meta, dsm, ground)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.lists(st.floats(0.0, 55.0), min_size=4, max_size=4))
@example(seed=1, pts=[0.0, 0.0, 1.5, 23.0])  # caa3d once descended through its goal's pixel column
def test_random_cities_every_path_feasible_connected_and_where_asked(seed: int, pts: list[float]) -> None:
    city = tiny_city(seed)
    with tempfile.TemporaryDirectory() as d:
        store = Store(d)
        spec = MapSpec(city_id=city.city_id, bands=(DEFAULT_BANDS["lte1800"],), area=city.meta.area, tile=16)
        cmap = store.open_map(store.build_map(city, spec))
        start, goal = xy(cmap, pts[0], pts[1]), xy(cmap, pts[2], pts[3])
        for name in PLANNERS:
            for params in ([{}, {"allow_backward": True}] if name == "caastar" else [{}]):
                req = request(start, goal, name, band="lte1800", params=params)
                try:
                    p = plan(cmap, req)
                except (InfeasiblePosition, NoFeasiblePath):
                    continue  # a start/goal over a tower, or a line that no path can follow
                assert (p.x[0], p.y[0], p.x[-1], p.y[-1]) == pytest.approx(
                    (start["x"], start["y"], goal["x"], goal["y"]))
                # feasible: checked against the map's own column limits at every node
                col, row = cmap.city.xy_to_grid(p.x, p.y)
                _, surface, floor, ceiling = cmap.column_limits(col, row)
                assert np.all(p.amsl >= floor) and np.all(p.amsl <= ceiling) and np.all(p.amsl > surface)
                assert np.isfinite(p.sinr_db).all() and (p.serving >= 0).all()
                # the lowest feasible altitude at both ends
                assert p.amsl[0] - floor[0] < 1.0 and p.amsl[-1] - floor[-1] < 1.0
                # neighbours: at most one profile step horizontally, 1 m vertically, never in place
                dh = np.hypot(np.diff(p.x), np.diff(p.y))
                dz = np.abs(np.diff(p.amsl))
                step = np.hypot(goal["x"] - start["x"], goal["y"] - start["y"]) / max(
                    int(p.sample.max()), 1)
                # caa3d leaves the profile: 26-neighbours on the 1 m grid (the ends at the exact points)
                hmax = np.sqrt(2.0) + 1.0 if name == "caa3d" else step
                assert np.all(dh <= hmax + 1e-6) and np.all(dz <= 1.0 + 1e-6) and np.all(dh + dz > 0)
