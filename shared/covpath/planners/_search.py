"""The coverage-cost search shared by ``caa3d`` and ``caastar_safe`` (cost: :mod:`covpath.planners.caa3d`).

A :class:`Corridor` is a set of map columns with their feasible level intervals; a :class:`Space` adds
one band's SINR and serving cell. :func:`search` runs the A* kernel
(:func:`~covpath.planners._kernels.caa3d_search`) on it, on a lattice ``lattice_m`` apart or on every
voxel; :func:`profile_corridor` turns a path profile into a 1-column-wide corridor (the paper's moves).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from covpath.errors import InvalidInput, NoFeasiblePath
from covpath.frozen import Frozen
from covpath.planners._base import VolumePath, feasible_band
from covpath.planners._kernels import HALF_LUT, caa3d_search, corridor_cells, cost_factors
from covpath.profile import Profile

SHAPES = {"linear": 0, "quadratic": 1, "step": 2}


class SafeCostParams(Frozen):
    """The non-negative coverage cost shared by ``caa3d`` and ``caastar_safe``."""

    w: Annotated[float, Field(ge=0.0, le=1000.0, description="weight of the SINR penalty")] = 1.0
    sinr_threshold_db: Annotated[
        float, Field(ge=-50.0, le=50.0, description="below it a node is penalised, dB")
    ] = -3.0
    shape: Literal["linear", "quadratic", "step"] = "linear"
    handover_cost: Annotated[
        float, Field(ge=0.0, le=10_000.0, description="cost of a serving-cell change, m of length")
    ] = 0.0


@dataclass(frozen=True)
class Corridor:
    """The band-independent part of a 3D search space: its columns and their feasible levels."""

    colmap: np.ndarray  # (bh, bw) int32: column index of each box cell, -1 outside
    box_r: np.ndarray
    box_c: np.ndarray
    vol_r: np.ndarray  # row / col of each column in the volume arrays
    vol_c: np.ndarray
    xs: np.ndarray  # grid col / row of each column (m); the start and goal columns at the exact points
    ys: np.ndarray
    lattice: bool  # the search uses pixel centres (the unit lattice) and the 26-neighbour octile heuristic
    lo: np.ndarray
    hi: np.ndarray
    ground: np.ndarray
    start_col: int
    goal_col: int
    t: np.ndarray  # position of each column's projection along the line, 0..1


@dataclass(frozen=True)
class Space:
    """A corridor with one band's volume (``sinr`` float16 or float32, ``serving``) indexed ``(y, x, z)``."""

    corridor: Corridor
    sinr: np.ndarray
    serving: np.ndarray


def corridor(
    area_origin: tuple[int, int],
    rasters: tuple[np.ndarray, np.ndarray, np.ndarray],
    start: tuple[float, float],
    goal: tuple[float, float],
    width: float,
) -> Corridor:
    """The columns within ``width / 2`` of the segment ``start -> goal`` (grid ``(col, row)``) inside the
    area (``area_origin = (row0, col0)``), with their feasible levels; infeasible columns are left out,
    except the start's and the goal's. ``rasters``: the area's ``(ground, lo, hi)`` (:func:`area_levels`)."""
    ground_r, lo_r, hi_r = rasters
    row0, col0 = area_origin
    ny, nx = lo_r.shape
    (c0, r0), (c1, r1) = start, goal
    hw = 0.5 * float(width)
    pad = int(np.ceil(hw)) + 1
    cs, rs = int(np.rint(c0)), int(np.rint(r0))
    cg, rg = int(np.rint(c1)), int(np.rint(r1))
    rlo, rhi = max(min(rs, rg) - pad, row0), min(max(rs, rg) + pad, row0 + ny - 1)
    clo, chi = max(min(cs, cg) - pad, col0), min(max(cs, cg) + pad, col0 + nx - 1)
    br, bc, tt = corridor_cells(lo_r, hi_r, row0, col0, rlo, rhi, clo, chi, float(c0), float(r0), float(c1),
                                float(r1), hw, rs, cs, rg, cg)
    gr, gc = br + rlo, bc + clo
    ar, ac = gr - row0, gc - col0
    colmap = np.full((rhi - rlo + 1, chi - clo + 1), -1, np.int32)
    colmap[br, bc] = np.arange(br.shape[0], dtype=np.int32)
    sj, gj = int(colmap[rs - rlo, cs - clo]), int(colmap[rg - rlo, cg - clo])
    return Corridor(colmap, br, bc, ar, ac, gc.astype(np.float64), gr.astype(np.float64), True,
                    lo_r[ar, ac].astype(np.int64), hi_r[ar, ac].astype(np.int64),
                    ground_r[ar, ac].astype(np.float64), sj, gj, tt)


