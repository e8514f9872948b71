"""Numba kernels. Private: use :mod:`covpath.los` and :mod:`covpath.volume`, which state the models.

Speed notes (why the code looks as it does):
- LLVM does not vectorise calls to libm's ``exp``/``log`` here (no SVML), so the SINR kernel uses
  branch-free float32 arithmetic that it does vectorise: ``ln(d^2)`` is split as
  ``ln(max(a, b)) + ln1p(min(a, b) / max(a, b))`` with ``a = d2D^2`` (one log per column and site) and
  ``b = dz^2`` (one log per site and height), and ``ln1p`` on [0, 1] is an odd atanh series (relative
  error < 2e-7); ``10^(x/10)`` is ``2^n * p(f)`` with ``2^n`` written into the float's exponent bits
  (relative error < 9e-5, i.e. < 0.0004 dB). Both are measured against float64 in the tests.
- ``error_model='numpy'``: Python's zero-division checks would stop LLVM from vectorising divisions.
- Loops over heights are innermost and contiguous; sums of powers are float64.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_LOG2_10_OVER_10 = np.float32(math.log2(10.0) / 10.0)
_LOG10_E = np.float32(1.0 / math.log(10.0))
_C_LIGHT = 299_792_458.0


# --------------------------------------------------------------------------------------------------
# horizon maps
# --------------------------------------------------------------------------------------------------
@nb.njit(cache=True, fastmath=False)
def _horizon_one(dsm: np.ndarray, sc: float, sr: float, zs: float, t: np.ndarray) -> None:
    """Max elevation slope ``T(p) = max(S(p), slope(p))`` for every cell, written into ``t``.

    ``S(p)`` (the slope the segment site -> p must clear, p excluded) is interpolated from the two cells
    of the previous ring that the ray from the site's cell crosses (the "XDraw"/R3-interpolation
    recurrence): O(1) per cell, processed ring by ring outward. ``t`` receives ``S``; the caller turns
    it into horizon heights.
    """
    rows, cols = dsm.shape
    r0 = min(max(int(round(sr)), 0), rows - 1)
    c0 = min(max(int(round(sc)), 0), cols - 1)
    neg = -1e30
    # tt holds T (own cell included) for propagation; t gets S (own cell excluded)
    tt = np.empty((rows, cols), dtype=np.float32)
    t[r0, c0] = neg
    tt[r0, c0] = neg
    rmax = max(r0, rows - 1 - r0, c0, cols - 1 - c0)
    for ring in range(1, rmax + 1):
        # x-dominant cells: columns c0 +- ring, rows within +-ring
        for side in (-1, 1):
            c = c0 + side * ring
            if c < 0 or c >= cols:
                continue
            cp = c - side
            for dr in range(-ring, ring + 1):
                r = r0 + dr
                if r < 0 or r >= rows:
                    continue
                pos = dr * (ring - 1) / ring
                fl = math.floor(pos)
                fr = pos - fl
                ra = r0 + int(fl)
                rb = ra + 1 if fr > 0.0 else ra
                s_prev = (1.0 - fr) * tt[ra, cp] + fr * tt[rb, cp]
                d = math.sqrt((c - sc) ** 2 + (r - sr) ** 2)
                own = (dsm[r, c] - zs) / max(d, 1e-6)
                t[r, c] = s_prev
                tt[r, c] = max(s_prev, own)
        # y-dominant cells: rows r0 +- ring, columns strictly inside (corners done above)
        for side in (-1, 1):
            r = r0 + side * ring
            if r < 0 or r >= rows:
                continue
            rp = r - side
            for dc in range(-ring + 1, ring):
                c = c0 + dc
                if c < 0 or c >= cols:
                    continue
                pos = dc * (ring - 1) / ring
                fl = math.floor(pos)
                fr = pos - fl
                ca = c0 + int(fl)
                cb = ca + 1 if fr > 0.0 else ca
                s_prev = (1.0 - fr) * tt[rp, ca] + fr * tt[rp, cb]
                d = math.sqrt((c - sc) ** 2 + (r - sr) ** 2)
                own = (dsm[r, c] - zs) / max(d, 1e-6)
                t[r, c] = s_prev
                tt[r, c] = max(s_prev, own)


@nb.njit(cache=True, parallel=True)
def horizon_maps(
    dsm: np.ndarray, sites: np.ndarray, r0: int, r1: int, c0: int, c1: int
) -> np.ndarray:
    """Horizon heights ``H[s, r - r0, c - c0]`` (float32) for every site ``(col, row, z)``."""
    n = sites.shape[0]
    out = np.empty((n, r1 - r0, c1 - c0), dtype=np.float32)
    for k in nb.prange(n):
        sc, sr, zs = sites[k, 0], sites[k, 1], sites[k, 2]
        t = np.empty(dsm.shape, dtype=np.float32)
        _horizon_one(dsm, sc, sr, zs, t)
        for r in range(r0, r1):
            for c in range(c0, c1):
                d = math.sqrt((c - sc) ** 2 + (r - sr) ** 2)
                out[k, r - r0, c - c0] = zs + d * t[r, c]
    return out


@nb.njit(cache=True, parallel=True)
def horizon_raymarch(
    dsm: np.ndarray, sites: np.ndarray, r0: int, r1: int, c0: int, c1: int, step: float
) -> np.ndarray:
    """Reference: horizon heights by marching every ray in steps of ``step`` m (nearest-cell DSM).

    Samples whose nearest cell is the target cell itself are skipped (the voxel's own column is the
    surface it stands on, not an obstacle between it and the antenna)."""
    n = sites.shape[0]
    out = np.empty((n, r1 - r0, c1 - c0), dtype=np.float32)
    rows, cols = dsm.shape
    for k in range(n):
        sc, sr, zs = sites[k, 0], sites[k, 1], sites[k, 2]
        for r in nb.prange(r0, r1):
            for c in range(c0, c1):
                d = math.sqrt((c - sc) ** 2 + (r - sr) ** 2)
                best = -1e30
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
                out[k, r - r0, c - c0] = zs + d * best
    return out


# --------------------------------------------------------------------------------------------------
# SINR tiles
# --------------------------------------------------------------------------------------------------
@nb.njit(cache=True, fastmath=True, inline="always", error_model="numpy")
def _ln1p01(r):  # ln(1 + r) for r in [0, 1]
    s = r / (np.float32(2.0) + r)
    s2 = s * s
    c = np.float32(1.0 / 9.0) + s2 * np.float32(1.0 / 11.0)
    c = np.float32(1.0 / 7.0) + s2 * c
    c = np.float32(0.2) + s2 * c
    c = np.float32(1.0 / 3.0) + s2 * c
    return (np.float32(2.0) * s) * (np.float32(1.0) + s2 * c)


@nb.njit(cache=True, fastmath=True, inline="always", error_model="numpy")
def _exp2(x):  # 2 ** x for x in [-126, 30], relative error < 9e-5
    v = min(max(x, np.float32(-126.0)), np.float32(30.0))
    fl = math.floor(v)
    f = v - fl
    c = np.float32(0.009618129) + f * np.float32(0.001333355)
    c = np.float32(0.05550411) + f * c
    c = np.float32(0.2402265) + f * c
    c = np.float32(0.6931472) + f * c
    p = np.float32(1.0) + f * c
    return p * np.int32((np.int32(fl) + np.int32(127)) << np.int32(23)).view(np.float32)


_FAST = {"cache": True, "fastmath": True, "error_model": "numpy", "inline": "always"}


@nb.njit(**_FAST)
def _log10_d3(z, k0, zs, d2sq, ld2, lzs, hs, l10, los):  # log10(d3D) (>= 0) and LoS per height
    for k in range(k0, z.shape[0]):
        dz = zs - z[k]
        bq = dz * dz
        big = max(max(d2sq, bq), np.float32(1e-12))
        small = min(d2sq, bq)
        lzk = lzs[k]
        lb = ld2 if d2sq >= bq else lzk
        ln = lb + _ln1p01(small / big)
        l10[k] = max(ln * np.float32(0.5 / math.log(10.0)), np.float32(0.0))
        los[k] = z[k] >= hs


@nb.njit(**_FAST)
def _uma_av_power(l10, lhn, los, k0, k1, a_los, a_nlos, base, buf):  # 2^(log2 P) for h > 22.5 m
    for k in range(k0, k1):
        pll = a_los + np.float32(22.0) * l10[k]
        pln = a_nlos + (np.float32(46.0) - np.float32(7.0) * lhn[k]) * l10[k]
        pl = pll if los[k] else max(pll, pln)
        buf[k] = (base - pl) * _LOG2_10_OVER_10


@nb.njit(**_FAST)
def _close_in_power(l10, los, k0, k1, n_los10, n_nlos10, base, buf):
    for k in range(k0, k1):
        pl = (n_los10 if los[k] else n_nlos10) * l10[k]
        buf[k] = (base - pl) * _LOG2_10_OVER_10


@nb.njit(**_FAST)
def _add_sector_gain(theta, k0, k1, tilt, th3, sla, ah, a_m, buf):
    for k in range(k0, k1):
        avk = -min(np.float32(12.0) * ((theta[k] - tilt) / th3) ** 2, sla)
        gain = -min(-(ah + avk), a_m)
        buf[k] += gain * _LOG2_10_OVER_10


@nb.njit(**_FAST)
def _exp2_accumulate(buf, k0, k1, tot, best, arg, kc):
    for k in range(k0, k1):
        buf[k] = _exp2(buf[k])
    kc16 = np.int16(kc)
    for k in range(k0, k1):  # branch-free: the comparison is unpredictable, selects vectorise
        p = np.float64(buf[k])
        bk = best[k]
        tot[k] += p
        up = p > bk
        best[k] = p if up else bk
        arg[k] = kc16 if up else arg[k]


@nb.njit(**_FAST)
def _log10(x):  # float32 log10 for positive normal x: exponent bits + ln1p series, abs error < 1e-6
    bits = np.float32(x).view(np.int32)
    e = np.float32((bits >> np.int32(23)) - np.int32(127))
    m = np.int32((bits & np.int32(0x007FFFFF)) | np.int32(0x3F800000)).view(np.float32)
    return np.float32(math.log10(2.0)) * (e + _ln1p01(m - np.float32(1.0)) * np.float32(1.0 / math.log(2.0)))


@nb.njit(**_FAST)
def _uma_ground_power(l10, hh, los, k0, k1, z, zs, d2d, hbs, fc, lfc, base, buf):
    """TR 38.901 UMa for h <= 22.5 m (below the flight floor in practice): d2D >= 10 m, breakpoint."""
    f32 = np.float32
    cbp = f32(4.0 * (hbs - 1.0) * fc * 1e9 / _C_LIGHT)
    d2c = f32(max(d2d, 10.0))
    near = d2d < 10.0
    a1 = f32(28.0 + lfc)
    a3 = f32(13.54 + lfc)
    hb = f32(hbs)
    for k in range(k0, k1):
        h = max(hh[k], f32(1.5))
        dz = zs - z[k]
        ld3 = _log10(max(d2c * d2c + dz * dz, f32(1.0))) * f32(0.5) if near else l10[k]
        dbp = cbp * (h - f32(1.0))
        pl1 = a1 + f32(22.0) * ld3
        pl2 = a1 + f32(40.0) * ld3 - f32(9.0) * _log10(dbp * dbp + (hb - h) * (hb - h))
        pll = pl1 if d2c <= dbp else pl2
        pln = a3 + f32(39.08) * ld3 - f32(0.6) * (h - f32(1.5))
        pl = pll if los[k] else max(pll, pln)
        buf[k] = (base - pl) * _LOG2_10_OVER_10


@nb.njit(**_FAST)
def _sinr_db(best, tot, noise, k0, k1, out):  # 10 log10(best / (tot - best + N))
    for k in range(k0, k1):
        out[k] = np.float32(10.0) * _log10(best[k] / (tot[k] - best[k] + noise))


@nb.njit(cache=True, fastmath=True, error_model="numpy")
def _column(
    r, c, g, top, z, sites, site_hbs, horizon_c, lz, cell_site, cell_az, cell_tilt, sectored,
    phi3, a_m, th3, sla, band_model, band_fc, band_par, cell_eirp, noise_mw,
    l10, lhn, hh, av, los, buf, tot, best, arg, out_s, out_v,
):
    """One column (all heights, all bands); scratch arrays are the caller's."""
    f32 = np.float32
    nb_ = band_fc.shape[0]
    nz = z.shape[0]
    ns = sites.shape[0]
    nk = cell_site.shape[0]
    k0 = nz
    for k in range(nz):
        if z[k] >= top:
            k0 = k
            break
    for b in range(nb_):
        for k in range(nz):
            tot[b, k] = 0.0
            best[b, k] = -1.0
            arg[b, k] = -1
    if k0 == nz:
        for b in range(nb_):
            for k in range(nz):
                out_s[b, k] = np.nan
                out_v[b, k] = -1
        return
    k_air = nz  # first height index with h > 22.5 m (UMa-AV regime)
    for k in range(k0, nz):
        h = z[k] - g
        hh[k] = h
        lhn[k] = _log10(min(max(h, f32(1.0)), f32(100.0)))
        if h > 22.5 and k_air == nz:
            k_air = k
    for s in range(ns):
        dxs = c - sites[s, 0]
        dys = r - sites[s, 1]
        d2sq = f32(dxs * dxs + dys * dys)
        ld2 = f32(math.log(max(d2sq, f32(1e-12))))
        hs = horizon_c[s]
        zs = f32(sites[s, 2])
        d2d = math.sqrt(d2sq)
        _log10_d3(z, k0, zs, d2sq, ld2, lz[s], hs, l10, los)
        if sectored:  # av holds theta (deg below horizontal) until turned into A_V per cell
            for k in range(k0, nz):
                av[k] = math.degrees(math.atan2(zs - z[k], d2d))
        for kc in range(nk):
            if cell_site[kc] != s:
                continue
            ah = f32(0.0)
            if sectored:
                bearing = math.degrees(math.atan2(dxs, -dys))  # clockwise from north (row up)
                phi = (bearing - cell_az[kc] + 540.0) % 360.0 - 180.0
                ah = -min(12.0 * (phi / phi3) ** 2, a_m)
            for b in range(nb_):
                eirp = cell_eirp[b, kc]
                if eirp < -1e3:
                    continue
                fc = band_fc[b]
                gmax = band_par[b, 2] if sectored else f32(0.0)
                if band_model[b] == 1:
                    fspl = 20.0 * math.log10(4.0 * math.pi * fc * 1e9 / _C_LIGHT)
                    nl = band_par[b, 0] * 10.0
                    nn = band_par[b, 1] * 10.0
                    base = f32(eirp + gmax - fspl)
                    _close_in_power(l10, los, k0, nz, f32(nl), f32(nn), base, buf)
                else:
                    lfc = 20.0 * math.log10(fc)
                    a_los = f32(28.0 + lfc)
                    a_nlos = f32(-17.5 + 20.0 * math.log10(40.0 * math.pi * fc / 3.0))
                    base = f32(eirp + gmax)
                    _uma_av_power(l10, lhn, los, max(k0, k_air), nz, a_los, a_nlos, base, buf)
                    if k_air > k0:
                        _uma_ground_power(
                            l10, hh, los, k0, k_air, z, zs, d2d, site_hbs[s], fc, lfc, base, buf
                        )
                if sectored:
                    _add_sector_gain(av, k0, nz, f32(cell_tilt[kc]), th3, sla, f32(ah), a_m, buf)
                _exp2_accumulate(buf, k0, nz, tot[b], best[b], arg[b], kc)
    for b in range(nb_):
        os_ = out_s[b]
        ov = out_v[b]
        _sinr_db(best[b], tot[b], noise_mw[b], k0, nz, os_)
        for k in range(k0):
            os_[k] = np.nan
            ov[k] = -1
        for k in range(k0, nz):
            ov[k] = arg[b, k]


