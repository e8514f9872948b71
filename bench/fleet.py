"""Fleet benchmark: 200 missions over an hour on the demo map, 20 external F3548 intents, 10 geozones.

Plans the fleet (:func:`covpath.fleet.plan_fleet`) with caastar, then caa3d, then caastar with
``max_uavs_per_cell`` = 3; checks the output with the independent conflict check
(:func:`covpath.fleet.conflicts`, shapely) and reports the price of deconfliction against each mission
flown alone, and the time to re-plan after cancelling one mission. Prints the figures and, with
``--write``, puts them in bench/RESULTS.md ("## Fleets").
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from shapely.geometry import LineString

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from _results import demo_map, machine, write_section  # noqa: E402

from covpath.airspace.zones import Circle, Zone, ZoneSet  # noqa: E402
from covpath.crs import to_lonlat  # noqa: E402
from covpath.evaluation import sample_pairs  # noqa: E402
from covpath.fleet import FleetRequest, conflicts, plan_fleet  # noqa: E402
from covpath.fleet.output import fleet_document  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Fleets (bench/fleet.py)"
T0 = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


def scenario(cmap, n: int, seed: int = 5) -> tuple[list[dict], list[dict], ZoneSet]:  # noqa: ANN001
    """``n`` missions between evaluation pairs whose ends are clear of the zones, leaving uniformly over
    an hour with 15 min windows and
    priorities 0-2; 20 external intents (other operators' flights: a 300-600 m track +- 20 m, 20-60 m
    above the ground, 3 min each); 10 static zones (circles of 20-40 m, ground to 120 m AGL)."""
    from covpath import geoid

    rng = np.random.default_rng(seed)
    city, a = cmap.city, cmap.area
    zones = []
    for k in range(10):
        c, r = rng.uniform(a.col0 + 60, a.col1 - 60), rng.uniform(a.row0 + 60, a.row1 - 60)
        x, y = (float(v) for v in city.grid_to_xy(c, r))
        zones.append(Zone(id=f"z{k}", circle=Circle(center=(x, y), radius_m=float(rng.uniform(20, 40))),
                          upper_m=120.0))
    zs = ZoneSet(name="bench-10", crs_epsg=int(city.meta.crs_epsg), zones=tuple(zones))
    centres = np.array([city.xy_to_grid(*z.circle.center) for z in zones])
    radii = np.array([z.circle.radius_m for z in zones]) + 15.0  # the 10 m buffer and a margin

    def clear(c: float, r: float) -> bool:
        return bool(np.all(np.hypot(centres[:, 0] - c, centres[:, 1] - r) > radii))

    pairs = [p for p in sample_pairs(cmap, 3 * n, seed=seed) if clear(p[0], p[1]) and clear(p[2], p[3])][:n]
    missions = []
    for k, (c0, r0, c1, r1) in enumerate(pairs):
        (x0, x1), (y0, y1) = city.grid_to_xy(np.array([c0, c1]), np.array([r0, r1]))
        e = T0 + timedelta(seconds=float(rng.uniform(0, 3600)))
        missions.append({"id": f"m{k:03d}", "start": {"x": float(x0), "y": float(y0)},
                         "goal": {"x": float(x1), "y": float(y1)}, "earliest": e.isoformat(),
                         "latest": (e + timedelta(minutes=15)).isoformat(),
                         "priority": int(rng.integers(0, 3)), "speed_mps": 10.0})
    intents = []
    for _k in range(20):  # other operators' flights: a 300-600 m track +- 20 m, 20-60 m above ground, 3 min
        c, r = rng.uniform(a.col0 + 100, a.col1 - 100), rng.uniform(a.row0 + 100, a.row1 - 100)
        th, half = rng.uniform(0, np.pi), rng.uniform(150, 300)
        track = LineString([(c - half * np.cos(th), r - half * np.sin(th)), (c + half * np.cos(th),
                                                                            r + half * np.sin(th))])
        ring = np.asarray(track.buffer(20.0, quad_segs=4).exterior.coords)[:-1]
        xs, ys = city.grid_to_xy(ring[:, 0], ring[:, 1])
        lon, lat = to_lonlat(int(city.meta.crs_epsg), np.asarray(xs), np.asarray(ys))
        g = float(city.ground[int(r), int(c)]) + float(geoid.undulation(lon[0], lat[0]))
        t = T0 + timedelta(seconds=float(rng.uniform(0, 3600)))
        verts = [{"lng": float(u), "lat": float(v)} for u, v in zip(lon, lat, strict=True)]
        intents.append({"volumes": [{"volume": {
            "outline_polygon": {"vertices": verts},
            "altitude_lower": {"value": round(g + 20, 2), "reference": "W84", "units": "M"},
            "altitude_upper": {"value": round(g + 60, 2), "reference": "W84", "units": "M"}},
            "time_start": {"value": t.isoformat().replace("+00:00", "Z"), "format": "RFC3339"},
            "time_end": {"value": (t + timedelta(minutes=3)).isoformat().replace("+00:00", "Z"),
                         "format": "RFC3339"}}], "off_nominal_volumes": [], "priority": 0})
    return missions, intents, zs


def run(cmap, body: dict, sets, say, label: str):  # noqa: ANN001, ANN201
    req = FleetRequest.parse(body)
    t = time.perf_counter()
    res = plan_fleet(cmap, req, sets)
    dt = time.perf_counter() - t
    doc = fleet_document(cmap, res)
    sm = doc["summary"]
    own = [v for r in res.results for v in r.volumes]
    bad = len(conflicts(own, res.external))
    unplanned = [m for m in doc["missions"] if m["status"] != "planned"]
    endpoint = sum(1 for m in unplanned if m["reason"] and "inside geozone" in m["reason"])

    def fmt(s: dict | None, d: int = 1) -> str:
        return "-" if s is None else f"{s['mean']:.{d}f} / {s['p95']:.{d}f}"

    say(f"| {label} | {dt:.1f} | {sm['planned']} of {sm['missions']} ({100 * sm['planned_share']:.1f} %) | "
        f"{endpoint} | {sm['how']['alone']} / {sm['how']['delayed']} / {sm['how']['layer']} / "
        f"{sm['how']['rerouted']} | "
        f"{fmt(sm['delay_s'])} | {fmt(sm['length_change_m'])} | {fmt(sm['outage_change'], 4)} | "
        f"{bad} | {doc['cell_load']['peak']} | {sm['plans']} |")
    return req, res, dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "data" / "store"))
    ap.add_argument("--missions", type=int, default=200)
    ap.add_argument("--no-caa3d", action="store_true")
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    from debian_support import find_egm96

    got = find_egm96(Path(tempfile.gettempdir()) / "covpath-bench-proj")
    if got is None:
        print("the external intents need the EGM96 grid (Debian proj-data)", file=sys.stderr)
        return 2
    os.environ["COVPATH_GEOID_DIR"] = got
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    cmap = demo_map(args.store)
    missions, intents, zs = scenario(cmap, args.missions)
    sets = [(zs.zone_set_id, zs)]
    base = {"band": "lte1800", "missions": missions, "intents": intents, "zones": [zs.zone_set_id]}
    say(machine())
    say()
    say(f"Demo map {cmap.map_id}, lte1800: {args.missions} missions between evaluation pairs (seed 5), "
        f"leaving uniformly over one hour with 15 min windows, priorities 0-2, 10 m/s, PX4 profile; 20 "
        f"external intents (other operators' flights: 300-600 m tracks +- 20 m, 20-60 m above the ground, "
        f"3 min each); 10 geozones "
        f"(circles of 20-40 m radius, ground to 120 m AGL). Separation 20 m / 10 m / 30 s, 15 s volumes, "
        f"departures every 60 s. Price against the same mission flown alone at its earliest departure "
        f"(mean / p95 over the planned missions).")
    say()
    say("| run | time s | planned | not planned: endpoint in a zone | alone / delayed / layer / re-routed | "
        "delay s | length change m | outage change | conflicts (independent check) | peak UAVs per cell "
        "and slot | plans |")
    say("|---|---|---|---|---|---|---|---|---|---|---|")
    req, res, dt = run(cmap, base, sets, say, "caastar")
    if not args.no_caa3d:
        run(cmap, {**base, "missions": [{**m, "planner": "caa3d"} for m in missions]}, sets, say, "caa3d")
    run(cmap, {**base, "max_uavs_per_cell": 3}, sets, say, "caastar, max 3 UAVs per cell")
    # re-plan after cancelling one mission (a planned one in the middle of the priority order)
    victim = next(r.id for r in res.results[len(res.results) // 2:] if r.status == "planned")
    fewer = FleetRequest.parse({**base, "missions": [m for m in missions if m["id"] != victim]})
    t = time.perf_counter()
    again = plan_fleet(cmap, fewer, sets, previous=res)
    dt2 = time.perf_counter() - t
    kept = sum(r.how == "kept" for r in again.results)
    say()
    say(f"Re-plan after cancelling {victim}: {dt2:.2f} s ({100 * dt2 / dt:.1f} % of the fleet's {dt:.1f} s); "
        f"{kept} of {len(again.results)} missions kept as they were, "
        f"{sum(r.plans for r in again.results)} plans.")
    if args.write:
        write_section(SECTION, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
