"""``covpath`` commands for ray-traced validation and calibration: raytrace, compare, calibrate
(docs/raytrace.md). ``raytrace`` needs the ``raytrace`` extra (Sionna RT); the others read stored
planes only."""

from __future__ import annotations

import argparse
import json
import sys

from covpath.cli._common import command, open_map_ref, open_store, parse_numbers, say
from covpath.errors import InvalidInput


def _heights(text: str, name: str) -> tuple[float, ...]:
    v = parse_numbers(text, name)
    if not v:
        raise InvalidInput("give at least one height, e.g. 30,60", name)
    return v


def _rays(text: str) -> int:
    try:
        v = float(text)
    except ValueError:
        raise InvalidInput(f"{text!r} is not a number (e.g. 1e7)", "rays") from None
    if not v.is_integer():
        raise InvalidInput(f"{text!r} is not a whole number of rays", "rays")
    return int(v)


def _map_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--band", required=True, help="band id")


def _cfg_raytrace(p: argparse.ArgumentParser) -> None:
    _map_options(p)
    p.add_argument("--heights", default="30,60,90", help="plane heights above ground, m, comma-separated")
    p.add_argument("--rays", default="1e7", help="rays per transmitter")
    p.add_argument("--depth", type=int, default=2, help="specular reflections per path")
    p.add_argument("--cell", type=int, default=5, help="plane cell edge, m")
    p.add_argument("--seed", type=int, default=42, help="the ray lattice's seed")


@command("raytrace", _cfg_raytrace)
def _raytrace(args: argparse.Namespace) -> int:
    """Ray-trace planes over a map with Sionna RT and store them beside it (needs covpath[raytrace]).

    The city is meshed from its DSM (flat roofs per building region, walls at height steps, terrain),
    every map cell becomes a transmitter with covpath's antenna pattern, and Sionna's radio-map solver
    gives each plane cell's path gain per map cell (line of sight and specular reflections). Prints the
    time taken; `covpath compare` and `covpath calibrate` read the result.
    """
    from pydantic import ValidationError

    from covpath.raytrace.planes import RaytraceSettings, save_planes
    from covpath.raytrace.solve import raytrace

    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    try:
        settings = RaytraceSettings(heights=_heights(args.heights, "heights"), rays=_rays(args.rays),
                                    depth=args.depth, cell_m=args.cell, seed=args.seed)
    except ValidationError as e:
        err = e.errors()[0]
        field = str(err["loc"][0]) if err["loc"] else "settings"
        raise InvalidInput(err["msg"], {"cell_m": "cell"}.get(field, field)) from None
    planes = raytrace(cmap.city, cmap.spec, args.band, settings,
                      progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_planes(store, cmap.spec, planes)
    i = planes.info
    say(f"ray-traced {len(settings.heights)} plane(s) of {planes.grid.ny} x {planes.grid.nx} cells, "
        f"{len(planes.cell_ids)} transmitters, {settings.rays:.3g} rays each: {i['total_s']:.1f} s "
        f"(solve {i['solve_s']:.1f} s, {i['triangles']} triangles)")
    return 0


def _cfg_compare(p: argparse.ArgumentParser) -> None:
    _map_options(p)
    p.add_argument("--figure", help="also draw SINR difference maps and CDFs to this PNG")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")


@command("compare", _cfg_compare)
def _compare(args: argparse.Namespace) -> int:
    """Compare a map's model with the ray-traced planes stored for it, on the same cells.

    Per height: strongest-cell power and SINR differences (ray tracer minus covpath), outage share of
    each, same serving cell, LoS agreement, and the median difference over LoS and NLoS links.
    """
    from covpath.raytrace.compare import compare, figure, table
    from covpath.raytrace.planes import load_planes

    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    planes = load_planes(store, cmap.spec, args.band)
    result = compare(cmap.city, cmap.spec, planes)
    if args.json:
        say(json.dumps(result["rows"], indent=2))  # no NaN: empty statistics are null
    else:
        say(f"map {cmap.map_id}, band {args.band} ({result['model']}), ray tracer: "
            f"{planes.settings.rays:.3g} rays, depth {planes.settings.depth}")
        say(table(result["rows"]))
    if args.figure:
        title = f"map {cmap.map_id}, {args.band}: ray tracer vs covpath ({result['model']})"
        try:
            figure(result, args.figure, title)
        except OSError as e:
            raise InvalidInput(f"cannot write {args.figure!r}: {e.strerror or e}", "figure") from None
        print(args.figure, file=sys.stderr if args.json else sys.stdout, flush=True)
    return 0


def _cfg_calibrate(p: argparse.ArgumentParser) -> None:
    _map_options(p)
    p.add_argument("--fit", default="30,90", help="heights to fit on, m")
    p.add_argument("--test", default="60", help="held-out heights to check on, m")
    p.add_argument("--no-build", action="store_true", help="only fit and print; do not build the map")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


@command("calibrate", _cfg_calibrate)
def _calibrate(args: argparse.Namespace) -> int:
    """Fit a band's path loss (log_distance: LoS and NLoS intercept and slope) to the ray-traced planes.

    Fits on --fit heights, reports the held-out --test heights before and after, then builds the
    calibrated map (the same spec with the fitted band; another map id) and prints its id last (--json:
    the id is in the JSON). Calibrate several bands by calibrating the printed map again with the next
    band.
    """
    from covpath.cli.maps import _build
    from covpath.raytrace.calibrate import calibrate
    from covpath.raytrace.compare import table
    from covpath.raytrace.planes import load_planes

    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    planes = load_planes(store, cmap.spec, args.band)
    res = calibrate(cmap.city, cmap.spec, planes, _heights(args.fit, "fit"), _heights(args.test, "test"))
    b = res["band"]
    if args.json:
        if not args.no_build:
            store.build_map(cmap.city, res["spec"])
        say(json.dumps({k: v for k, v in res.items() if k not in ("band", "spec")} |
                       {"band": b.model_dump(mode="json"), "map_id": res["spec"].map_id}, indent=2))
        return 0
    say(f"{args.band}: PL_LoS = {b.pl0_los_db:.2f} + {10 * b.n_los:.2f} log10(d3D), "
        f"PL_NLoS = max(PL_LoS, {b.pl0_nlos_db:.2f} + {10 * b.n_nlos:.2f} log10(d3D)); "
        f"objective (mean |SINR error| + mean |power error|) on the fit heights "
        f"{res['objective_db']:.3f} dB ({res['evaluations']} evaluations)")
    if not res["converged"]:
        say(f"note: the fit did not converge ({res['message']})")
    if res["at_bounds"]:
        say(f"note: the fit left {', '.join(res['at_bounds'])} on a bound")
    say(f"held out, the map's model ({cmap.spec.band(args.band).model}):")
    say(table(res["test_rows_before"]))
    say("held out, calibrated:")
    say(table(res["test_rows"]))
    if args.no_build:
        say(res["spec"].map_id)
        return 0
    _build(store, cmap.city, res["spec"])
    return 0
