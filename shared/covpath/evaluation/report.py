"""The report of an evaluation: the paper's tables side by side with covpath's, CSV, JSON, figures.

:func:`write_report` writes, to a folder: one Markdown and one CSV table per metric (mean SINR: the
paper's Table I; mean outage length: Table II; outage probability; normalised length), ``summary.json``
(every table, the variants, constraints and timings), ``pairs.csv``, ``paths.csv`` (one row per pair x
planner x band), the figures (SINR CDF per band, outage probability, outage-length CDF, normalised
length) and ``README.md`` with all of it together.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from covpath.evaluation.run import Evaluation, hist_edges

PAPER_BANDS: dict[str, str] = {"lte1800": "4G", "nr3500": "5G 3.5 GHz", "mmw28": "5G 28 GHz"}
"""The paper's column for each of covpath's default bands."""

PAPER: dict[str, dict[str, tuple[str, str, str]]] = {
    "mean_sinr_db": {
        "straight": ("1.61", "1.62", "-0.12"),
        "agl22": ("3.08", "3.12", "1.29"),
        "caastar": ("4.88", "4.97", "4.43"),
        "och": ("5.46", "5.58", "4.80"),
    },
    "mean_outage_length_m": {
        "straight": ("49.9", "50.0", "61.9"),
        "agl22": ("18.2", "18.2", "32.7"),
        "caastar": ("19.0", "18.6", "21.8"),
        "och": ("18.1", "20.1", "15.5"),
    },
    "outage_probability_pct": {
        "straight": ("~2", "~2", "~10"),
        "caastar": ("0.2", "0.2", "1.0"),
    },
    "length_normalised": {
        "straight": ("1.00", "1.00", "1.00"),
        "caastar": ("1.07-1.08", "1.07-1.08", "1.07-1.08"),
        "och": ("1.38-1.54", "1.38-1.54", "1.38-1.54"),
    },
}
"""The paper's numbers (Table I, Table II, the text of section III; "~": 10x CAA*'s, as the text says)."""

_TABLES: tuple[tuple[str, str, str, str], ...] = (
    # (metric, paper key, title, format)
    ("mean_sinr_db", "mean_sinr_db", "Mean SINR (dB) - the paper's Table I", "{:.2f}"),
    ("mean_outage_length_m", "mean_outage_length_m", "Mean outage length (m) - the paper's Table II",
     "{:.1f}"),
    ("outage_probability", "outage_probability_pct", "Outage probability (%, SINR <= -6 dB)", "{:.2f}"),
    ("length_normalised", "length_normalised", "Normalised path length (mean length / mean straight length)",
     "{:.3f}"),
)


def _cell(value: float | None, fmt: str, scale: float = 1.0) -> str:
    return "-" if value is None else fmt.format(value * scale)


def table_rows(ev: Evaluation, metric: str, paper_key: str, fmt: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one table: per band, our value and the paper's."""
    values = ev.table(metric)
    scale = 100.0 if metric == "outage_probability" else 1.0
    header = ["planner"]
    for b in ev.bands:
        header += [f"{b} (covpath)", f"{PAPER_BANDS.get(b, b)} (paper)"]
    rows = []
    for var in ev.variants:
        row = [var.label]
        paper = PAPER.get(paper_key, {}).get(var.name)
        for b in ev.bands:
            row.append(_cell(values[var.name][b], fmt, scale))
            col = list(PAPER_BANDS).index(b) if b in PAPER_BANDS else None
            row.append(paper[col] if paper is not None and col is not None else "-")
        rows.append(row)
    return header, rows


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_report(ev: Evaluation, out: str | Path, figures: bool = True) -> dict[str, Path]:
    """Write tables (``.md``, ``.csv``), ``summary.json``, ``pairs.csv``, ``paths.csv``, figures and
    ``README.md`` (everything together) to ``out``; returns the written files by name."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    md_parts = [
        f"# Evaluation of map `{ev.map_id}`\n",
        f"{ev.n_pairs} seeded pairs (seed {ev.seed}), bands {', '.join(ev.bands)}, planners "
        f"{', '.join(v.name for v in ev.variants)}; constraints {ev.constraints.model_dump()}. "
        f"Wall time {ev.timings.get('total_s', 0.0):.1f} s (volumes {ev.timings.get('load_s', 0.0):.1f} s, "
        f"pairs and profiles {ev.timings.get('pairs_s', 0.0):.1f} s, planning and metrics "
        f"{ev.timings.get('plan_s', 0.0):.1f} s).\n",
        "The paper's numbers are for Ghent with its radio parameters: compare trends, not digits. "
        "Mean SINR and outage probability pool every node of every path; the mean outage length pools "
        "every outage; the normalised length is mean length / mean straight length. The paper gives "
        "outage probabilities only for CAA* (and 'a factor 10' for straight) and length ranges over "
        "the bands.\n",
    ]
    for metric, paper_key, title, fmt in _TABLES:
        header, rows = table_rows(ev, metric, paper_key, fmt)
        md = _markdown(header, rows)
        (out / f"{metric}.md").write_text(f"## {title}\n\n{md}")
        with open(out / f"{metric}.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([h.replace(" (covpath)", "").replace(" (paper)", "_paper") for h in header])
            w.writerows(rows)
        files[f"{metric}.md"] = out / f"{metric}.md"
        files[f"{metric}.csv"] = out / f"{metric}.csv"
        md_parts.append(f"## {title}\n\n{md}")
    summary: dict[str, Any] = {
        "map_id": ev.map_id,
        "pairs": ev.n_pairs,
        "seed": ev.seed,
        "bands": list(ev.bands),
        "variants": [
            {"name": v.name, "planner": v.planner, "params": v.params.model_dump()} for v in ev.variants
        ],
        "constraints": ev.constraints.model_dump(),
        "timings": ev.timings,
        "tables": {
            m: ev.table(m)
            for m in ("mean_sinr_db", "outage_probability", "mean_outage_length_m", "length_normalised",
                      "length_normalised_per_pair", "handovers_per_km")
        },
        "outages": {f"{k[0]}/{k[1]}": int(v.size) for k, v in ev.runs.items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    files["summary.json"] = out / "summary.json"
    with open(out / "pairs.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pair", "start_x", "start_y", "goal_x", "goal_y", "distance_m"])
        for k, (x0, y0, x1, y1) in enumerate(ev.pairs_xy):
            d = np.hypot(x1 - x0, y1 - y0)
            w.writerow([k, f"{x0:.2f}", f"{y0:.2f}", f"{x1:.2f}", f"{y1:.2f}", f"{d:.2f}"])
    files["pairs.csv"] = out / "pairs.csv"
    with open(out / "paths.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["pair", "planner", "band", "nodes", "mean_sinr_db", "outage_nodes", "length_m", "handovers"]
        )
        for vi, var in enumerate(ev.variants):
            for bi, band in enumerate(ev.bands):
                for k in range(ev.n_pairs):
                    n = int(ev.nodes[vi, bi, k])
                    w.writerow([k, var.name, band, n, f"{ev.sinr_sum[vi, bi, k] / n:.3f}",
                                int(ev.outage_nodes[vi, bi, k]), f"{ev.length_m[vi, bi, k]:.2f}",
                                int(ev.handovers[vi, bi, k])])
    files["paths.csv"] = out / "paths.csv"
    if figures:
        files.update(_figures(ev, out))
        pngs = [n for n in files if n.endswith(".png")]
        md_parts.append("## Figures\n\n" + "\n".join(f"![{n}]({n})" for n in pngs) + "\n")
    (out / "README.md").write_text("\n".join(md_parts))
    files["README.md"] = out / "README.md"
    return files


def _figures(ev: Evaluation, out: Path) -> dict[str, Path]:
    from covpath import plots

    labels = {v.name: v.label for v in ev.variants}
    files: dict[str, Path] = {}
    edges = hist_edges()
    for bi, band in enumerate(ev.bands):
        name = f"sinr_cdf_{band}.png"
        plots.sinr_cdf_figure(
            edges, {labels[v.name]: ev.hist[vi, bi] for vi, v in enumerate(ev.variants)},
            f"SINR CDF, {band} ({PAPER_BANDS.get(band, band)})", out / name,
        )
        files[name] = out / name
    op = ev.table("outage_probability")
    plots.bars_figure(
        {labels[k]: {b: (None if v is None else 100 * v) for b, v in row.items()} for k, row in op.items()},
        "outage probability (%)", "Outage probability (SINR <= -6 dB)", out / "outage_probability.png",
    )
    files["outage_probability.png"] = out / "outage_probability.png"
    plots.outage_length_cdf_figure(
        {b: {labels[v.name]: ev.runs[(v.name, b)] for v in ev.variants} for b in ev.bands},
        out / "outage_length_cdf.png",
    )
    files["outage_length_cdf.png"] = out / "outage_length_cdf.png"
    ln = ev.table("length_normalised")
    plots.bars_figure(
        {labels[k]: row for k, row in ln.items()}, "mean length / mean straight length",
        "Normalised path length", out / "length_normalised.png", reference=1.0,
    )
    files["length_normalised.png"] = out / "length_normalised.png"
    return files
