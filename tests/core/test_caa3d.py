"""The non-negative coverage-aware planners ``caa3d`` (3D corridor) and ``caastar_safe`` (the profile)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from test_planning import ends, request  # noqa: F401 - the fixture

from covpath.errors import NoFeasiblePath
from covpath.planners import (
    PLANNERS,
    Caa3dParams,
    CaaStarSafeParams,
    VolumePath,
    caa3d,
    caastar_safe,
    hand_profile,
)
from covpath.planners.caa3d import SHAPES, Corridor, Space, corridor, profile_corridor, search
from covpath.planning import PlannedPath, PlanRequest, plan
from covpath.store import CoverageMap


def _penalty(s: np.ndarray, thr: float, shape: str) -> np.ndarray:
    d = np.maximum(thr - s, 0.0)
    return {"linear": d, "quadratic": d * d, "step": (s < thr).astype(float)}[shape]


def brute_force(space: Space, ks: int, kg: int, p: Caa3dParams | CaaStarSafeParams) -> float:
    """scipy's Dijkstra on the same graph: every feasible voxel, 26 (or 8) neighbours, the same costs."""
    c = space.corridor
    nz = space.sinr.shape[2]
    lo, hi = c.lo.copy(), c.hi.copy()
    for j, k in ((c.start_col, ks), (c.goal_col, kg)):
        lo[j], hi[j] = min(lo[j], k), max(hi[j], k)
    s = space.sinr.astype(np.float64)
    rows, cols, vals = [], [], []
    bh, bw = c.colmap.shape
    for uj in range(lo.shape[0]):
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, q = c.box_r[uj] + dr, c.box_c[uj] + dc
                if not (0 <= r < bh and 0 <= q < bw) or c.colmap[r, q] < 0:
                    continue
                vj = int(c.colmap[r, q])
                dh2 = (c.xs[vj] - c.xs[uj]) ** 2 + (c.ys[vj] - c.ys[uj]) ** 2
                for uk in range(lo[uj], hi[uj] + 1):
                    if np.isnan(s[c.vol_r[uj], c.vol_c[uj], uk]):
                        continue
                    for dk in (-1, 0, 1):
                        vk = uk + dk
                        if (vj == uj and dk == 0) or not lo[vj] <= vk <= hi[vj]:
                            continue
                        sv = s[c.vol_r[vj], c.vol_c[vj], vk]
                        if np.isnan(sv):
                            continue
                        d = math.sqrt(dh2 + dk * dk)
                        cost = d * (1.0 + p.w * float(_penalty(np.array(sv), p.sinr_threshold_db, p.shape)))
                        su = space.serving[c.vol_r[uj], c.vol_c[uj], uk]
                        if space.serving[c.vol_r[vj], c.vol_c[vj], vk] != su:
                            cost += p.handover_cost
                        rows.append(uj * nz + uk)
                        cols.append(vj * nz + vk)
                        vals.append(cost)
    n = lo.shape[0] * nz
    g = coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    dist = dijkstra(g, indices=c.start_col * nz + ks)
    return float(dist[c.goal_col * nz + kg])


