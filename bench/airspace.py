"""Airspace benchmark: the demo map with 20 random geozones (5 time-limited), every planner.

Measures, on the demo map (3 bands):

- the evaluation's seeded pairs planned with and without the zones (the same pairs): per planner the
  share of pairs flown (an endpoint inside a zone, or no route around, is not), the detour (ground track
  over the direct line), the change of mean SINR and of outage probability, and the nodes inside a zone
  (exact shapes, :meth:`covpath.airspace.space.Airspace.violations`; must be 0);
- warm ``plan`` times with the 20 zones on 1 km lines whose direct line crosses a zone (caastar, caa3d);
- a warm ``check_route`` of a 5 km lawn-mower mission (GeoJSON, 40 m above home).

Prints the figures and, with ``--write``, puts them in bench/RESULTS.md ("## Airspace").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import demo_map, machine, write_section  # noqa: E402

from covpath.airspace.check import check_route  # noqa: E402
from covpath.airspace.space import compile_airspace  # noqa: E402
from covpath.airspace.zones import Circle, TimeWindow, Zone, ZoneSet  # noqa: E402
from covpath.errors import NoFeasiblePath  # noqa: E402
from covpath.evaluation import VARIANTS, evaluate  # noqa: E402
from covpath.evaluation.run import variant_by_name  # noqa: E402
from covpath.loaders.missions import read_mission  # noqa: E402
from covpath.planning import plan  # noqa: E402
from covpath.request import PlanRequest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Airspace (bench/airspace.py)"
DEPARTURE = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


def random_zones(cmap, n: int = 20, n_timed: int = 5, seed: int = 3) -> ZoneSet:  # noqa: ANN001
    """``n`` seeded zones inside the area: circles (radius 15-50 m) and rectangles (30-120 m a side),
    ground to 120 m AGL or from 40-70 m AGL up; ``n_timed`` of them active for one hour within the
    three hours after :data:`DEPARTURE`."""
    rng = np.random.default_rng(seed)
    a, city = cmap.area, cmap.city
    zones = []
    for k in range(n):
        c = rng.uniform(a.col0 + 60, a.col1 - 60)
        r = rng.uniform(a.row0 + 60, a.row1 - 60)
        x, y = (float(v) for v in city.grid_to_xy(c, r))
        lower, upper = (0.0, 120.0) if rng.random() < 0.7 else (float(rng.uniform(40, 70)), 500.0)
        windows = ()
        if k < n_timed:
            t0 = DEPARTURE + timedelta(minutes=float(rng.uniform(-30, 150)))
            windows = (TimeWindow(start=t0, end=t0 + timedelta(hours=1)),)
        common = {"id": f"z{k:02d}", "lower_m": lower, "upper_m": upper, "windows": windows}
        if rng.random() < 0.5:
            zones.append(Zone(circle=Circle(center=(x, y), radius_m=float(rng.uniform(15, 50))), **common))
        else:
            hw, hh = rng.uniform(15, 60, 2)
            ring = ((x - hw, y - hh), (x + hw, y - hh), (x + hw, y + hh), (x - hw, y + hh), (x - hw, y - hh))
            zones.append(Zone(polygons=((ring,),), **common))
    return ZoneSet(name="bench-20", crs_epsg=int(city.meta.crs_epsg), zones=tuple(zones))


def crossing_lines(cmap, air, n: int, seed: int = 5) -> list[tuple[dict, dict]]:  # noqa: ANN001
    """``n`` seeded 1 km lines whose direct line crosses a zone's buffer, endpoints outside every zone."""
    import shapely
    from shapely.geometry import LineString

    a, city = cmap.area, cmap.city
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        c0, r0 = rng.uniform(a.col0 + 5, a.col1 - 6), rng.uniform(a.row0 + 5, a.row1 - 6)
        th = rng.uniform(0, 2 * np.pi)
        c1, r1 = c0 + 1000 * np.cos(th), r0 + 1000 * np.sin(th)
        if not (a.col0 + 5 <= c1 <= a.col1 - 6 and a.row0 + 5 <= r1 <= a.row1 - 6):
            continue
        if air.violations(np.array([c0, c1]), np.array([r0, r1]), np.array([50.0, 50.0]), buffered=True):
            continue
        line = LineString([(c0, r0), (c1, r1)])
        if not any(shapely.intersects(line, pz.buffered) for pz in air.zones):
            continue
        (x0, x1), (y0, y1) = city.grid_to_xy(np.array([c0, c1]), np.array([r0, r1]))
        out.append(({"x": float(x0), "y": float(y0)}, {"x": float(x1), "y": float(y1)}))
    return out


