"""Benchmark: mission waypoints per km before and after simplification (issue 13, covpath.simplify).

On the demo map (built into ``data/store`` when missing) and the evaluation's seeded pairs
(:func:`covpath.evaluation.run.sample_pairs`), every planner of the paper plus ``caa3d``, one band:
the planned path's nodes and direction changes (:meth:`PlannedPath.waypoints`, what the missions wrote
before) against the simplified waypoints (tolerance 2 m, the default), per km; what the simplified
missions keep (outage metres, mean SINR on 1 m samples of the legs); the cost of the simplification
(median ms per plan); and how many paths exceed PX4's 500 mission items before and after.

Run: ``.venv/bin/python bench/missions.py [--pairs 300] [--band nr3500] [--write]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _results import demo_map, machine, publish  # noqa: E402

from covpath.errors import CovpathError
from covpath.evaluation.run import sample_pairs
from covpath.planning import plan
from covpath.request import PlanRequest

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Mission waypoints (bench/missions.py)"
PLANNERS = ("straight", "agl22", "och", "caastar", "caa3d")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "data" / "store"))
    ap.add_argument("--pairs", type=int, default=300)
    ap.add_argument("--band", default="nr3500")
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    cmap = demo_map(args.store)
    city = cmap.city
    cmap.volume(args.band)
    pairs = sample_pairs(cmap, args.pairs, seed=0)
    rows = []
    for planner in PLANNERS:
        km = nodes = turns = items = d_out = over_b = over_a = 0.0
        dmean, ms = [], []
        n = 0
        for sc, sr, gc, gr in pairs:
            s = dict(zip(("x", "y"), (float(v) for v in city.grid_to_xy(sc, sr)), strict=True))
            g = dict(zip(("x", "y"), (float(v) for v in city.grid_to_xy(gc, gr)), strict=True))
            try:
                p = plan(cmap, PlanRequest(band=args.band, planner=planner, start=s, goal=g))
            except CovpathError:
                continue
            m = p.mission
            n += 1
            km += m.length_m / 1000.0
            nodes += p.n_nodes
            turns += len(p.waypoints())
            items += len(m.nodes)
            d_out += m.outage_m_after - m.outage_m_before
            over_b += len(p.waypoints()) + 3 > 500
            over_a += len(m.nodes) + 3 > 500
            dmean.append(m.mean_sinr_db_after - m.mean_sinr_db_before)
            ms.append(p.timings["mission_ms"])
        dm = np.abs(dmean)
        rows.append((planner, n, nodes / km, turns / km, items / km, d_out, float(dm.max()),
                     float(np.median(ms)), int(over_b), int(over_a)))
        print(rows[-1], flush=True)
    t = time.strftime("%Y-%m-%d %H:%M")
    md = "\n".join([
        f"Machine: {machine()}. Demo map `{cmap.map_id}`, band {args.band}, the evaluation's first "
        f"{args.pairs} seeded pairs (those each planner can plan), default mission options (tolerance 2 m, "
        f"max_items 500); {t}. Items per km of path; 'direction changes' is what the mission formats wrote "
        "before (every node where the direction changes). Outage and mean SINR on 1 m samples of the legs.",
        "",
        "| planner | paths | nodes / km | direction changes / km | mission waypoints / km "
        "| outage m added (sum) | max abs mean SINR change dB | simplify ms (median) | > 500 items before "
        "| after |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *(f"| {p} | {n} | {a:.0f} | {b:.1f} | {c:.1f} | {d:.2f} | {e:.3f} | {f:.1f} | {g} | {h} |"
          for p, n, a, b, c, d, e, f, g, h in rows),
    ])
    return publish(SECTION, md, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
