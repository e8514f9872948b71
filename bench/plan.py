"""Benchmark: planning on the demo map (docs/design.md 5), and the paper's evaluation.

On 1 km profiles of the built demo map (seeded, all three bands), in process and warm:

- each planner alone on a ready profile (the kernel targets: caastar <= 2 ms median, others <= 1 ms);
- the whole :func:`covpath.planning.plan` (validation, profile extraction, planner, per-node data,
  lon/lat and metrics), and the profile extraction alone;
- beside them, scikit-image's ``MCP_Geometric`` (Dijkstra with the same 8-neighbour moves and
  anisotropic sampling) on the same grid with non-negative costs ``1 + max(c(n), 0)`` (feasible voxels;
  others impassable), for scale;

then the full evaluation (3000 pairs x 3 bands, with and without the ``allow_backward`` CAA*
variant; target <= 30 s for the 4 planners), whose report goes to ``docs/eval/<map_id>``.

Builds the demo map into ``data/store`` first when it is missing (as ``covpath build-map --city demo``).
Prints and writes to ``bench/RESULTS.md`` (section "Planning").

``caa3d`` (beyond the paper; ``--caa3d-only`` runs just this part and replaces only its subsection
"### caa3d" of the section): median and p99 time of the whole :func:`~covpath.planning.plan` per 1 km
line (corridor 300 m, default parameters) and of the search alone, on the default lattice and on the
exact 1 m one (with the lattice's cost against the 1 m optimum), the peak memory the plans add (peak RSS
growth, the volumes already loaded), and the evaluation with ``caa3d`` (the paper's planners + caa3d)
on ``--caa3d-pairs`` pairs (default 3000), timed, with caa3d's results against CAA*.

Run: ``.venv/bin/python bench/plan.py [--profiles 100] [--pairs 3000] [--no-eval] [--caa3d-only]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _results import demo_map, machine, write_section  # noqa: E402

from covpath.evaluation import VARIANTS, evaluate, write_report
from covpath.planners import PLANNERS, feasible_band
from covpath.planning import plan
from covpath.profile import guard_surface as profile_guard_surface
from covpath.profile import sample_segment
from covpath.request import PlanRequest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "RESULTS.md"
SECTION = "## Planning (bench/plan.py)"


Segment = tuple[tuple[float, float], tuple[float, float]]


def one_km_segments(cmap, n: int, seed: int) -> list[Segment]:  # noqa: ANN001
    """``n`` seeded 1000 m segments inside the area whose profiles have a feasible path."""
    a = cmap.area
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        c0, r0 = rng.uniform(a.col0, a.col1 - 1), rng.uniform(a.row0, a.row1 - 1)
        th = rng.uniform(0.0, 2 * np.pi)
        c1, r1 = c0 + 1000.0 * np.cos(th), r0 + 1000.0 * np.sin(th)
        if not (a.col0 <= c1 <= a.col1 - 1 and a.row0 <= r1 <= a.row1 - 1):
            continue
        prof = cmap.profile("nr3500", (c0, r0), (c1, r1))
        lo, hi = feasible_band(prof)
        if (lo > hi).any() or np.any((lo[1:] > hi[:-1] + 1) | (lo[:-1] > hi[1:] + 1)):
            continue
        out.append(((c0, r0), (c1, r1)))
    return out


def stats(ts: list[float]) -> tuple[float, float]:
    a = np.asarray(ts) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def mcp_time(prof, ks: int, kg: int) -> float:  # noqa: ANN001
    from skimage.graph import MCP_Geometric

    feas = prof.feasible()
    c = (-3.0 - prof.sinr.astype(np.float64)) / 1.5
    costs = np.where(feas, 1.0 + np.maximum(c, 0.0), np.inf)
    t0 = time.perf_counter()
    m = MCP_Geometric(costs, fully_connected=True, sampling=(prof.step, 1.0))
    m.find_costs([(0, ks)], [(prof.n - 1, kg)], find_all_ends=True)
    m.traceback((prof.n - 1, kg))
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "data" / "store"))
    ap.add_argument("--profiles", type=int, default=100, help="1 km profiles per band")
    ap.add_argument("--pairs", type=int, default=3000)
    ap.add_argument("--no-eval", action="store_true")
    ap.add_argument("--caa3d-only", action="store_true", help="only the caa3d subsection")
    ap.add_argument("--caa3d-lines", type=int, default=10, help="1 km lines per band for caa3d")
    ap.add_argument("--caa3d-pairs", type=int, default=3000, help="evaluation pairs for the caa3d timing")
    args = ap.parse_args()
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    cmap = demo_map(args.store)
    t0 = time.perf_counter()
    for b in cmap.bands:
        cmap.volume(b)
    t_load = time.perf_counter() - t0

    say(f"Machine: {machine()}. Demo map `{cmap.map_id}` ({cmap.area.shape[1]} x {cmap.area.shape[0]} x "
        f"{cmap.nz} voxels, 3 bands); volumes loaded into memory in {t_load:.1f} s (not counted below).")
    say()
    if args.caa3d_only:
        c_lines: list[str] = []
        bench_caa3d(cmap, one_km_segments(cmap, args.caa3d_lines, seed=1), args.caa3d_pairs, c_lines)
        write_caa3d_subsection("\n".join(c_lines))
        return 0
    segs = one_km_segments(cmap, args.profiles, seed=1)
    profs = []
    t_prof: list[float] = []
    for band in cmap.bands:
        for s, g in segs:
            t = time.perf_counter()
            prof = cmap.profile(band, s, g)
            t_prof.append(time.perf_counter() - t)
            prof = replace(prof, sinr=prof.sinr.astype(np.float32))
            lo, _ = feasible_band(prof)
            profs.append((band, prof, int(lo[0]), int(lo[-1])))
    for v in VARIANTS:  # warm up: numba loads its cache on the first call
        PLANNERS[v.planner](profs[0][1], profs[0][2], profs[0][3], v.params)

    say(f"One plan on a 1 km profile ({len(profs)} profiles: {args.profiles} per band, ~1000 samples x "
        f"{cmap.nz} levels each), in process, warm; ms:")
    say()
    say("| planner | kernel median | kernel p99 | target (median) | mean expanded nodes "
        "| mean length / straight | `plan()` median | `plan()` p99 |")
    say("|---|---|---|---|---|---|---|---|")
    straight_len = {}
    for v in VARIANTS:
        ts, exp, ratio = [], [], []
        for k, (_band, prof, ks, kg) in enumerate(profs):
            fn = PLANNERS[v.planner]
            t = time.perf_counter()
            path = fn(prof, ks, kg, v.params)
            ts.append(time.perf_counter() - t)
            exp.append(path.expanded)
            ln = path.length(prof.step)
            if v.name == "straight":
                straight_len[k] = ln
            ratio.append(ln / straight_len[k])
        tp = []
        for band in cmap.bands:
            for s, g in segs[: max(1, 100 // len(cmap.bands))]:
                sx, sy = cmap.city.grid_to_xy(*s)
                gx, gy = cmap.city.grid_to_xy(*g)
                req = PlanRequest(band=band, planner=v.planner, start={"x": float(sx), "y": float(sy)},
                                  goal={"x": float(gx), "y": float(gy)}, params=v.params.model_dump())
                t = time.perf_counter()
                plan(cmap, req)
                tp.append(time.perf_counter() - t)
        med, p99 = stats(ts)
        pmed, pp99 = stats(tp)
        target = {"caastar": "<= 2", "caastar_backward": "-"}.get(v.name, "<= 1")
        say(f"| {v.name} | {med:.3f} | {p99:.3f} | {target} | {np.mean(exp):.0f} | {np.mean(ratio):.3f} | "
            f"{pmed:.2f} | {pp99:.2f} |")
    tm = [mcp_time(prof, ks, kg) for _b, prof, ks, kg in profs]
    med, p99 = stats(tm)
    say(f"| skimage `MCP_Geometric` (Dijkstra, costs `1 + max(c, 0)`) | {med:.3f} | {p99:.3f} "
        "| - | - | - | - | - |")
    pm, pp = stats(t_prof)
    t_guard = []
    for s, g in segs:
        cols, rows, _ = sample_segment(s, g)
        t = time.perf_counter()
        profile_guard_surface(cmap.city.dsm, rows, cols, 3.0)
        t_guard.append(time.perf_counter() - t)
    say()
    say(f"`plan()` = validation + `CoverageMap.profile` + planner + straight reference + per-node data, "
        f"lon/lat and metrics. `CoverageMap.profile` alone: median {pm:.2f} ms, p99 {pp:.2f} ms, of which "
        f"the guard surface (`profile.guard_surface`, compiled) takes {stats(t_guard)[0]:.3f} ms per 1 km "
        "line.")

    if not args.no_eval:
        say()
        say(f"Evaluation, {args.pairs} seeded pairs (seed 0) x 3 bands, in process, volumes in memory, "
            f"{os.cpu_count()} planning threads:")
        say()
        say("| planners | pairs + profiles (s) | planning + metrics (s) | total (s) "
            "| CPU time, all threads (s) | target (total) |")
        say("|---|---|---|---|---|---|")
        four = tuple(v for v in VARIANTS if v.name != "caastar_backward")
        evaluate(cmap, 5, seed=0)  # warm
        ev4 = evaluate(cmap, args.pairs, seed=0, variants=four)
        t = ev4.timings
        say(f"| 4 (straight, agl22, caastar, och) | {t['pairs_s']:.1f} | {t['plan_s']:.1f} "
            f"| {t['total_s']:.1f} | {t['cpu_s']:.1f} | <= 30 |")
        ev = evaluate(cmap, args.pairs, seed=0)
        t = ev.timings
        say(f"| 5 (+ caastar allow_backward) | {t['pairs_s']:.1f} | {t['plan_s']:.1f} "
            f"| {t['total_s']:.1f} | {t['cpu_s']:.1f} | - |")
        out = ROOT / "docs" / "eval" / cmap.map_id
        write_report(ev, out)
        say()
        say(f"Report with tables and figures: `docs/eval/{cmap.map_id}/README.md`. Its tables:")
        say()
        readme = (out / "README.md").read_text()
        body = readme.split("## Figures")[0].split("\n## ", 1)[1]
        say("### " + body.replace("\n## ", "\n### ").strip())
    say()
    bench_caa3d(cmap, segs[: args.caa3d_lines], args.caa3d_pairs, lines)
    write_section(SECTION, "\n".join(lines))
    return 0


CAA3D = "### caa3d (beyond the paper)"


def bench_caa3d(cmap, segs: list[Segment], n_pairs: int, lines: list[str]) -> None:  # noqa: ANN001
    """The caa3d lines (see the module docstring), appended to ``lines`` and printed."""
    import resource

    from covpath.evaluation import Variant
    from covpath.planners import Caa3dParams
    from covpath.planners._search import search
    from covpath.planning import plan_profile, plan_space

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    def rss() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    default = Caa3dParams()
    say(CAA3D)
    say()
    say(f"Machine: {machine()}.")  # this subsection may be rerun alone (--caa3d-only)
    say()
    say(f"`caa3d` (w = 1, threshold -3 dB, linear, corridor 300 m) on {3 * len(segs)} 1 km lines "
        f"({len(segs)} per band), in process, warm; the default lattice (`lattice_m` = {default.lattice_m}) "
        "and the exact 1 m search (`lattice_m` = 1); ms:")
    say()
    say("| lattice | `plan()` median | `plan()` p99 | target (median) | search median | search p99 "
        "| mean expanded nodes | mean length / straight | mean search cost / 1 m optimum |")
    say("|---|---|---|---|---|---|---|---|---|")
    growth = 0.0
    rows: dict[int, tuple[float, ...]] = {}
    costs: dict[int, np.ndarray] = {}
    for m in (default.lattice_m, 1):
        reqs = []
        for band in cmap.bands:
            for s, g in segs:
                sx, sy = cmap.city.grid_to_xy(*s)
                gx, gy = cmap.city.grid_to_xy(*g)
                reqs.append(PlanRequest(band=band, planner="caa3d", start={"x": float(sx), "y": float(sy)},
                                        goal={"x": float(gx), "y": float(gy)}, params={"lattice_m": m}))
        plan(cmap, reqs[0])  # warm: numba cache, the level rasters, this thread's workspace
        rss0 = rss()
        tp, ts, exp, ratio, cost = [], [], [], [], []
        for req in reqs:
            t = time.perf_counter()
            p = plan(cmap, req)
            tp.append(time.perf_counter() - t)
            exp.append(p.expanded)
            ratio.append(p.metrics["length_normalised"])
            prof, ks, kg, _via = plan_profile(cmap, req)
            space = plan_space(cmap, req.band, prof, req.constraints, 300.0)
            t = time.perf_counter()
            cost.append(float(search(space, ks, kg, req.planner_params)[3]))
            ts.append(time.perf_counter() - t)
        if m == default.lattice_m:
            growth = rss() - rss0
        costs[m] = np.asarray(cost)
        rows[m] = (*stats(tp), *stats(ts), float(np.mean(exp)), float(np.mean(ratio)))
    for m, (pmed, pp99, smed, sp99, ex, ln) in rows.items():
        rel = costs[m] / costs[1]
        say(f"| {m} m | {pmed:.1f} | {pp99:.0f} | <= 200 | {smed:.1f} | {sp99:.0f} | {ex:.0f} | {ln:.3f} "
            f"| {rel.mean():.4f} (max {rel.max():.4f}) |")
    say()
    say(f"Peak memory added by the default-lattice plans after the first (peak RSS growth, volumes loaded): "
        f"{growth:.0f} MiB (peak RSS {rss():.0f} MiB after all plans).")
    var = (*VARIANTS, Variant("caa3d", "caa3d", default, "caa3d"))
    ev = evaluate(cmap, n_pairs, seed=0, variants=var)
    t = ev.timings
    say(f"Evaluation with `caa3d` (`covpath evaluate --planners caa3d`: the paper's 4 planners, the "
        f"backward CAA* and caa3d), {n_pairs} pairs x 3 bands, {t['workers']} threads: {t['total_s']:.1f} s "
        f"total, {t['plan_s']:.1f} s planning (target < 300 s for 3000 pairs); peak RSS {rss():.0f} MiB.")
    say()
    say("Its results, caa3d against the paper's CAA* (outage probability / mean outage length / "
        "normalised length / mean SINR):")
    say()
    say("| band | CAA* | caa3d | goal reached |")
    say("|---|---|---|---|")
    tabs = {m: ev.table(m) for m in ("outage_probability", "mean_outage_length_m", "length_normalised",
                                     "mean_sinr_db")}
    for band in ev.bands:
        cells = []
        for name in ("caastar", "caa3d"):
            op, ol, ln, ms = (tabs[m][name][band] for m in tabs)
            cells.append((op, ol or 0.0, ln, f"{100 * op:.2f} % / {'-' if ol is None else f'{ol:.1f} m'} / "
                                            f"{ln:.3f} / {ms:.2f} dB"))
        ok = all(cells[1][i] <= cells[0][i] for i in range(3))
        say(f"| {band} | {cells[0][3]} | {cells[1][3]} | {'yes' if ok else 'no'} |")


def write_caa3d_subsection(body: str) -> None:
    """Replace (or add) only the caa3d subsection of the Planning section."""
    text = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    if SECTION not in text:
        write_section(SECTION, body)
        return
    head, rest = text.split(SECTION, 1)
    nxt = rest.find("\n## ")
    sec, tail = (rest[:nxt], rest[nxt:]) if nxt >= 0 else (rest, "")
    if CAA3D in sec:
        a, b = sec.split(CAA3D, 1)
        k = b.find("\n### ")
        sec = a + body + "\n" + (b[k:] if k >= 0 else "")
    else:
        sec = sec.rstrip() + "\n\n" + body + "\n"
    RESULTS.write_text(head + SECTION + sec + tail)


if __name__ == "__main__":
    sys.exit(main())
