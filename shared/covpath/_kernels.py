"""Numba kernels. Private: use :mod:`covpath.los` and :mod:`covpath.volume`, which state the models.

SINR kernel (:func:`sinr_tile`): how it is fast, and what it approximates
-----------------------------------------------------------------------------
Layout. A tile is processed row by row (``prange`` over rows, one row per task). For one row, one
height level ``z_k`` and one site, every inner loop runs over the row's columns (the tile width, 128 by
default): the quantities that vary along it (horizontal distance, horizon height, ground) are
contiguous, the per-(site, level) ones are scalars, and the output ``(band, level, row, :)`` is a
contiguous store, already in the layout :func:`covpath.volume.compute_tile` returns (no transpose).
Accumulators (best power, sum of the others, serving cell) are float32/int32 rows of one level; the
loops over a level's columns are short, branch-free, 8-wide AVX2/AVX-512VL code (checked in the
disassembly). What kept the previous kernel at ~40 ns per site-voxel was its structure, not its maths:
array views created inside the hot loops (NRT reference-count atomics), per-column scratch set-up,
short loops over ~100 heights with scalar remainders, float64/float32 mixing and int64 promotion in
the bit tricks.

Maths, all float32 and branch-free:
- Powers are handled as ``q = log2(P / mW)``; path loss is linear in ``L2 = log2(d3D^2)``, so e.g. the
  UMa-AV LoS power is ``q = c - 1.1 L2`` and the received power ``2^q``.
- ``log2`` (:func:`_log2f`): exponent bits plus an atanh series on ``[sqrt(1/2), sqrt(2))``, absolute
  error < 2e-6; ``2^q`` (:func:`_exp2f`): a degree-4 minimax polynomial on the fraction, the integer
  part written into the float's exponent bits, relative error < 3e-6. ``atan2`` (sector3 angles,
  :func:`_atan2_deg`): octant reduction and a degree-15 odd polynomial, error < 1e-5 deg.
- The sum of the non-serving powers is accumulated directly (``other += min(p, best)``,
  ``best = max(p, best)``) from positive terms, so float32 loses nothing to ``total - best``.
- Bands share work: a band whose received power from every cell is one constant multiple ``c`` of an
  earlier band's (same model and exponents, tx powers differing by one constant, the same cells on) is
  not computed: ``SINR_b = best / (other + N_b / c)`` from the earlier band's sums. Both default
  ``uma`` bands are such a pair (path loss differs by ``20 log10(fc)``), except in the TR 38.901
  breakpoint region: at levels where some voxel of the row may be beyond the breakpoint distance of the
  lowest uma carrier (a conservative bound from the row's largest distance and highest ground), each
  band is computed on its own, with the breakpoint formula. (Up to model version 2 a map whose uma
  bands shared nothing, e.g. ``nr3500`` alone, skipped the breakpoint there: found by the far-field
  accuracy test, fixed in version 3.)
- sector3: the gain is separable, ``10^(A/10) = max(10^(A_H/10) 10^(A_V/10), 10^(-A_m/10))``
  (``G_max`` folded into the band's constant): ``10^(A_H/10)`` is computed once per row and cell,
  ``10^(A_V/10)`` once per site, level and tilt; the cells of a site are reduced to their largest gain,
  the sum of the others and the index of the largest, so each site costs one ``2^q`` per voxel and band
  however many sectors it has.
- the fast-math flags :data:`_FAST` (no NaN/inf, no signed zeros; no reassociation or contraction, so
  a build's bits do not depend on how numba compiled or cached the kernel) and ``error_model='numpy'``
  (no zero-division checks in vector loops).

Measured error against :func:`covpath.volume.sinr_reference` (float64), every column and level of
whole 128 x 128 tiles of the demo city: max |dSINR| 4e-5 dB (omni) and 7e-5 dB (sector3), the bar being
0.05 dB; NaN exactly inside the surface; serving cell identical except at near-ties of two cells
(agreement >= 0.99999). Speed (bench/RESULTS.md, "Map build", the 2-core machine): the full demo
(1e6 columns x 125 levels, 19 sites, 3 bands, every tile through :func:`covpath.volume.compute_tile`,
per-tile horizons, the far field and the writes included) builds in about 7-8 s with ``omni``; the
machine's speed moves by up to ~2x within hours, so compare only interleaved runs. Hot loops index with
unsigned ints where numba cannot prove an index non-negative: it wraps negative indices around, a compare
and a select per access (docs/scale.md).

Horizon maps (:func:`horizon_maps`)
-----------------------------------
:func:`horizon_raymarch` is the reference of docs/design.md 2.2: 1 m samples along the exact ray to every
target cell, the nearest cell's DSM height, the target's own cell excluded. :func:`horizon_maps`
shares the marching between targets with a binary tree of rays per site (:func:`_horizon_one`): every
tree ray stays within ~``HORIZON_EPS`` m sideways of the exact rays it stands for, so its samples mostly
land in the same cells. Measured agreement with the reference on (site, above-surface voxel) LoS states:
99.94-99.98 % on ``demo_city(260..500, 3..8 sites, seeds 1-13)``, 99.976 % for 3 sites of the full demo
over its 1000 x 1000 area (bar 99.5 %; the previous ring recurrence, XDraw-style interpolation between
the two cells of the previous ring, gave 99.15-99.76 %). Cost (bench/RESULTS.md): about 0.07 s per site
over the full 1500 x 1500 demo (19 sites: ~1.3 s wall, ~2.6 s CPU on 2 threads); sites are shared
round-robin among the threads, each reusing its scratch.
"""

from __future__ import annotations

import math
import platform

import llvmlite.binding as llb
import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import config, types
from numba.extending import intrinsic

MODEL_UMA = 0
"""Kernel id of the ``uma`` path-loss model (:data:`covpath.propagation.MODELS`)."""
MODEL_CLOSE_IN = 1
"""Kernel id of the log-distance family: the ``close_in`` and ``log_distance`` path-loss models (their
intercepts are data: ``band_par[:, 4:6]``)."""

_C_LIGHT = 299_792_458.0
_KAPPA = math.log2(10.0) / 10.0  # dBm -> log2(mW)
_FAST = {"nnan", "ninf", "nsz"}
"""The fast-math flags of the SINR kernels: no NaN or infinity reaches them, and the sign of a zero does not
matter. Not ``reassoc``, ``contract``, ``arcp`` or ``afn``: those let LLVM compile the same source
differently depending on how it was compiled, so up to model version 3 a freshly compiled kernel and the
one numba loaded from its cache gave different float32 bits (16 % of the voxels, <= 4e-6 dB; a float16
ulp in a few voxels of a map), and a content-addressed map depended on the JIT cache. Tried on every tile
of a 1.1 km city (3 bands, omni and sector3, fresh against cache-loaded): all flags but ``contract``,
and ``arcp`` alone, still differ; these three give the same bits (tests/core/test_volume.py). Cost,
interleaved runs of 2 demo tiles x 3 bands on the 2-core machine: omni 6.05-6.38 s before, 6.05-7.01 s
after; sector3 7.86-9.83 s before, 8.15-10.56 s after (at most ~10 %, inside its run-to-run noise)."""

_FM = {"cache": True, "fastmath": _FAST, "error_model": "numpy"}
f32 = np.float32


# --------------------------------------------------------------------------------------------------
# horizon maps
# --------------------------------------------------------------------------------------------------
HORIZON_EPS = 0.3
"""Sideways spacing (m) of the horizon ray tree at the far end of each level (see :func:`_horizon_one`)."""
_HZ_D0 = 8  # level 0 of the ray tree covers the samples 1 .. 8 m from the site
_NO_HORIZON = -1e30  # horizon height where no sample lies between site and target: LoS at any height


@nb.njit(cache=True)
def _box_exit(sc, sr, ux, uy, x0, x1, y0, y1):
    """Distance at which the ray from (sc, sr) along (ux, uy) leaves the box, -1 when it misses it."""
    tn = -1e300
    tf = 1e300
    if ux != 0.0:
        a = (x0 - sc) / ux
        b = (x1 - sc) / ux
        tn = max(tn, min(a, b))
        tf = min(tf, max(a, b))
    elif sc < x0 or sc > x1:
        return -1.0
    if uy != 0.0:
        a = (y0 - sr) / uy
        b = (y1 - sr) / uy
        tn = max(tn, min(a, b))
        tf = min(tf, max(a, b))
    elif sr < y0 or sr > y1:
        return -1.0
    if tf < max(tn, 0.0):
        return -1.0
    return tf


@nb.njit(cache=True, fastmath=_FAST)
def _atan2_rad(y, x):
    """atan2(y, x) in radians, float64, abs error < 2e-7 (octant reduction, odd polynomial)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(max(ax, ay), 1e-300)
    t = min(ax, ay) / mx
    t2 = t * t
    c = 0.02186327036224847 + t2 * -0.004054622012211587
    c = -0.055912997804575704 + t2 * c
    c = 0.09642268749220478 + t2 * c
    c = -0.1390867004965161 + t2 * c
    c = 0.19946577630735438 + t2 * c
    c = -0.3332986242210253 + t2 * c
    c = 0.999999336307506 + t2 * c
    a = t * c
    a = math.pi / 2 - a if ay > ax else a
    a = math.pi - a if x < 0.0 else a
    return -a if y < 0.0 else a


@nb.njit(cache=True)
def _sector_far(sc, sr, th, half, x0, x1, y0, y1, cang, cdist):
    """Largest distance from the site to a box point within the angular sector th +- half (-1: none).

    ``cang``, ``cdist``: angles (0 .. 2 pi) and distances of the box corners from the site."""
    far = max(_box_exit(sc, sr, math.cos(th - half), math.sin(th - half), x0, x1, y0, y1),
              _box_exit(sc, sr, math.cos(th + half), math.sin(th + half), x0, x1, y0, y1))
    for q in range(4):
        dth = cang[q] - th
        if dth > math.pi:
            dth -= 2.0 * math.pi
        elif dth < -math.pi:
            dth += 2.0 * math.pi
        if abs(dth) <= half:
            far = max(far, cdist[q])
    return far


@nb.njit(cache=True)
def _exact_slope(dsm, sc, sr, zs, c, r, d, i0, i1):
    """Max slope over the reference's samples i0..i1 (1 m apart) on the ray to cell (r, c)."""
    rows, cols = dsm.shape
    best = _NO_HORIZON
    for i in range(i0, i1 + 1):
        u = i / d
        qc = int(round(sc + u * (c - sc)))
        qr = int(round(sr + u * (r - sr)))
        if qc >= 0 and qr >= 0 and qc < cols and qr < rows:
            best = max(best, (dsm[qr, qc] - zs) / i)
    return best


