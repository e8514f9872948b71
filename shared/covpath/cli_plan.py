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
from typing import Any

from covpath.cli import command, open_store
from covpath.errors import InvalidInput

_PLANNER_CHOICES = ("straight", "agl22", "och", "caastar", "caastar_safe", "caa3d")


def open_map_ref(store, ref: str):  # noqa: ANN001, ANN201 - Store -> CoverageMap
    """A map id, or ``demo``: the map ``covpath build-map --city demo`` builds with its defaults."""
    if ref == "demo":
        from covpath.bands import DEFAULT_BANDS
        from covpath.demo import demo_city
        from covpath.volume import MapSpec

        city = demo_city()
        ref = MapSpec(city_id=city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=city.meta.area).map_id
    return store.open_map(ref)


def _position(text: str, lonlat: bool, alt: str, name: str) -> dict[str, float]:
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        raise InvalidInput(f"{text!r} is not X,Y or X,Y,ALT", name) from None
    if len(v) not in (2, 3):
        raise InvalidInput(f"{text!r} is not X,Y or X,Y,ALT", name)
    keys = ("lon", "lat") if lonlat else ("x", "y")
    out: dict[str, float] = dict(zip(keys, v[:2], strict=True))
    if len(v) == 3:
        out["agl" if alt == "agl" else "z"] = v[2]
    return out


def _params(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise InvalidInput(f"{item!r} is not KEY=VALUE", "param")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _add_positions(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--band", default="nr3500")
    p.add_argument("--from", dest="start", required=True, metavar="X,Y[,ALT]")
    p.add_argument("--to", dest="goal", required=True, metavar="X,Y[,ALT]")
    p.add_argument("--lonlat", action="store_true", help="positions are LON,LAT (WGS84)")
    p.add_argument("--alt", choices=["agl", "amsl"], default="agl", help="reference of a position's ALT")


def _cfg_plan(p: argparse.ArgumentParser) -> None:
    _add_positions(p)
    p.add_argument("--planner", choices=_PLANNER_CHOICES, default="caastar")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="planner parameter (repeatable)")
    p.add_argument("--allow-backward", action="store_true", help="caastar: allow backward moves")
    p.add_argument("--out", default="path.geojson", help="GeoJSON output")
    p.add_argument("--qgc", help="also write a QGroundControl .plan here")
    p.add_argument("--kml", help="also write KML here")


@command("plan", _cfg_plan)
def _plan(args: argparse.Namespace) -> int:
    """Plan one path; print its metrics and write it as GeoJSON."""
    from covpath.formats import FORMATS
    from covpath.planning import plan
    from covpath.request import PlanRequest

    params = _params(args.param)
    if args.allow_backward:
        params["allow_backward"] = True
    req = PlanRequest.parse(
        {
            "band": args.band,
            "planner": args.planner,
            "start": _position(args.start, args.lonlat, args.alt, "start"),
            "goal": _position(args.goal, args.lonlat, args.alt, "goal"),
            "params": params,
        }
    )
    cmap = open_map_ref(open_store(args), args.map)
    path = plan(cmap, req)
    m = path.metrics
    mol = m["mean_outage_length_m"]
    norm = m["length_normalised"]
    print(f"map {cmap.map_id}, band {req.band}, planner {req.planner} {json.dumps(req.params)}")
    print(f"  nodes               {m['n_nodes']} ({len(path.waypoints())} waypoints)")
    ratio = "-" if norm is None else f"{norm:.3f}"
    print(f"  length              {m['length_m']:.1f} m ({ratio} x straight)")
    print(f"  mean SINR           {m['mean_sinr_db']:.2f} dB")
    print(f"  outage probability  {100 * m['outage_probability']:.2f} % (SINR <= -6 dB)")
    print(f"  outages             {len(m['outage_lengths_m'])}, mean length "
          f"{'-' if mol is None else f'{mol:.1f} m'}")
    print(f"  handovers           {m['handovers']}")
    print(f"  altitude            {path.agl.min():.1f}-{path.agl.max():.1f} m AGL, "
          f"{path.amsl.min():.1f}-{path.amsl.max():.1f} m AMSL")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(FORMATS["geojson"].render(path))
    print(f"wrote {out}")
    if args.qgc:
        Path(args.qgc).write_bytes(FORMATS["plan"].render(path))
        print(f"wrote {args.qgc}")
    if args.kml:
        Path(args.kml).write_bytes(FORMATS["kml"].render(path))
        print(f"wrote {args.kml}")
    return 0


def _cfg_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--pairs", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bands", help="comma-separated band ids (default: all of the map's)")
    p.add_argument("--out", help="output folder (default docs/eval/<map_id>)")
    p.add_argument("--workers", type=int, help="planning threads (default: the CPU count)")
    p.add_argument("--no-backward", action="store_true", help="skip the allow_backward CAA* variant")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--planners",
                   help="comma-separated extra variants beyond the paper's: caastar_safe, caa3d")
    p.add_argument("--pareto", action="store_true",
                   help="sweep w of caa3d and caastar_safe (figures, tables to --out, default docs/pareto)")
    p.add_argument("--weights", help="comma-separated w of the --pareto sweep (default 0,0.05,0.2,1)")
    p.add_argument("--handover-costs",
                   help="comma-separated handover costs (m) of extra caa3d variants in the --pareto sweep")


