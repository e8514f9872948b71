"""Running the evaluation: the seeded pairs, the variants, :func:`evaluate` and its :class:`Evaluation`.

The rules (pairs, variants, aggregates) are in :mod:`covpath.evaluation`. Every plan goes through
:func:`covpath.planning.run_planner`, the planning entry of the API; the profiles are read from the whole
decoded volumes (:meth:`CoverageMap.volume`) instead of chunk by chunk, and the pairs are split over
threads (the planner kernels release the GIL); results do not depend on the number of threads.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace

import numpy as np

from covpath._path_kernels import path_summary
from covpath.airspace.route import route_around
from covpath.airspace.space import Airspace
from covpath.coverage import CoverageMap
from covpath.errors import InvalidInput, NoFeasiblePath, NotFound
from covpath.frozen import Frozen
from covpath.metrics import OUTAGE_DB, outage_runs
from covpath.planners import PLANNERS, CaaStarParams, VolumePath, feasible_levels, passable
from covpath.planners._search import Space, corridor, route_corridor
from covpath.planning import level_rasters, run_planner
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints, Profile, sample_polyline, sample_segment


@dataclass(frozen=True)
class Variant:
    """A planner with fixed parameters, as one row of the evaluation."""

    name: str
    planner: str
    params: Frozen
    label: str


def _default(name: str) -> Variant:
    spec = PLANNERS[name]
    return Variant(name, name, spec.params(), spec.label)


VARIANTS: tuple[Variant, ...] = (
    _default("straight"),
    _default("agl22"),
    _default("caastar"),
    Variant("caastar_backward", "caastar", CaaStarParams(allow_backward=True),
            f"{PLANNERS['caastar'].label} (allow_backward)"),
    _default("och"),
)
"""The evaluated variants, in the paper's table order (the backward CAA* beside CAA*)."""

OPTIONAL_VARIANTS: tuple[Variant, ...] = tuple(_default(n) for n, p in PLANNERS.items() if not p.in_paper)
"""Every registered planner beyond the paper (``caastar_safe``, ``caa3d``, ...), not in the default run
(``covpath evaluate --planners ...``, ``--pareto``)."""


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
    _, rl = outage_runs(s, seg, OUTAGE_DB)
    b = np.clip(np.floor((s - HIST_LO_DB) / HIST_BIN_DB).astype(np.int64), 0, hist.shape[0] - 1)
    np.add.at(hist, b, 1)
    return (float(s.sum()), int((s <= OUTAGE_DB).sum()), float(seg.sum()),
            int(np.count_nonzero(np.diff(path.serving))), rl)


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