@nb.njit(cache=True, fastmath=True, parallel=True, error_model="numpy")
def sinr_tile(
    dsm: np.ndarray,
    ground: np.ndarray,
    horizon_t: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    z: np.ndarray,
    sites: np.ndarray,
    site_hbs: np.ndarray,
    cell_site: np.ndarray,
    cell_az: np.ndarray,
    cell_tilt: np.ndarray,
    sectored: bool,
    ant: np.ndarray,
    band_model: np.ndarray,
    band_fc: np.ndarray,
    band_par: np.ndarray,
    cell_eirp: np.ndarray,
    noise_mw: np.ndarray,
    out_sinr: np.ndarray,
    out_serv: np.ndarray,
) -> None:
    """SINR (dB) and serving cell of every voxel of a tile, for every band.

    dsm, ground: (R, C) rasters of the tile's columns (indexed by ``rows``/``cols`` local to them);
    horizon_t: (len(rows), len(cols), S); rows/cols: grid coordinates of the tile's pixel centres;
    z: (nz,) voxel altitudes; sites: (S, 3) col, row, antenna altitude; site_hbs: antenna height AGL;
    cell_*: per cell (K); ant: phi3dB, A_m, theta3dB, SLA_V (deg / dB);
    band_model: 0 uma, 1 close_in; band_par: (B, 4) n_los, n_nlos, g_max, unused;
    cell_eirp: (B, K) tx power dBm (-inf: cell off in that band); noise_mw: (B,).
    out_sinr: (ty, tx, B, nz) float32 (NaN inside the surface); out_serv: (ty, tx, B, nz) int16 (-1):
    column-contiguous, since strided stores 16 KiB apart (a multiple of 4 KiB) thrash the L1 sets.
    """
    nb_ = band_fc.shape[0]
    nz = z.shape[0]
    ns = sites.shape[0]
    ty = rows.shape[0]
    tx = cols.shape[0]
    f32 = np.float32
    phi3, a_m, th3, sla = f32(ant[0]), f32(ant[1]), f32(ant[2]), f32(ant[3])
    for i in nb.prange(ty):
        lz = np.empty((ns, nz), dtype=np.float32)  # ln(dz^2) per site and height
        for s in range(ns):
            for k in range(nz):
                dz = sites[s, 2] - z[k]
                lz[s, k] = math.log(max(dz * dz, 1e-12))
        l10 = np.empty(nz, dtype=np.float32)  # log10(d3D)
        lhn = np.empty(nz, dtype=np.float32)  # log10(min(h, 100)) for UMa-AV NLoS
        hh = np.empty(nz, dtype=np.float32)  # UAV height AGL
        av = np.empty(nz, dtype=np.float32)  # vertical antenna attenuation A_V (dB, <= 0)
        los = np.empty(nz, dtype=np.bool_)
        buf = np.empty(nz, dtype=np.float32)
        tot = np.empty((nb_, nz), dtype=np.float64)
        best = np.empty((nb_, nz), dtype=np.float64)
        arg = np.empty((nb_, nz), dtype=np.int16)
        for j in range(tx):
            _column(
                rows[i], cols[j], ground[i, j], dsm[i, j], z, sites, site_hbs, horizon_t[i, j], lz,
                cell_site, cell_az, cell_tilt, sectored, phi3, a_m, th3, sla, band_model, band_fc,
                band_par, cell_eirp, noise_mw, l10, lhn, hh, av, los, buf, tot, best, arg,
                out_sinr[i, j], out_serv[i, j],
            )
