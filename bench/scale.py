"""Benchmark: whole cities (issue 10 / docs/scale.md). Prints and writes ``bench/RESULTS.md`` ("City scale").

- Builds of synthetic cities made by the demo generator at the demo's site density (1.5 km / 19 sites,
  3 km / 76, 5 km / 210), one band (``nr3500``), ``omni``, in a fresh process each: wall time, peak RSS
  and store size; the cost exponent in area; the 3 km city also in exact mode (every cell exactly) and the
  5 km city also with the coarse tier beyond 1.5 km; the 3 km city through the service with 1 and 2 workers.
- Accuracy of the default far field against exact mode on the 3 km city: every voxel of randomly chosen
  128 x 128 chunks (both computed in float32, so the stored float16 rounding is not counted), all voxels
  and flight levels (10 m AGL and up), serving cell, per-height outage share.
- Planning on the 5 km map: 4 km ``caastar`` and ``caa3d`` plans, with the default chunk cache and with
  one that holds the corridor (chunks warm), and new 4 km ``caastar`` paths through the service (HTTP
  p50 / p99 over warm chunks); a cold
  ``covpath plan`` on the demo map (a new process: wall time and peak RSS).

Run: ``.venv/bin/python bench/scale.py [--quick]`` (``--quick``: no 5 km city, 4 accuracy chunks);
``--plans STORE MAP_ID``: only the 4 km plans, on a 5 km map built before.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import machine, run_label, write_section  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## City scale (bench/scale.py)"
HISTORY = ("| run | 1.5 km | 3 km | 5 km | exact 3 km | coarse 5 km | exponent | service, 1 / 2 workers "
           "| the same, a core each |\n|---|---|---|---|---|---|---|---|---|")
"""The header of the section's earlier runs (:data:`_results.EARLIER`)."""
SECTION_RES = "## City scale, coarser voxels (bench/scale.py --resolutions)"
SECTION_PLANS = "## Long paths on a city map (bench/scale.py --plans)"
BAND = "nr3500"


