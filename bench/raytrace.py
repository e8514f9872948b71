"""Ray-traced validation and calibration on the demo city (docs/raytrace.md).

For every band of the demo map: Sionna RT planes at 30, 60 and 90 m (reused from the store when planes
with the same settings are there), covpath's 3GPP model against them, a log_distance calibration fitted
on 30 and 90 m and checked on 60 m, the calibrated 3-band map's build time beside the default's (same
process, same store), and the paper's evaluation on both maps.

    python bench/raytrace.py [--rays 1e8] [--pairs 3000] [--write]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from _results import demo_map, machine, publish

from covpath.evaluation import VARIANTS, evaluate
from covpath.raytrace.calibrate import calibrate
from covpath.raytrace.compare import compare, table
from covpath.raytrace.planes import RaytraceSettings, load_planes, save_planes
from covpath.store import Store

SECTION = "## Ray-traced validation and calibration (demo city)"
HEIGHTS = (30.0, 60.0, 90.0)
FIT, TEST = (30.0, 90.0), (60.0,)


def _planes(store: Store, cmap, band: str, settings: RaytraceSettings):  # noqa: ANN001, ANN202
    try:
        planes = load_planes(store, cmap.spec, band)
        if planes.settings == settings:
            return planes, "stored"
    except Exception:  # noqa: BLE001 - none stored yet
        pass
    from covpath.raytrace.solve import raytrace

    planes = raytrace(cmap.city, cmap.spec, band, settings, progress=print)
    save_planes(store, cmap.spec, planes)
    return planes, "new"


def _build_s(city, spec) -> float:  # noqa: ANN001
    with tempfile.TemporaryDirectory() as d:
        s = Store(d)
        s.put_city(city)
        t = time.perf_counter()
        s.build_map(city, spec)
        return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--store", default="data/store")
    ap.add_argument("--rays", type=float, default=1e8)
    ap.add_argument("--pairs", type=int, default=3000)
    ap.add_argument("--sector3-rays", type=float, default=1e7,
                    help="rays of the sector3 check (nr3500 only, no calibration); 0 skips it")
    ap.add_argument("--write", action="store_true", help="write bench/RESULTS.md")
    args = ap.parse_args()
    store = Store(args.store)
    cmap = demo_map(args.store)
    settings = RaytraceSettings(heights=HEIGHTS, rays=int(args.rays))
    md = [f"Machine: {machine()}", "",
          f"Sionna RT planes: {settings.rays:.0e} rays per transmitter, depth {settings.depth} (LoS + "
          f"specular reflections), {settings.cell_m} m cells over the 1000 x 1000 m area, heights {HEIGHTS} "
          "m above ground, 19 omni cells. Differences are ray tracer minus covpath.", ""]
    spec = cmap.spec
    fits = {}
    for band in spec.bands:
        planes, how = _planes(store, cmap, band.id, settings)
        res = compare(cmap.city, spec, planes)
        md += [f"### {band.id}: the 3GPP model (`{band.model}`) against the ray tracer", "",
               f"Ray tracing ({how}): {planes.info['total_s']:.0f} s ({planes.info['triangles']} triangles, "
               f"Sionna RT {planes.info['versions']['sionna-rt']}, {planes.info['variant']}).", "",
               table(res["rows"]), ""]
        t = time.perf_counter()
        cal = calibrate(cmap.city, spec, planes, FIT, TEST)
        fit_s = time.perf_counter() - t
        b = cal["band"]
        fits[band.id] = cal
        md += [f"Calibrated on {FIT} m ({fit_s:.0f} s, {cal['evaluations']} evaluations): "
               f"`PL_LoS = {b.pl0_los_db:.2f} + {10 * b.n_los:.2f} log10(d3D)`, "
               f"`PL_NLoS = max(PL_LoS, {b.pl0_nlos_db:.2f} + {10 * b.n_nlos:.2f} log10(d3D))`. "
               f"Held out ({TEST[0]:g} m), before and after:", "",
               table(cal["test_rows_before"] + cal["test_rows"]).replace(
                   f"| | {TEST[0]:g} m | {TEST[0]:g} m |",
                   f"| | {TEST[0]:g} m, 3GPP | {TEST[0]:g} m, calibrated |"),
               ""]
        spec = cal["spec"]
    times = {"default": [], "calibrated": []}
    for _ in range(2):  # alternating, the faster of two each
        times["default"].append(_build_s(cmap.city, cmap.spec))
        times["calibrated"].append(_build_s(cmap.city, spec))
    t_default, t_cal = min(times["default"]), min(times["calibrated"])
    store.build_map(cmap.city, spec)
    cal_map = store.open_map(spec.map_id)
    md += ["### The calibrated map", "",
           f"Map `{spec.map_id}` (all three bands calibrated). Build, 3 bands, in process, one after the "
           f"other in this run, alternating, the faster of two each: default model {t_default:.1f} s, "
           f"calibrated {t_cal:.1f} s.", ""]
    evs = {}
    for name, m in (("3GPP", cmap), ("calibrated", cal_map)):
        evs[name] = evaluate(m, args.pairs, 0, variants=tuple(v for v in VARIANTS))
    for metric, fmt, scale, head in (("mean_sinr_db", "{:.2f}", 1.0, "mean SINR (dB)"),
                                     ("outage_probability", "{:.2f}", 100.0, "outage probability (%)"),
                                     ("mean_outage_length_m", "{:.1f}", 1.0, "mean outage length (m)"),
                                     ("length_normalised", "{:.3f}", 1.0, "normalised length")):
        tabs = {k: ev.table(metric) for k, ev in evs.items()}
        cols = [(b.id, k) for b in cmap.spec.bands for k in evs]
        md += [f"| {head}, {args.pairs} pairs | " + " | ".join(f"{b} {k}" for b, k in cols) + " |",
               "|---|" + "---|" * len(cols)]
        for v in VARIANTS:
            cells = []
            for b, k in cols:
                val = tabs[k][v.name][b]
                cells.append("-" if val is None else fmt.format(val * scale))
            md.append(f"| {v.name} | " + " | ".join(cells) + " |")
        md.append("")
    if args.sector3_rays:
        from covpath.cli._common import map_spec

        spec3 = map_spec(cmap.city, antenna="sector3")
        store.build_map(cmap.city, spec3)
        m3 = store.open_map(spec3.map_id)
        st3 = RaytraceSettings(heights=HEIGHTS, rays=int(args.sector3_rays))
        planes, how = _planes(store, m3, "nr3500", st3)
        res = compare(m3.city, m3.spec, planes)
        md += [f"### nr3500 with `sector3` antennas (57 cells; map `{spec3.map_id}`), {st3.rays:.0e} rays",
               "", f"Ray tracing ({how}): {planes.info['total_s']:.0f} s. covpath's sector pattern is "
               "registered with Sionna RT, so both sides use the same antennas.", "", table(res["rows"]), ""]
        from covpath.raytrace.solve import raytrace

        st0 = st3.model_copy(update={"heights": (60.0,), "depth": 0})
        los_only = raytrace(m3.city, m3.spec, "nr3500", st0)
        md += ["The same at 60 m with the line of sight alone (depth 0, not stored): the pattern against "
               "covpath's.", "", table(compare(m3.city, m3.spec, los_only)["rows"]), ""]
    return publish(SECTION, "\n".join(md), args.write)


if __name__ == "__main__":
    raise SystemExit(main())
