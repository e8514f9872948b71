"""Numba kernels of the planners. Private: use :mod:`covpath.planners`, whose modules state the rules.

Nodes of a profile are ``(i, k)``: sample ``i`` along start -> goal, level ``k`` (1 m apart). A node is
feasible when ``lo[i] <= k <= hi[i]`` (the per-sample feasible interval, docs/design.md 2.7). Moves go to
the 8 neighbours: vertical (1 m), horizontal (``step`` m) and diagonal (``sqrt(step^2 + 1)`` m).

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


@nb.njit(cache=True, inline="always")
def _put(hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, pos: np.ndarray, p: int, fv: float, gv: float,
         v: int) -> None:
    # heap slot p holds node v with keys (fv, gv)
    hf[p] = fv
    hg[p] = gv
    hn[p] = v
    pos[v] = p


@nb.njit(cache=True, nogil=True)
def _sift_up(
    hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, pos: np.ndarray, p: int, fv: float, gv: float, v: int
) -> None:
    """Place node ``v`` with keys ``(fv, gv)`` at heap slot ``p`` or above."""
    while p > 0:
        q = (p - 1) >> 1
        if _before(fv, gv, hf[q], hg[q]):
            _put(hf, hg, hn, pos, p, hf[q], hg[q], hn[q])
            p = q
        else:
            break
    _put(hf, hg, hn, pos, p, fv, gv, v)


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
            _put(hf, hg, hn, pos, p, hf[c], hg[c], hn[c])
            p = c
        else:
            break
    _put(hf, hg, hn, pos, p, fv, gv, v)


@nb.njit(cache=True, nogil=True)
def _grow3(a: np.ndarray, b: np.ndarray, c: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three arrays at twice their size, their first ``n`` entries kept."""
    na = np.empty(2 * a.shape[0], a.dtype)
    nb_ = np.empty(2 * b.shape[0], b.dtype)
    nc = np.empty(2 * c.shape[0], c.dtype)
    na[:n] = a[:n]
    nb_[:n] = b[:n]
    nc[:n] = c[:n]
    return na, nb_, nc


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
                        hf, hg, hn = _grow3(hf, hg, hn, size)
                        cap = hf.shape[0]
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


