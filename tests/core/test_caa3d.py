"""The non-negative coverage-aware planners ``caa3d`` (3D corridor) and ``caastar_safe`` (the profile)."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from test_planning import ends, request  # noqa: F401 - the fixture

from covpath.coverage import CoverageMap
from covpath.errors import NoFeasiblePath
from covpath.formats import geojson
from covpath.path import PlannedPath
from covpath.planners import (
    PLANNERS,
    Caa3dParams,
    CaaStarSafeParams,
    VolumePath,
    caa3d,
    caastar_safe,
    hand_profile,
)
from covpath.planners._search import SHAPES, Corridor, Space, corridor, profile_corridor, search
from covpath.planning import plan
from covpath.request import PlanRequest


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


def random_space(rng: np.random.Generator, bh: int = 6, bw: int = 9, nz: int = 6, holes: float = 0.05,
                 gaps: float = 0.15) -> Space:
    """A random box corridor on the unit lattice: random SINR (a share ``holes`` NaN), floors, ceilings,
    cells; a share ``gaps`` of the columns left out."""
    sinr = rng.normal(0.0, 6.0, (bh, bw, nz)).astype(np.float32)
    sinr[rng.random(sinr.shape) < holes] = np.nan
    serving = rng.integers(0, 3, (bh, bw, nz)).astype(np.int8)
    rr, cc = np.mgrid[0:bh, 0:bw]
    keep = rng.random((bh, bw)) > gaps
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
        p = Caa3dParams(w=w, shape=shape, handover_cost=h, lattice_m=1)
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


def _round_half_up(d: int, i: int, n: int) -> int:
    return (2 * d * i + n) // (2 * n)


def lattice_brute_force(space: Space, ks: int, kg: int, p: Caa3dParams) -> float:
    """scipy's Dijkstra on the lattice graph of ``p.lattice_m``, built here from its definition: nodes every
    m voxels from the start on each axis; moves to the 26 lattice neighbours through the voxels between
    (all feasible), and to an off-lattice goal from nodes at most m voxels away along the rounded digital
    line; cost the sum of the unit steps' costs."""
    c = space.corridor
    m = p.lattice_m
    nz = space.sinr.shape[2]
    bh, bw = c.colmap.shape
    s = space.sinr.astype(np.float64)

    def feasible(r: int, q: int, k: int) -> int:
        if not (0 <= r < bh and 0 <= q < bw) or c.colmap[r, q] < 0:
            return -1
        j = int(c.colmap[r, q])
        if not c.lo[j] <= k <= c.hi[j] or np.isnan(s[c.vol_r[j], c.vol_c[j], k]):
            return -1
        return j

    def walk(r: int, q: int, k: int, d: tuple[int, int, int]) -> float:
        n = max(abs(x) for x in d)
        cost, pr, pq, pk = 0.0, r, q, k
        ps = space.serving[c.vol_r[c.colmap[r, q]], c.vol_c[c.colmap[r, q]], k]
        for i in range(1, n + 1):
            fr, fq, fk = (r + _round_half_up(d[0], i, n), q + _round_half_up(d[1], i, n),
                          k + _round_half_up(d[2], i, n))
            j = feasible(fr, fq, fk)
            if j < 0:
                return math.inf
            sv = s[c.vol_r[j], c.vol_c[j], fk]
            length = math.sqrt((fr - pr) ** 2 + (fq - pq) ** 2 + (fk - pk) ** 2)
            cost += length * (1.0 + p.w * float(_penalty(np.array(sv), p.sinr_threshold_db, p.shape)))
            sb = space.serving[c.vol_r[j], c.vol_c[j], fk]
            cost += p.handover_cost * float(sb != ps)
            ps, pr, pq, pk = sb, fr, fq, fk
        return cost

    r0, q0 = int(c.box_r[c.start_col]), int(c.box_c[c.start_col])
    goal = (int(c.box_r[c.goal_col]), int(c.box_c[c.goal_col]), kg)
    nodes = [(r, q, k) for r in range(r0 % m, bh, m) for q in range(q0 % m, bw, m)
             for k in range(ks % m, nz, m) if feasible(r, q, k) >= 0 or (r, q, k) == (r0, q0, ks)]
    on_lattice = goal in set(nodes)
    if not on_lattice:
        nodes.append(goal)
    index = {x: i for i, x in enumerate(nodes)}
    rows, cols, vals = [], [], []
    for (r, q, k), i in index.items():
        if (r, q, k) == goal and not on_lattice:
            continue
        for d in itertools.product((-1, 0, 1), repeat=3):
            if d == (0, 0, 0):
                continue
            v = (r + m * d[0], q + m * d[1], k + m * d[2])
            if v in index:
                cost = walk(r, q, k, (m * d[0], m * d[1], m * d[2]))
                if math.isfinite(cost):
                    rows.append(i), cols.append(index[v]), vals.append(cost)
        dg = (goal[0] - r, goal[1] - q, goal[2] - k)
        if not on_lattice and max(abs(x) for x in dg) <= m:
            cost = walk(r, q, k, dg)
            if math.isfinite(cost):
                rows.append(i), cols.append(index[goal]), vals.append(cost)
    g = coo_matrix((vals, (rows, cols)), shape=(len(nodes),) * 2).tocsr()
    return float(dijkstra(g, indices=index[(r0, q0, ks)])[index[goal]])