def pair_geometry(
    cmap: CoverageMap, start: tuple[float, float], goal: tuple[float, float], constraints: FlightConstraints,
    airspace: Airspace | None = None, via: tuple[tuple[float, float], ...] = (),
) -> PairGeometry:
    """The band-independent part of the profile start -> goal (grid coordinates), through ``via`` when
    given, with the zones of ``airspace`` taken out."""
    cols, rows, step = sample_polyline([start, *via, goal]) if via else sample_segment(start, goal)
    ground, surface, floor, ceiling = cmap.column_limits(cols, rows, constraints, airspace)
    lo, hi = feasible_levels(cmap.z, floor, ceiling)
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
        lo_end, hi_end = feasible_levels(z, f_end, c_end)
        ok_end = lo_end <= hi_end
        far = np.hypot(pts[:, 2] - pts[:, 0], pts[:, 3] - pts[:, 1]) >= min_distance_m
        found = False
        for p in pts[ok_end[:batch] & ok_end[batch:] & far]:
            pg = pair_geometry(cmap, (float(p[0]), float(p[1])), (float(p[2]), float(p[3])), constraints)
            if passable(pg.lo, pg.hi):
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
    zone_violations: np.ndarray | None = None
    """With zones: ``[variant, band, pair]`` nodes inside a zone (exact shapes: ``Airspace.violations``)."""
    flown: np.ndarray | None = None
    """With zones: ``[pair]`` whether the pair was planned (False: an endpoint inside a zone, or no route)."""
    no_route: np.ndarray | None = None
    """With zones: ``[pair]`` not flown because no ground track joins its endpoints (the rest of the pairs
    not flown have an endpoint inside a zone)."""
    unplanned: np.ndarray | None = None
    """With zones: ``[variant, band, pair]`` a flown pair this planner could not plan (``straight``: no
    single level clears the line under a zone; its results stay 0)."""
    track_m: np.ndarray | None = None
    """With zones: ``[pair]`` the ground track's length (the direct line's, or the route's around zones)."""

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
                            sel = slice(None)
                            if self.flown is not None and self.unplanned is not None:
                                skip = self.unplanned[vi, bi] | self.unplanned[self._v("straight"), bi]
                                sel = self.flown & ~skip
                            val = float(np.mean(own[sel] / np.maximum(ref[sel], 1e-9)))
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
    airspace: Airspace | None = None,
) -> Evaluation:
    """Run every variant x band on ``n_pairs`` seeded pairs (see the module docstring).

    ``workers`` threads (default: the CPU count, at most 8) plan disjoint chunks of pairs; the
    planner kernels release the GIL. Results do not depend on ``workers``.

    With ``airspace``, the same pairs (drawn without the zones) are planned with the zones taken out of
    the feasible heights, along the direct line where it stays passable and else along a route around
    the zones (:func:`covpath.airspace.route.route_around`), as :func:`covpath.planning.plan` does; a
    pair with an endpoint inside a zone, or without a route, is not flown (:attr:`Evaluation.flown`
    False; its results stay 0). Every node of every path is checked against the zones' exact shapes
    (:attr:`Evaluation.zone_violations`).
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
    a = cmap.area
    z = cmap.z
    res = cmap.res
    widths = sorted({float(v.params.corridor_width_m) for v in variants if PLANNERS[v.planner].needs_space})
    if widths or airspace:
        rasters = level_rasters(cmap, constraints, airspace)
    zone_bad = np.zeros(shape, np.int64) if airspace else None
    unplanned = np.zeros(shape, bool)
    flown = np.ones(n_pairs, bool)
    no_route = np.zeros(n_pairs, bool)
    track = np.zeros(n_pairs)

    def geometry(p: int) -> tuple[PairGeometry | None, tuple[tuple[float, float], ...]]:
        c0, r0, c1, r1 = pairs[p]
        pg = pair_geometry(cmap, (c0, r0), (c1, r1), constraints, airspace)
        if airspace is None or passable(pg.lo, pg.hi):
            return pg, ()
        if pg.lo[0] > pg.hi[0] or pg.lo[-1] > pg.hi[-1]:  # an endpoint inside a zone
            return None, ()
        try:
            pts = route_around(rasters[1], rasters[2], (a.row0, a.col0), (c0, r0), (c1, r1))
        except NoFeasiblePath:
            no_route[p] = True
            return None, ()
        via = tuple(pts[1:-1])
        pg = pair_geometry(cmap, (c0, r0), (c1, r1), constraints, airspace, via)
        if not passable(pg.lo, pg.hi):
            pts = route_around(rasters[1], rasters[2], (a.row0, a.col0), (c0, r0), (c1, r1), smooth=False)
            via = tuple(pts[1:-1])
            pg = pair_geometry(cmap, (c0, r0), (c1, r1), constraints, airspace, via)
        if passable(pg.lo, pg.hi):
            return pg, via
        no_route[p] = True
        return None, ()

    def work(chunk: range) -> np.ndarray:
        hist = np.zeros((nv, nb, nbins), np.int64)
        for p in chunk:
            c0, r0, c1, r1 = pairs[p]
            pg, via = geometry(p)
            if pg is None:
                flown[p] = False
                continue
            track[p] = pg.step * (pg.cols.shape[0] - 1)
            ri = np.rint(pg.rows).astype(np.int64) - a.row0
            ci = np.rint(pg.cols).astype(np.int64) - a.col0
            ks, kg = int(pg.lo[0]), int(pg.lo[-1])
            if via:
                line = np.array([(c0, r0), *via, (c1, r1)])
                cors = {wd: route_corridor((a.row0, a.col0), rasters, line, wd) for wd in widths}
            else:
                cors = {wd: corridor((a.row0, a.col0), rasters, (c0, r0), (c1, r1), wd) for wd in widths}
            if res > 1:
                cors = {wd: replace(c, vol_r=c.vol_r // res, vol_c=c.vol_c // res) for wd, c in cors.items()}
            for bi, (svol, vvol) in enumerate(vols):
                prof = Profile(
                    cols=pg.cols, rows=pg.rows, step=pg.step, z=z,
                    sinr=svol[ri // res, ci // res].astype(np.float32),
                    serving=vvol[ri // res, ci // res],
                    ground=pg.ground, surface=pg.surface, floor=pg.floor, ceiling=pg.ceiling,
                )

                def space(params: Frozen, svol: np.ndarray = svol, vvol: np.ndarray = vvol,
                          cors: dict = cors) -> Space:
                    return Space(cors[float(params.corridor_width_m)], svol, vvol)

                for vi, var in enumerate(variants):
                    try:
                        path = run_planner(prof, ks, kg, var.planner, var.params, space)
                    except NoFeasiblePath:
                        if airspace is None:  # the pairs are drawn passable: only zones can do this
                            raise
                        unplanned[vi, bi, p] = True  # e.g. straight: no single level under a zone
                        continue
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
                    if zone_bad is not None:
                        cols, rows, lv = path.nodes(prof)[:3]
                        zone_bad[vi, bi, p] = len(airspace.violations(cols, rows, z[lv]))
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
        zone_violations=zone_bad,
        flown=flown if airspace else None,
        unplanned=unplanned if airspace else None,
        no_route=no_route if airspace else None,
        track_m=track if airspace else None,
        timings={"load_s": t_load, "pairs_s": t_pairs, "plan_s": t_plan, "total_s": time.perf_counter() - t0,
                 "cpu_s": time.process_time() - cpu0, "workers": workers},
    )
