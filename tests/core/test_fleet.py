"""Fleet deconfliction (covpath.fleet), checked by a checker written apart from the planner: the filed
F3548 intents (lon/lat polygons with shapely, W84 altitude and time intervals) intersect neither each other
nor the external ones, every moment of every flight lies inside its own intent, every zone is kept."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from covpath.airspace.zones import Zone, ZoneSet
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.errors import InvalidInput
from covpath.fleet import FleetRequest, plan_fleet
from covpath.fleet.output import fleet_document, flown_path, missions_zip

T0 = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


def star(cmap: CoverageMap, n: int = 6) -> list[dict[str, Any]]:
    """``n`` missions across the area's centre from evenly spaced directions, all wanting to leave at
    once (15 min windows)."""
    a, city = cmap.area, cmap.city
    c, r = (a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2
    out = []
    for k in range(n):
        th = np.pi * k / n
        c0, r0 = c + 85 * np.cos(th), r + 85 * np.sin(th)
        c1, r1 = c - 85 * np.cos(th), r - 85 * np.sin(th)
        (x0, x1), (y0, y1) = city.grid_to_xy(np.array([c0, c1]), np.array([r0, r1]))
        out.append({"id": f"m{k}", "start": {"x": float(x0), "y": float(y0)}, "goal": {"x": float(x1),
                                                                                      "y": float(y1)},
                    "earliest": T0.isoformat(), "latest": (T0 + timedelta(minutes=15)).isoformat(),
                    "priority": n - k, "speed_mps": 8.0})
    return out


def _volumes(doc: dict[str, Any]) -> list[tuple[Polygon, float, float, datetime, datetime]]:
    def when(v: dict) -> datetime:
        return datetime.fromisoformat(v["value"].replace("Z", "+00:00"))

    return [(Polygon([(q["lng"], q["lat"]) for q in v["volume"]["outline_polygon"]["vertices"]]),
             v["volume"]["altitude_lower"]["value"], v["volume"]["altitude_upper"]["value"],
             when(v["time_start"]), when(v["time_end"])) for v in doc["volumes"]]


def _intersect(a: tuple, b: tuple) -> bool:
    return a[0].intersects(b[0]) and a[1] <= b[2] and b[1] <= a[2] and a[3] <= b[4] and b[3] <= a[4]


def external_intent(cmap: CoverageMap) -> dict[str, Any]:
    """Another operator's intent: a 40 m square at the centre, 0-300 m W84, for the first 3 minutes."""
    a, city = cmap.area, cmap.city
    c, r = (a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2
    xs, ys = city.grid_to_xy(np.array([c - 20, c + 20, c + 20, c - 20]),
                             np.array([r - 20, r - 20, r + 20, r + 20]))
    lon, lat = to_lonlat(city.meta.crs_epsg, np.asarray(xs), np.asarray(ys))
    return {"volumes": [{"volume": {"outline_polygon": {"vertices": [{"lng": float(u), "lat": float(v)}
                                                                     for u, v in zip(lon, lat, strict=True)]},
                                    "altitude_lower": {"value": 0, "reference": "W84", "units": "M"},
                                    "altitude_upper": {"value": 300, "reference": "W84", "units": "M"}},
                         "time_start": {"value": "2026-06-01T10:00:00Z", "format": "RFC3339"},
                         "time_end": {"value": "2026-06-01T10:03:00Z", "format": "RFC3339"}}],
            "off_nominal_volumes": [], "priority": 0}


def test_a_crossing_fleet_files_intents_that_do_not_intersect(small_map: CoverageMap,
                                                              with_geoid: str) -> None:
    city = small_map.city
    a = small_map.area
    x, y = (float(v) for v in city.grid_to_xy(a.col0 + 30, a.row0 + 30))
    ring = ((x - 8, y - 8), (x + 8, y - 8), (x + 8, y + 8), (x - 8, y + 8), (x - 8, y - 8))
    zs = ZoneSet(crs_epsg=city.meta.crs_epsg, zones=(Zone(id="mast", polygons=((ring,),)),))
    req = FleetRequest.parse({"band": "lte1800", "missions": star(small_map), "zones": [zs.zone_set_id],
                              "intents": [external_intent(small_map)], "departure_step_s": 30})
    res = plan_fleet(small_map, req, [(zs.zone_set_id, zs)])
    doc = fleet_document(small_map, res)
    planned = [m for m in doc["missions"] if m["status"] == "planned"]
    assert len(planned) >= 5, [(m["id"], m.get("reason")) for m in doc["missions"]]
    assert doc["summary"]["conflicts"] == 0
    assert any(m["how"] in ("delayed", "rerouted") for m in planned)  # they cannot all go at once
    # the independent check, on the documents as filed
    ext = _volumes(external_intent(small_map))
    mine = {m["id"]: _volumes(m["intent"]) for m in planned}
    ids = list(mine)
    for i, p in enumerate(ids):
        for v in mine[p]:
            assert not any(_intersect(v, w) for w in ext), (p, "external")
            for q in ids[i + 1:]:
                assert not any(_intersect(v, w) for w in mine[q]), (p, q)
    # every moment of every flight inside its own intent; every node outside the zone
    from covpath import geoid

    by_id = res.by_id()
    for p in ids:
        r = by_id[p]
        fl = r.flight
        lon, lat = to_lonlat(31370, fl.x, fl.y)
        h = geoid.ellipsoidal(lon, lat, fl.z)
        for u, v, hh, t in zip(lon[::7], lat[::7], h[::7], fl.t[::7], strict=True):
            at = r.departure + timedelta(seconds=float(t))
            assert any(poly.contains(Point(u, v)) and lo <= hh <= hi and t0 <= at <= t1
                       for poly, lo, hi, t0, t1 in mine[p]), (p, t)
        assert not Polygon(ring).contains(Point(r.path.x[0], r.path.y[0]))
        assert r.path.metrics["airspace"]["violations"] == 0
    # price against flying alone, and the GeoJSON with times
    for m in planned:
        assert m["price"]["delay_s"] >= 0 and m["alone"]["length_m"] > 0
    gj = doc["geojson"]
    assert len(gj["features"]) == len(planned)
    f0 = gj["features"][0]["properties"]
    assert len(f0["times"]) == len(gj["features"][0]["geometry"]["coordinates"])
    assert f0["times"] == sorted(f0["times"])
    json.dumps(doc)  # JSON-ready
    z = missions_zip(res, "plan")
    import io
    import zipfile

    assert sorted(zipfile.ZipFile(io.BytesIO(z)).namelist()) == sorted(f"{p}.plan" for p in ids)
    assert flown_path(by_id[ids[0]]).request.mission.departure == by_id[ids[0]].departure


def test_replanning_after_a_cancellation_plans_nothing_anew(small_map: CoverageMap) -> None:
    missions = star(small_map)
    req = FleetRequest.parse({"band": "lte1800", "missions": missions, "departure_step_s": 30})
    first = plan_fleet(small_map, req)
    fewer = FleetRequest.parse({"band": "lte1800", "missions": missions[1:], "departure_step_s": 30})
    again = plan_fleet(small_map, fewer, previous=first)
    assert all(r.how == "kept" for r in again.results) and sum(r.plans for r in again.results) == 0
    was = first.by_id()
    assert all(r.departure == was[r.id].departure for r in again.results if r.status == "planned")
    later = [{**m, "earliest": (T0 + timedelta(minutes=1)).isoformat()} if m["id"] == "m0" else m
             for m in missions]
    moved = plan_fleet(small_map, FleetRequest.parse({"band": "lte1800", "missions": later,
                                                      "departure_step_s": 30}), previous=first)
    assert moved.by_id()["m0"].how != "kept"  # the changed mission is planned again


def test_the_cell_limit_holds_in_every_slot(small_map: CoverageMap) -> None:
    req = FleetRequest.parse({"band": "lte1800", "missions": star(small_map, 8), "max_uavs_per_cell": 2,
                              "slot_s": 30, "departure_step_s": 30})
    res = plan_fleet(small_map, req)
    count: dict[tuple[int, int], set[str]] = {}
    for r in res.results:
        if r.status != "planned":
            continue
        slots = np.floor(((r.departure - T0).total_seconds() + r.flight.t) / 30.0).astype(int)
        for cell, slot in set(zip(r.serving.tolist(), slots.tolist(), strict=True)):
            if cell >= 0:
                count.setdefault((cell, slot), set()).add(r.id)
    assert max(len(v) for v in count.values()) <= 2
    assert res.cell_load["peak"] <= 2


@pytest.mark.parametrize(("change", "field"), [
    (lambda ms: ms + [dict(ms[0])], "missions[6].id"),
    (lambda ms: [{**ms[0], "latest": (T0 - timedelta(minutes=1)).isoformat()}, *ms[1:]],
     "missions[0].latest"),
    (lambda ms: [{**ms[0], "earliest": "2026-06-01T10:00:00"}, *ms[1:]], "missions[0].earliest"),
    (lambda ms: [{**ms[0], "planner": "dijkstra"}, *ms[1:]], "missions[0].planner"),
    (lambda ms: [{**ms[0], "speed_mps": -1}, *ms[1:]], "missions[0].speed_mps"),
    (lambda ms: [], "missions"),
])
def test_bad_fleets_name_the_mission_and_field(small_map: CoverageMap, change: Any, field: str) -> None:
    with pytest.raises(InvalidInput) as e:
        FleetRequest.parse({"band": "lte1800", "missions": change(star(small_map))})
    assert e.value.field == field, e.value


def test_bad_intents_and_params_name_their_field(small_map: CoverageMap) -> None:
    bad = {"volumes": [{"volume": {"outline_polygon": {"vertices": [{"lng": 3.7, "lat": 51.0}]}}}]}
    req = FleetRequest.parse({"band": "lte1800", "missions": star(small_map, 2), "intents": [bad]})
    with pytest.raises(InvalidInput) as e:
        plan_fleet(small_map, req)
    assert e.value.field.startswith("intents[0].volumes[0]")
    ms = star(small_map, 2)
    ms[1]["params"] = {"c_norm": -5}
    with pytest.raises(InvalidInput) as e:
        plan_fleet(small_map, FleetRequest.parse({"band": "lte1800", "missions": ms}))
    assert e.value.field == "missions[1].params.c_norm"