def path_cost(space: Space, cj: np.ndarray, lv: np.ndarray, p: Caa3dParams) -> float:
    """The cost of a unit-step path by the rule (module docstring)."""
    c = space.corridor
    sv = space.sinr[c.vol_r[cj], c.vol_c[cj], lv].astype(np.float64)
    seg = np.sqrt(np.diff(c.xs[cj]) ** 2 + np.diff(c.ys[cj]) ** 2 + np.diff(lv) ** 2)
    ho = np.diff(space.serving[c.vol_r[cj], c.vol_c[cj], lv].astype(np.int64)) != 0
    return float((seg * (1 + p.w * _penalty(sv[1:], p.sinr_threshold_db, p.shape))).sum()
                 + p.handover_cost * ho.sum())


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("m", [2, 3, 4])
def test_caa3d_lattice_search_is_exact_on_its_lattice(seed: int, m: int) -> None:
    rng = np.random.default_rng(100 + seed)
    space = random_space(rng, 13, 17, 12, holes=0.0, gaps=0.03)
    c = space.corridor
    c = replace(c, hi=np.minimum(np.maximum(c.hi, c.lo + 6), 11))  # room for the lattice's levels
    sinr = space.sinr.copy()
    sinr[4:8, 5:10, 2:9] = np.nan  # a building in the way
    space = Space(c, sinr, space.serving)
    ks, kg = int(c.lo[c.start_col]), int(c.lo[c.goal_col])
    for w, h in ((0.0, 0.0), (0.7, 0.0), (3.0, 2.5)):
        p = Caa3dParams(w=w, handover_cost=h, lattice_m=m)
        want = lattice_brute_force(space, ks, kg, p)
        assert math.isfinite(want)  # these spaces are open enough for the lattice
        cj, lv, _, cost = search(space, ks, kg, p)
        assert cost == pytest.approx(want, rel=1e-9, abs=1e-9)
        assert cost >= brute_force(space, ks, kg, p) - 1e-9  # a subset of the 1 m paths
        # the path comes in unit steps, every node feasible, and costs what the search says
        steps = np.abs(np.diff(np.stack([c.box_r[cj], c.box_c[cj], lv])))
        assert (steps <= 1).all() and (steps.sum(axis=0) > 0).all()
        assert ((c.lo[cj] <= lv) & (lv <= c.hi[cj])).all()
        assert not np.isnan(space.sinr[c.vol_r[cj], c.vol_c[cj], lv]).any()
        assert (cj[0], lv[0], cj[-1], lv[-1]) == (c.start_col, ks, c.goal_col, kg)
        assert path_cost(space, cj, lv, p) == pytest.approx(cost, rel=1e-9)


def test_caa3d_lattice_falls_back_to_1m_where_the_lattice_has_no_path() -> None:
    # a wall with a 1 voxel wide slot at an odd row: the 2 m lattice cannot pass it, the 1 m search can
    rng = np.random.default_rng(5)
    space = random_space(rng, 9, 12, 6, holes=0.0, gaps=0.0)
    c = space.corridor
    wall = c.box_c == 6
    lo, hi = c.lo.copy(), c.hi.copy()
    lo[wall], hi[wall] = 5, 0
    slot = wall & (c.box_r == 3)
    lo[slot], hi[slot] = 0, 5
    space = Space(replace(c, lo=lo, hi=hi), space.sinr, space.serving)
    ks, kg = int(lo[c.start_col]), int(lo[c.goal_col])
    p = Caa3dParams(lattice_m=2)
    assert math.isinf(lattice_brute_force(space, ks, kg, p))
    cj, lv, _, cost = search(space, ks, kg, p)
    assert cost == pytest.approx(brute_force(space, ks, kg, p), rel=1e-9)
    assert slot[cj].any()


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
            cj, lv, _, cost = search(space, ks, kg, Caa3dParams(w=0.0, lattice_m=1))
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
    cor = corridor((100, 200), (ground, lo, hi), (205.2, 110.0), (250.0, 130.4), 10.0)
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
    for params in ({}, {"w": 0.0}, {"handover_cost": 20.0}, {"lattice_m": 1}):
        if planner != "caa3d" and "lattice_m" in params:
            continue
        p = plan(small_map, request(start, goal, planner, params=params))
        assert isinstance(p, PlannedPath) and p.planner == planner
        m = p.n_nodes
        for arr in (p.x, p.y, p.amsl, p.agl, p.sinr_db, p.serving, p.sample, p.level):
            assert arr.shape == (m,)
        assert (p.x[0], p.y[0]) == pytest.approx((start["x"], start["y"]))
        assert (p.x[-1], p.y[-1]) == pytest.approx((goal["x"], goal["y"]))
        cols, rows = small_map.city.xy_to_grid(p.x, p.y)
        _, _, floor, ceiling = small_map.column_limits(cols, rows)
        # every node feasible (docs/design.md 2.7): between its column's floor (snapped up), ceiling
        assert (p.amsl >= floor - 1.0 + 1e-6).all() and (p.amsl <= ceiling + 1e-6).all()
        assert (p.amsl[1:-1] >= floor[1:-1] - 1e-4).all()
        for k in np.linspace(0, m - 1, 9).astype(int):
            s, c = small_map.point("nr3500", float(cols[k]), float(rows[k]), float(p.amsl[k]))
            assert p.sinr_db[k] == pytest.approx(s, abs=1e-6) and p.serving[k] == c
        assert p.metrics["length_m"] == pytest.approx(
            float(np.sum(np.sqrt(np.diff(p.x) ** 2 + np.diff(p.y) ** 2 + np.diff(p.amsl) ** 2))))
        g = geojson.feature(p)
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