@nb.njit(cache=True)
def corridor_cells(
    lo: np.ndarray, hi: np.ndarray, row0: int, col0: int, rlo: int, rhi: int, clo: int, chi: int, c0: float,
    r0: float, c1: float, r1: float, hw: float, rs: int, cs: int, rg: int, cg: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells of the box ``[rlo, rhi] x [clo, chi]`` (grid rows/cols) within ``hw`` of the segment
    ``(c0, r0) -> (c1, r1)`` whose area pixel (``lo``, ``hi`` from ``(row0, col0)``) has a feasible level,
    plus the pixels ``(rs, cs)`` and ``(rg, cg)``, row-major: box row, box col and the position of the
    cell's projection along the segment (0..1)."""
    dc = c1 - c0
    dr = r1 - r0
    ll = dc * dc + dr * dr
    out_r = np.empty(0, np.int64)
    out_c = np.empty(0, np.int64)
    out_t = np.empty(0, np.float64)
    for rep in range(2):  # count, then fill
        n = 0
        for r in range(rlo, rhi + 1):
            for c in range(clo, chi + 1):
                pc = c - c0
                pr = r - r0
                t = min(max((pc * dc + pr * dr) / ll, 0.0), 1.0) if ll > 0.0 else 0.0
                ex = pc - t * dc
                ey = pr - t * dr
                end = (r == rs and c == cs) or (r == rg and c == cg)
                out = ex * ex + ey * ey > hw * hw or lo[r - row0, c - col0] > hi[r - row0, c - col0]
                if out and not end:
                    continue
                if rep == 1:
                    out_r[n] = r - rlo
                    out_c[n] = c - clo
                    out_t[n] = t
                n += 1
        if rep == 0:
            out_r = np.empty(n, np.int64)
            out_c = np.empty(n, np.int64)
            out_t = np.empty(n, np.float64)
    return out_r, out_c, out_t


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
_UNIT = np.array([0.0, 1.0, _SQ2, _SQ3])  # length of a unit lattice step along 0..3 axes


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


_QUANT = float(2**30)


@nb.njit(cache=True, inline="always")
def _fkey(f: float) -> float:
    # f rounded to 2^-30 m: paths of equal cost reach a node by different sums of sqrt(2)s and sqrt(3)s
    # whose f differ by rounding noise only; rounded, they tie and the deeper node goes first (_before)
    return math.floor(f * _QUANT + 0.5) / _QUANT


@nb.njit(cache=True)
def cost_factors(values: np.ndarray, w: float, threshold: float, shape: int) -> np.ndarray:
    """``1 + w * penalty(s)`` of each value ``s`` (float32), -1 where ``s`` is NaN."""
    out = np.empty(values.shape[0], np.float32)
    for i in range(values.shape[0]):
        s = float(values[i])
        out[i] = -1.0 if s != s else 1.0 + w * _penalty(s, threshold, shape)
    return out


@nb.njit(cache=True, inline="always")
def _factor(sinr: np.ndarray, factors: np.ndarray, at: int, w: float, threshold: float, shape: int) -> float:
    # the cost per metre of voxel ``at`` of the flattened volume, < 0 when its SINR is NaN; ``factors``:
    # per float16 bit pattern, or None (float32 values)
    if factors is None:
        s = float(sinr[at])
        return -1.0 if s != s else 1.0 + w * _penalty(s, threshold, shape)
    return float(factors[sinr[at]])


@nb.njit(cache=True, inline="always")
def _line_off(d: int, i: int, n: int) -> int:
    # offset after i of n unit steps along a digital line of displacement d (|d| <= n), rounded half up
    return (2 * d * i + n) // (2 * n)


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
    m: int,
    stamp: np.ndarray,
    g: np.ndarray,
    parent: np.ndarray,
    pos: np.ndarray,
    gen: int,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """A* over a lattice of the feasible voxels of a corridor (see :mod:`covpath.planners.caa3d`).

    Columns ``j`` sit at box cell ``(box_r[j], box_c[j])`` (``colmap[r, c] == j``; -1: not in the
    corridor), read the volume at ``(vol_r[j], vol_c[j])`` (``sinr_bits``: float16 bit patterns whose
    cost factors ``lut`` holds (:func:`cost_factors`), or float32 values when ``lut`` is None) and lie
    at ``(xs[j], ys[j])`` metres; voxel ``(j, k)`` is feasible when ``lo[j] <= k <= hi[j]`` and its SINR
    is not NaN.

    Search nodes are the voxels ``m`` apart on each axis from the start (``m = 1``: every voxel). A move
    goes to one of the 26 lattice neighbours through the ``m - 1`` voxels between (each feasible); the
    goal, when it is off the lattice, is reached from any node at most ``m`` voxels away on each axis
    along the digital line between them. A move costs the sum over its unit steps ``a -> b`` (``d`` m) of
    ``d * (1 + w * penalty(SINR_b)) + h_cost * [serving(b) != serving(a)]`` (>= its length), so the
    heuristic is consistent and the first time the goal is closed its cost is minimal over the lattice's
    paths. ``octile``: the columns lie on the unit lattice and the heuristic is the length of the shortest
    free 26-neighbour path (a norm equal to each unit step's length); else the Euclidean distance.
    ``forward_only``: no move to a lower box column (on a profile, no backward move).

    ``stamp``, ``g``, ``parent``, ``pos`` are a workspace of at least ``nodes + 1`` entries reused across
    searches: a node is open in this search when ``stamp == 2 * gen``, closed at ``2 * gen + 1`` (older
    stamps are lower), so nothing is cleared per search.

    Returns ``(columns, levels, expanded, cost)`` of the unit-step path; empty arrays when the goal is
    unreachable.
    """
    nz = sinr_bits.shape[2]
    bh, bw = colmap.shape
    r_off = box_r[start_col] % m
    c_off = box_c[start_col] % m
    k_off = start_k % m
    bhc = (bh - r_off + m - 1) // m
    bwc = (bw - c_off + m - 1) // m
    nzc = (nz - k_off + m - 1) // m
    ccolmap = np.full((bhc, bwc), -1, np.int32)
    ncc = 0
    for rc in range(bhc):
        for cc in range(bwc):
            if colmap[r_off + m * rc, c_off + m * cc] >= 0:
                ccolmap[rc, cc] = ncc
                ncc += 1
    crow = np.empty(ncc, np.int64)
    ccol = np.empty(ncc, np.int64)
    for rc in range(bhc):
        for cc in range(bwc):
            q = ccolmap[rc, cc]
            if q >= 0:
                crow[q] = rc
                ccol[q] = cc
    # per column: its voxels' offset in the flattened volume and its feasible levels, side by side
    nc = lo.shape[0]
    info = np.empty(3 * nc, np.int64)
    for j in range(nc):
        info[3 * j] = (vol_r[j] * sinr_bits.shape[1] + vol_c[j]) * nz
        info[3 * j + 1] = lo[j]
        info[3 * j + 2] = hi[j]
    flat = sinr_bits.reshape(-1)
    sflat = serving.reshape(-1)
    open_ = 2 * gen
    closed = open_ + 1
    goal_r = box_r[goal_col]
    goal_c = box_c[goal_col]
    on_lattice = (goal_r - r_off) % m == 0 and (goal_c - c_off) % m == 0 and (goal_k - k_off) % m == 0
    if on_lattice:
        goal_node = ccolmap[(goal_r - r_off) // m, (goal_c - c_off) // m] * nzc + (goal_k - k_off) // m
    else:
        goal_node = ncc * nzc
    start = ccolmap[(box_r[start_col] - r_off) // m, (box_c[start_col] - c_off) // m] * nzc \
        + (start_k - k_off) // m
    cap = 4096
    hf = np.empty(cap, np.float64)
    hg = np.empty(cap, np.float64)
    hn = np.empty(cap, np.int32)
    gx = xs[goal_col]
    gy = ys[goal_col]
    gz = float(goal_k)
    g[start] = 0.0
    parent[start] = -1
    stamp[start] = open_
    hf[0] = _fkey(_heur(xs[start_col] - gx, ys[start_col] - gy, start_k - gz, octile))
    hg[0] = 0.0
    hn[0] = start
    pos[start] = 0
    size = 1
    expanded = 0
    found = start == goal_node
    while size > 0 and not found:
        u = hn[0]
        gu = hg[0]
        size -= 1
        if size > 0:
            _sift_down_last(hf, hg, hn, pos, size)
        stamp[u] = closed
        if u == goal_node:
            found = True
            break
        expanded += 1
        uq = u // nzc
        ukc = u - uq * nzc
        urc = crow[uq]
        ucc = ccol[uq]
        ufr = r_off + m * urc
        ufc = c_off + m * ucc
        uk = k_off + m * ukc
        uj = colmap[ufr, ufc]
        su = sflat[info[3 * uj] + uk]
        for step in range(27):
            if step < 26:  # the lattice neighbours
                t = step if step < 13 else step + 1
                dr = t // 9 - 1
                dc = (t // 3) % 3 - 1
                dk = t % 3 - 1
                if forward_only and dc < 0:
                    continue
                vrc = urc + dr
                vcc = ucc + dc
                vkc = ukc + dk
                if vrc < 0 or vrc >= bhc or vcc < 0 or vcc >= bwc or vkc < 0 or vkc >= nzc:
                    continue
                vq = ccolmap[vrc, vcc]
                if vq < 0:
                    continue
                v = vq * nzc + vkc
                n = m
                er, ec, ek = m * dr, m * dc, m * dk
            elif not on_lattice:  # the goal, when in reach
                er, ec, ek = goal_r - ufr, goal_c - ufc, goal_k - uk
                n = max(abs(er), abs(ec), abs(ek))
                if n > m:
                    continue
                v = goal_node
            else:
                continue
            st = stamp[v]
            if st == closed:
                continue
            # a move costs at least its length: skip the walk when that cannot improve an open node
            if st == open_ and octile and gu + _heur(float(er), float(ec), float(ek), True) >= g[v]:
                continue
            cost = 0.0
            pj = uj
            pk = uk
            pr = ufr
            pc = ufc
            ps = su
            ok = True
            for i in range(1, n + 1):
                fr = ufr + _line_off(er, i, n)
                fc = ufc + _line_off(ec, i, n)
                fk = uk + _line_off(ek, i, n)
                fj = colmap[fr, fc]
                if fj < 0 or fk < info[3 * fj + 1] or fk > info[3 * fj + 2]:
                    ok = False
                    break
                at = info[3 * fj] + fk
                fac = _factor(flat, lut, at, w, threshold, shape)
                if fac < 0.0:
                    ok = False
                    break
                if octile:  # unit lattice: the step's length from its axes
                    cost += _UNIT[abs(fr - pr) + abs(fc - pc) + abs(fk - pk)] * fac
                else:
                    dx = xs[fj] - xs[pj]
                    dy = ys[fj] - ys[pj]
                    ddk = float(fk - pk)
                    cost += math.sqrt(dx * dx + dy * dy + ddk * ddk) * fac
                if h_cost != 0.0:
                    sb = sflat[at]
                    if sb != ps:
                        cost += h_cost
                    ps = sb
                pj = fj
                pk = fk
                pr = fr
                pc = fc
            if not ok:
                continue
            gv = gu + cost
            if st != open_:
                g[v] = gv
                parent[v] = u
                stamp[v] = open_
                if size == cap:
                    hf, hg, hn = _grow3(hf, hg, hn, size)
                    cap = hf.shape[0]
                fv = _fkey(gv + _heur(xs[pj] - gx, ys[pj] - gy, pk - gz, octile))
                _sift_up(hf, hg, hn, pos, size, fv, gv, v)
                size += 1
            elif gv < g[v]:
                g[v] = gv
                parent[v] = u
                fv = _fkey(gv + _heur(xs[pj] - gx, ys[pj] - gy, pk - gz, octile))
                _sift_up(hf, hg, hn, pos, pos[v], fv, gv, v)
    if not found:
        return np.empty(0, np.int64), np.empty(0, np.int64), expanded, math.inf
    # the lattice path, start first, then each move unrolled into its unit steps
    nl = 0
    u = goal_node
    while u != -1:
        nl += 1
        u = parent[u]
    lat = np.empty(nl, np.int64)
    u = goal_node
    for p in range(nl - 1, -1, -1):
        lat[p] = u
        u = parent[u]
    fr_ = np.empty(nl, np.int64)
    fc_ = np.empty(nl, np.int64)
    fk_ = np.empty(nl, np.int64)
    total = 1
    for p in range(nl):
        u = lat[p]
        if u == ncc * nzc:
            fr_[p], fc_[p], fk_[p] = goal_r, goal_c, goal_k
        else:
            uq = u // nzc
            fr_[p] = r_off + m * crow[uq]
            fc_[p] = c_off + m * ccol[uq]
            fk_[p] = k_off + m * (u - uq * nzc)
        if p > 0:
            total += max(abs(fr_[p] - fr_[p - 1]), abs(fc_[p] - fc_[p - 1]), abs(fk_[p] - fk_[p - 1]))
    cj = np.empty(total, np.int64)
    lv = np.empty(total, np.int64)
    cj[0] = start_col
    lv[0] = start_k
    q = 1
    for p in range(1, nl):
        er = fr_[p] - fr_[p - 1]
        ec = fc_[p] - fc_[p - 1]
        ek = fk_[p] - fk_[p - 1]
        n = max(abs(er), abs(ec), abs(ek))
        for i in range(1, n + 1):
            cj[q] = colmap[fr_[p - 1] + _line_off(er, i, n), fc_[p - 1] + _line_off(ec, i, n)]
            lv[q] = fk_[p - 1] + _line_off(ek, i, n)
            q += 1
    return cj, lv, expanded, g[goal_node]