def lawnmower(cmap, length_m: float = 5000.0) -> bytes:  # noqa: ANN001
    """A GeoJSON LineString of about ``length_m`` in back-and-forth legs 40 m above home."""
    from covpath.crs import to_lonlat

    a, city = cmap.area, cmap.city
    c0, c1 = a.col0 + 50, a.col1 - 51
    pts, r, sign = [], a.row0 + 50.0, 1
    total = 0.0
    while total < length_m and r < a.row1 - 51:
        ends = (c0, c1) if sign > 0 else (c1, c0)
        pts += [(ends[0], r), (ends[1], r)]
        total += abs(c1 - c0) + 100
        r += 100.0
        sign = -sign
    cols, rows = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    x, y = city.grid_to_xy(cols, rows)
    lon, lat = to_lonlat(int(city.meta.crs_epsg), np.asarray(x), np.asarray(y))
    coords = [[float(u), float(v), 40.0] for u, v in zip(lon, lat, strict=True)]
    return json.dumps({"type": "Feature", "properties": {"altitude_reference": "home"},
                       "geometry": {"type": "LineString", "coordinates": coords}}).encode()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "data" / "store"))
    ap.add_argument("--pairs", type=int, default=3000)
    ap.add_argument("--caa3d", action="store_true", help="evaluate caa3d too (slower)")
    ap.add_argument("--lines", type=int, default=20, help="1 km crossing lines per planner for the timings")
    ap.add_argument("--repairs", type=int, default=300, help="straight-line missions with outage to repair")
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    args = ap.parse_args()
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    cmap = demo_map(args.store)
    zs = random_zones(cmap)
    sid = zs.zone_set_id
    sets = [(sid, zs)]
    window = (DEPARTURE, DEPARTURE + timedelta(minutes=20))
    air = compile_airspace(cmap.city, sets, (), *window)
    say(f"{machine()}")
    say()
    say(f"Demo map {cmap.map_id}, 20 random zones (set {sid}, seed 3: 70 % ground-120 m AGL, 30 % from "
        f"40-70 m AGL up; 5 time-limited), departure {DEPARTURE:%Y-%m-%d %H:%M} UTC, 20 min window: "
        f"{len(air.zones)} zones enforced, {len(air.ignored)} not active; buffer {air.buffer_m:g} m.")
    say()
    variants = VARIANTS + ((variant_by_name("caa3d"),) if args.caa3d else ())
    t0 = time.perf_counter()
    base = evaluate(cmap, args.pairs, variants=variants)
    t_base = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = evaluate(cmap, args.pairs, variants=variants, airspace=air)
    t_zone = time.perf_counter() - t0
    flown = ev.flown
    direct = np.hypot(ev.pairs[:, 2] - ev.pairs[:, 0], ev.pairs[:, 3] - ev.pairs[:, 1])
    detour = ev.track_m[flown] / direct[flown]
    say(f"### {args.pairs} evaluation pairs, with and without the zones (same pairs)")
    say()
    say(f"Evaluation without zones {t_base:.1f} s, with zones {t_zone:.1f} s. Pairs flown with zones: "
        f"{flown.sum()} of {args.pairs} ({100 * flown.mean():.1f} %); not flown: {int(ev.no_route.sum())} "
        f"without a ground track around the zones, {int((~flown & ~ev.no_route).sum())} with an endpoint "
        f"inside a zone; ground track / direct line: mean {detour.mean():.4f}, p95 "
        f"{np.percentile(detour, 95):.4f}, max {detour.max():.3f}; {int((detour > 1.0001).sum())} pairs "
        f"re-routed.")
    say()
    say("Per planner and band, over the pairs it planned both ways (`straight` finds no single level "
        "under a zone on some flown pairs: `not planned`):")
    say()
    say("| planner | band | not planned | mean SINR dB (no zones -> zones) | outage % (no zones -> zones) | "
        "length m per pair | nodes inside a zone |")
    say("|---|---|---|---|---|---|---|")
    for vi, var in enumerate(variants):
        for bi, band in enumerate(ev.bands):
            both = flown & ~ev.unplanned[vi, bi]

            def mean_sinr(e, sel=both, vi=vi, bi=bi) -> float:  # noqa: ANN001
                return float(e.sinr_sum[vi, bi, sel].sum() / e.nodes[vi, bi, sel].sum())

            def outage(e, sel=both, vi=vi, bi=bi) -> float:  # noqa: ANN001
                return float(100 * e.outage_nodes[vi, bi, sel].sum() / e.nodes[vi, bi, sel].sum())

            lb, lz = base.length_m[vi, bi, both].mean(), ev.length_m[vi, bi, both].mean()
            say(f"| {var.name} | {band} | {int((flown & ev.unplanned[vi, bi]).sum())} | "
                f"{mean_sinr(base):.2f} -> {mean_sinr(ev):.2f} | "
                f"{outage(base):.2f} -> {outage(ev):.2f} | {lb:.1f} -> {lz:.1f} | "
                f"{int(ev.zone_violations[vi, bi].sum())} |")
    say()
    lines_ = crossing_lines(cmap, air, args.lines)
    say(f"### Warm plans with the 20 zones: {len(lines_)} seeded 1 km lines crossing a zone, band nr3500")
    say()
    say("| planner | median ms | p95 ms | max ms | re-routed | no path | nodes inside a zone |")
    say("|---|---|---|---|---|---|---|")
    for planner in ("straight", "caastar", "caa3d"):
        ts, rerouted, bad, failed = [], 0, 0, 0
        for start, goal in lines_:
            req = PlanRequest(band="nr3500", planner=planner, start=start, goal=goal, zones=(sid,),
                              mission={"departure": DEPARTURE})
            try:
                plan(cmap, req, zone_sets=sets)  # warm: the map's chunks, the zones' rasters
            except NoFeasiblePath:
                failed += 1
                continue
            t = time.perf_counter()
            p = plan(cmap, req, zone_sets=sets)
            ts.append(time.perf_counter() - t)
            rerouted += bool(p.metrics["airspace"]["route"])
            bad += p.metrics["airspace"]["violations"]
        ms = np.array(ts) * 1e3
        say(f"| {planner} | {np.median(ms):.1f} | {np.percentile(ms, 95):.1f} | {ms.max():.1f} | "
            f"{rerouted} of {len(ts)} | {failed} | {bad} |")
    say()
    data = lawnmower(cmap)
    mission = read_mission(data, "m.geojson")
    check_route(cmap, "lte1800", mission, airspace=air, departure=DEPARTURE)
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        out = check_route(cmap, "lte1800", mission, airspace=air, departure=DEPARTURE)
        ts.append(time.perf_counter() - t)
    kinds = {k: v for k, v in out["violation_count"].items() if v}
    say(f"### Route check: a {out['metrics']['length_m']:.0f} m lawn-mower mission ({out['points']} points, "
        f"40 m above home), lte1800, warm")
    say()
    say(f"median {1e3 * float(np.median(ts)):.1f} ms over 5 runs; {out['samples']} samples, outage "
        f"{100 * out['metrics']['outage_probability']:.2f} % in {len(out['metrics']['outage_spans'])} spans, "
        f"violation spans {kinds}.")
    if args.repairs:
        say()
        repairs(cmap, args.repairs, say)
    if args.write:
        write_section(SECTION, "\n".join(lines))
    return 0