@command("evaluate", _cfg_evaluate)
def _evaluate(args: argparse.Namespace) -> int:
    """Run the paper's evaluation: every planner x band on seeded pairs; write tables and figures."""
    from tqdm import tqdm

    from covpath.evaluation import (
        PARETO_WEIGHTS,
        VARIANTS,
        evaluate,
        pareto_variants,
        variant_by_name,
        write_pareto,
        write_report,
    )

    cmap = open_map_ref(open_store(args), args.map)
    bands = tuple(b.strip() for b in args.bands.split(",") if b.strip()) if args.bands else None
    variants = tuple(v for v in VARIANTS if not (args.no_backward and v.name == "caastar_backward"))
    if args.planners:
        variants += tuple(variant_by_name(n.strip()) for n in args.planners.split(",") if n.strip())
    if args.pareto:
        weights = (tuple(float(w) for w in args.weights.split(",") if w.strip()) if args.weights
                   else PARETO_WEIGHTS)
        hos = tuple(float(h) for h in (args.handover_costs or "").split(",") if h.strip())
        variants = pareto_variants(weights, handover_costs=hos)
    bar = tqdm(total=args.pairs, unit="pair", desc="evaluating", disable=not sys.stderr.isatty())

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    ev = evaluate(cmap, args.pairs, args.seed, bands=bands, variants=variants, workers=args.workers,
                  progress=progress)
    bar.close()
    if args.pareto:
        out = Path(args.out or "docs/pareto")
        files = write_pareto(ev, out)
        print((out / "sweep.md").read_text())
        print(f"wrote {len(files)} files to {out}")
        return 0
    out = Path(args.out or f"docs/eval/{cmap.map_id}")
    files = write_report(ev, out, figures=not args.no_figures)
    print((out / "README.md").read_text().split("## Figures")[0])
    print(f"wrote {len(files)} files to {out}")
    return 0


def _cfg_profile_figure(p: argparse.ArgumentParser) -> None:
    _add_positions(p)
    p.add_argument("--out", help="PNG output (default docs/profile-<band>.png)")


@command("profile-figure", _cfg_profile_figure)
def _profile_figure(args: argparse.Namespace) -> int:
    """The paper's Fig. 2: the profile start -> goal coloured by SINR, with every planner's path."""
    import numpy as np

    from covpath.evaluation import VARIANTS
    from covpath.metrics import path_metrics
    from covpath.planners import PLANNERS, straight
    from covpath.planning import plan_profile
    from covpath.plots import profile_figure
    from covpath.request import PlanRequest

    req = PlanRequest.parse(
        {
            "band": args.band,
            "planner": "straight",
            "start": _position(args.start, args.lonlat, args.alt, "start"),
            "goal": _position(args.goal, args.lonlat, args.alt, "goal"),
        }
    )
    cmap = open_map_ref(open_store(args), args.map)
    prof, ks, kg = plan_profile(cmap, req)
    ref = straight(prof, ks, kg).length(prof.step)
    drawn = {}
    for var in VARIANTS:
        path = PLANNERS[var.planner](prof, ks, kg, var.params)
        si, lv = path.sample, path.level
        m = path_metrics(prof.sinr[si, lv], prof.serving[si, lv], path.segment_lengths(prof.step), ref)
        mol = m["mean_outage_length_m"]
        text = (f"{var.label}: {m['mean_sinr_db']:.1f} dB, outage {100 * m['outage_probability']:.1f} %"
                f" ({'-' if mol is None else f'{mol:.0f} m'}), length x{m['length_normalised']:.2f}")
        drawn[var.label] = (si * prof.step, prof.z[lv].astype(np.float64), text)
        print(text)
    out = Path(args.out or f"docs/profile-{args.band}.png")
    length = (prof.n - 1) * prof.step
    title = f"{cmap.city.meta.name}, band {args.band}: {length:.0f} m profile ({cmap.map_id})"
    profile_figure(prof, drawn, out, title=title)
    print(f"wrote {out}")
    return 0
