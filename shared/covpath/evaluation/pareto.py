"""The Pareto sweep: the coverage weight ``w`` of ``caa3d`` and ``caastar_safe`` against length and outage.

:func:`pareto_variants` lists the paper's variants plus ``planner x w`` for each swept weight (and
``caa3d`` with extra handover costs); :func:`write_pareto` draws one front per band (normalised length
against outage probability, mean SINR as colour) and writes ``sweep.md`` with the tables and, for
``caa3d``, whether a setting reaches the goal: outage probability and mean outage length no worse than
CAA*'s at a normalised length no longer than CAA*'s.
"""

from __future__ import annotations

import json
from pathlib import Path

from covpath.evaluation.run import VARIANTS, Evaluation, Variant
from covpath.planners import PLANNERS, Caa3dParams

PARETO_WEIGHTS: tuple[float, ...] = (0.0, 0.05, 0.2, 1.0)
"""The default weights ``w`` of the Pareto sweep."""


def pareto_variants(weights: tuple[float, ...] = PARETO_WEIGHTS, planners: tuple[str, ...] = ("caa3d",
                    "caastar_safe"), handover_costs: tuple[float, ...] = ()) -> tuple[Variant, ...]:
    """The paper's variants (without the backward CAA*), ``planner x w`` for every swept weight, and
    ``caa3d`` with its default ``w`` and each of ``handover_costs`` (m of length per serving-cell change)."""
    out = [v for v in VARIANTS if v.name != "caastar_backward"]
    for p in planners:
        model = PLANNERS[p].params
        out += [Variant(f"{p}_w{w:g}", p, model(w=w), f"{p} w={w:g}") for w in weights]
    out += [Variant(f"caa3d_ho{h:g}", "caa3d", Caa3dParams(handover_cost=h), f"caa3d handover {h:g} m")
            for h in handover_costs]
    return tuple(out)


def write_pareto(ev: Evaluation, out: str | Path, goal_reference: str = "caastar") -> dict[str, Path]:
    """Figures ``pareto_<band>.png`` and ``sweep.md`` (tables per band; for ``caa3d``, the settings that
    reach the goal: outage probability and mean outage length no worse than ``goal_reference`` at a
    normalised length at most its) of a Pareto sweep (:func:`pareto_variants`)."""
    from covpath import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tabs = {m: ev.table(m) for m in ("mean_sinr_db", "outage_probability", "mean_outage_length_m",
                                     "length_normalised", "handovers_per_km")}
    files: dict[str, Path] = {}
    md = [f"# Pareto sweep on map `{ev.map_id}`\n",
          f"{ev.n_pairs} seeded pairs (seed {ev.seed}, the evaluation's first pairs), bands "
          f"{', '.join(ev.bands)}; wall time {ev.timings.get('total_s', 0.0):.0f} s "
          f"({ev.timings.get('workers')} threads).\n"]
    for band in ev.bands:
        curves: dict[str, list[tuple[float, float, float, float]]] = {}
        points: dict[str, tuple[float, float]] = {}
        sinr: dict[str, float] = {}
        for v in ev.variants:
            ln, ms, op = (tabs[m][v.name][band] for m in ("length_normalised", "mean_sinr_db",
                                                         "outage_probability"))
            if hasattr(v.params, "w") and not v.params.handover_cost:  # a w curve; others are points
                curves.setdefault(v.planner, []).append((float(v.params.w), ln, ms, op))
            else:
                points[v.label] = (ln, op)
                sinr[v.label] = ms
        name = f"pareto_{band}.png"
        plots.pareto_figure(curves, points, sinr, f"Pareto front, {band} ({ev.n_pairs} pairs)", out / name)
        files[name] = out / name
        md.append(f"## {band}\n\n![{name}]({name})\n")
        md.append("| variant | mean SINR (dB) | outage (%) | mean outage length (m) | normalised length | "
                  "handovers / km | goal |\n|---|---|---|---|---|---|---|")
        ref = goal_reference
        r_op, r_ol, r_ln = (tabs[m][ref][band] for m in ("outage_probability", "mean_outage_length_m",
                                                         "length_normalised"))
        for v in ev.variants:
            op, ol, ln = (tabs[m][v.name][band] for m in ("outage_probability", "mean_outage_length_m",
                                                          "length_normalised"))
            goal = ""
            if v.planner == "caa3d":
                ok = op <= r_op and (ol or 0.0) <= (r_ol or 0.0) and ln <= r_ln
                goal = "yes" if ok else "no"
            md.append(f"| {v.name} | {tabs['mean_sinr_db'][v.name][band]:.2f} | {100 * op:.2f} | "
                      f"{'-' if ol is None else f'{ol:.1f}'} | {ln:.3f} | "
                      f"{tabs['handovers_per_km'][v.name][band]:.2f} | {goal} |")
        md.append("")
    (out / "summary.json").write_text(json.dumps({
        "map_id": ev.map_id, "pairs": ev.n_pairs, "seed": ev.seed, "timings": ev.timings,
        "variants": [{"name": v.name, "planner": v.planner, "params": v.params.model_dump()}
                     for v in ev.variants], "tables": tabs}, indent=2))
    files["summary.json"] = out / "summary.json"
    (out / "sweep.md").write_text("\n".join(md) + "\n")
    files["sweep.md"] = out / "sweep.md"
    return files