def random_space(rng: np.random.Generator, bh: int = 6, bw: int = 9, nz: int = 6) -> Space:
    """A random box corridor on the unit lattice: random SINR (some NaN), floors, ceilings, cells."""
    sinr = rng.normal(0.0, 6.0, (bh, bw, nz)).astype(np.float32)
    sinr[rng.random(sinr.shape) < 0.05] = np.nan
    serving = rng.integers(0, 3, (bh, bw, nz)).astype(np.int8)
    rr, cc = np.mgrid[0:bh, 0:bw]
    keep = rng.random((bh, bw)) > 0.15
    keep[0, 0] = keep[-1, -1] = True
    br, bc = rr[keep], cc[keep]
    colmap = np.full((bh, bw), -1, np.int32)
    colmap[br, bc] = np.arange(br.size)
    lo = rng.integers(0, 3, br.size)
    hi = lo + rng.integers(1, nz - 2, br.size)
    hi = np.minimum(hi, nz - 1)
    cor = Corridor(colmap, br.astype(np.int64), bc.astype(np.int64), br.astype(np.int64), bc.astype(np.int64),
                   bc.astype(np.float64), br.astype(np.float64), True, lo.astype(np.int64),
                   hi.astype(np.int64), np.zeros(br.size), 0, int(br.size - 1), np.zeros(br.size))
    sinr[0, 0, lo[0]] = 0.0
    sinr[-1, -1, lo[-1]] = 0.0
    return Space(cor, sinr, serving)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_caa3d_search_is_exact_against_dijkstra(seed: int, shape: str) -> None:
    rng = np.random.default_rng(seed)
    space = random_space(rng)
    c = space.corridor
    ks, kg = int(c.lo[c.start_col]), int(c.lo[c.goal_col])
    for w, h in ((0.0, 0.0), (0.7, 0.0), (3.0, 2.5)):
        p = Caa3dParams(w=w, shape=shape, handover_cost=h)
        want = brute_force(space, ks, kg, p)
        try:
            cj, lv, _, cost = search(space, ks, kg, p)
        except NoFeasiblePath:
            assert math.isinf(want)
            continue
        assert cost == pytest.approx(want, rel=1e-9, abs=1e-9)
        # the returned path: neighbours, feasible, and its cost is the returned one
        dr, dc = np.abs(np.diff(c.box_r[cj])), np.abs(np.diff(c.box_c[cj]))
        assert (dr <= 1).all() and (dc <= 1).all() and (np.abs(np.diff(lv)) <= 1).all()
        assert ((c.lo[cj] <= lv) & (lv <= c.hi[cj]))[1:-1].all()
        assert not np.isnan(space.sinr[c.vol_r[cj], c.vol_c[cj], lv]).any()


