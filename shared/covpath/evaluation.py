"""The paper's evaluation (section III; DESIGN 2.9): every planner x band on the same random pairs.

Pairs: seeded (``numpy.random.default_rng(seed)``), start and goal uniform over the map's area (grid
coordinates between the first and last pixel centres), both feasible at their lowest feasible
altitude, at least ``min_distance_m`` (100 m) apart, and joined by a feasible corridor (a pair whose
line crosses an obstacle above the ceiling is drawn again, so every planner plans every pair). Each
path starts and ends at the lowest feasible altitude of its endpoints.

Planner variants: ``straight``, ``agl22``, ``caastar`` (``allow_backward=False``, the paper's),
``caastar_backward`` (``allow_backward=True``) and ``och``, all with their default parameters.

Aggregates over all pairs of a variant and band (the paper's way: the SINR logged along every path):

- mean SINR: mean over all nodes of all paths (dB); SINR CDF: over the same nodes;
- outage probability: outage nodes / nodes, over all paths;
- mean outage length: mean over all outages of all paths (:mod:`covpath.metrics` defines a run's
  length); outage-length CDF: over the same outages;
- normalised path length: mean path length / mean ``straight`` path length (the paper: "first
  averaged and afterwards normalised"); the mean of the per-pair ratios is reported beside it.

:func:`write_report` writes the tables (Markdown and CSV, with the paper's numbers side by side),
the figures (PNG) and the per-pair data to a folder.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from covpath.city import Frozen
from covpath.errors import InvalidInput, NotFound
from covpath.metrics import OUTAGE_DB
from covpath.planners import (
    PLANNERS,
    Agl22Params,
    Caa3dParams,
    CaaStarParams,
    CaaStarSafeParams,
    OchParams,
    StraightParams,
    VolumePath,
)
from covpath.planners._kernels import outage_runs, path_summary
from covpath.planners.caa3d import Space, corridor
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints, Profile, sample_segment
from covpath.store import CoverageMap


@dataclass(frozen=True)
class Variant:
    """A planner with fixed parameters, as one row of the evaluation."""

    name: str
    planner: str
    params: Frozen
    label: str


VARIANTS: tuple[Variant, ...] = (
    Variant("straight", "straight", StraightParams(), "Straight path"),
    Variant("agl22", "agl22", Agl22Params(), "22 m AGL"),
    Variant("caastar", "caastar", CaaStarParams(), "CAA*"),
    Variant("caastar_backward", "caastar", CaaStarParams(allow_backward=True), "CAA* (allow_backward)"),
    Variant("och", "och", OchParams(), "OCH"),
)
"""The evaluated variants, in the paper's table order (the backward CAA* beside CAA*)."""

OPTIONAL_VARIANTS: tuple[Variant, ...] = (
    Variant("caastar_safe", "caastar_safe", CaaStarSafeParams(), "CAA* safe (non-negative cost)"),
    Variant("caa3d", "caa3d", Caa3dParams(), "CAA 3D"),
)
"""Beyond the paper, not in the default run (``covpath evaluate --planners ...``, ``--pareto``)."""


def variant_by_name(name: str) -> Variant:
    """A variant of :data:`VARIANTS` or :data:`OPTIONAL_VARIANTS` by name."""
    for v in (*VARIANTS, *OPTIONAL_VARIANTS):
        if v.name == name:
            return v
    raise InvalidInput(f"unknown planner variant {name!r}", "planners")


def _volume_summary(
    path: VolumePath, hist: np.ndarray
) -> tuple[float, int, float, int, np.ndarray]:
    """:func:`path_summary` of a 3D path (its nodes carry their own SINR and serving cell)."""
    s = path.sinr.astype(np.float64)
    seg = path.segment_lengths()
    share = np.zeros(s.shape[0])
    share[:-1] += 0.5 * seg
    share[1:] += 0.5 * seg
    _, rl = outage_runs(s, share, OUTAGE_DB)
    b = np.clip(np.floor((s - HIST_LO_DB) / HIST_BIN_DB).astype(np.int64), 0, hist.shape[0] - 1)
    np.add.at(hist, b, 1)
    return (float(s.sum()), int((s <= OUTAGE_DB).sum()), float(seg.sum()),
            int(np.count_nonzero(np.diff(path.serving))), rl)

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

HIST_LO_DB, HIST_HI_DB, HIST_BIN_DB = -40.0, 80.0, 0.05
"""SINR histogram of the CDFs: range and bin width (values outside fall into the end bins)."""