@nb.njit(cache=True)
def _last_outside(sc, sr, c, r, d):
    """Index of the last 1 m sample on the ray to cell (r, c) that is not in that cell (0: none)."""
    for i in range(int(d), 0, -1):
        u = i / d
        if u >= 1.0:
            continue
        if int(round(sc + u * (c - sc))) != c or int(round(sr + u * (r - sr))) != r:
            return i
    return 0


@nb.njit(cache=True)
def _ray_loc(k, klo, width, n):
    """Local index of ray ``k`` (of ``n``) in a level's window ``klo .. klo + width`` (-1: outside)."""
    m = k - klo
    m = m + n if m < 0 else m
    return m if m < width else -1


@nb.njit(cache=True, error_model="numpy")
def _horizon_one(
    dsm: np.ndarray, sc: float, sr: float, zs: float, r0: int, r1: int, c0: int, c1: int, eps: float,
    out: np.ndarray, tg: np.ndarray, ti: np.ndarray, td: np.ndarray, order: np.ndarray,
) -> int:
    """Horizon heights of one site (grid col ``sc``, row ``sr``, antenna altitude ``zs``) into ``out``.

    The reference (:func:`horizon_raymarch`) samples the DSM every 1 m along the exact ray to each target
    cell. Here targets share rays: a binary tree of rays from the site, level ``l`` holding
    ``n0 2^l`` rays at equal angles that cover the samples ``8 * 2^(l-1) < i <= 8 * 2^l`` (level 0:
    ``1..8``), each ray starting from the running max slope of its parent. At every distance a tree ray
    lies within about ``eps`` m (sideways) of the exact ray of any target in its angular bin, so its 1 m
    samples mostly fall in the same cells as the reference's. A target reads the running max of its
    nearest ray at the level of its last sample outside its own cell, which is computed exactly (the
    reference's samples ``i < D - 0.5 D / max(|dx|, |dy|)``); rays are marched only as far as some
    target in their angular sector (the area's box) needs. The tree's rays are fixed by the site alone,
    so a target's value does not depend on the box it is computed in (a tile gives the same bits as the
    whole area). Only the rays in the box's angular window (plus two on each side) are visited, so a
    box far from the site costs its wedge (about ``2.3 w D`` samples for a box ``w`` wide at distance
    ``D``), not the whole tree. ``tg``, ``ti``, ``td``, ``order``: scratch of at least the box's size
    (int64, int32, float32, int32), reused from site to site. Returns the number of targets that fell
    back to exact marching (none by construction; a guard).
    """
    rows, cols = dsm.shape
    d0 = _HZ_D0
    if eps <= 0.0:
        eps = HORIZON_EPS
    x0, x1, y0, y1 = c0 - 1.5, c1 - 1 + 1.5, r0 - 1.5, r1 - 1 + 1.5
    rmax = 0.0
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        rmax = max(rmax, math.hypot(cx - sc, cy - sr))
    nlev = 1
    while d0 * 2 ** (nlev - 1) < rmax + 2.0:
        nlev += 1
    n0 = 4 * int(math.ceil(2.0 * math.pi * d0 / eps / 4.0))
    cang = np.empty(4)
    cdist = np.empty(4)
    for q, (cx, cy) in enumerate(((x0, y0), (x0, y1), (x1, y0), (x1, y1))):
        a = math.atan2(cy - sr, cx - sc)
        cang[q] = a + 2.0 * math.pi if a < 0.0 else a
        cdist[q] = math.hypot(cx - sc, cy - sr)
    # the box's angular window seen from the site (the whole circle when the site is in or next to it)
    full = x0 - 2.0 <= sc <= x1 + 2.0 and y0 - 2.0 <= sr <= y1 + 2.0
    ac = math.atan2(0.5 * (y0 + y1) - sr, 0.5 * (x0 + x1) - sc)
    alo = 0.0
    ahi = 0.0
    for q in range(4):
        dth = cang[q] - ac
        dth -= 2.0 * math.pi * math.floor((dth + math.pi) / (2.0 * math.pi))
        alo = min(alo, dth)
        ahi = max(ahi, dth)
    # rays: level l has n0 2^l rays at angles 2 pi k / n_l and covers samples lo_l < i <= hi_l; only the
    # window klo_l .. klo_l + width_l - 1 (mod n_l) is stored, at base_l + local index
    nray = np.empty(nlev, np.int64)
    lo = np.empty(nlev, np.int64)
    hi = np.empty(nlev, np.int64)
    klo = np.empty(nlev, np.int64)
    wid = np.empty(nlev, np.int64)
    base = np.empty(nlev + 1, np.int64)
    base[0] = 0
    for lv in range(nlev):
        n = n0 * 2**lv
        nray[lv] = n
        lo[lv] = 0 if lv == 0 else d0 * 2 ** (lv - 1)
        hi[lv] = d0 * 2**lv
        tw = n / (2.0 * math.pi)
        a0 = int(math.floor((ac + alo) * tw)) - 3
        a1 = int(math.ceil((ac + ahi) * tw)) + 4
        if full or a1 - a0 >= n:
            klo[lv] = 0
            wid[lv] = n
        else:
            klo[lv] = a0 % n
            wid[lv] = a1 - a0
        base[lv + 1] = base[lv] + wid[lv]
    nloc = base[nlev]
    need = np.zeros(nloc, np.int64)  # last sample index each ray must reach
    for lv in range(nlev - 1, -1, -1):
        n = nray[lv]
        half = 0.51 * 2.0 * math.pi / n
        for m in range(wid[lv]):
            k = (klo[lv] + m) % n
            nd = 0
            if lv + 1 < nlev:
                for kc in (2 * k, 2 * k + 1):
                    lc = _ray_loc(kc, klo[lv + 1], wid[lv + 1], nray[lv + 1])
                    if lc >= 0 and need[base[lv + 1] + lc] > 0:
                        nd = hi[lv]
            if nd == 0:  # a ray with a child marched to its level's end; else as far as the box needs
                far = _sector_far(sc, sr, 2.0 * math.pi * k / n, half, x0, x1, y0, y1, cang, cdist)
                if far > lo[lv]:
                    nd = min(int(math.ceil(far)) + 1, hi[lv])
            need[base[lv] + m] = nd
    # each target reads the running max of its nearest ray (at the level of its last sample) at that
    # sample: bucket the targets by ray, then march ray by ray into a small buffer and serve its targets
    w = c1 - c0
    nt = (r1 - r0) * w
    of = out.reshape(nt)
    cnt = np.zeros(nloc + 1, np.int64)
    nfb = 0
    tw0 = n0 / (2.0 * math.pi)
    one = np.int32(1)
    n032 = np.int32(n0)
    for r in range(r0, r1):
        dy = r - sr
        t0 = (r - r0) * w
        # vector loop: distance, last sample outside the target's cell, level and nearest ray; its integer
        # conversions are int32 (AVX2 has none between int64 and float64: they were scalar code)
        for c in range(c0, c1):
            dx = np.float64(np.int32(c)) - sc
            d = math.sqrt(dx * dx + dy * dy)
            # the reference's samples i < d - 0.5 d / max(|dx|, |dy|) lie outside the target's cell
            x = d - 0.5 * d / max(max(abs(dx), abs(dy)), 1e-300)
            cx = math.ceil(x)
            it = np.int32(cx) - one
            edge = (cx - x < 1e-9) | (x - math.floor(x) < 1e-9)  # a sample on a cell edge: redo exactly
            it = -one if edge else it
            lv = max(((np.float32(max(it - one, one)).view(np.int32) >> np.int32(23)) - np.int32(127))
                     - np.int32(2), np.int32(0))
            n = n032 << lv
            kf = math.floor(_atan2_rad(dy, dx) * (tw0 * np.float64(one << lv)) + 0.5)
            k = np.int32(kf)
            k = k + n if k < np.int32(0) else (k - n if k >= n else k)
            tu = np.uint64(t0 + c - c0)
            td[tu] = d
            ti[tu] = it
            tg[tu] = np.int64(lv) * (1 << 40) + np.int64(k)
        for c in range(c0, c1):
            t = t0 + c - c0
            it = ti[t]
            d = td[t]
            if it < 0 and d > 0.0:  # on a cell edge
                it = _last_outside(sc, sr, c, r, d)
                ti[t] = it
                if it > 0:
                    lv = 0
                    while it > hi[lv]:
                        lv += 1
                    n = nray[lv]
                    k = int(math.floor(_atan2_rad(dy, c - sc) * (n / (2.0 * math.pi)) + 0.5))
                    k = k + n if k < 0 else (k - n if k >= n else k)
                    tg[t] = lv * (1 << 40) + k
            if it <= 0 or d == 0.0:
                of[t] = _NO_HORIZON
                tg[t] = -1
                continue
            lv = tg[t] >> 40
            k = tg[t] & ((1 << 40) - 1)
            lc = _ray_loc(k, klo[lv], wid[lv], nray[lv])
            g = base[lv] + lc
            if lc < 0 or it > need[g]:
                nfb += 1
                v = _exact_slope(dsm, sc, sr, zs, c, r, d, 1, it)
                of[t] = zs + d * v if v > _NO_HORIZON else _NO_HORIZON
                tg[t] = -1
                continue
            tg[t] = g
            cnt[np.uint64(g + 1)] += 1
    for g in range(nloc):
        cnt[g + 1] += cnt[g]
    fill = cnt[:-1].copy()
    for t in range(nt):
        g = tg[t]
        if g >= 0:
            ug = np.uint64(g)
            order[np.uint64(fill[ug])] = t
            fill[ug] += 1
    endv = np.full(nloc, _NO_HORIZON)  # running max of each ray at the end of its range
    buf = np.empty(hi[nlev - 1] + 1, np.float64)
    inv = np.empty(hi[nlev - 1] + 1, np.float64)
    for i in range(1, hi[nlev - 1] + 1):
        inv[i] = 1.0 / i
    for lv in range(nlev):
        n = nray[lv]
        l0 = lo[lv]
        for mm in range(wid[lv]):
            g = base[lv] + mm
            i1 = need[g]
            if i1 <= l0:
                continue
            k = (klo[lv] + mm) % n
            th = 2.0 * math.pi * k / n
            ux = math.cos(th)
            uy = math.sin(th)
            # samples up to ie are inside the DSM (the ray leaves it once and for all)
            te = _box_exit(sc, sr, ux, uy, -0.5, cols - 0.5, -0.5, rows - 0.5)
            ie = min(int(te) + 1, i1)
            while ie > l0:
                qc = int(round(sc + ie * ux))
                qr = int(round(sr + ie * uy))
                if qc >= 0 and qr >= 0 and qc < cols and qr < rows:
                    break
                ie -= 1
            m = _NO_HORIZON
            if lv > 0:
                lp = _ray_loc(k // 2, klo[lv - 1], wid[lv - 1], nray[lv - 1])
                m = endv[base[lv - 1] + lp] if lp >= 0 else _NO_HORIZON
            # unsigned indices (every sample up to ie is on the DSM): numba adds no negative-index
            # wraparound to them; 15-16 % less horizon time on the 3 km tile, the same bits
            for i in range(l0 + 1, ie + 1):
                qc = np.uint64(round(sc + i * ux))
                qr = np.uint64(round(sr + i * uy))
                m = max(m, (dsm[qr, qc] - zs) * inv[np.uint64(i)])
                buf[np.uint64(i - l0)] = m
            for i in range(max(ie, l0) + 1, i1 + 1):
                buf[np.uint64(i - l0)] = m
            endv[g] = m
            for p in range(cnt[g], cnt[g + 1]):
                t = np.uint64(order[np.uint64(p)])
                v = buf[np.uint64(ti[t] - l0)]
                of[t] = zs + td[t] * v if v > _NO_HORIZON else _NO_HORIZON
    return nfb


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous read-only array (a view where it is contiguous already).

    Numba compiles a kernel once per argument type, and an array's type includes whether it is
    writable. A city's rasters are read-only, so a slice of them that is contiguous (a tile spanning the
    DSM's whole width: small cities) is too, while other slices are copies, and coarse or pooled rasters
    writable: each caller would make the kernel compile another variant (~20 s for :func:`sinr_tile`),
    which ``covpath warm-up`` did not cover. The kernels' raster inputs go through this, so they have one
    type."""
    v = np.ascontiguousarray(a).view()
    v.flags.writeable = False
    return v


def horizon_maps(
    dsm: np.ndarray, sites: np.ndarray, r0: int, r1: int, c0: int, c1: int, eps: float = HORIZON_EPS
) -> np.ndarray:
    """Horizon heights ``H[s, r - r0, c - c0]`` (float32) for every site ``(col, row, z)``.

    ``H = zs + D * max_i (dsm(sample_i) - zs) / i`` over the 1 m samples of the ray to the cell
    (:func:`_horizon_one`); ``-1e30`` where there is none (the site's own cell and its neighbours).
    Sites are shared round-robin among numba's threads."""
    return _horizon_maps(readonly(dsm), sites, r0, r1, c0, c1, eps, nb.get_num_threads())


@nb.njit(cache=True, parallel=True)
def _horizon_maps(
    dsm: np.ndarray, sites: np.ndarray, r0: int, r1: int, c0: int, c1: int, eps: float, nthreads: int
) -> np.ndarray:
    n = sites.shape[0]
    out = np.empty((n, r1 - r0, c1 - c0), dtype=np.float32)
    nt = (r1 - r0) * (c1 - c0)
    nw = max(min(nthreads, n), 1)
    # one set of per-target scratch arrays per thread, reused site after site: allocated per site, those
    # of a whole-area map (36 MB a site on the demo) were fresh pages every time, 20 % of its CPU in
    # page faults
    for w in nb.prange(nw):
        tg = np.empty(nt, np.int64)
        ti = np.empty(nt, np.int32)
        td = np.empty(nt, np.float32)
        order = np.empty(nt, np.int32)
        for k in range(w, n, nw):
            _horizon_one(dsm, sites[k, 0], sites[k, 1], sites[k, 2], r0, r1, c0, c1, eps, out[k], tg, ti, td,
                         order)
    return out


@nb.njit(cache=True, parallel=True)
def horizon_raymarch(
    dsm: np.ndarray, sites: np.ndarray, r0: int, r1: int, c0: int, c1: int, step: float
) -> np.ndarray:
    """Reference: horizon heights by marching every ray in steps of ``step`` m (nearest-cell DSM).

    Sample ``i`` is the point at horizontal distance ``i * step`` from the site on the way to the target
    cell's centre (``0 < i * step < D``), read from the DSM cell nearest to it; samples whose nearest cell
    is the target cell itself are skipped (the voxel's own column is the surface it stands on, not an
    obstacle between it and the antenna), as are samples off the DSM. ``H = zs + D * max_i (dsm_i - zs) /
    (i * step)``, and ``-1e30`` (LoS at any height) where no sample remains: the site's own cell, where
    ``D = 0``, and its neighbours."""
    n = sites.shape[0]
    out = np.empty((n, r1 - r0, c1 - c0), dtype=np.float32)
    rows, cols = dsm.shape
    for k in range(n):
        sc, sr, zs = sites[k, 0], sites[k, 1], sites[k, 2]
        for r in nb.prange(r0, r1):
            for c in range(c0, c1):
                d = math.sqrt((c - sc) ** 2 + (r - sr) ** 2)
                best = _NO_HORIZON
                m = int(d / step)
                for i in range(1, m + 1):
                    u = i * step / d
                    if u >= 1.0:
                        break
                    qc = int(round(sc + u * (c - sc)))
                    qr = int(round(sr + u * (r - sr)))
                    if qc == c and qr == r:
                        continue
                    if qc < 0 or qr < 0 or qc >= cols or qr >= rows:
                        continue
                    s = (dsm[qr, qc] - zs) / (i * step)
                    best = max(best, s)
                out[k, r - r0, c - c0] = zs + d * best if best > _NO_HORIZON else _NO_HORIZON
    return out


# --------------------------------------------------------------------------------------------------
# SINR tiles
# --------------------------------------------------------------------------------------------------
@nb.njit(**_FM)
def _log2f(x):
    """log2 of a positive normal float32: exponent bits, atanh series on [sqrt(1/2), sqrt(2)); err < 2e-6."""
    b = np.float32(x).view(np.int32)
    t = np.int32(b - np.int32(0x3F3504F3))
    e = np.int32(t >> np.int32(23))
    m = np.int32(b - np.int32(t & np.int32(-8388608))).view(np.float32)
    s = (m - f32(1.0)) / (m + f32(1.0))
    s2 = s * s
    c = f32(2.0 / 3.0) + s2 * f32(2.0 / 5.0)
    c = f32(2.0) + s2 * c
    return f32(e) + (s * c) * f32(1.0 / math.log(2.0))


@nb.njit(**_FM)
def _exp2f(y):
    """2**y for float32 y (clamped to [-126, 126]), relative error < 3e-6."""
    v = min(max(y, f32(-126.0)), f32(126.0))
    fl = np.floor(v)
    f = v - fl
    c = f32(0.0522424315484416) + f * f32(0.013426700812048553)
    c = f32(0.2412802389258351) + f * c
    c = f32(0.6930448366588907) + f * c
    p = f32(1.0) + f * c
    return p * np.int32((np.int32(fl) + np.int32(127)) << np.int32(23)).view(np.float32)


@nb.njit(**_FM)
def _atan2_deg(y, x):
    """atan2(y, x) in degrees for float32, abs error < 1e-5 deg."""
    ax = abs(x)
    ay = abs(y)
    mx = max(max(ax, ay), f32(1e-30))
    t = min(ax, ay) / mx
    t2 = t * t
    c = f32(0.02186327036224847) + t2 * f32(-0.004054622012211587)
    c = f32(-0.055912997804575704) + t2 * c
    c = f32(0.09642268749220478) + t2 * c
    c = f32(-0.1390867004965161) + t2 * c
    c = f32(0.19946577630735438) + t2 * c
    c = f32(-0.3332986242210253) + t2 * c
    c = f32(0.999999336307506) + t2 * c
    a = t * c
    a = f32(math.pi / 2) - a if ay > ax else a
    a = f32(math.pi) - a if x < f32(0.0) else a
    a = -a if y < f32(0.0) else a
    return a * f32(180.0 / math.pi)


# q = log2(received power / mW) before antenna gain; L2 = log2(d3D^2) (>= 0), Lc the same with d2D >= 10 m;
# cl, cn, g3: the band's constants (tx power included) of the LoS, NLoS and 38.901 NLoS formulas
@nb.njit(**_FM)
def _q_close(l2, los, cl, cn, sl, sn):
    """Log-distance family: ``PL = PL0 + 10 n log10(d3D)``, i.e. ``q = c - (n / 2) L2``; NLoS never
    stronger than LoS (for ``close_in``, whose intercepts are equal and ``n_nlos >= n_los``, the minimum is
    always the NLoS term, bit for bit)."""
    return (cl - sl * l2) if los else min(cn - sn * l2, cl - sl * l2)


@nb.njit(**_FM)
def _q_air(l2, sln, los, cl, cn):
    """TR 36.777 UMa-AV (h > 22.5 m); ``sln`` = (46 - 7 log10 min(h, 100)) / 20, the NLoS slope."""
    ql = cl - f32(1.1) * l2
    return ql if los else min(ql, cn - sln * l2)


@nb.njit(**_FM)
def _q_ground(l2, lc, sln, h, hterm, los, cl, cn, g3):
    """UMa-AV above 22.5 m, else TR 38.901 UMa without its breakpoint (``hterm`` = 0.6 kappa (h - 1.5))."""
    ql = cl - f32(1.1) * l2
    qav = ql if los else min(ql, cn - sln * l2)
    q1 = cl - f32(1.1) * lc
    qg = q1 if los else min(q1, g3 - f32(1.954) * lc + hterm)
    return qav if h > f32(22.5) else qg


@nb.njit(**_FM)
def _q_exact(l2, lc, sln, h, hterm, los, cl, cn, g3, d2c, cbp, hbs):
    """As :func:`_q_ground`, plus the 38.901 LoS breakpoint ``d'BP = cbp (h - 1)``, ``cbp = 4 h'BS fc/c``."""
    ql = cl - f32(1.1) * l2
    qav = ql if los else min(ql, cn - sln * l2)
    hh = max(h, f32(1.5))
    dbp = cbp * (hh - f32(1.0))
    q1 = cl - f32(1.1) * lc
    q2 = cl - f32(2.0) * lc + f32(0.9) * _log2f(dbp * dbp + (hbs - hh) * (hbs - hh))
    qll = q1 if d2c <= dbp else q2
    qg = qll if los else min(qll, g3 - f32(1.954) * lc + hterm)
    return qav if h > f32(22.5) else qg


@nb.njit(cache=True)
def _band_consts(band_model, band_fc, band_par):
    """Per band: the constants of the LoS, NLoS and 38.901 NLoS formulas (log2 mW, before tx power) and
    the close-in slopes: uma ``c_los = -kappa (28 + 20 log10 fc)``, ``c_nlos = -kappa (-17.5 + 20 log10(40 pi
    fc / 3))``, ``c_g3 = -kappa (13.54 + 20 log10 fc)``; the log-distance family ``c = -kappa PL0`` (its
    intercepts ``band_par[:, 4:6]``: FSPL(1 m) for close_in), ``s = n / 2``."""
    nb_ = band_fc.shape[0]
    c_los = np.empty(nb_, np.float64)
    c_nlos = np.empty(nb_, np.float64)
    c_g3 = np.empty(nb_, np.float64)
    s_los = np.empty(nb_, np.float32)
    s_nlos = np.empty(nb_, np.float32)
    for b in range(nb_):
        fc = band_fc[b]
        lfc = 20.0 * math.log10(fc)
        if band_model[b] == MODEL_CLOSE_IN:
            c_los[b] = -_KAPPA * band_par[b, 4]
            c_nlos[b] = -_KAPPA * band_par[b, 5]
        else:
            c_los[b] = -_KAPPA * (28.0 + lfc)
            c_nlos[b] = -_KAPPA * (-17.5 + 20.0 * math.log10(40.0 * math.pi * fc / 3.0))
        c_g3[b] = -_KAPPA * (13.54 + lfc)
        s_los[b] = band_par[b, 0] / 2.0
        s_nlos[b] = band_par[b, 1] / 2.0
    return c_los, c_nlos, c_g3, s_los, s_nlos


@nb.njit(**_FM)
def _phi_off(dx, dy, az):
    """Horizontal angle (deg, -180..180) of the direction (dx east, dy south) off a sector azimuth."""
    bear = _atan2_deg(dx, -dy)
    # numpy's atan2(+0, -0) = 180 deg: the reference's bearing at the site's own column
    bear = f32(180.0) if (dx == f32(0.0)) & (dy == f32(0.0)) else bear
    phi = bear - az
    return phi - f32(360.0) * np.floor((phi + f32(180.0)) * f32(1.0 / 360.0))


@nb.njit(**_FM)
def _gain_h(phi, phi3, a_m, kap):
    """Linear horizontal sector gain ``10^(A_H / 10)``, ``A_H = -min(12 (phi / phi3dB)^2, A_m)``."""
    return _exp2f(-min(f32(12.0) * (phi / phi3) ** 2, a_m) * kap)


@nb.njit(**_FM)
def _gain_v(th, tilt, th3, sla, kap):
    """Linear vertical sector gain ``10^(A_V / 10)``, ``A_V = -min(12 ((th - tilt) / th3dB)^2, SLA_V)``."""
    return _exp2f(-min(f32(12.0) * ((th - tilt) / th3) ** 2, sla) * kap)


@nb.njit(**_FM)
def _acc(pw, rest, bj, oj, aj, kc):
    """Add a candidate ``pw`` (cell ``kc``) and ``rest`` (power that cannot serve) to best/other/argmax.

    ``other += min(pw, best) + rest; best = max(pw, best)``: the sum of the non-serving powers is built
    from positive terms only (no ``total - best`` cancellation, so float32 suffices); strict ``>`` keeps
    the first of equal cells, as numpy's argmax does."""
    return max(pw, bj), oj + (min(pw, bj) + rest), kc if pw > bj else aj


@nb.njit(cache=True, fastmath=_FAST, parallel=True, error_model="numpy")
def sinr_tile(
    dsm: np.ndarray,
    ground: np.ndarray,
    hor: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    z: np.ndarray,
    sites: np.ndarray,
    site_hbs: np.ndarray,
    cell_ptr: np.ndarray,
    cell_idx: np.ndarray,
    cell_az: np.ndarray,
    cell_tilt: np.ndarray,
    sectored: bool,
    ant: np.ndarray,
    band_model: np.ndarray,
    band_fc: np.ndarray,
    band_par: np.ndarray,
    site_eirp: np.ndarray,
    noise_mw: np.ndarray,
    band_rep: np.ndarray,
    noise_eff: np.ndarray,
    far_best: np.ndarray,
    far_oth: np.ndarray,
    far_arg: np.ndarray,
    has_far: bool,
    kshare: np.ndarray,
    far_rblk: np.ndarray,
    far_cstart: np.ndarray,
    blk_best: np.ndarray,
    blk_oth: np.ndarray,
    blk_arg: np.ndarray,
    out_sinr: np.ndarray,
    out_serv: np.ndarray,
) -> None:
    """SINR (dB) and serving cell of every voxel of a tile, for every band (see the module docstring).

    dsm, ground: (ty, tx) float32 rasters of the tile's columns; hor: (S, ty, tx) float32 horizon
    heights; rows/cols: grid coordinates of the tile's pixel centres; z: (nz,) float32 voxel altitudes;
    sites: (S, 3) col, row, antenna altitude; site_hbs: (S,) antenna height AGL;
    cell_ptr (S + 1) / cell_idx: the cells of site ``s`` are ``cell_idx[cell_ptr[s]:cell_ptr[s + 1]]``
    in increasing order; cell_az, cell_tilt: (K,) deg; ant: phi3dB, A_m, theta3dB, SLA_V;
    band_model: (B,) kernel ids (MODEL_UMA, MODEL_CLOSE_IN); band_fc: GHz;
    band_par: (B, 6) n_los, n_nlos, g_max, unused, and the LoS and NLoS intercepts (dB) of the
    log-distance family;
    site_eirp: (B, S) tx power dBm per cell of the site (< -1e3: off); noise_mw: (B,);
    band_rep, noise_eff: from :func:`shared_bands`.
    far_best, far_oth, far_arg, has_far: where ``has_far``, (B, nz, ty, tx) the far cells' largest power,
    the sum of the others (float32 mW, band ``b``'s own units) and the largest one's cell (int16), from
    :func:`far_tile`: they join the voxel's sums, and a far cell serves where it is the strongest.
    kshare: (B,) where ``has_far``, the first level from which band ``b``'s far powers are its
    representative's times a constant (:meth:`covpath.volume.TileContext.far_field`; ``nz``: none): from
    there :func:`far_tile` left band ``b`` out, and ``b`` takes its representative's sums, near and far,
    with its own effective noise, in the representative's pass over the row.
    far_rblk (ty,), far_cstart (nbc + 1,), blk_best, blk_oth, blk_arg: where ``has_far``, the block sums
    of :func:`far_tile`'s last call (``join=False``), pixel row ``i`` being in its block row
    ``far_rblk[i]`` and block column ``bc`` the columns ``far_cstart[bc] ..``: joined into far_best,
    far_oth, far_arg here, as :func:`far_tile` would have (the same float32 operations in the same order,
    so the same bits).
    out_sinr: (B, nz, ty, tx) float32, NaN inside the surface; out_serv: same shape, int16, -1 there.
    """
    nb_ = band_fc.shape[0]
    nz = z.shape[0]
    ns = sites.shape[0]
    nk = cell_az.shape[0]
    ty = rows.shape[0]
    tx = cols.shape[0]
    kap = f32(_KAPPA)
    phi3, a_m, th3, sla = f32(ant[0]), f32(ant[1]), f32(ant[2]), f32(ant[3])
    g_floor = f32(2.0 ** (-_KAPPA * ant[1]))  # linear 10^(-A_m / 10)
    c_los, c_nlos, c_g3, s_los, s_nlos = _band_consts(band_model, band_fc, band_par)
    is_rep = np.empty(nb_, np.bool_)
    splittable = np.empty(nb_, np.bool_)  # shares a representative's powers above the breakpoint region
    fc_split = np.inf  # lowest uma carrier: the smallest 38.901 breakpoint distance
    for b in range(nb_):
        is_rep[b] = band_rep[b] == b
        splittable[b] = (not is_rep[b]) and band_model[b] == MODEL_UMA
        if band_model[b] == MODEL_UMA:
            fc_split = min(fc_split, band_fc[b])
    any_split = fc_split < np.inf
    for i in nb.prange(ty):
        d2sq = np.empty((ns, tx), np.float32)
        d2 = np.empty((ns, tx), np.float32)
        d2c_max = np.empty(ns, np.float64)
        near = np.empty(ns, np.bool_)
        hlin = np.empty((nk, tx), np.float32)  # linear horizontal gain 10^(A_H / 10) per cell
        g = np.empty(tx, np.float32)
        top = np.empty(tx, np.float32)
        hcol = np.empty(tx, np.float32)
        hterm = np.empty(tx, np.float32)
        sln = np.empty(tx, np.float32)
        l2 = np.empty(tx, np.float32)
        lc = np.empty(tx, np.float32)
        th = np.empty(tx, np.float32)
        vl = np.empty(tx, np.float32)
        gmx = np.empty(tx, np.float32)  # per site: largest linear cell gain, sum of the others, its cell
        grs = np.empty(tx, np.float32)
        gam = np.empty(tx, np.int32)
        best = np.empty((nb_, tx), np.float32)
        oth = np.empty((nb_, tx), np.float32)
        arg = np.empty((nb_, tx), np.int32)
        jb = np.empty(tx, np.float32)  # the last far block sums, spread over a voxel row
        jo = np.empty(tx, np.float32)
        ja = np.empty(tx, np.int16)
        rsig = np.empty(tx, np.float32)  # a band's signal, interference (far included) and serving cell
        rden = np.empty(tx, np.float32)
        rarg = np.empty(tx, np.int16)
        active = np.empty(nb_, np.bool_)
        ri = rows[i]
        tmin = np.inf
        gmax = -np.inf
        for j in range(tx):
            g[j] = ground[i, j]
            top[j] = dsm[i, j]
            tmin = min(tmin, top[j])
            gmax = max(gmax, g[j])
        for s in range(ns):
            mx = 0.0
            mn = np.inf
            for j in range(tx):
                dx = f32(cols[j] - sites[s, 0])
                dy = f32(ri - sites[s, 1])
                v = dx * dx + dy * dy
                d2sq[s, j] = v
                d2[s, j] = math.sqrt(v)
                mx = max(mx, d2[s, j])
                mn = min(mn, v)
            d2c_max[s] = max(mx, 10.0)
            near[s] = mn < 100.0
            if sectored:
                for p in range(cell_ptr[s], cell_ptr[s + 1]):
                    kc = cell_idx[p]
                    az = f32(cell_az[kc])
                    for j in range(tx):
                        phi = _phi_off(f32(cols[j] - sites[s, 0]), f32(ri - sites[s, 1]), az)
                        hlin[kc, j] = _gain_h(phi, phi3, a_m, kap)
        kmin = nz
        for k in range(nz):
            if z[k] >= tmin:
                kmin = k
                break
        for k in range(kmin):
            for b in range(nb_):
                for j in range(tx):
                    out_sinr[b, k, i, j] = np.nan
                    out_serv[b, k, i, j] = -1
        for k in range(kmin, nz):
            zk = z[k]
            ground_level = False
            for j in range(tx):
                h = zk - g[j]
                hcol[j] = h
                hn = min(max(h, f32(1.0)), f32(100.0))
                sln[j] = (f32(46.0) - f32(7.0 * math.log10(2.0)) * _log2f(hn)) * f32(0.05)
                hterm[j] = f32(0.6 * _KAPPA) * (max(h, f32(1.5)) - f32(1.5))
                ground_level |= (h <= f32(22.5)) & (zk >= top[j])
            # where some voxel of the row may be beyond the 38.901 breakpoint of the lowest uma carrier
            # (conservative test on row bounds), uma bands take the breakpoint formula and bands sharing a
            # representative's powers get their own
            split_level = False
            if ground_level and any_split:
                hlow = max(zk - gmax, 1.5) - 1.0
                for s in range(ns):
                    cbp = 4.0 * (site_hbs[s] - 1.0) * fc_split * 1e9 / _C_LIGHT
                    if d2c_max[s] > cbp * hlow - 1e-3:
                        split_level = True
            for b in range(nb_):
                active[b] = is_rep[b] or (split_level and splittable[b])
                if active[b]:
                    for j in range(tx):
                        best[b, j] = 0.0
                        oth[b, j] = 0.0
                        arg[b, j] = -1
            for s in range(ns):
                zs = f32(sites[s, 2])
                dz = zs - zk
                dz2 = dz * dz
                hbs = f32(site_hbs[s])
                for j in range(tx):
                    l2[j] = max(_log2f(d2sq[s, j] + dz2), f32(0.0))
                nr = ground_level and near[s]  # some column within 10 m: 38.901's d2D clamp matters
                if nr:
                    for j in range(tx):
                        lc[j] = max(_log2f(max(d2sq[s, j], f32(100.0)) + dz2), f32(0.0))
                if sectored:
                    # cell gains: 10^(A/10) = max(10^(A_H/10) 10^(A_V/10), 10^(-A_m/10)) (G_max in the band)
                    for j in range(tx):
                        th[j] = _atan2_deg(dz, d2[s, j])
                    tprev = np.nan
                    for p in range(cell_ptr[s], cell_ptr[s + 1]):
                        kc = cell_idx[p]
                        kc32 = np.int32(kc)
                        tilt = f32(cell_tilt[kc])
                        if tilt != tprev:
                            for j in range(tx):
                                vl[j] = _gain_v(th[j], tilt, th3, sla, kap)
                            tprev = tilt
                        if p == cell_ptr[s]:
                            for j in range(tx):
                                gmx[j] = max(hlin[kc, j] * vl[j], g_floor)
                                grs[j] = 0.0
                                gam[j] = kc32
                        else:
                            for j in range(tx):
                                gmx[j], grs[j], gam[j] = _acc(
                                    max(hlin[kc, j] * vl[j], g_floor), f32(0.0), gmx[j], grs[j], gam[j], kc32
                                )
                for b in range(nb_):
                    if not active[b]:
                        continue
                    e = site_eirp[b, s]
                    if e < -1e3:
                        continue
                    if band_model[b] == MODEL_CLOSE_IN:
                        mode = 0
                    else:
                        mode = 1 if not ground_level else (3 if split_level else 2)
                    sl = s_los[b]
                    sn = s_nlos[b]
                    cbp = f32(4.0 * (site_hbs[s] - 1.0) * band_fc[b] * 1e9 / _C_LIGHT)
                    ce = _KAPPA * (e + (band_par[b, 2] if sectored else 0.0))
                    cl = f32(c_los[b] + ce)
                    cn = f32(c_nlos[b] + ce)
                    g3 = f32(c_g3[b] + ce)
                    # one loop per (path-loss regime, antenna model): no branch inside the vector loops
                    if not sectored:
                        kc = np.int32(cell_idx[cell_ptr[s]])
                        if mode == 0:
                            for j in range(tx):
                                pw = _exp2f(_q_close(l2[j], zk >= hor[s, i, j], cl, cn, sl, sn))
                                best[b, j], oth[b, j], arg[b, j] = _acc(
                                    pw, f32(0.0), best[b, j], oth[b, j], arg[b, j], kc
                                )
                        elif mode == 1:
                            for j in range(tx):
                                pw = _exp2f(_q_air(l2[j], sln[j], zk >= hor[s, i, j], cl, cn))
                                best[b, j], oth[b, j], arg[b, j] = _acc(
                                    pw, f32(0.0), best[b, j], oth[b, j], arg[b, j], kc
                                )
                        elif mode == 2:
                            for j in range(tx):
                                lcj = lc[j] if nr else l2[j]
                                los = zk >= hor[s, i, j]
                                pw = _exp2f(_q_ground(l2[j], lcj, sln[j], hcol[j], hterm[j], los, cl, cn, g3))
                                best[b, j], oth[b, j], arg[b, j] = _acc(
                                    pw, f32(0.0), best[b, j], oth[b, j], arg[b, j], kc
                                )
                        else:
                            for j in range(tx):
                                lcj = lc[j] if nr else l2[j]
                                los = zk >= hor[s, i, j]
                                d2c = max(d2[s, j], f32(10.0))
                                q = _q_exact(
                                    l2[j], lcj, sln[j], hcol[j], hterm[j], los, cl, cn, g3, d2c, cbp, hbs
                                )
                                pw = _exp2f(q)
                                best[b, j], oth[b, j], arg[b, j] = _acc(
                                    pw, f32(0.0), best[b, j], oth[b, j], arg[b, j], kc
                                )
                    elif mode == 0:
                        for j in range(tx):
                            pw = _exp2f(_q_close(l2[j], zk >= hor[s, i, j], cl, cn, sl, sn))
                            best[b, j], oth[b, j], arg[b, j] = _acc(
                                pw * gmx[j], pw * grs[j], best[b, j], oth[b, j], arg[b, j], gam[j]
                            )
                    elif mode == 1:
                        for j in range(tx):
                            pw = _exp2f(_q_air(l2[j], sln[j], zk >= hor[s, i, j], cl, cn))
                            best[b, j], oth[b, j], arg[b, j] = _acc(
                                pw * gmx[j], pw * grs[j], best[b, j], oth[b, j], arg[b, j], gam[j]
                            )
                    elif mode == 2:
                        for j in range(tx):
                            lcj = lc[j] if nr else l2[j]
                            los = zk >= hor[s, i, j]
                            pw = _exp2f(_q_ground(l2[j], lcj, sln[j], hcol[j], hterm[j], los, cl, cn, g3))
                            best[b, j], oth[b, j], arg[b, j] = _acc(
                                pw * gmx[j], pw * grs[j], best[b, j], oth[b, j], arg[b, j], gam[j]
                            )
                    else:
                        for j in range(tx):
                            lcj = lc[j] if nr else l2[j]
                            los = zk >= hor[s, i, j]
                            d2c = max(d2[s, j], f32(10.0))
                            q = _q_exact(
                                l2[j], lcj, sln[j], hcol[j], hterm[j], los, cl, cn, g3, d2c, cbp, hbs
                            )
                            pw = _exp2f(q)
                            best[b, j], oth[b, j], arg[b, j] = _acc(
                                pw * gmx[j], pw * grs[j], best[b, j], oth[b, j], arg[b, j], gam[j]
                            )
            for b in range(nb_):
                if has_far and k >= kshare[b]:
                    continue  # written with its representative's far sums, below
                src = b if active[b] else band_rep[b]
                nse = f32(noise_mw[b] if active[b] else noise_eff[b])
                if has_far:
                    # band b's far powers in the units of its source's sums: x_src = x_b / c = x_b N_eff / N_b
                    scale = f32(1.0 if active[b] else noise_eff[b] / noise_mw[b])
                    # the last far block sums, spread over the row and joined as far_tile joins them
                    ar = far_rblk[i]
                    for bc in range(far_cstart.shape[0] - 1):
                        for j in range(far_cstart[bc], far_cstart[bc + 1]):
                            jb[j] = blk_best[ar, b, k, bc]
                            jo[j] = blk_oth[ar, b, k, bc]
                            ja[j] = np.int16(blk_arg[ar, b, k, bc])
                    for j in range(tx):
                        vb = jb[j]
                        ob = far_best[b, k, i, j]
                        win = vb > ob
                        fb = (vb if win else ob) * scale
                        fo = (far_oth[b, k, i, j] + (jo[j] + min(vb, ob))) * scale
                        fa = ja[j] if win else far_arg[b, k, i, j]
                        nbj = best[src, j]
                        fwin = fb > nbj
                        sig = fb if fwin else nbj
                        den = oth[src, j] + fo + min(fb, nbj)
                        ratio = sig / (den + nse)
                        v = f32(10.0 * math.log10(2.0)) * _log2f(ratio)
                        v = v if ratio > f32(0.0) else -np.inf
                        a = fa if fwin else np.int16(arg[src, j])
                        out_sinr[b, k, i, j] = v if zk >= top[j] else np.nan
                        out_serv[b, k, i, j] = a if zk >= top[j] else np.int16(-1)
                        rsig[j] = sig  # (stored always: a branch here costs more than the stores)
                        rden[j] = den
                        rarg[j] = a
                    # bands whose far powers are b's times a constant at this level (kshare): b's sums with
                    # their own effective noise
                    for b2 in range(b + 1, nb_):
                        if band_rep[b2] != b or k < kshare[b2]:
                            continue
                        nse2 = f32(noise_eff[b2])
                        for j in range(tx):
                            ratio = rsig[j] / (rden[j] + nse2)
                            v = f32(10.0 * math.log10(2.0)) * _log2f(ratio)
                            v = v if ratio > f32(0.0) else -np.inf
                            out_sinr[b2, k, i, j] = v if zk >= top[j] else np.nan
                            out_serv[b2, k, i, j] = rarg[j] if zk >= top[j] else np.int16(-1)
                    continue
                for j in range(tx):
                    ratio = best[src, j] / (oth[src, j] + nse)
                    v = f32(10.0 * math.log10(2.0)) * _log2f(ratio)
                    v = v if ratio > f32(0.0) else -np.inf
                    out_sinr[b, k, i, j] = v if zk >= top[j] else np.nan
                    out_serv[b, k, i, j] = np.int16(arg[src, j]) if zk >= top[j] else np.int16(-1)


@nb.njit(cache=True, fastmath=_FAST, parallel=True, error_model="numpy")
def far_tile(
    hor: np.ndarray,
    row_start: np.ndarray,
    col_start: np.ndarray,
    blk_r: np.ndarray,
    blk_c: np.ndarray,
    blk_ground: np.ndarray,
    ground: np.ndarray,
    z: np.ndarray,
    sites: np.ndarray,
    site_hbs: np.ndarray,
    cell_ptr: np.ndarray,
    cell_idx: np.ndarray,
    cell_az: np.ndarray,
    cell_tilt: np.ndarray,
    sectored: bool,
    ant: np.ndarray,
    band_model: np.ndarray,
    band_fc: np.ndarray,
    band_par: np.ndarray,
    site_eirp: np.ndarray,
    kshare: np.ndarray,
    init: bool,
    join: bool,
    out_best: np.ndarray,
    out_oth: np.ndarray,
    out_arg: np.ndarray,
    blk_best: np.ndarray,
    blk_oth: np.ndarray,
    blk_arg: np.ndarray,
) -> None:
    """Far field of a tile: per voxel, the strongest far cell's power, the sum of the others, its cell.

    hor: (F, ty, tx) float32 horizon heights of the far sites over the tile (the same as the near ones:
    every voxel's LoS state is exact); the tile's pixels form blocks, block row ``a`` being the pixel rows
    ``row_start[a] .. row_start[a + 1] - 1`` and block column ``b`` the columns ``col_start[b] ..``;
    blk_r, blk_c: grid coordinates of the block centres; blk_ground: (nbr, nbc) ground there; ground:
    (ty, tx) the pixels' own ground: at the levels where a block's columns (and its centre) lie on both
    sides of the 22.5 m switch between TR 38.901 and TR 36.777 (none on flat ground; about one where the
    ground spans a metre), each column takes the formula of its own height above ground, with the block
    centre's distance. Each far
    cell's LoS and NLoS received powers (the model of :func:`sinr_tile`, TR 38.901 breakpoint and d2D
    clamp included: :func:`_q_exact`; close-in: :func:`_q_close`; sector gain at the block centre) are
    evaluated once per block and level; the voxel takes the LoS or NLoS one by its own horizon. Levels
    where a site is LoS (or NLoS) at every column of a block are summed once for the block.
    Loops run over a block row (``prange``), site after site, block after block; the join of the block
    sums into the voxels spreads a row's block sums first and then runs one contiguous loop per voxel
    row (joining block by block, 8 columns at a time, was ~2/3 of the far field's time with 3 bands).
    ``kshare``: (B,) band ``b`` is computed at the levels below ``kshare[b]`` only: from there its far
    powers are its representative's times a constant, and :func:`sinr_tile` takes the representative's
    (model version 6: ~25 % less far-field time on a 3-band demo tile, where ``nr3500`` shares
    ``lte1800``'s powers above 22.5 m).
    Other parameters as :func:`sinr_tile`. out_best, out_oth: (B, nz, ty, tx) float32 (band units);
    out_arg: int16 cell index (-1: no far cell). ``init``: start from zero; otherwise the sites are added
    to what the outputs hold (sites of another block size, from an earlier call). ``join``: join the
    block sums into the outputs; otherwise (the last call of a chunk) leave them in blk_best, blk_oth,
    blk_arg ((nbr, B, nz, nbc) float32, float32, int32) for :func:`sinr_tile` to join as it reads the
    voxels, with the same operations (one pass over the far arrays less: a 3-band demo tile's far field
    0.31 -> 0.22 s, and its whole tile 1.20-1.24 -> 1.00-1.07 s)."""
    nb_ = band_fc.shape[0]
    nz = z.shape[0]
    nf = sites.shape[0]
    tx = out_best.shape[3]
    nbr = blk_r.shape[0]
    nbc = blk_c.shape[0]
    kap = f32(_KAPPA)
    phi3, a_m, th3, sla = f32(ant[0]), f32(ant[1]), f32(ant[2]), f32(ant[3])
    g_floor = f32(2.0 ** (-_KAPPA * ant[1]))
    c_los, c_nlos, c_g3, s_los, s_nlos = _band_consts(band_model, band_fc, band_par)
    z0 = np.float64(z[0])
    for a in nb.prange(nbr):
        i0 = row_start[a]
        i1 = row_start[a + 1]
        ni = i1 - i0
        kl = np.empty((ni, tx), np.int64)  # first LoS level of each column
        pl = np.empty(nz, np.float32)
        pn = np.empty(nz, np.float32)
        vg = np.empty(nz, np.float32)
        l2a = np.empty(nz, np.float32)
        lca = np.empty(nz, np.float32)
        sw0 = np.empty(nbc, np.int64)  # levels sw0 .. sw1 - 1 of a block straddle the 22.5 m switch
        sw1 = np.empty(nbc, np.int64)
        for bc in range(nbc):
            # the levels where h = z - ground (float32, as the formulas compute it) is above 22.5 m at some
            # column and not at another, the block centre counted as a column: h is monotone in the
            # ground, so those are the levels with z - gmin > 22.5 >= z - gmax (a contiguous range)
            gmin = f32(blk_ground[a, bc])
            gmax = gmin
            for i in range(i0, i1):
                for j in range(col_start[bc], col_start[bc + 1]):
                    gmin = min(gmin, ground[i, j])
                    gmax = max(gmax, ground[i, j])
            sw0[bc] = nz
            sw1[bc] = 0
            for k in range(nz):
                if (z[k] - gmin > f32(22.5)) and not (z[k] - gmax > f32(22.5)):
                    sw0[bc] = min(sw0[bc], k)
                    sw1[bc] = k + 1
        bb = np.zeros((nb_, nz, nbc), np.float32)  # per block: strongest certain power, others, its cell
        bo = np.zeros((nb_, nz, nbc), np.float32)
        ba = np.full((nb_, nz, nbc), -1, np.int32)
        if init:
            for b in range(nb_):
                for k in range(kshare[b]):
                    for i in range(i0, i1):
                        for j in range(tx):
                            out_best[b, k, i, j] = 0.0
                            out_oth[b, k, i, j] = 0.0
                            out_arg[b, k, i, j] = -1
        for s in range(nf):
            zs = f32(sites[s, 2])
            hbs = f32(site_hbs[s])
            for i in range(ni):
                for j in range(tx):
                    # z[k] = z0 + k exactly (float32 integers), so z[k] >= h  <=>  k >= ceil(h - z0)
                    kl[i, j] = min(max(np.int64(math.ceil(np.float64(hor[s, i0 + i, j]) - z0)), 0), nz)
            for bc in range(nbc):
                j0 = col_start[bc]
                j1 = col_start[bc + 1]
                kmin = nz
                kmax = 0
                for i in range(ni):
                    for j in range(j0, j1):
                        kmin = min(kmin, kl[i, j])
                        kmax = max(kmax, kl[i, j])
                dx = f32(blk_c[bc] - sites[s, 0])
                dy = f32(blk_r[a] - sites[s, 1])
                d2sq = dx * dx + dy * dy
                d2 = math.sqrt(d2sq)
                d2c = max(d2, f32(10.0))
                gb = f32(blk_ground[a, bc])
                for p in range(cell_ptr[s], cell_ptr[s + 1]):
                    kc = cell_idx[p]
                    kc32 = np.int32(kc)
                    if sectored:
                        hl = _gain_h(_phi_off(dx, dy, f32(cell_az[kc])), phi3, a_m, kap)
                        tilt = f32(cell_tilt[kc])
                        for k in range(nz):
                            vg[k] = max(hl * _gain_v(_atan2_deg(zs - z[k], d2), tilt, th3, sla, kap), g_floor)
                    else:
                        for k in range(nz):
                            vg[k] = 1.0
                    for b in range(nb_):
                        e = site_eirp[b, s]
                        if e < -1e3:
                            continue
                        ce = _KAPPA * (e + (band_par[b, 2] if sectored else 0.0))
                        cl = f32(c_los[b] + ce)
                        cn = f32(c_nlos[b] + ce)
                        g3 = f32(c_g3[b] + ce)
                        cbp = f32(4.0 * (site_hbs[s] - 1.0) * band_fc[b] * 1e9 / _C_LIGHT)
                        kt = kshare[b]  # levels from kt up: band_rep's powers times a constant
                        k0 = sw0[bc] if band_model[b] == MODEL_UMA else 0
                        k1 = min(sw1[bc], kt) if band_model[b] == MODEL_UMA else 0
                        if band_model[b] == MODEL_CLOSE_IN:
                            sl = s_los[b]
                            sn = s_nlos[b]
                            for k in range(kt):
                                dz = zs - z[k]
                                l2 = max(_log2f(d2sq + dz * dz), f32(0.0))
                                pl[k] = _exp2f(_q_close(l2, True, cl, cn, sl, sn)) * vg[k]
                                pn[k] = _exp2f(_q_close(l2, False, cl, cn, sl, sn)) * vg[k]
                        else:
                            for k in range(kt):
                                zk = z[k]
                                dz = zs - zk
                                h = zk - gb
                                hn = min(max(h, f32(1.0)), f32(100.0))
                                sln = (f32(46.0) - f32(7.0 * math.log10(2.0)) * _log2f(hn)) * f32(0.05)
                                hterm = f32(0.6 * _KAPPA) * (max(h, f32(1.5)) - f32(1.5))
                                l2 = max(_log2f(d2sq + dz * dz), f32(0.0))
                                lc = max(_log2f(max(d2sq, f32(100.0)) + dz * dz), f32(0.0))
                                l2a[k] = l2
                                lca[k] = lc
                                ql = _q_exact(l2, lc, sln, h, hterm, True, cl, cn, g3, d2c, cbp, hbs)
                                qn = _q_exact(l2, lc, sln, h, hterm, False, cl, cn, g3, d2c, cbp, hbs)
                                pl[k] = _exp2f(ql) * vg[k]
                                pn[k] = _exp2f(qn) * vg[k]
                        for k in range(min(kmin, kt)):
                            if k0 <= k < k1:
                                continue
                            bb[b, k, bc], bo[b, k, bc], ba[b, k, bc] = _acc(
                                pn[k], f32(0.0), bb[b, k, bc], bo[b, k, bc], ba[b, k, bc], kc32)
                        for k in range(kmax, kt):
                            if k0 <= k < k1:
                                continue
                            bb[b, k, bc], bo[b, k, bc], ba[b, k, bc] = _acc(
                                pl[k], f32(0.0), bb[b, k, bc], bo[b, k, bc], ba[b, k, bc], kc32)
                        for k in range(kmin, min(kmax, kt)):
                            if k0 <= k < k1:
                                continue
                            # unsigned indices: numba adds no negative-index wraparound to them (this loop
                            # is half the far field on the 3 km city; 11-13 % less far-field time, same bits)
                            plk = pl[k]
                            pnk = pn[k]
                            kc16 = np.int16(kc32)
                            ub = np.uint64(b)
                            uk = np.uint64(k)
                            for i in range(ni):
                                ui = np.uint64(i0 + i)
                                uil = np.uint64(i)
                                for j in range(j0, j1):
                                    uj = np.uint64(j)
                                    pw = plk if k >= kl[uil, uj] else pnk
                                    ob = out_best[ub, uk, ui, uj]
                                    out_best[ub, uk, ui, uj] = max(pw, ob)
                                    out_oth[ub, uk, ui, uj] += min(pw, ob)
                                    out_arg[ub, uk, ui, uj] = kc16 if pw > ob else out_arg[ub, uk, ui, uj]
                        for k in range(k0, k1):  # the 22.5 m switch: each column by its own height
                            for i in range(ni):
                                for j in range(j0, j1):
                                    h = z[k] - ground[i0 + i, j]
                                    hn = min(max(h, f32(1.0)), f32(100.0))
                                    sln = (f32(46.0) - f32(7.0 * math.log10(2.0)) * _log2f(hn)) * f32(0.05)
                                    hterm = f32(0.6 * _KAPPA) * (max(h, f32(1.5)) - f32(1.5))
                                    los = k >= kl[i, j]
                                    q = _q_exact(l2a[k], lca[k], sln, h, hterm, los, cl, cn, g3, d2c, cbp,
                                                 hbs)
                                    pw = _exp2f(q) * vg[k]
                                    ob = out_best[b, k, i0 + i, j]
                                    out_best[b, k, i0 + i, j] = max(pw, ob)
                                    out_oth[b, k, i0 + i, j] += min(pw, ob)
                                    if pw > ob:
                                        out_arg[b, k, i0 + i, j] = np.int16(kc32)
        if not join:
            for b in range(nb_):
                for k in range(kshare[b]):
                    for bc in range(nbc):
                        blk_best[a, b, k, bc] = bb[b, k, bc]
                        blk_oth[a, b, k, bc] = bo[b, k, bc]
                        blk_arg[a, b, k, bc] = ba[b, k, bc]
            continue
        # join the block sums into the voxels: best of both, the other's best joins the others. The block
        # sums are spread over a row first, so the join is one contiguous vector loop per row (looping
        # block by block, 8 columns at a time, took ~2/3 of the far field's time)
        rb = np.empty(tx, np.float32)
        ro = np.empty(tx, np.float32)
        ra = np.empty(tx, np.int16)
        for b in range(nb_):
            for k in range(kshare[b]):
                for bc in range(nbc):
                    for j in range(col_start[bc], col_start[bc + 1]):
                        rb[j] = bb[b, k, bc]
                        ro[j] = bo[b, k, bc]
                        ra[j] = np.int16(ba[b, k, bc])
                for i in range(i0, i1):
                    for j in range(tx):
                        vb = rb[j]
                        ob = out_best[b, k, i, j]
                        win = vb > ob
                        out_oth[b, k, i, j] += ro[j] + min(vb, ob)
                        out_best[b, k, i, j] = vb if win else ob
                        out_arg[b, k, i, j] = ra[j] if win else out_arg[b, k, i, j]


@nb.njit(cache=True)
def max_pool(dsm: np.ndarray, block: int) -> np.ndarray:
    """Maximum of every ``block`` x ``block`` cell of ``dsm`` (partial cells at the far edges)."""
    rows, cols = dsm.shape
    out = np.full((-(-rows // block), -(-cols // block)), -np.inf, np.float32)
    for r in range(rows):
        a = r // block
        for c in range(cols):
            b = c // block
            out[a, b] = max(out[a, b], dsm[r, c])
    return out


def shared_bands(
    model: np.ndarray,
    fc_ghz: np.ndarray,
    n_exp: np.ndarray,
    g_max: np.ndarray,
    tx_dbm: np.ndarray,
    noise_mw: np.ndarray,
    sectored: bool,
    pl0_db: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Which bands :func:`sinr_tile` may derive from an earlier band's sums, and with which noise.

    Band ``b`` shares band ``r < b``'s powers when every cell's received power in ``b`` is the one in ``r``
    times a constant ``c``: same model (``model``: (B,) kernel ids; and equal rows ``n_exp[b] ==
    n_exp[r]`` (exponents, and the NLoS minus LoS intercept) for the log-distance family), the same cells
    on, and tx powers ``tx_dbm`` (B, K; -inf: off) differing by one constant. Then ``c = 10^((dP + dG_max
    - dPL0) / 10)`` with ``dPL0 = 20 log10(fc_b / fc_r)`` for ``uma`` (its path losses differ by that,
    except beyond the 38.901 breakpoint, which the kernel handles) and the difference of the LoS intercepts
    ``pl0_db`` (B,) for the log-distance family; and ``SINR_b = best_r / (other_r + N_b / c)``. Returns
    ``rep`` (B,) int64 (``rep[b] == b``: computed) and ``noise_eff`` (B,) (``N_b / c``; ``N_b`` where
    ``rep[b] == b``).
    """
    nb_ = len(model)
    rep = np.arange(nb_, dtype=np.int64)
    neff = np.array(noise_mw, dtype=np.float64)
    for b in range(nb_):
        for r in range(b):
            if rep[r] != r or model[r] != model[b]:
                continue
            if model[b] != MODEL_UMA and not np.array_equal(n_exp[b], n_exp[r]):
                continue
            on_b, on_r = np.isfinite(tx_dbm[b]), np.isfinite(tx_dbm[r])
            if not np.array_equal(on_b, on_r) or not on_b.any():
                continue
            diff = tx_dbm[b][on_b] - tx_dbm[r][on_r]
            if np.ptp(diff) > 1e-9:
                continue
            dg = float(g_max[b] - g_max[r]) if sectored else 0.0
            if model[b] == MODEL_UMA:
                dpl = 20.0 * math.log10(fc_ghz[b] / fc_ghz[r])
            else:
                dpl = float(pl0_db[b] - pl0_db[r])
            off = float(diff[0]) + dg - dpl
            rep[b] = r
            neff[b] = noise_mw[b] / 10.0 ** (off / 10.0)
            break
    return rep, neff


@nb.njit(cache=True, inline="always")
def _half_bits(f):
    """IEEE binary16 bits of the float32 whose bits are ``f`` (uint32), as numpy's ``astype(float16)``
    (``npy_floatbits_to_halfbits``): rounded to nearest even, subnormal halves, overflow to infinity, a
    NaN's payload kept (and kept a NaN). Identical to numpy for all 2^32 patterns (checked once, and on a
    sample in tests/core/test_store.py). Every case is computed and the right one selected, with no
    branch, so a loop over a row compiles to vector code (~2 ns per value here, against ~3.3 ns for the
    same cases as branches)."""
    u = np.uint32
    h_sgn = (f & u(0x80000000)) >> u(16)
    f_exp = f & u(0x7F800000)
    f_sig = f & u(0x007FFFFF)
    # a normal half: rebias the exponent; round up unless the dropped bits are a tie to an even half
    rn = u(0x1000) if (f_sig & u(0x3FFF)) != u(0x1000) else u(0)
    v_norm = ((f_exp - u(0x38000000)) >> u(13)) + ((f_sig + rn) >> u(13))
    # a subnormal half (float32 exponents 102 .. 112) or a signed zero (below)
    sig = (u(0x00800000) + f_sig) >> (u(113) - min(max(f_exp >> u(23), u(102)), u(113)))
    rs = u(0x1000) if ((sig & u(0x3FFF)) != u(0x1000)) or ((f & u(0x7FF)) != u(0)) else u(0)
    v_sub = (sig + rs) >> u(13) if f_exp >= u(0x33000000) else u(0)
    # infinity, or a NaN with its payload's top bits (at least one set), or an overflow to infinity
    v_inf = u(0x7C00) + max(f_sig >> u(13), u(1) if f_sig != u(0) else u(0))
    v_inf = v_inf if f_exp == u(0x7F800000) else u(0x7C00)
    v = v_norm if f_exp > u(0x38000000) else v_sub
    v = v_inf if f_exp >= u(0x47800000) else v
    return np.uint16(h_sgn + v)


_HW_HALF = platform.machine().lower() in ("aarch64", "arm64") or (
    config.CPU_NAME is None and bool(llb.get_host_cpu_features().get("f16c", False))
)
"""Whether this machine converts float32 to float16 in hardware (x86 F16C ``vcvtps2ph``, which numba's host
target has when the CPU does; aarch64's ``fcvt``). Otherwise (or for a portable cache, ``NUMBA_CPU_NAME``
set) :func:`encode_sinr` uses the integer :func:`_half_bits`."""


@intrinsic
def _half_hw(typingctx, x):  # noqa: ANN001, ANN202, ARG001
    """IEEE binary16 bits of the float32 ``x`` by LLVM's ``fptrunc`` (F16C ``vcvtps2ph``, 8 values per
    instruction): rounded to nearest even, as numpy. Identical to numpy's ``astype(float16)`` for all 2^32
    patterns but the signalling NaNs, which it quietens (a NaN stays a NaN with its sign; the kernels only
    ever write the quiet ``np.nan``). ~0.14 ns per value against ~1.5 ns for :func:`_half_bits`."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.bitcast(builder.fptrunc(args[0], ir.HalfType()), ir.IntType(16))

    return types.uint16(types.float32), codegen


@nb.njit(cache=True)  # not parallel: it runs in the build's writer thread beside sinr_tile
def encode_sinr(sinr: np.ndarray, offsets: np.ndarray, thr: float) -> tuple[np.ndarray, np.ndarray]:
    """One band's chunk as stored: its float16 bits, and per height above ground the (sum of SINR dB,
    voxel count, outage count).

    ``sinr``: (nz, ty, tx) float32, NaN inside the surface; level ``k`` of column ``(i, j)`` lies
    ``k + offsets[i, j]`` metres above its ground (bins outside ``[0, nz)`` are dropped). Returns
    ``(bits, sums)``: ``bits`` (nz, ty, tx) uint16, ``sinr.astype(float16)``'s bits (:func:`_half_hw`, or
    :func:`_half_bits` without hardware conversion); ``sums`` (nz, 3) float64, the rows' sums added up
    (bit for bit what one addition per voxel gives: along a row, level after level).

    One pass over the chunk, row after row: ~1.7 ns per voxel on the 2-core AMD EPYC (2.8 ns with the
    integer conversion and one chain of sums; numpy's float16 conversion alone takes ~3.4). A row's sum
    in a bin is a chain of dependent float64 additions (its order fixes the bits). Where the row's
    columns share one ground offset (56 % of a chunk's rows on the demo city, 79 % on the 3 km city),
    each level is one bin, so four levels are summed side by side: four independent chains, the same
    additions in the same order; a voxel that does not count adds ``-0.0``, which leaves every float64
    as it is (signed zeros included), so those loops have no branch. Other rows keep one bin's sums in
    registers while neighbouring voxels share it."""
    nz, ty, tx = sinr.shape
    bits = np.empty((nz, ty, tx), np.uint16)
    part = np.zeros((ty, nz, 3))
    src = sinr.view(np.uint32)
    for i in range(ty):
        for k in range(nz):
            if _HW_HALF:
                for j in range(tx):
                    bits[k, i, j] = _half_hw(sinr[k, i, j])
            else:
                for j in range(tx):
                    bits[k, i, j] = _half_bits(src[k, i, j])
        omin = offsets[i, 0]
        omax = omin
        for j in range(tx):
            omin = min(omin, offsets[i, j])
            omax = max(omax, offsets[i, j])
        if omin == omax:
            k = min(max(-omin, 0), nz)  # levels k .. k1 - 1 have their bin k + omin in [0, nz)
            k1 = min(max(nz - omin, 0), nz)
            while k + 4 <= k1:
                s0 = s1 = s2 = s3 = 0.0
                c0 = c1 = c2 = c3 = u0 = u1 = u2 = u3 = 0
                for j in range(tx):
                    a0 = sinr[k, i, j]
                    a1 = sinr[k + 1, i, j]
                    a2 = sinr[k + 2, i, j]
                    a3 = sinr[k + 3, i, j]
                    s0 += a0 if a0 == a0 else -0.0
                    s1 += a1 if a1 == a1 else -0.0
                    s2 += a2 if a2 == a2 else -0.0
                    s3 += a3 if a3 == a3 else -0.0
                    c0 += a0 == a0
                    c1 += a1 == a1
                    c2 += a2 == a2
                    c3 += a3 == a3
                    u0 += a0 <= thr
                    u1 += a1 <= thr
                    u2 += a2 <= thr
                    u3 += a3 <= thr
                h = k + omin
                part[i, h, 0], part[i, h, 1], part[i, h, 2] = s0, c0, u0
                part[i, h + 1, 0], part[i, h + 1, 1], part[i, h + 1, 2] = s1, c1, u1
                part[i, h + 2, 0], part[i, h + 2, 1], part[i, h + 2, 2] = s2, c2, u2
                part[i, h + 3, 0], part[i, h + 3, 1], part[i, h + 3, 2] = s3, c3, u3
                k += 4
            while k < k1:
                s = 0.0
                c = u = 0
                for j in range(tx):
                    a = sinr[k, i, j]
                    s += a if a == a else -0.0
                    c += a == a
                    u += a <= thr
                part[i, k + omin, 0], part[i, k + omin, 1], part[i, k + omin, 2] = s, c, u
                k += 1
            continue
        for k in range(nz):
            h = -1
            s = 0.0
            n = 0.0
            o = 0.0
            for j in range(tx):
                hj = k + offsets[i, j]
                if hj != h:
                    if 0 <= h < nz:
                        part[i, h, 0] = s
                        part[i, h, 1] = n
                        part[i, h, 2] = o
                    h = hj
                    if 0 <= h < nz:
                        s = part[i, h, 0]
                        n = part[i, h, 1]
                        o = part[i, h, 2]
                v = sinr[k, i, j]
                if v == v and 0 <= h < nz:
                    s += v
                    n += 1.0
                    if v <= thr:
                        o += 1.0
            if 0 <= h < nz:
                part[i, h, 0] = s
                part[i, h, 1] = n
                part[i, h, 2] = o
    return bits, part.sum(axis=0)