def one_build(size: int, sites: int, store: str, mode: str) -> dict:
    """Build one city's map in this process (``mode``: default, exact or coarse); a JSON-ready record."""
    from covpath.bands import resolve_bands
    from covpath.demo import demo_city
    from covpath.store import Store
    from covpath.volume import FarField, MapSpec, snap_area

    city = demo_city(size, sites)
    st = Store(store)
    st.put_city(city)
    ff = {"exact": None, "coarse": FarField(coarse_radius_m=1500.0)}.get(mode, FarField())
    res = int(mode[3:]) if mode.startswith("res") else 1
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands([BAND]), area=snap_area(city.meta.area, res),
                   far_field=ff, resolution_m=res)
    t0 = time.perf_counter()
    st.build_map(city, spec)
    total = time.perf_counter() - t0
    t = st.open_map(spec.map_id).info()["timings"]
    files = (Path(store) / "maps" / spec.map_id / BAND).rglob("*")
    size_b = sum(p.stat().st_size for p in files if p.is_file())
    a = city.meta.area
    return {"size": size, "sites": sites, "mode": mode, "map_id": spec.map_id, "total_s": total,
            "create_s": t["create_s"], "compute_s": t["compute_s"], "area_km2": a.shape[0] * a.shape[1] / 1e6,
            "voxels": int(np.prod(st.open_map(spec.map_id).group[f"{BAND}/sinr"].shape)),
            "band_bytes": size_b,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def child_build(size: int, sites: int, store: Path, mode: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", str(size), str(sites), str(store), mode],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def accuracy(n_chunks: int) -> dict:
    """Default far field vs exact mode on the 3 km city, every voxel of ``n_chunks`` random chunks."""
    from covpath.bands import resolve_bands
    from covpath.demo import demo_city
    from covpath.metrics import OUTAGE_DB
    from covpath.volume import FarField, MapSpec, TileContext, VolumeGrid

    city = demo_city(3000, 76)
    ex = MapSpec(city_id=city.city_id, bands=resolve_bands([BAND]), area=city.meta.area, tile=128,
                 far_field=None)
    ap = ex.model_copy(update={"far_field": FarField()})
    grid = VolumeGrid.for_city(city, ex)
    ce, ca = TileContext(city, ex, grid), TileContext(city, ap, grid)
    tiles = grid.tiles()
    pick = np.random.default_rng(2026).choice(len(tiles), n_chunks, replace=False)
    errs, flight, same = [], [], []
    nz = grid.nz
    out_e = np.zeros(nz + 200)
    out_a = np.zeros(nz + 200)
    cnt = np.zeros(nz + 200)
    t_e = t_a = 0.0
    for k in pick:
        t0 = time.perf_counter()
        se, ve = ce.compute(tiles[k])
        t1 = time.perf_counter()
        sa, va = ca.compute(tiles[k])
        t_a += time.perf_counter() - t1
        t_e += t1 - t0
        r0, r1, c0, c1 = ca._tile_pixels(tiles[k])
        agl = np.broadcast_to(grid.z[:, None, None] - city.ground[r0:r1, c0:c1][None], se.shape[1:])
        ok = np.isfinite(se[0])
        e = np.abs(se[0] - sa[0])[ok]
        h = agl[ok]
        errs.append(e)
        flight.append(e[h >= 10.0])
        same.append((ve[0] == va[0])[ok])
        hb = np.clip(np.rint(h).astype(np.int64), 0, nz + 199)
        np.add.at(cnt, hb, 1.0)
        np.add.at(out_e, hb, (se[0][ok] <= OUTAGE_DB).astype(float))
        np.add.at(out_a, hb, (sa[0][ok] <= OUTAGE_DB).astype(float))
    e, f = np.concatenate(errs), np.concatenate(flight)
    has = cnt > 1000
    share = np.abs(out_e[has] - out_a[has]) / cnt[has] * 100.0
    return {"chunks": int(n_chunks), "voxels": int(e.size), "median": float(np.median(e)),
            "p99": float(np.percentile(e, 99)), "max": float(e.max()), "f_median": float(np.median(f)),
            "f_p99": float(np.percentile(f, 99)), "f_max": float(f.max()), "f_voxels": int(f.size),
            "serving": float(np.mean(np.concatenate(same))), "outage_share_pts": float(share.max()),
            "exact_s_per_chunk": t_e / n_chunks, "far_s_per_chunk": t_a / n_chunks}


WARM_CACHE = 3 * 2**30
"""Chunk cache of the warm runs: a 4 km x 300 m caa3d corridor touches ~140 chunks (~1.2 GB decoded), more
than the 512 MiB default of a CoverageMap (or the worker's 1 GiB), which would decode them again each plan."""


def plans(store: str, map_id: str, length: float = 4000.0) -> dict:
    """``length`` m caastar and caa3d plans on a built map (3 lines, each planned twice, the second timed):
    with the default chunk cache and with one that holds the corridor (:data:`WARM_CACHE`)."""
    from covpath.planning import plan
    from covpath.request import PlanRequest, Position
    from covpath.store import Store

    out: dict = {}
    for cache in ("default", "warm"):
        cmap = Store(store).open_map(map_id)
        if cache == "warm":
            cmap.cache_bytes = WARM_CACHE
        for planner in ("caastar", "caa3d"):
            ts, loads = [], []
            for k in range(3):
                x0, y0, x1, y1 = lines_on(cmap, k, length)
                req = PlanRequest(band=BAND, planner=planner, start=Position(x=x0, y=y0),
                                  goal=Position(x=x1, y=y1))
                plan(cmap, req)
                n0 = cmap.loads
                t0 = time.perf_counter()
                plan(cmap, req)
                ts.append(time.perf_counter() - t0)
                loads.append(cmap.loads - n0)
            out[f"{planner}_{cache}"] = {"median": float(np.median(ts)), "each": ts, "loads": loads}
    out["http"] = http_new_paths(store, map_id)
    return out


def lines_on(cmap, k: int, length: float = 4000.0) -> tuple[float, float, float, float]:  # noqa: ANN001
    """Start and goal (map x, y) of :func:`plans`' ``k``-th line."""
    a = cmap.area
    r = a.row0 + int(length / 12) + int(length / 25) * k
    x0, y0 = (float(v) for v in cmap.city.grid_to_xy(a.col0 + length / 20, r))
    return x0, y0, x0 + length * math.cos(0.1 * k), y0 - length * math.sin(0.1 * k)


def http_new_paths(store: str, map_id: str, per_line: int = 20) -> dict:
    """New 4 km ``caastar`` paths through the service (API, Redis, one worker with a 3 GiB chunk cache)
    on a built map: each of :func:`plans`' 3 lines planned once (its chunks decoded), then ``per_line``
    requests per line with start and goal moved by up to 3 m (new paths, so no cached answer, over warm
    chunks), one client at a time; p50 / p99 of the whole HTTP round trip, measured in the client."""
    import asyncio
    import random

    from http_load import sequential_new

    from covpath.store import Store
    from services.procs import Stack

    cmap = Store(store).open_map(map_id)
    rng = random.Random(7)

    def body(k: int, jitter: float) -> bytes:
        x0, y0, x1, y1 = lines_on(cmap, k)
        j = [rng.uniform(-jitter, jitter) for _ in range(4)]
        return json.dumps({"map": map_id, "band": BAND, "planner": "caastar",
                           "start": {"x": round(x0 + j[0], 2), "y": round(y0 + j[1], 2)},
                           "goal": {"x": round(x1 + j[2], 2), "y": round(y1 + j[3], 2)}}).encode()

    with tempfile.TemporaryDirectory(prefix="covpath-scale-http-") as tmp:
        stack = Stack(Path(tmp), workers=1, store=store, worker_cache_bytes=WARM_CACHE, log_level="WARNING",
                      path_wait_s=60, rate_limit_jobs_per_min=0)
        try:
            stack.start()
            host, port = "127.0.0.1", stack.api_port
            warm = asyncio.run(sequential_new(host, port, [body(k, 0.0) for k in range(3)]))
            new = asyncio.run(sequential_new(host, port, [body(k, 3.0) for k in range(3)
                                                          for _ in range(per_line)]))
        finally:
            stack.stop()
    return {"warm": warm, "new": new}


def service_builds(size: int = 3000, sites: int = 76, pin: bool = False) -> dict[int, float]:
    """The city of ``size`` / ``sites`` built through the service with 1 and then 2 workers (one numba
    thread each, a fresh stack and store each): seconds from ``POST /v1/maps`` to the job's ``successful``
    (:func:`http_load.build_demo`). ``pin``: each worker on a CPU of its own, as on separate hosts
    (unpinned, a lone worker's writer thread runs on the second core beside its kernels)."""
    from http_load import build_demo

    from services.procs import Stack

    out: dict[int, float] = {}
    with tempfile.TemporaryDirectory(prefix="covpath-scale-svc-") as tmp:
        for n in (1, 2):
            stack = Stack(Path(tmp) / f"w{n}", workers=n, pin=pin, demo_size=size, demo_sites=sites,
                          log_level="WARNING", rate_limit_jobs_per_min=0)
            try:
                stack.start()
                out[n] = build_demo(stack.base_url, [BAND])[1]
            finally:
                stack.stop()
    return out


def say_plans(say, p: dict) -> None:  # noqa: ANN001
    """The lines of :func:`plans`' figures."""
    def each(r: dict) -> str:
        return " / ".join(f"{t * 1e3:.0f}" for t in r["each"])
    for cache, what in (("warm", f"chunks warm (cache {WARM_CACHE / 2**30:g} GiB)"),
                        ("default", "default chunk cache (512 MiB)")):
        ca, c3 = p[f"caastar_{cache}"], p[f"caa3d_{cache}"]
        say(f"4 km paths on the 5 km map, {what}, `plan()` median of 3: caastar {ca['median'] * 1e3:.0f} ms "
            f"({each(ca)}), caa3d {c3['median'] * 1e3:.0f} ms ({each(c3)}); chunks decoded by the timed "
            f"caa3d plans: {' / '.join(str(n) for n in c3['loads'])}.")
        say()
    n = p["http"]["new"]
    say(f"New 4 km caastar paths through the service (API, Redis, one worker with a "
        f"{WARM_CACHE / 2**30:g} GiB chunk cache; the 3 lines with start and goal moved by up to 3 m, chunks "
        f"warm, one client): p50 {n['p50_ms']:.0f} ms, p99 {n['p99_ms']:.0f} ms (target p50 <= 100 ms); "
        f"answers by status {n['statuses']} of {n['requests']}; the 3 first plans, which decoded the "
        f"chunks: p50 {p['http']['warm']['p50_ms']:.0f} ms.")
    say()


def cold_plan(store: Path) -> dict:
    """``covpath plan`` in a new process on the demo map (3 bands), with /usr/bin/time's peak RSS."""
    run = [str(Path(sys.executable).parent / "covpath"), "--store", str(store)]
    subprocess.run([*run, "build-map", "--city", "demo"], check=True, capture_output=True)
    map_id = subprocess.run([*run, "build-map", "--city", "demo"], check=True, capture_output=True,
                            text=True).stdout.split()[-1]
    args = [*run, "plan", "--map", map_id, "--band", BAND, "--planner", "caastar", "--from", "104300,196200",
            "--to", "105200,195300", "--out", str(store / "p.geojson")]
    subprocess.run(args, check=True, capture_output=True)  # JIT caches and OS file cache warm
    t0 = time.perf_counter()
    r = subprocess.run(["/usr/bin/time", "-f", "%M", *args], check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "rss_mb": int(r.stderr.strip().splitlines()[-1]) / 1024}


def warm_up() -> None:
    """``covpath warm-up`` in a new process: every kernel compiled into numba's cache, none loaded here."""
    subprocess.run([sys.executable, "-m", "covpath.cli", "warm-up"], check=True, capture_output=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--resolutions", action="store_true", help="only the 5 km city at 2 m and 5 m voxels")
    ap.add_argument("--plans", nargs=2, metavar=("STORE", "MAP_ID"),
                    help="only the 4 km plans, on a 5 km map already built in STORE")
    ap.add_argument("--one", nargs=4, metavar=("SIZE", "SITES", "STORE", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_build(int(args.one[0]), int(args.one[1]), args.one[2], args.one[3])))
        return 0
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    label = run_label()
    say(f"Machine: {machine()}")
    say()
    if args.plans:
        from covpath.store import Store
        built = Store(args.plans[0]).open_map(args.plans[1]).attrs.get("model_version")
        say(f"Map `{args.plans[1]}` (`covpath demo-city --size 5000 --sites 210`, `nr3500`, default far "
            f"field, built by model version {built}; the planners read any version alike).")
        say()
        say_plans(say, plans(*args.plans))
        write_section(SECTION_PLANS, "\n".join(lines))
        return 0
    if args.resolutions:
        with tempfile.TemporaryDirectory(prefix="covpath-scale-") as tmp:
            warm_up()
            say("| city | sites | voxels | voxel columns | build s | peak RSS GB | store MB (nr3500) |")
            say("|---|---|---|---|---|---|---|")
            for mode in ("res2", "res5"):
                r = child_build(5000, 210, Path(tmp) / mode, mode)
                say(f"| 5 km | 210 | {r['voxels']:.3g} | {mode[3:]} m | {r['total_s']:.1f} | "
                    f"{r['peak_rss_gb']:.2f} | {r['band_bytes'] / 1e6:.0f} |")
        write_section(SECTION_RES, "\n".join(lines))
        return 0
    cities = [(1500, 19), (3000, 76)] + ([] if args.quick else [(5000, 210)])
    with tempfile.TemporaryDirectory(prefix="covpath-scale-") as tmp:
        root = Path(tmp)
        warm_up()  # numba's cache holds every kernel before the timed builds (each in a new process)
        runs = [child_build(s, n, root / f"s{s}", "default") for s, n in cities]
        extra = [child_build(3000, 76, root / "exact3", "exact")]
        if not args.quick:
            extra.append(child_build(5000, 210, root / "s5000c", "coarse"))
        say("| city | sites | mode | area km² | voxels | build s | peak RSS GB | store MB (nr3500) "
            "| MB / km² |")
        say("|---|---|---|---|---|---|---|---|---|")
        for r in runs + extra:
            say(f"| {r['size'] / 1000:g} km | {r['sites']} | {r['mode']} | {r['area_km2']:.2f} | "
                f"{r['voxels']:.3g} | {r['total_s']:.1f} | {r['peak_rss_gb']:.2f} | "
                f"{r['band_bytes'] / 1e6:.0f} | "
                f"{r['band_bytes'] / 1e6 / r['area_km2']:.0f} |")
        xs = np.log([r["area_km2"] for r in runs])
        ys = np.log([r["total_s"] for r in runs])
        slope = float(np.polyfit(xs, ys, 1)[0])
        say()
        say(f"Cost exponent in area (least squares over {len(runs)} default builds): **{slope:.2f}**.")
        ex, de = extra[0]["total_s"], runs[1]["total_s"]
        say(f"Exact mode / default on the 3 km city: {ex:.1f} s / {de:.1f} s = {ex / de:.2f}x.")
        svc = service_builds()
        pinned = service_builds(pin=True)
        say()
        say(f"The 3 km city through the service (API, Redis, workers of one numba thread each, a fresh "
            f"store each): 1 worker {svc[1]:.1f} s, 2 workers {svc[2]:.1f} s: **{svc[1] / svc[2]:.2f}x** "
            f"(target >= 1.8x). With each worker on a core of its own (as on separate hosts; unpinned, "
            f"the lone worker's writer thread has the second core): 1 worker {pinned[1]:.1f} s, 2 workers "
            f"{pinned[2]:.1f} s: **{pinned[1] / pinned[2]:.2f}x**.")
        acc = accuracy(4 if args.quick else 12)
        say()
        say(f"Accuracy of the default far field on the 3 km city against exact mode: every voxel of "
            f"{acc['chunks']} random 128 x 128 chunks ({acc['voxels']:.3g} voxels, float32 on both sides):")
        say()
        say("| voxels | median dB | p99 dB | max dB |")
        say("|---|---|---|---|")
        say(f"| all | {acc['median']:.4f} | {acc['p99']:.4f} | {acc['max']:.3f} |")
        say(f"| 10 m AGL and up ({acc['f_voxels']:.3g}) | {acc['f_median']:.4f} | {acc['f_p99']:.4f} | "
            f"{acc['f_max']:.3f} |")
        say()
        say(f"Serving cell identical at {acc['serving']:.4%} of voxels; per-height outage share "
            f"(SINR <= -6 dB) differs by at most {acc['outage_share_pts']:.3f} points. Per chunk: exact "
            f"{acc['exact_s_per_chunk']:.2f} s, default {acc['far_s_per_chunk']:.2f} s.")
        if not args.quick:
            say()
            say_plans(say, plans(str(root / "s5000"), runs[2]["map_id"]))
        c = cold_plan(root / "demo")
        say()
        say(f"Cold `covpath plan` (caastar, 1.3 km, a new process) on the demo map: {c['wall_s']:.2f} s "
            f"wall, {c['rss_mb']:.0f} MB peak RSS.")
    t = {(r["size"], r["mode"]): r["total_s"] for r in runs + extra}
    five = (lambda m: f"{t[(5000, m)]:.1f} s" if (5000, m) in t else "-")  # noqa: E731
    row = (f"| {label} | {t[(1500, 'default')]:.1f} s | {t[(3000, 'default')]:.1f} s | {five('default')} | "
           f"{t[(3000, 'exact')]:.1f} s | {five('coarse')} | {slope:.2f} | {svc[1]:.1f} / {svc[2]:.1f} s: "
           f"{svc[1] / svc[2]:.2f}x | {pinned[1]:.1f} / {pinned[2]:.1f} s: {pinned[1] / pinned[2]:.2f}x |")
    write_section(SECTION, "\n".join(lines), (HISTORY, row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
