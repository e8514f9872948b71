"""Numba kernels of the planners. Private: use :mod:`covpath.planners`, whose modules state the rules.

Nodes of a profile are ``(i, k)``: sample ``i`` along start -> goal, level ``k`` (1 m apart). A node is
feasible when ``lo[i] <= k <= hi[i]`` (the per-sample feasible interval of DESIGN 2.7). Moves go to the
8 neighbours: vertical (1 m), horizontal (``step`` m) and diagonal (``sqrt(step^2 + 1)`` m).

Speed notes: the A* open set is an *indexed* binary heap (a node sits in it at most once and its key
is decreased in place, so it never holds stale entries) whose keys ``(f, g)`` are stored inline in the
heap arrays: sifting compares contiguous memory instead of chasing node ids (2-3x faster than keys
looked up per node). Only the node-state array is zero-filled per search; every other array is written
before it is read.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def follow_targets(
    targets: np.ndarray, start: int, goal: int, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Nodes through one target level per sample, joined by neighbour moves ("climb early, descend late").

    ``targets[0]`` and ``targets[-1]`` are replaced by ``start`` and ``goal``. From ``(i, a)`` to
    ``(i + 1, b)``: if ``b > a`` climb at sample ``i`` to ``min(b - 1, hi[i])``, move diagonally up, climb
    the rest at ``i + 1``; if ``b < a`` descend at ``i`` only as far as the next sample's ceiling needs
    (``min(a, hi[i+1] + 1)``), move diagonally down, descend the rest at ``i + 1``; if ``b == a`` move
    horizontally. Every node is feasible when the targets are and consecutive intervals overlap or touch
    (``lo[i+1] <= hi[i] + 1`` and ``lo[i] <= hi[i+1] + 1``). A single sample gives a vertical segment.

    Returns ``(samples, levels, bad)``; ``bad`` is -1, or the first sample whose move is impossible.
    """
    n = targets.shape[0]
    t = targets.copy()
    t[0] = start
    t[n - 1] = goal if n > 1 else t[0]
    cap = 1
    if n == 1:
        cap += abs(goal - start)
    for i in range(n - 1):
        cap += max(abs(t[i + 1] - t[i]), 1)
    si = np.empty(cap, np.int64)
    lv = np.empty(cap, np.int64)
    si[0] = 0
    lv[0] = start
    m = 1
    if n == 1:
        d = 1 if goal > start else -1
        k = start
        while k != goal:
            k += d
            si[m] = 0
            lv[m] = k
            m += 1
        return si[:m], lv[:m], -1
    for i in range(n - 1):
        a = t[i]
        b = t[i + 1]
        j = i + 1
        if b > a:
            top = min(b - 1, hi[i])
            for k in range(a + 1, top + 1):
                si[m] = i
                lv[m] = k
                m += 1
            k1 = top + 1
            if k1 < lo[j] or k1 > hi[j]:
                return si[:m], lv[:m], i
            si[m] = j
            lv[m] = k1
            m += 1
            for k in range(k1 + 1, b + 1):
                si[m] = j
                lv[m] = k
                m += 1
        elif b < a:
            d = min(a, hi[j] + 1)
            if d < lo[i]:
                return si[:m], lv[:m], i
            for k in range(a - 1, d - 1, -1):
                si[m] = i
                lv[m] = k
                m += 1
            k1 = d - 1
            if k1 < lo[j] or k1 > hi[j]:
                return si[:m], lv[:m], i
            si[m] = j
            lv[m] = k1
            m += 1
            for k in range(k1 - 1, b - 1, -1):
                si[m] = j
                lv[m] = k
                m += 1
        else:
            if a < lo[j] or a > hi[j]:
                return si[:m], lv[:m], i
            si[m] = j
            lv[m] = a
            m += 1
    return si[:m], lv[:m], -1