def route_corridor(
    area_origin: tuple[int, int],
    rasters: tuple[np.ndarray, np.ndarray, np.ndarray],
    points: np.ndarray,
    width: float,
) -> Corridor:
    """As :func:`corridor`, around the polyline ``points`` (grid ``(col, row)``, start first, goal last)
    instead of one segment: the columns within ``width / 2`` of any of its segments, ``t`` the position of
    each column's nearest point along the polyline (0..1 of its length)."""
    ground_r, lo_r, hi_r = rasters
    row0, col0 = area_origin
    ny, nx = lo_r.shape
    pts = np.asarray(points, np.float64)
    hw = 0.5 * float(width)
    pad = int(np.ceil(hw)) + 1
    ends = np.rint(pts[[0, -1]]).astype(np.int64)
    (cs, rs), (cg, rg) = (tuple(int(v) for v in e) for e in ends)
    rlo = max(int(np.floor(pts[:, 1].min())) - pad, row0)
    rhi = min(int(np.ceil(pts[:, 1].max())) + pad, row0 + ny - 1)
    clo = max(int(np.floor(pts[:, 0].min())) - pad, col0)
    chi = min(int(np.ceil(pts[:, 0].max())) + pad, col0 + nx - 1)
    C, R = np.meshgrid(np.arange(clo, chi + 1, dtype=np.float64), np.arange(rlo, rhi + 1, dtype=np.float64))
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = max(float(cum[-1]), 1e-12)
    best = np.full(C.shape, np.inf)
    tt = np.zeros(C.shape)
    for i in range(pts.shape[0] - 1):
        (a0, a1), (d0, d1) = pts[i], pts[i + 1] - pts[i]
        ll = d0 * d0 + d1 * d1
        t = np.clip(((C - a0) * d0 + (R - a1) * d1) / ll, 0.0, 1.0) if ll > 0 else np.zeros(C.shape)
        ex, ey = C - a0 - t * d0, R - a1 - t * d1
        d2 = ex * ex + ey * ey
        nearer = d2 < best
        best = np.where(nearer, d2, best)
        tt = np.where(nearer, (cum[i] + t * seg[i]) / total, tt)
    ar_box = (R - row0).astype(np.int64)
    ac_box = (C - col0).astype(np.int64)
    keep = (best <= hw * hw) & (lo_r[ar_box, ac_box] <= hi_r[ar_box, ac_box])
    keep[rs - rlo, cs - clo] = keep[rg - rlo, cg - clo] = True
    br, bc = np.nonzero(keep)
    gr, gc = br + rlo, bc + clo
    ar, ac = gr - row0, gc - col0
    colmap = np.full(keep.shape, -1, np.int32)
    colmap[br, bc] = np.arange(br.shape[0], dtype=np.int32)
    sj, gj = int(colmap[rs - rlo, cs - clo]), int(colmap[rg - rlo, cg - clo])
    return Corridor(colmap, br.astype(np.int64), bc.astype(np.int64), ar, ac, gc.astype(np.float64),
                    gr.astype(np.float64), True, lo_r[ar, ac].astype(np.int64), hi_r[ar, ac].astype(np.int64),
                    ground_r[ar, ac].astype(np.float64), sj, gj, tt[br, bc])