def test_caa3d_climbs_at_the_exact_start_where_the_pixel_centre_is_too_low() -> None:
    # the start point admits levels 0..5 but its pixel centre and every neighbour only 3..5 (a building's
    # guard zone ends between them): the path climbs at the exact start, which only `ends` tells the search
    rng = np.random.default_rng(8)
    space = random_space(rng, 6, 9, 6, holes=0.0, gaps=0.0)
    c = space.corridor
    c = replace(c, lo=np.full_like(c.lo, 3), hi=np.full_like(c.hi, 5))
    space = Space(c, space.sinr, space.serving)
    p = Caa3dParams(lattice_m=1)
    with pytest.raises(NoFeasiblePath):
        search(space, 0, 3, p)
    cj, lv, _, cost = search(space, 0, 3, p, ends=((0, 5), (3, 5)))
    assert (cj[0], lv[0]) == (c.start_col, 0) and (cj[:3] == c.start_col).all() and list(lv[:3]) == [0, 1, 2]
    assert ((c.lo[cj] <= lv) | (cj == c.start_col)).all()


def test_caa3d_start_and_goal_in_one_pixel() -> None:
    # both exact points in one pixel: the column takes both points' intervals (found by review)
    rng = np.random.default_rng(8)
    space = random_space(rng, 6, 9, 8, holes=0.0, gaps=0.0)
    c = replace(space.corridor, lo=np.full_like(space.corridor.lo, 3), hi=np.full_like(space.corridor.hi, 5))
    c = replace(c, goal_col=c.start_col)
    space = Space(c, space.sinr, space.serving)
    for m in (1, 2):
        cj, lv, _, _ = search(space, 0, 4, Caa3dParams(lattice_m=m), ends=((0, 5), (3, 5)))
        assert (cj == c.start_col).all() and list(lv) == [0, 1, 2, 3, 4]


def test_plan_start_and_goal_in_one_pixel(small_map: CoverageMap, ends) -> None:  # noqa: F811
    start, _ = ends
    goal = {"x": start["x"] + 0.3, "y": start["y"] + 0.2, "agl": 40.0}
    p = plan(small_map, request(start, goal, "caa3d"))
    assert (p.x[0], p.y[0]) == pytest.approx((start["x"], start["y"]))
    assert (p.x[-1], p.y[-1]) == pytest.approx((goal["x"], goal["y"]))
    assert p.agl[-1] == pytest.approx(40.0, abs=0.6) and (np.abs(np.diff(p.level)) <= 1).all()


def test_a_search_over_the_node_limit_is_refused(small_map: CoverageMap, ends) -> None:  # noqa: F811
    from covpath.errors import InputTooLarge

    start, goal = ends
    req = PlanRequest.parse({"band": "nr3500", "planner": "caa3d", "start": start, "goal": goal,
                             "params": {"lattice_m": 1, "corridor_width_m": 100}})
    with pytest.raises(InputTooLarge) as e:
        plan(small_map, req, max_search_nodes=1000)
    assert e.value.field == "params.corridor_width_m" and "lattice 1 m" in e.value.reason
    coarse = PlanRequest.parse({**req.model_dump(), "params": {"lattice_m": 4, "corridor_width_m": 100}})
    with pytest.raises(InputTooLarge):  # 4^3 = 64 times fewer nodes, still over
        plan(small_map, coarse, max_search_nodes=1000 // 64)
    assert plan(small_map, req, max_search_nodes=10**9).n_nodes > 2
