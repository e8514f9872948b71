"""A 2D route around geozones: the ground track the paper's planners then follow (their profile).

The paper's planners move only in the vertical plane of the line start -> goal, so a zone that closes
that line leaves them nothing. :func:`route_around` finds a ground track through open columns instead:

1. *Cells*: the area is cut into ``cell_m`` x ``cell_m`` cells (default 4 m). A cell's feasible heights
   are the intersection of its pixels' (``[max lo, min hi]`` of the area's level rasters, flight
   constraints and zones included): a cell is open when that interval is not empty, so every pixel of
   an open cell admits every level of the cell's interval (the start's and the goal's cells are open
   with their own pixel's interval).
2. *Graph*: 8-neighbour moves between open cells whose intervals overlap or touch (a diagonal move also
   needs both cells beside it open: no corner is cut), each costing its Euclidean length in metres;
   Dijkstra (scipy.sparse.csgraph) from the start's cell gives the shortest cell path to the goal's cell.
3. *Smoothing*: string pulling -- from a waypoint, the farthest cell of the path (found by doubling
   the step, then bisecting) whose straight segment keeps every half-metre sample in an open cell
   (consecutive samples' cells with overlapping intervals) becomes the next waypoint. The start and the
   goal keep their exact positions.

The route is shortest on the cell graph (an *approximation* of the shortest open ground track: cells are
conservative by up to ``cell_m`` near a zone's edge, and the cell path is up to ~8 % longer than a
free-angle path before smoothing; smoothing removes most of that). The profile along it is checked again
at 1 m by the planners (:func:`covpath.planners.check_passable`); if smoothing produced a profile that
does not pass, the unsmoothed cell path is used.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from covpath.errors import NoFeasiblePath

DEFAULT_CELL_M = 4

__all__ = ["DEFAULT_CELL_M", "cell_rasters", "route_around"]


def cell_rasters(lo: np.ndarray, hi: np.ndarray, cell_m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` per cell of ``cell_m`` pixels: the highest ``lo`` and the lowest ``hi`` of its pixels
    (int32; a cell is open when ``lo <= hi``). Edge cells cover what is left."""
    ny, nx = lo.shape
    m = int(cell_m)
    py, px = -(-ny // m) * m, -(-nx // m) * m
    big = np.iinfo(np.int32).max
    L = np.full((py, px), -big, np.int32)
    H = np.full((py, px), big, np.int32)
    L[:ny, :nx], H[:ny, :nx] = lo, hi
    # padding takes its row's / column's edge pixel, so edge cells are ruled by their real pixels
    L[ny:, :] = L[ny - 1 : ny, :]
    H[ny:, :] = H[ny - 1 : ny, :]
    L[:, nx:] = L[:, nx - 1 : nx]
    H[:, nx:] = H[:, nx - 1 : nx]
    cl = L.reshape(py // m, m, px // m, m).max(axis=(1, 3))
    ch = H.reshape(py // m, m, px // m, m).min(axis=(1, 3))
    return cl, ch


def _segment_ok(cl: np.ndarray, ch: np.ndarray, a: np.ndarray, b: np.ndarray, m: int) -> bool:
    """Whether the segment ``a -> b`` (area-local grid ``(col, row)``) keeps every ~1 m sample in an open
    cell, consecutive samples' cells with overlapping or touching intervals."""
    n = max(int(np.ceil(np.hypot(*(b - a)) * 2)), 1) + 1  # half-metre samples: no cell is skipped
    t = np.linspace(0.0, 1.0, n)[:, None]
    p = a + t * (b - a)
    ci = np.clip(np.rint(p[:, 0]).astype(np.int64) // m, 0, cl.shape[1] - 1)
    ri = np.clip(np.rint(p[:, 1]).astype(np.int64) // m, 0, cl.shape[0] - 1)
    lo, hi = cl[ri, ci], ch[ri, ci]
    if np.any(lo > hi):
        return False
    return bool(np.all(np.maximum(lo[1:], lo[:-1]) <= np.minimum(hi[1:], hi[:-1]) + 1))


_CELLS: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _cached_cells(lo: np.ndarray, hi: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cell_rasters` of the same raster objects computed once (the planning's level rasters are
    cached objects; the entry holds them, so their ids stay theirs)."""
    key = (id(lo), id(hi), m)
    got = _CELLS.get(key)
    if got is None or got[0] is not lo or got[1] is not hi:
        if len(_CELLS) > 8:
            _CELLS.clear()
        got = _CELLS[key] = (lo, hi, *cell_rasters(lo, hi, m))
    return got[2], got[3]


def _shortest(cl: np.ndarray, ch: np.ndarray, ends: tuple[tuple[int, int], tuple[int, int]],
              box: tuple[int, int, int, int], m: int) -> list[tuple[int, int]] | None:
    """The shortest cell path (8 neighbours, overlapping intervals, no corner cutting) between two cells
    inside the window ``box`` = ``(r0, r1, c0, c1)`` of cells, or ``None``."""
    r0, r1, c0, c1 = box
    L, H = cl[r0:r1, c0:c1], ch[r0:r1, c0:c1]
    gy, gx = L.shape
    open_ = L <= H
    idx = np.arange(gy * gx).reshape(gy, gx)
    rows, cols, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0s, r1s = slice(0, gy - dr), slice(dr, gy)
        c0s, c1s = (slice(0, gx - dc), slice(dc, gx)) if dc >= 0 else (slice(-dc, gx), slice(0, gx + dc))
        ok = open_[r0s, c0s] & open_[r1s, c1s]
        ok &= np.maximum(L[r0s, c0s], L[r1s, c1s]) <= np.minimum(H[r0s, c0s], H[r1s, c1s]) + 1
        if dr and dc:  # no corner cutting: both cells beside a diagonal move are open
            ok &= open_[r0s, c1s] & open_[r1s, c0s]
        u, v = idx[r0s, c0s][ok], idx[r1s, c1s][ok]
        rows += [u, v]
        cols += [v, u]
        w += [np.full(u.shape, m * float(np.hypot(dr, dc)))] * 2
    graph = csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(gy * gx, gy * gx))
    s = (ends[0][0] - r0) * gx + ends[0][1] - c0
    g = (ends[1][0] - r0) * gx + ends[1][1] - c0
    dist, pred = dijkstra(graph, indices=s, return_predecessors=True)
    if not np.isfinite(dist[g]):
        return None
    cells = [g]
    while cells[-1] != s:
        cells.append(int(pred[cells[-1]]))
    return [(q // gx + r0, q % gx + c0) for q in reversed(cells)]


def route_around(
    lo: np.ndarray, hi: np.ndarray, origin: tuple[int, int], start: tuple[float, float],
    goal: tuple[float, float], cell_m: int = DEFAULT_CELL_M, smooth: bool = True,
) -> list[tuple[float, float]]:
    """Waypoints (grid ``(col, row)``, start and goal included) of a ground track from ``start`` to
    ``goal`` through open columns of the area's level rasters ``lo``/``hi`` (area-local, origin
    ``(row0, col0)``); see the module docstring. The search runs first in a window of cells around the
    two ends (200 m, or half their distance, beyond them), then over the whole area when the window
    holds no track. Raises :class:`NoFeasiblePath` when no track exists."""
    row0, col0 = origin
    m = int(cell_m)
    base_l, base_h = _cached_cells(lo, hi, m)
    cl, ch = base_l.copy(), base_h.copy()
    gy, gx = cl.shape
    a = np.array([start[0] - col0, start[1] - row0])
    b = np.array([goal[0] - col0, goal[1] - row0])
    ends = []
    for p in (a, b):
        pr, pc = int(np.rint(p[1])), int(np.rint(p[0]))
        r, c = pr // m, pc // m
        cl[r, c], ch[r, c] = lo[pr, pc], hi[pr, pc]
        ends.append((r, c))
    pad = max(50, int(0.5 * np.hypot(ends[0][0] - ends[1][0], ends[0][1] - ends[1][1])))
    box = (max(min(ends[0][0], ends[1][0]) - pad, 0), min(max(ends[0][0], ends[1][0]) + pad + 1, gy),
           max(min(ends[0][1], ends[1][1]) - pad, 0), min(max(ends[0][1], ends[1][1]) + pad + 1, gx))
    cells = _shortest(cl, ch, (ends[0], ends[1]), box, m)
    if cells is None and box != (0, gy, 0, gx):
        cells = _shortest(cl, ch, (ends[0], ends[1]), (0, gy, 0, gx), m)
    if cells is None:
        raise NoFeasiblePath("no ground track through open columns joins the start and the goal")
    centre = np.array([[c * m + (m - 1) / 2.0, r * m + (m - 1) / 2.0] for r, c in cells])
    centre[0], centre[-1] = a, b
    if smooth and len(centre) > 2:
        keep = [0]
        i = 0
        n = len(centre)
        while i < n - 1:  # the farthest cell whose segment stays open: doubling, then bisection
            good, step = i + 1, 1
            while good + step < n and _segment_ok(cl, ch, centre[i], centre[good + step], m):
                good += step
                step *= 2
            bad = min(good + step, n)
            while bad - good > 1:
                mid = (good + bad) // 2
                if _segment_ok(cl, ch, centre[i], centre[mid], m):
                    good = mid
                else:
                    bad = mid
            keep.append(good)
            i = good
        centre = centre[keep]
    else:
        # drop the cells between collinear neighbours: the same track, fewer points
        d = np.diff(centre, axis=0)
        turn = np.flatnonzero(np.any(np.abs(d[1:] - d[:-1]) > 1e-9, axis=1)) + 1
        centre = centre[np.concatenate([[0], turn, [len(centre) - 1]])]
    return [(float(c + col0), float(r + row0)) for c, r in centre]
