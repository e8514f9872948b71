"""``covpath`` commands for planning and evaluation: plan, evaluate, profile-figure.

``--map`` takes a map id, or ``demo`` for the demo city's default map (``covpath build-map --city demo``).
Positions are ``X,Y`` in the map's CRS (``--lonlat``: ``LON,LAT``), optionally ``X,Y,ALT`` with ALT
metres above ground (``--alt amsl``: AMSL); without ALT the lowest feasible altitude is used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from covpath import specs
from covpath.cli._common import (
    command,
    open_map_ref,
    open_store,
    parse_numbers,
    parse_params,
    parse_position,
    say,
)


def _add_positions(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo' (the demo city's default map)")
    p.add_argument("--band", default="nr3500", help="band id")
    p.add_argument("--from", dest="start", required=True, metavar="X,Y[,ALT]", help="start")
    p.add_argument("--to", dest="goal", required=True, metavar="X,Y[,ALT]", help="goal")
    p.add_argument("--lonlat", action="store_true", help="positions are LON,LAT (WGS84)")
    p.add_argument("--alt", choices=["agl", "amsl"], default="agl", help="reference of a position's ALT")


def _cfg_plan(p: argparse.ArgumentParser) -> None:
    # no registry import here: building the parser must stay fast for every command (covpath maps)
    _add_positions(p)
    p.add_argument("--planner", default=specs.DEFAULT_PLANNER,
                   help="a registered planner (covpath planners lists them)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="planner parameter, repeatable (e.g. caa3d: w=0.2); covpath planners lists them")
    p.add_argument("--allow-backward", action="store_true", help="caastar: allow backward moves")
    p.add_argument("--out", action="append", metavar="FILE",
                   help="output file, repeatable; the extension picks the format (.geojson, .plan, .kml, "
                   "...: covpath planners lists them) (default: path.geojson here)")
    p.add_argument("--zones", action="append", default=[], metavar="ID",
                   help="zone set id (covpath zones import FILE), repeatable: plan around its geozones")
    p.add_argument("--authorise", action="append", default=[], metavar="ZONE",
                   help="a REQ_AUTHORISATION / CONDITIONAL zone id the flight may enter, repeatable")
    p.add_argument("--zone-buffer", type=float, default=None, metavar="M",
                   help="lateral buffer around every zone, m (default 10)")
    p.add_argument("--via", action="append", default=[], metavar="X,Y",
                   help="a route point the ground track follows, repeatable, in order")
    p.add_argument("--departure", help="take-off time, RFC 3339 (time-limited zones and the intent)")


@command("plan", _cfg_plan)
def _plan(args: argparse.Namespace) -> int:
    """Plan one path; print its metrics and write it (GeoJSON, QGroundControl .plan, KML, ...).

    Positions are X,Y in the map's CRS (--lonlat: LON,LAT), optionally X,Y,ALT with ALT in metres above
    ground (--alt amsl: above mean sea level); without ALT the lowest feasible altitude is used.
    """
    from covpath.formats import by_extension
    from covpath.planning import plan
    from covpath.request import PlanRequest

    params = parse_params(args.param)
    if args.allow_backward:
        params["allow_backward"] = True
    outs = [(Path(o), by_extension(o)) for o in (args.out or ["path.geojson"])]
    body = {
        "band": args.band,
        "planner": args.planner,
        "start": parse_position(args.start, args.lonlat, args.alt, "start"),
        "goal": parse_position(args.goal, args.lonlat, args.alt, "goal"),
        "params": params,
        "zones": args.zones,
        "authorisations": args.authorise,
        "route": [parse_position(v, args.lonlat, args.alt, f"route[{i}]") for i, v in enumerate(args.via)],
    }
    if args.zone_buffer is not None:
        body["zone_buffer_m"] = args.zone_buffer
    if args.departure:
        body["mission"] = {"departure": args.departure}
    req = PlanRequest.parse(body)
    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    path = plan(cmap, req, zone_sets=[(z, store.get_zones(z)) for z in dict.fromkeys(req.zones)])
    m = path.metrics
    mol = m["mean_outage_length_m"]
    norm = m["length_normalised"]
    say(f"map {cmap.map_id}, band {req.band}, planner {req.planner} {json.dumps(req.params)}")
    say(f"  nodes               {m['n_nodes']} ({len(path.waypoints())} waypoints)")
    ratio = "-" if norm is None else f"{norm:.3f}"
    say(f"  length              {m['length_m']:.1f} m ({ratio} x straight)")
    say(f"  mean SINR           {m['mean_sinr_db']:.2f} dB")
    say(f"  outage probability  {100 * m['outage_probability']:.2f} % (SINR <= -6 dB)")
    say(f"  outages             {len(m['outage_lengths_m'])}, mean length "
        f"{'-' if mol is None else f'{mol:.1f} m'}")
    say(f"  handovers           {m['handovers']}")
    say(f"  altitude            {path.agl.min():.1f}-{path.agl.max():.1f} m AGL, "
        f"{path.amsl.min():.1f}-{path.amsl.max():.1f} m AMSL")
    air = m.get("airspace")
    if air is not None:
        say(f"  ground track        {air['track_length_m']:.1f} m ({air['direct_length_m']:.1f} m direct), "
            f"{len(air['route'])} route points")
        if "zones" in air:
            say(f"  geozones            {len(air['zones'])} enforced, {len(air['ignored'])} ignored, "
                f"{air['violations']} nodes inside one")
    rendered = [(out, fmt.render(path)) for out, fmt in outs]  # every format first: no partial output
    for out, body in rendered:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(body)
        say(f"wrote {out}")
    return 0


def _cfg_planners(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="the registry as JSON (with parameter schemas)")


@command("planners", _cfg_planners)
def _planners(args: argparse.Namespace) -> int:
    """List the planners and output formats with their parameters and defaults."""
    from covpath.formats import FORMATS
    from covpath.planners import PLANNERS

    if args.json:
        say(json.dumps({"planners": [p.describe() for p in PLANNERS.values()],
                        "formats": [f.describe() for f in FORMATS.values()]}, indent=2))
        return 0
    for spec in PLANNERS.values():
        defaults = ", ".join(f"{k}={v}" for k, v in spec.params().model_dump().items()) or "no parameters"
        say(f"{spec.name:13s} {spec.summary}{' (the paper)' if spec.in_paper else ''}")
        say(f"{'':13s} {defaults}")
    say("formats: " + ", ".join(f"{f.name} ({f.extension})" for f in FORMATS.values()))
    return 0


def _cfg_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--pairs", type=int, default=3000, help="number of seeded start/goal pairs")
    p.add_argument("--seed", type=int, default=0, help="seed of the pairs")
    p.add_argument("--bands", help="comma-separated band ids (default: all of the map's)")
    p.add_argument("--out", help="output folder (default: eval-<map id> here, pareto-<map id> with --pareto)")
    p.add_argument("--workers", type=int, help="planning threads (default: the CPU count, at most 8)")
    p.add_argument("--no-backward", action="store_true", help="skip the allow_backward CAA* variant")
    p.add_argument("--no-figures", action="store_true", help="tables and data only")
    p.add_argument("--planners",
                   help="comma-separated extra variants beyond the paper's (e.g. caastar_safe,caa3d)")
    p.add_argument("--pareto", action="store_true", help="sweep w of caa3d and caastar_safe instead")
    p.add_argument("--weights", help="comma-separated w of the --pareto sweep (default 0,0.05,0.2,1)")
    p.add_argument("--handover-costs",
                   help="comma-separated handover costs (m) of extra caa3d variants in the --pareto sweep")
    p.add_argument("--zones", action="append", default=[], metavar="ID",
                   help="zone set id, repeatable: the same pairs planned around its geozones")
    p.add_argument("--authorise", action="append", default=[], metavar="ZONE", help="authorised zone id")
    p.add_argument("--departure", help="with --zones: take-off time of every pair, RFC 3339 (time-limited "
                   "zones count when active within --window minutes of it)")
    p.add_argument("--window", type=float, default=30.0, help="with --departure: minutes the flights span")


@command("evaluate", _cfg_evaluate)
def _evaluate(args: argparse.Namespace) -> int:
    """Run the paper's evaluation: every planner x band on seeded pairs; write tables and figures.

    The tables (mean SINR, mean outage length, outage probability, normalised length) stand beside the
    paper's numbers, in Markdown and CSV, with summary.json, per-pair CSVs and figures.
    """
    from tqdm import tqdm

    from covpath.errors import InvalidInput
    from covpath.evaluation import (
        PARETO_WEIGHTS,
        VARIANTS,
        evaluate,
        pareto_variants,
        variant_by_name,
        write_pareto,
        write_report,
    )

    if args.pairs < 1:
        raise InvalidInput(f"must be at least 1, got {args.pairs}", "pairs")
    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    airspace = None
    if args.zones:
        from datetime import datetime, timedelta

        from covpath.airspace.space import compile_airspace

        t0 = t1 = None
        if args.departure:
            try:
                t0 = datetime.fromisoformat(args.departure)
            except ValueError:
                raise InvalidInput(f"{args.departure!r} is not an RFC 3339 time", "departure") from None
            if t0.tzinfo is None:
                raise InvalidInput("give the departure's time zone (e.g. 2026-06-01T10:00:00Z)", "departure")
            t1 = t0 + timedelta(minutes=args.window)
        sets = [(z, store.get_zones(z)) for z in dict.fromkeys(args.zones)]
        airspace = compile_airspace(cmap.city, sets, args.authorise, t0, t1)
    bands = tuple(b.strip() for b in args.bands.split(",") if b.strip()) if args.bands else None
    variants = tuple(v for v in VARIANTS if not (args.no_backward and v.name == "caastar_backward"))
    if args.planners:
        variants += tuple(variant_by_name(n.strip()) for n in args.planners.split(",") if n.strip())
    if args.pareto:
        weights = parse_numbers(args.weights, "weights") or PARETO_WEIGHTS
        hos = parse_numbers(args.handover_costs, "handover-costs")
        variants = pareto_variants(weights, handover_costs=hos)
    bar = tqdm(total=args.pairs, unit="pair", desc="evaluating", disable=not sys.stderr.isatty())

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    ev = evaluate(cmap, args.pairs, args.seed, bands=bands, variants=variants, workers=args.workers,
                  progress=progress, airspace=airspace)
    bar.close()
    if ev.flown is not None:
        import numpy as np

        f = ev.flown
        direct = np.hypot(ev.pairs[f, 2] - ev.pairs[f, 0], ev.pairs[f, 3] - ev.pairs[f, 1])
        say(f"geozones: {int(f.sum())} of {ev.n_pairs} pairs flown ({int(ev.no_route.sum())} without a "
            f"route, {int((~f & ~ev.no_route).sum())} with an endpoint inside a zone), "
            f"{int((ev.track_m[f] > 1.0001 * direct).sum())} re-routed; nodes inside a zone: "
            f"{int(ev.zone_violations.sum())}")
    if args.pareto:
        out = Path(args.out or f"pareto-{cmap.map_id}")
        files = write_pareto(ev, out)
        say((out / "sweep.md").read_text())
        say(f"wrote {len(files)} files to {out}")
        return 0
    out = Path(args.out or f"eval-{cmap.map_id}")
    files = write_report(ev, out, figures=not args.no_figures)
    say((out / "README.md").read_text().split("## Figures")[0])
    say(f"wrote {len(files)} files to {out}")
    return 0


def _cfg_profile_figure(p: argparse.ArgumentParser) -> None:
    _add_positions(p)
    p.add_argument("--out", help="PNG output (default: profile-<band>.png here)")


@command("profile-figure", _cfg_profile_figure)
def _profile_figure(args: argparse.Namespace) -> int:
    """Draw the paper's Fig. 2: the profile start -> goal coloured by SINR, with every planner's path.

    Positions are X,Y in the map's CRS (--lonlat: LON,LAT), optionally X,Y,ALT with ALT in metres above
    ground (--alt amsl: above mean sea level); without ALT the lowest feasible altitude is used.
    """
    import numpy as np

    from covpath.evaluation import VARIANTS
    from covpath.metrics import path_metrics
    from covpath.planners import straight
    from covpath.planning import plan_profile, run_planner
    from covpath.plots import profile_figure
    from covpath.request import PlanRequest

    req = PlanRequest.parse(
        {
            "band": args.band,
            "planner": "straight",
            "start": parse_position(args.start, args.lonlat, args.alt, "start"),
            "goal": parse_position(args.goal, args.lonlat, args.alt, "goal"),
        }
    )
    cmap = open_map_ref(open_store(args), args.map)
    prof, ks, kg, _via = plan_profile(cmap, req)
    ref = straight(prof, ks, kg).length(prof.step)
    drawn = {}
    for var in VARIANTS:
        path = run_planner(prof, ks, kg, var.planner, var.params)
        si, lv = path.sample, path.level
        m = path_metrics(prof.sinr[si, lv], prof.serving[si, lv], path.segment_lengths(prof.step), ref)
        mol = m["mean_outage_length_m"]
        text = (f"{var.label}: {m['mean_sinr_db']:.1f} dB, outage {100 * m['outage_probability']:.1f} %"
                f" ({'-' if mol is None else f'{mol:.0f} m'}), length x{m['length_normalised']:.2f}")
        drawn[var.label] = (si * prof.step, prof.z[lv].astype(np.float64), text)
        say(text)
    out = Path(args.out or f"profile-{args.band}.png")
    length = (prof.n - 1) * prof.step
    title = f"{cmap.city.meta.name}, band {args.band}: {length:.0f} m profile ({cmap.map_id})"
    profile_figure(prof, drawn, out, title=title)
    say(f"wrote {out}")
    return 0