def area_levels(column_limits, z: np.ndarray, origin: tuple[int, int],  # noqa: ANN001
                shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ground, lo, hi)`` rasters of the area: ``column_limits(cols, rows)`` at every pixel centre, as
    feasible level intervals of ``z`` (int16)."""
    row0, col0 = origin
    ny, nx = shape
    ground = np.empty((ny, nx), np.float32)
    lo = np.empty((ny, nx), np.int16)
    hi = np.empty((ny, nx), np.int16)
    cols = (col0 + np.arange(nx)).astype(np.float64)
    for r in range(ny):
        g, _, floor, ceiling = column_limits(cols, np.full(nx, float(row0 + r)))
        ground[r] = g
        lo[r] = np.searchsorted(z, floor, side="left")
        hi[r] = np.searchsorted(z, ceiling, side="right") - 1
    return ground, lo, hi


def profile_corridor(profile: Profile) -> Space:
    """The profile as a 1-column-wide corridor (its 8-neighbour moves)."""
    n = profile.n
    lo, hi = feasible_band(profile)
    idx = np.arange(n, dtype=np.int64)
    cor = Corridor(
        colmap=idx.astype(np.int32)[None, :], box_r=np.zeros(n, np.int64), box_c=idx,
        vol_r=np.zeros(n, np.int64), vol_c=idx, xs=np.arange(n) * float(profile.step), ys=np.zeros(n),
        lattice=False, lo=lo, hi=hi, ground=np.asarray(profile.ground, np.float64), start_col=0,
        goal_col=n - 1,
        t=idx / max(n - 1, 1),
    )
    sinr = np.ascontiguousarray(profile.sinr, dtype=np.float32)[None]
    return Space(cor, sinr, np.ascontiguousarray(profile.serving)[None])


@functools.lru_cache(maxsize=16)
def _factor_table(w: float, threshold: float, shape: str) -> np.ndarray:
    """The cost factor of every float16 bit pattern (256 KiB)."""
    return cost_factors(HALF_LUT, float(w), float(threshold), SHAPES[shape])


_WORKSPACE = threading.local()
_NODE = np.dtype([("g", np.float64), ("stamp", np.int32), ("parent", np.int32), ("pos", np.int32),
                  ("pad", np.int32)])


_KEEP_NODES = 16_000_000
"""A workspace up to this many nodes (384 MB of address space, touched only where searches reach) stays
with its thread; a bigger one (a 1 m search of a long corridor) is freed after its search."""


def _workspace(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """This thread's search workspace of at least ``n`` nodes and the next generation stamp (see
    :func:`~covpath.planners._kernels.caa3d_search`): kept between searches (up to :data:`_KEEP_NODES`),
    so a search touches only the memory of the nodes it reaches and clears nothing."""
    ws = getattr(_WORKSPACE, "arrays", None)
    gen = getattr(_WORKSPACE, "gen", 0) + 1
    if ws is None or ws[0].shape[0] < n or 2 * gen + 1 >= np.iinfo(np.int32).max:
        size = min(n + n // 4, _KEEP_NODES) if n <= _KEEP_NODES else n
        rec = np.zeros(size, _NODE)  # one record per node: a node's fields share a cache line
        ws = (rec["stamp"], rec["g"], rec["parent"], rec["pos"])
        gen = 1
    _WORKSPACE.arrays, _WORKSPACE.gen = (ws, gen) if ws[0].shape[0] <= _KEEP_NODES else (None, 0)
    return (*ws, gen)


def search(
    space: Space, start_level: int, goal_level: int, params: SafeCostParams, forward_only: bool = False,
    ends: tuple[tuple[int, int], tuple[int, int]] | None = None,
) -> tuple[np.ndarray, ...]:
    """Run the kernel; ``(columns, levels, expanded, cost)`` of the unit-step path. Raises
    :class:`NoFeasiblePath`. ``forward_only``: no move to a lower box column (on a profile corridor: no
    backward move). The lattice spacing is ``params.lattice_m`` (1 when ``params`` has none).

    ``ends``: the feasible level intervals ``(lo, hi)`` at the exact start and goal points; the endpoint
    columns take them (the path climbs and descends at the exact points, where :func:`volume_path` puts
    every node of those columns). Without ``ends``, an endpoint column whose pixel centre does not admit
    the endpoint's level admits that voxel alone."""
    c = space.corridor
    m = int(getattr(params, "lattice_m", 1))
    if m > 1 and not c.lattice:
        raise InvalidInput("a search lattice coarser than 1 m needs a 3D corridor", "lattice_m")
    lo, hi = c.lo.copy(), c.hi.copy()
    if ends is not None and c.start_col == c.goal_col:  # both points in one pixel: both intervals
        ends = ((min(ends[0][0], ends[1][0]), max(ends[0][1], ends[1][1])),) * 2
    for i, (j, k) in enumerate(((c.start_col, start_level), (c.goal_col, goal_level))):
        if ends is not None:
            lo[j], hi[j] = ends[i]
        elif not lo[j] <= k <= hi[j]:
            lo[j], hi[j] = k, k
    sinr = np.ascontiguousarray(space.sinr)
    serving = np.ascontiguousarray(space.serving)
    lut = None
    if sinr.dtype == np.float16:
        sinr, lut = sinr.view(np.uint16), _factor_table(params.w, params.sinr_threshold_db, params.shape)
    nz = sinr.shape[2]
    bh, bw = c.colmap.shape
    expanded = 0
    # a coarse lattice may miss a passage narrower than its spacing: then the 1 m lattice decides
    for mm in (m, 1) if m > 1 else (1,):
        nodes = min(c.lo.shape[0], -(-bh // mm) * -(-bw // mm)) * -(-nz // mm) + 1
        cj, lv, ex, cost = caa3d_search(
            sinr, serving, lut, c.colmap, c.box_r, c.box_c, c.vol_r, c.vol_c, c.xs, c.ys, lo, hi,
            int(c.start_col), int(start_level), int(c.goal_col), int(goal_level), float(params.w),
            float(params.sinr_threshold_db), SHAPES[params.shape], float(params.handover_cost),
            bool(c.lattice), bool(forward_only), mm, *_workspace(nodes),
        )
        expanded += ex
        if cj.shape[0]:
            break
    if cj.shape[0] == 0:
        raise NoFeasiblePath(
            "the search exhausted the feasible voxels of the corridor without reaching the goal"
        )
    return cj, lv, expanded, cost


def volume_path(space: Space, profile: Profile, cj: np.ndarray, lv: np.ndarray, expanded: int,
                cost: float) -> VolumePath:
    """The nodes of a search result with their SINR, serving cell and ground; the nodes of the start's and
    the goal's column at the profile's exact start and goal (the search uses their pixel centres)."""
    c = space.corridor
    n_samples = profile.n
    vr, vc = c.vol_r[cj], c.vol_c[cj]
    sinr = space.sinr[vr, vc, lv].astype(np.float32)
    serving = space.serving[vr, vc, lv].astype(np.int16)
    sample = np.rint(c.t[cj] * (n_samples - 1)).astype(np.int64)
    xs, ys, ground = c.xs[cj], c.ys[cj], c.ground[cj]
    if c.lattice:
        at_s, at_g = cj == c.start_col, cj == c.goal_col
        if c.start_col == c.goal_col:  # one pixel: the last node at the goal, the others at the start
            at_g = np.arange(cj.shape[0]) == cj.shape[0] - 1
            at_s &= ~at_g
        for at, i in ((at_s, 0), (at_g, -1)):
            xs[at], ys[at], ground[at] = profile.cols[i], profile.rows[i], profile.ground[i]
    return VolumePath(xs, ys, lv.astype(np.int64), sinr, serving, ground, sample, int(expanded), float(cost))