@nb.njit(cache=True, nogil=True)
def best_levels(sinr: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per sample, the feasible level of highest SINR (the lowest one on ties; NaN never wins)."""
    n = sinr.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        best = -np.inf
        kb = lo[i]
        for k in range(lo[i], hi[i] + 1):
            v = sinr[i, k]
            if v > best:
                best = v
                kb = k
        out[i] = kb
    return out


@nb.njit(cache=True, inline="always")
def _before(fa: float, ga: float, fb: float, gb: float) -> bool:
    # heap order: lower f first; on equal f the deeper node (higher g, i.e. lower h) first
    return fa < fb or (fa == fb and ga > gb)


@nb.njit(cache=True, nogil=True)
def _sift_up(
    hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, pos: np.ndarray, p: int, fv: float, gv: float, v: int
) -> None:
    """Place node ``v`` with keys ``(fv, gv)`` at heap slot ``p`` or above."""
    while p > 0:
        q = (p - 1) >> 1
        if _before(fv, gv, hf[q], hg[q]):
            hf[p] = hf[q]
            hg[p] = hg[q]
            w = hn[q]
            hn[p] = w
            pos[w] = p
            p = q
        else:
            break
    hf[p] = fv
    hg[p] = gv
    hn[p] = v
    pos[v] = p


@nb.njit(cache=True, nogil=True)
def _sift_down_last(hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, pos: np.ndarray, size: int) -> None:
    """After removing the root: move the entry in slot ``size`` (the old last) down from the root."""
    fv = hf[size]
    gv = hg[size]
    v = hn[size]
    p = 0
    while True:
        c = 2 * p + 1
        if c >= size:
            break
        if c + 1 < size and _before(hf[c + 1], hg[c + 1], hf[c], hg[c]):
            c += 1
        if _before(hf[c], hg[c], fv, gv):
            hf[p] = hf[c]
            hg[p] = hg[c]
            w = hn[c]
            hn[p] = w
            pos[w] = p
            p = c
        else:
            break
    hf[p] = fv
    hg[p] = gv
    hn[p] = v
    pos[v] = p


@nb.njit(cache=True, nogil=True)
def caastar_search(
    sinr: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    step: float,
    start: int,
    goal: int,
    threshold: float,
    c_norm: float,
    allow_backward: bool,
) -> tuple[np.ndarray, np.ndarray, int]:
    """CAA* (see :mod:`covpath.planners.caastar`) from ``(0, start)`` to ``(n - 1, goal)``.

    Returns ``(samples, levels, expanded)``; empty arrays when the goal is unreachable. Nodes whose
    SINR is NaN are treated as infeasible. The open set is a binary heap holding its keys ``(f, g)``
    inline (contiguous compares) with a node -> slot index for decrease-key.
    """
    n, nz = sinr.shape
    total = n * nz
    state = np.zeros(total, np.uint8)  # 0 unseen, 1 open, 2 closed
    g = np.empty(total, np.float64)
    parent = np.empty(total, np.int32)
    pos = np.empty(total, np.int32)
    cap = 1024
    hf = np.empty(cap, np.float64)
    hg = np.empty(cap, np.float64)
    hn = np.empty(cap, np.int32)
    diag = math.sqrt(step * step + 1.0)
    inv = 1.0 / c_norm
    gi = n - 1
    goal_node = gi * nz + goal
    g[start] = 0.0
    parent[start] = -1
    state[start] = 1
    hf[0] = math.sqrt((gi * step) ** 2 + float(goal - start) ** 2)
    hg[0] = 0.0
    hn[0] = start
    pos[start] = 0
    size = 1
    expanded = 0
    di0 = -1 if allow_backward else 0
    found = False
    while size > 0:
        u = hn[0]
        gu = hg[0]
        size -= 1
        if size > 0:
            _sift_down_last(hf, hg, hn, pos, size)
        state[u] = 2
        if u == goal_node:
            found = True
            break
        expanded += 1
        ui = u // nz
        uk = u - ui * nz
        for di in range(di0, 2):
            vi = ui + di
            if vi < 0 or vi > gi:
                continue
            lov = lo[vi]
            hiv = hi[vi]
            hx = ((gi - vi) * step) ** 2
            for dk in range(-1, 2):
                if di == 0 and dk == 0:
                    continue
                vk = uk + dk
                if vk < lov or vk > hiv:
                    continue
                v = vi * nz + vk
                st = state[v]
                if st == 2:
                    continue
                sv = sinr[vi, vk]
                if sv != sv:
                    continue
                if di == 0:
                    d = 1.0
                elif dk == 0:
                    d = step
                else:
                    d = diag
                gv = gu + d + (threshold - sv) * inv
                if st == 0:
                    g[v] = gv
                    parent[v] = u
                    state[v] = 1
                    if size == cap:
                        cap *= 2
                        nf = np.empty(cap, np.float64)
                        nf[:size] = hf
                        hf = nf
                        ng = np.empty(cap, np.float64)
                        ng[:size] = hg
                        hg = ng
                        nn = np.empty(cap, np.int32)
                        nn[:size] = hn
                        hn = nn
                    _sift_up(hf, hg, hn, pos, size, gv + math.sqrt(hx + float(goal - vk) ** 2), gv, v)
                    size += 1
                elif gv < g[v]:
                    p = pos[v]
                    fv = hf[p] + (gv - g[v])
                    g[v] = gv
                    parent[v] = u
                    _sift_up(hf, hg, hn, pos, p, fv, gv, v)
    if not found:
        return np.empty(0, np.int64), np.empty(0, np.int64), expanded
    m = 0
    u = goal_node
    while u != -1:
        m += 1
        u = parent[u]
    si = np.empty(m, np.int64)
    lv = np.empty(m, np.int64)
    u = goal_node
    for p in range(m - 1, -1, -1):
        si[p] = u // nz
        lv[p] = u - (u // nz) * nz
        u = parent[u]
    return si, lv, expanded


@nb.njit(cache=True, nogil=True)
def outage_runs(sinr: np.ndarray, share: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Maximal runs of nodes with ``sinr <= threshold``: ``(first_last (m, 2) int64, length_m (m,))``.

    A run's length is the sum of its nodes' ``share`` (see :mod:`covpath.metrics`).
    """
    n = sinr.shape[0]
    idx = np.empty((n, 2), np.int64)
    ln = np.empty(n, np.float64)
    m = 0
    i = 0
    while i < n:
        if sinr[i] <= threshold:
            j = i
            acc = 0.0
            while j < n and sinr[j] <= threshold:
                acc += share[j]
                j += 1
            idx[m, 0] = i
            idx[m, 1] = j - 1
            ln[m] = acc
            m += 1
            i = j
        else:
            i += 1
    return idx[:m], ln[:m]


@nb.njit(cache=True, nogil=True)
def path_summary(
    sinr: np.ndarray,
    serving: np.ndarray,
    si: np.ndarray,
    lv: np.ndarray,
    step: float,
    threshold: float,
    hist: np.ndarray,
    hist_lo: float,
    hist_bin: float,
) -> tuple[float, int, float, int, np.ndarray]:
    """One pass over a path's nodes for the evaluation: the quantities of :mod:`covpath.metrics`.

    Returns ``(sum of SINR dB, outage nodes, length m, handovers, outage lengths m)`` and adds the
    nodes' SINR to ``hist`` (bins of ``hist_bin`` dB from ``hist_lo``; outside values in the end bins).
    """
    m = si.shape[0]
    nbins = hist.shape[0]
    runs = np.empty(m, np.float64)
    nr = 0
    total = 0.0
    n_out = 0
    length = 0.0
    hand = 0
    acc = 0.0
    in_run = False
    prev_seg = 0.0
    for j in range(m):
        s = float(sinr[si[j], lv[j]])
        total += s
        b = int(math.floor((s - hist_lo) / hist_bin))
        hist[min(max(b, 0), nbins - 1)] += 1
        seg = 0.0
        if j + 1 < m:
            dx = float(si[j + 1] - si[j]) * step
            dz = float(lv[j + 1] - lv[j])
            seg = math.sqrt(dx * dx + dz * dz)
            if serving[si[j + 1], lv[j + 1]] != serving[si[j], lv[j]]:
                hand += 1
        share = 0.5 * prev_seg + 0.5 * seg
        length += seg
        if s <= threshold:
            n_out += 1
            acc += share
            in_run = True
        elif in_run:
            runs[nr] = acc
            nr += 1
            acc = 0.0
            in_run = False
        prev_seg = seg
    if in_run:
        runs[nr] = acc
        nr += 1
    return total, n_out, length, hand, runs[:nr]


@nb.njit(cache=True, nogil=True)
def guard_surface(dsm: np.ndarray, rows: np.ndarray, cols: np.ndarray, guard: float) -> np.ndarray:
    """:func:`covpath.profile.guard_surface`, compiled: per point, the highest surface pixel whose centre is
    within ``guard`` of it (the same disc test on squared distances: the same values except for a pixel
    within ~1e-15 m of the disc's edge)."""
    n = rows.shape[0]
    nr, nc = dsm.shape
    g = int(math.ceil(guard))
    lim = (guard + 1e-9) ** 2
    out = np.empty(n, np.float32)
    for p in range(n):
        r = rows[p]
        c = cols[p]
        ri = int(np.rint(r))
        ci = int(np.rint(c))
        best = -np.inf
        for qr in range(max(ri - g, 0), min(ri + g, nr - 1) + 1):
            dr = qr - r
            for qc in range(max(ci - g, 0), min(ci + g, nc - 1) + 1):
                dc = qc - c
                if dr * dr + dc * dc <= lim:
                    v = dsm[qr, qc]
                    if v > best:
                        best = v
        out[p] = best
    return out


HALF_LUT = np.arange(65536, dtype=np.uint16).view(np.float16).astype(np.float32)
"""float32 value of every float16 bit pattern (numba has no float16 arithmetic)."""


@nb.njit(cache=True, inline="always")
def _penalty(s: float, threshold: float, shape: int) -> float:
    # 0 linear max(0, thr - s); 1 quadratic max(0, thr - s)^2; 2 step 1[s < thr]
    d = threshold - s
    if d <= 0.0:
        return 0.0
    if shape == 0:
        return d
    if shape == 1:
        return d * d
    return 1.0


_SQ2 = math.sqrt(2.0)
_SQ3 = math.sqrt(3.0)


@nb.njit(cache=True, inline="always")
def _heur(dx: float, dy: float, dz: float, octile: bool) -> float:
    if not octile:
        return math.sqrt(dx * dx + dy * dy + dz * dz)
    a = abs(dx)
    b = abs(dy)
    c = abs(dz)
    if a < b:
        a, b = b, a
    if b < c:
        b, c = c, b
    if a < b:
        a, b = b, a
    return _SQ3 * c + _SQ2 * (b - c) + (a - b)


@nb.njit(cache=True, nogil=True)
def caa3d_search(
    sinr_bits: np.ndarray,
    serving: np.ndarray,
    lut: np.ndarray,
    colmap: np.ndarray,
    box_r: np.ndarray,
    box_c: np.ndarray,
    vol_r: np.ndarray,
    vol_c: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    start_col: int,
    start_k: int,
    goal_col: int,
    goal_k: int,
    w: float,
    threshold: float,
    shape: int,
    h_cost: float,
    octile: bool,
    forward_only: bool,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """A* over the feasible voxels of a corridor (see :mod:`covpath.planners.caa3d`).

    Columns ``j`` (``nc``) sit at box cell ``(box_r[j], box_c[j])`` (``colmap[r, c] == j``; -1: not in the
    corridor), read the volume at ``(vol_r[j], vol_c[j])`` (``sinr_bits``: float16 bit patterns decoded
    by ``lut``, or float32 values when ``lut`` is None) and lie at ``(xs[j], ys[j])`` metres; level ``k``
    is feasible when ``lo[j] <= k <= hi[j]``
    and its SINR is not NaN. Moves go to the 26 neighbours (box cells and levels +-1); a move of length
    ``d`` into node ``v`` costs ``d * (1 + w * penalty(SINR_v)) + h_cost * [serving changes]`` (>= d), so
    the Euclidean heuristic is consistent and the first time the goal is closed its cost is minimal.
    ``octile``: the columns lie on the unit lattice (``xs``, ``ys`` integers), and the heuristic is the
    length of the shortest free 26-neighbour lattice path (a norm equal to each move's length, so still
    consistent, and much tighter: far fewer expansions). ``forward_only``: no move to a lower box column
    (``dc = -1``; on a profile, no backward move).

    Returns ``(columns, levels, expanded, cost)``; empty arrays when the goal is unreachable.
    """
    nc = lo.shape[0]
    nz = sinr_bits.shape[2]
    bh, bw = colmap.shape
    total = nc * nz
    state = np.zeros(total, np.uint8)  # 0 unseen, 1 open, 2 closed
    g = np.empty(total, np.float64)
    parent = np.empty(total, np.int32)
    pos = np.empty(total, np.int32)
    cap = 4096
    hf = np.empty(cap, np.float64)
    hg = np.empty(cap, np.float64)
    hn = np.empty(cap, np.int32)
    gx = xs[goal_col]
    gy = ys[goal_col]
    gz = float(goal_k)
    start = start_col * nz + start_k
    goal_node = goal_col * nz + goal_k
    g[start] = 0.0
    parent[start] = -1
    state[start] = 1
    hf[0] = _heur(xs[start_col] - gx, ys[start_col] - gy, start_k - gz, octile)
    hg[0] = 0.0
    hn[0] = start
    pos[start] = 0
    size = 1
    expanded = 0
    found = False
    while size > 0:
        u = hn[0]
        gu = hg[0]
        size -= 1
        if size > 0:
            _sift_down_last(hf, hg, hn, pos, size)
        state[u] = 2
        if u == goal_node:
            found = True
            break
        expanded += 1
        uj = u // nz
        uk = u - uj * nz
        ur = box_r[uj]
        uc = box_c[uj]
        su = serving[vol_r[uj], vol_c[uj], uk]
        for dr in range(-1, 2):
            r = ur + dr
            if r < 0 or r >= bh:
                continue
            for dc in range(0 if forward_only else -1, 2):
                c = uc + dc
                if c < 0 or c >= bw:
                    continue
                vj = colmap[r, c]
                if vj < 0:
                    continue
                dx = xs[vj] - xs[uj]
                dy = ys[vj] - ys[uj]
                dh2 = dx * dx + dy * dy
                hdx = xs[vj] - gx
                hdy = ys[vj] - gy
                lov = lo[vj]
                hiv = hi[vj]
                vr = vol_r[vj]
                vc = vol_c[vj]
                for dk in range(-1, 2):
                    if vj == uj and dk == 0:
                        continue
                    vk = uk + dk
                    if vk < lov or vk > hiv:
                        continue
                    v = vj * nz + vk
                    st = state[v]
                    if st == 2:
                        continue
                    if lut is None:  # noqa: SIM108 - numba prunes the untyped branch
                        sv = float(sinr_bits[vr, vc, vk])
                    else:
                        sv = float(lut[sinr_bits[vr, vc, vk]])
                    if sv != sv:
                        continue
                    d = math.sqrt(dh2 + float(dk * dk))
                    gv = gu + d * (1.0 + w * _penalty(sv, threshold, shape))
                    if h_cost != 0.0 and serving[vr, vc, vk] != su:
                        gv += h_cost
                    if st == 0:
                        g[v] = gv
                        parent[v] = u
                        state[v] = 1
                        if size == cap:
                            cap *= 2
                            nf = np.empty(cap, np.float64)
                            nf[:size] = hf[:size]
                            hf = nf
                            ng = np.empty(cap, np.float64)
                            ng[:size] = hg[:size]
                            hg = ng
                            nn = np.empty(cap, np.int32)
                            nn[:size] = hn[:size]
                            hn = nn
                        _sift_up(hf, hg, hn, pos, size, gv + _heur(hdx, hdy, vk - gz, octile), gv, v)
                        size += 1
                    elif gv < g[v]:
                        p = pos[v]
                        fv = hf[p] + (gv - g[v])
                        g[v] = gv
                        parent[v] = u
                        _sift_up(hf, hg, hn, pos, p, fv, gv, v)
    if not found:
        return np.empty(0, np.int64), np.empty(0, np.int64), expanded, math.inf
    m = 0
    u = goal_node
    while u != -1:
        m += 1
        u = parent[u]
    cj = np.empty(m, np.int64)
    lv = np.empty(m, np.int64)
    u = goal_node
    for p in range(m - 1, -1, -1):
        cj[p] = u // nz
        lv[p] = u - (u // nz) * nz
        u = parent[u]
    return cj, lv, expanded, g[goal_node]