@dataclass(frozen=True)
class PairGeometry:
    """A start/goal pair with its band-independent profile geometry."""

    start: tuple[float, float]
    goal: tuple[float, float]
    cols: np.ndarray
    rows: np.ndarray
    step: float
    ground: np.ndarray
    surface: np.ndarray
    floor: np.ndarray
    ceiling: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _levels(z: np.ndarray, floor: np.ndarray, ceiling: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.searchsorted(z, floor, side="left").astype(np.int64)
    hi = (np.searchsorted(z, ceiling, side="right") - 1).astype(np.int64)
    return lo, hi


def _passable(lo: np.ndarray, hi: np.ndarray) -> bool:
    if (lo > hi).any():
        return False
    return not bool(np.any((lo[1:] > hi[:-1] + 1) | (lo[:-1] > hi[1:] + 1)))


def pair_geometry(
    cmap: CoverageMap, start: tuple[float, float], goal: tuple[float, float], constraints: FlightConstraints
) -> PairGeometry:
    """The band-independent part of the profile start -> goal (grid coordinates)."""
    cols, rows, step = sample_segment(start, goal)
    ground, surface, floor, ceiling = cmap.column_limits(cols, rows, constraints)
    lo, hi = _levels(cmap.z, floor, ceiling)
    return PairGeometry(start, goal, cols, rows, step, ground, surface, floor, ceiling, lo, hi)


def iter_pairs(
    cmap: CoverageMap,
    seed: int = 0,
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
    min_distance_m: float = 100.0,
    batch: int = 256,
) -> Iterator[PairGeometry]:
    """The endless, seeded stream of evaluation pairs (see the module docstring)."""
    a = cmap.area
    if np.hypot(a.shape[0] - 1, a.shape[1] - 1) < min_distance_m:
        raise InvalidInput(f"the area {a.shape} has no two points {min_distance_m:g} m apart", "area")
    rng = np.random.default_rng(seed)
    z = cmap.z
    misses = 0
    while True:
        pts = np.empty((batch, 4))
        pts[:, 0] = rng.uniform(a.col0, a.col1 - 1, batch)
        pts[:, 1] = rng.uniform(a.row0, a.row1 - 1, batch)
        pts[:, 2] = rng.uniform(a.col0, a.col1 - 1, batch)
        pts[:, 3] = rng.uniform(a.row0, a.row1 - 1, batch)
        ends = np.concatenate([pts[:, :2], pts[:, 2:]])
        _, _, f_end, c_end = cmap.column_limits(ends[:, 0], ends[:, 1], constraints)
        lo_end, hi_end = _levels(z, f_end, c_end)
        ok_end = lo_end <= hi_end
        far = np.hypot(pts[:, 2] - pts[:, 0], pts[:, 3] - pts[:, 1]) >= min_distance_m
        found = False
        for p in pts[ok_end[:batch] & ok_end[batch:] & far]:
            pg = pair_geometry(cmap, (float(p[0]), float(p[1])), (float(p[2]), float(p[3])), constraints)
            if _passable(pg.lo, pg.hi):
                found = True
                yield pg
        misses = 0 if found else misses + 1
        if misses > 20:
            raise InvalidInput("no feasible start/goal pairs found in this area", "area")


def sample_pairs(
    cmap: CoverageMap, n: int, seed: int = 0, constraints: FlightConstraints = DEFAULT_CONSTRAINTS
) -> np.ndarray:
    """The first ``n`` evaluation pairs as ``(n, 4)`` grid coordinates: start col, row, goal col, row."""
    out = np.empty((n, 4))
    for k, pg in zip(range(n), iter_pairs(cmap, seed, constraints), strict=False):
        out[k] = (*pg.start, *pg.goal)
    return out


@dataclass
class Evaluation:
    """Per-pair results of every variant x band, and the pooled data of the CDFs.

    Arrays ``nodes``, ``outage_nodes``, ``sinr_sum`` (dB summed over nodes), ``length_m``,
    ``handovers`` are indexed ``[variant, band, pair]``; ``hist`` is ``[variant, band, bin]`` over
    :func:`hist_edges`; ``runs[(variant, band)]`` holds every outage length (m), pairs in order.
    """

    map_id: str
    bands: tuple[str, ...]
    variants: tuple[Variant, ...]
    seed: int
    pairs: np.ndarray
    pairs_xy: np.ndarray
    nodes: np.ndarray
    outage_nodes: np.ndarray
    sinr_sum: np.ndarray
    length_m: np.ndarray
    handovers: np.ndarray
    hist: np.ndarray
    runs: dict[tuple[str, str], np.ndarray]
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n_pairs(self) -> int:
        return int(self.pairs.shape[0])

    def _v(self, name: str) -> int:
        return [v.name for v in self.variants].index(name)

    def table(self, metric: str) -> dict[str, dict[str, float | None]]:
        """``{variant: {band: value}}`` of ``mean_sinr_db``, ``outage_probability``,
        ``mean_outage_length_m``, ``length_normalised``, ``length_normalised_per_pair`` or
        ``handovers_per_km``."""
        has_straight = "straight" in [v.name for v in self.variants]
        out: dict[str, dict[str, float | None]] = {}
        for vi, var in enumerate(self.variants):
            row: dict[str, float | None] = {}
            for bi, band in enumerate(self.bands):
                nodes = self.nodes[vi, bi].sum()
                val: float | None
                if metric == "mean_sinr_db":
                    val = self.sinr_sum[vi, bi].sum() / nodes
                elif metric == "outage_probability":
                    val = self.outage_nodes[vi, bi].sum() / nodes
                elif metric == "mean_outage_length_m":
                    r = self.runs[(var.name, band)]
                    val = float(r.mean()) if r.size else None
                elif metric in ("length_normalised", "length_normalised_per_pair"):
                    if not has_straight:
                        val = None
                    else:
                        ref = self.length_m[self._v("straight"), bi]
                        own = self.length_m[vi, bi]
                        if metric == "length_normalised":
                            val = own.sum() / ref.sum()
                        else:
                            val = float(np.mean(own / np.maximum(ref, 1e-9)))
                elif metric == "handovers_per_km":
                    val = self.handovers[vi, bi].sum() / (self.length_m[vi, bi].sum() / 1000.0)
                else:
                    raise KeyError(metric)
                row[band] = None if val is None else float(val)
            out[var.name] = row
        return out


def hist_edges() -> np.ndarray:
    """Bin edges (dB) of :attr:`Evaluation.hist`."""
    n = int(round((HIST_HI_DB - HIST_LO_DB) / HIST_BIN_DB))
    return HIST_LO_DB + HIST_BIN_DB * np.arange(n + 1)


def evaluate(
    cmap: CoverageMap,
    n_pairs: int = 3000,
    seed: int = 0,
    bands: tuple[str, ...] | None = None,
    variants: tuple[Variant, ...] = VARIANTS,
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Evaluation:
    """Run every variant x band on ``n_pairs`` seeded pairs (see the module docstring).

    ``workers`` threads (default: the CPU count, at most 8) plan disjoint chunks of pairs; the
    planner kernels release the GIL. Results do not depend on ``workers``.
    """
    bands = tuple(bands or cmap.bands)
    for b in bands:
        if b not in cmap.bands:
            raise NotFound(f"map {cmap.map_id} has no band {b!r}; it has {list(cmap.bands)}", "bands")
    if n_pairs < 1:
        raise InvalidInput("at least one pair", "pairs")
    workers = max(1, min(8, os.cpu_count() or 1) if workers is None else int(workers))
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    vols = [cmap.volume(b) for b in bands]
    t_load = time.perf_counter() - t0
    pairs = sample_pairs(cmap, n_pairs, seed, constraints)
    t_pairs = time.perf_counter() - t0 - t_load
    nv, nb = len(variants), len(bands)
    shape = (nv, nb, n_pairs)
    nodes = np.zeros(shape, np.int64)
    outage = np.zeros(shape, np.int64)
    sinr_sum = np.zeros(shape)
    length = np.zeros(shape)
    hand = np.zeros(shape, np.int64)
    nbins = hist_edges().shape[0] - 1
    runs: list[list[np.ndarray | None]] = [[None] * n_pairs for _ in range(nv * nb)]
    fns = [PLANNERS[v.planner] for v in variants]
    a = cmap.area
    z = cmap.z
    res = cmap.res
    widths = sorted({float(v.params.corridor_width_m) for v in variants if getattr(PLANNERS[v.planner],
                                                                                    "needs_space", False)})
    if widths:
        from covpath.planning import level_rasters

        rasters = level_rasters(cmap, constraints)

    def work(chunk: range) -> np.ndarray:
        hist = np.zeros((nv, nb, nbins), np.int64)
        for p in chunk:
            c0, r0, c1, r1 = pairs[p]
            pg = pair_geometry(cmap, (c0, r0), (c1, r1), constraints)
            ri = np.rint(pg.rows).astype(np.int64) - a.row0
            ci = np.rint(pg.cols).astype(np.int64) - a.col0
            ks, kg = int(pg.lo[0]), int(pg.lo[-1])
            cors = {wd: corridor((a.row0, a.col0), rasters, (c0, r0), (c1, r1), wd) for wd in widths}
            for bi, (svol, vvol) in enumerate(vols):
                prof = Profile(
                    cols=pg.cols, rows=pg.rows, step=pg.step, z=z,
                    sinr=svol[ri // res, ci // res].astype(np.float32),
                    serving=vvol[ri // res, ci // res],
                    ground=pg.ground, surface=pg.surface, floor=pg.floor, ceiling=pg.ceiling,
                )
                for vi, (var, fn) in enumerate(zip(variants, fns, strict=True)):
                    if getattr(fn, "needs_space", False):
                        cor = cors[float(var.params.corridor_width_m)]
                        if res > 1:
                            cor = replace(cor, vol_r=cor.vol_r // res, vol_c=cor.vol_c // res)
                        space = Space(cor, svol, vvol)
                        path = fn(prof, ks, kg, var.params, space=space)
                    else:
                        path = fn(prof, ks, kg, var.params)
                    if isinstance(path, VolumePath):
                        tot, n_out, ln, ho, rl = _volume_summary(path, hist[vi, bi])
                    else:
                        tot, n_out, ln, ho, rl = path_summary(
                            prof.sinr, prof.serving, path.sample, path.level, pg.step, OUTAGE_DB,
                            hist[vi, bi], HIST_LO_DB, HIST_BIN_DB,
                        )
                    nodes[vi, bi, p] = path.n_nodes
                    outage[vi, bi, p] = n_out
                    sinr_sum[vi, bi, p] = tot
                    length[vi, bi, p] = ln
                    hand[vi, bi, p] = ho
                    if rl.shape[0]:
                        runs[vi * nb + bi][p] = rl
        return hist

    size = max(1, min(50, -(-n_pairs // (4 * workers))))
    chunks = [range(k, min(k + size, n_pairs)) for k in range(0, n_pairs, size)]
    hist = np.zeros((nv, nb, nbins), np.int64)
    done = 0
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(work, c): c for c in chunks}
        for fut in as_completed(futures):
            hist += fut.result()
            done += len(futures[fut])
            if progress is not None:
                progress(done, n_pairs)
    t_plan = time.perf_counter() - t0 - t_load - t_pairs
    xs, ys = cmap.city.grid_to_xy(pairs[:, 0], pairs[:, 1])
    xg, yg = cmap.city.grid_to_xy(pairs[:, 2], pairs[:, 3])
    run_arrays = {}
    for vi, var in enumerate(variants):
        for bi, band in enumerate(bands):
            got = [r for r in runs[vi * nb + bi] if r is not None]
            run_arrays[(var.name, band)] = np.concatenate(got) if got else np.empty(0)
    return Evaluation(
        map_id=cmap.map_id,
        bands=bands,
        variants=tuple(variants),
        seed=seed,
        pairs=pairs,
        pairs_xy=np.stack([xs, ys, xg, yg], axis=1),
        nodes=nodes,
        outage_nodes=outage,
        sinr_sum=sinr_sum,
        length_m=length,
        handovers=hand,
        hist=hist,
        runs=run_arrays,
        constraints=constraints,
        timings={"load_s": t_load, "pairs_s": t_pairs, "plan_s": t_plan, "total_s": time.perf_counter() - t0,
                 "cpu_s": time.process_time() - cpu0, "workers": workers},
    )


# -- report ---------------------------------------------------------------------------------------------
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



# -- Pareto sweep ----------------------------------------------------------------------------------------
PARETO_WEIGHTS: tuple[float, ...] = (0.0, 0.05, 0.2, 1.0)
"""The default weights ``w`` of the Pareto sweep."""


def pareto_variants(weights: tuple[float, ...] = PARETO_WEIGHTS, planners: tuple[str, ...] = ("caa3d",
                    "caastar_safe"), handover_costs: tuple[float, ...] = ()) -> tuple[Variant, ...]:
    """The paper's variants (without the backward CAA*), ``planner x w`` for every swept weight, and
    ``caa3d`` with its default ``w`` and each of ``handover_costs`` (m of length per serving-cell change)."""
    out = [v for v in VARIANTS if v.name != "caastar_backward"]
    for p in planners:
        model = Caa3dParams if p == "caa3d" else CaaStarSafeParams
        out += [Variant(f"{p}_w{w:g}", p, model(w=w), f"{p} w={w:g}") for w in weights]
    out += [Variant(f"caa3d_ho{h:g}", "caa3d", Caa3dParams(handover_cost=h), f"caa3d handover {h:g} m")
            for h in handover_costs]
    return tuple(out)


def write_pareto(ev: Evaluation, out: str | Path, goal_reference: str = "caastar") -> dict[str, Path]:
    """Figures ``pareto_<band>.png`` and ``README.md`` (tables per band; for ``caa3d``, the settings that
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