@pytest.mark.parametrize("seed", range(4))
def test_caastar_safe_is_exact_on_the_profile(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sinr = rng.normal(0.0, 5.0, (25, 8))
    floor = rng.integers(0, 3, 25).astype(float)
    prof = hand_profile(sinr, floor=floor, step=1.02)
    ks, kg = int(floor[0]), int(floor[-1])
    for w in (0.0, 0.5, 4.0):
        p = CaaStarSafeParams(w=w, shape="quadratic", allow_backward=True)
        want = brute_force(profile_corridor(prof), ks, kg, p)
        got = caastar_safe(prof, ks, kg, p)
        pen = _penalty(prof.sinr[got.sample, got.level].astype(float), -3.0, "quadratic")
        cost = float((got.segment_lengths(prof.step) * (1 + w * pen[1:])).sum())
        assert cost == pytest.approx(want, rel=1e-9)
        assert (np.abs(np.diff(got.sample)) <= 1).all() and (np.abs(np.diff(got.level)) <= 1).all()


def test_w0_gives_the_shortest_feasible_path() -> None:
    rng = np.random.default_rng(11)
    for _ in range(4):
        space = random_space(rng, 7, 7, 5)
        c = space.corridor
        ks, kg = int(c.lo[c.start_col]), int(c.lo[c.goal_col])
        try:
            cj, lv, _, cost = search(space, ks, kg, Caa3dParams(w=0.0))
        except NoFeasiblePath:
            continue
        seg = np.sqrt(np.diff(c.xs[cj]) ** 2 + np.diff(c.ys[cj]) ** 2 + np.diff(lv) ** 2)
        assert cost == pytest.approx(seg.sum())
        # the shortest: every SINR set above the threshold changes nothing
        bright = Space(c, np.where(np.isnan(space.sinr), np.nan, 50.0).astype(np.float32), space.serving)
        assert cost == pytest.approx(brute_force(bright, ks, kg, Caa3dParams(w=5.0)))


def test_caa3d_on_a_bare_profile_is_the_profile_search() -> None:
    sinr = np.full((9, 5), -3.0)
    sinr[:, 0:2] = -20.0
    prof = hand_profile(sinr)
    p = caa3d(prof, 0, 0, Caa3dParams(w=1.0))
    assert isinstance(p, VolumePath) and p.n_nodes >= 9
    q = caastar_safe(prof, 0, 0, CaaStarSafeParams(w=1.0))
    assert (np.diff(p.sample) >= 0).all()
    assert p.length() == pytest.approx(q.length(prof.step))
    assert p.sinr.max() == -3.0  # leaves the penalised levels at once


def test_corridor_columns() -> None:
    ground = np.zeros((40, 60), np.float32)
    lo = np.zeros((40, 60), np.int16)
    hi = np.full((40, 60), 9, np.int16)
    lo[20, 30] = 12  # infeasible column: left out
    cor = corridor((100, 200), (40, 60), lambda r, c: (ground[r, c], lo[r, c], hi[r, c]),
                   (205.2, 110.0), (250.0, 130.4), 10.0)
    gx, gy = cor.xs, cor.ys
    # every column within 5 m of the segment, and the endpoints' pixels
    a, b = np.array([205.2, 110.0]), np.array([250.0, 130.4])
    t = np.clip(((np.stack([gx, gy], 1) - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
    d = np.hypot(gx - (a[0] + t * (b - a)[0]), gy - (a[1] + t * (b - a)[1]))
    assert (d <= 5.0 + 1e-9).all()
    assert not ((cor.vol_r == 20) & (cor.vol_c == 30)).any()
    assert (gx[cor.start_col], gy[cor.start_col]) == (205.0, 110.0)
    assert (gx[cor.goal_col], gy[cor.goal_col]) == (250.0, 130.0)
    assert (cor.colmap[cor.box_r, cor.box_c] == np.arange(cor.lo.shape[0])).all()


# -- on a built map ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("planner", ["caa3d", "caastar_safe"])
def test_plan_on_a_built_map(small_map: CoverageMap, ends, planner: str) -> None:  # noqa: F811
    start, goal = ends
    for params in ({}, {"w": 0.0}, {"handover_cost": 20.0}):
        p = plan(small_map, request(start, goal, planner, params=params))
        assert isinstance(p, PlannedPath) and p.planner == planner
        m = p.n_nodes
        for arr in (p.x, p.y, p.amsl, p.agl, p.sinr_db, p.serving, p.sample, p.level):
            assert arr.shape == (m,)
        assert (p.x[0], p.y[0]) == pytest.approx((start["x"], start["y"]))
        assert (p.x[-1], p.y[-1]) == pytest.approx((goal["x"], goal["y"]))
        cols, rows = small_map.city.xy_to_grid(p.x, p.y)
        _, _, floor, ceiling = small_map.column_limits(cols, rows)
        # every node feasible (DESIGN 2.7): between its column's floor (snapped up to a level) and ceiling
        assert (p.amsl >= floor - 1.0 + 1e-6).all() and (p.amsl <= ceiling + 1e-6).all()
        assert (p.amsl[1:-1] >= floor[1:-1] - 1e-4).all()
        for k in np.linspace(0, m - 1, 9).astype(int):
            s, c = small_map.point("nr3500", float(cols[k]), float(rows[k]), float(p.amsl[k]))
            assert p.sinr_db[k] == pytest.approx(s, abs=1e-6) and p.serving[k] == c
        assert p.metrics["length_m"] == pytest.approx(
            float(np.sum(np.sqrt(np.diff(p.x) ** 2 + np.diff(p.y) ** 2 + np.diff(p.amsl) ** 2))))
        g = p.to_geojson()
        assert len(g["geometry"]["coordinates"]) == m
        assert p.waypoints()[0] == 0 and p.waypoints()[-1] == m - 1


def test_handover_cost_reduces_handovers(small_map: CoverageMap, ends) -> None:  # noqa: F811
    start, goal = ends
    free = plan(small_map, request(start, goal, "caa3d"))
    costly = plan(small_map, request(start, goal, "caa3d", params={"handover_cost": 500.0}))
    assert costly.metrics["handovers"] <= free.metrics["handovers"]


def test_registry_and_request() -> None:
    assert {"caa3d", "caastar_safe"} <= set(PLANNERS)
    req = PlanRequest.parse({"band": "nr3500", "planner": "caa3d", "start": {"x": 0, "y": 0},
                             "goal": {"x": 1, "y": 1}, "params": {"w": 2, "shape": "step"}})
    assert req.params["corridor_width_m"] == 300.0 and req.params["shape"] == "step"
    with pytest.raises(Exception, match="params"):
        PlanRequest.parse({"band": "nr3500", "planner": "caa3d", "start": {"x": 0, "y": 0},
                           "goal": {"x": 1, "y": 1}, "params": {"w": -1}})