def repairs(cmap, n: int, say) -> None:  # noqa: ANN001
    """``n`` straight-line missions with outage (the ``straight`` planner's paths between evaluation
    pairs, as GeoJSON missions), repaired with caa3d, against caa3d planned between the same ends."""
    import base64

    from covpath.airspace.repair import repair_route
    from covpath.evaluation import sample_pairs
    from covpath.formats import FORMATS

    city = cmap.city
    pairs = sample_pairs(cmap, 6 * n, seed=11)
    before, after, planned, length_b, length_a, changed, ts = [], [], [], [], [], [], []
    for c0, r0, c1, r1 in pairs:
        if len(before) >= n:
            break
        (x0, x1), (y0, y1) = city.grid_to_xy(np.array([c0, c1]), np.array([r0, r1]))
        ends = {"start": {"x": float(x0), "y": float(y0)}, "goal": {"x": float(x1), "y": float(y1)}}
        p = plan(cmap, PlanRequest(band="lte1800", planner="straight", **ends))
        if p.metrics["outage_probability"] == 0:
            continue
        m = read_mission(FORMATS["geojson"].render(p), "m.geojson")
        t = time.perf_counter()
        out = repair_route(cmap, "lte1800", m)
        ts.append(time.perf_counter() - t)
        ref = plan(cmap, PlanRequest(band="lte1800", planner="caa3d",
                                     start={**ends["start"], "z": float(p.amsl[0])},
                                     goal={**ends["goal"], "z": float(p.amsl[-1])}))
        before.append(out["before"]["outage_probability"])
        after.append(out["after"]["outage_probability"])
        planned.append(ref.metrics["outage_probability"])
        length_b.append(out["before"]["length_m"])
        length_a.append(out["after"]["length_m"])
        changed.append(out["changed_share"])
        assert read_mission(base64.b64decode(out["mission"]["base64"]), out["mission"]["filename"])
    b, a, c = (100 * np.array(v) for v in (before, after, planned))
    say(f"### Repair of {len(b)} straight-line missions with outage (demo, lte1800, caa3d, corridor 120 m)")
    say()
    say("| | outage % (mean over missions) | missions with outage | length m (mean) |")
    say("|---|---|---|---|")
    say(f"| the missions as given | {b.mean():.2f} | {int((b > 0).sum())} | {np.mean(length_b):.1f} |")
    say(f"| repaired (failing spans re-planned) | {a.mean():.2f} | {int((a > 0).sum())} | "
        f"{np.mean(length_a):.1f} |")
    say(f"| caa3d planned between the same ends | {c.mean():.2f} | {int((c > 0).sum())} | - |")
    say()
    say(f"Repaired outage <= caa3d's on {int((a <= c + 1e-9).sum())} of {len(a)} missions; share of the "
        f"track re-planned: mean {100 * np.mean(changed):.1f} %, p95 "
        f"{100 * np.percentile(changed, 95):.1f} %; repair time median {1e3 * np.median(ts):.0f} ms, "
        f"p95 {1e3 * np.percentile(ts, 95):.0f} ms.")


if __name__ == "__main__":
    raise SystemExit(main())
