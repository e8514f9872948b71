"""Numba kernels of the read side: the path metrics, the path profile and the layout of decoded chunks.
Private: use :mod:`covpath.metrics`, :mod:`covpath.profile` and :mod:`covpath.coverage`, which state the
rules (outage runs, the node summary of the evaluation, the guard surface of docs/design.md 2.7, chunks
held column-major).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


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


@nb.njit(cache=True, nogil=True)
def zyx_to_yxz(a: np.ndarray) -> np.ndarray:
    """A C-contiguous ``(ny, nx, nz)`` copy of a ``(nz, ny, nx)`` array (float16 through its uint16
    view: numba has no float16), row by row: a row's ``nx x nz`` output stays in cache while its ``nz``
    levels are read in order (numpy's transposing copy: ~3.4 ns per element of a 128 x 128 chunk, this
    ~0.8 ns)."""
    nz, ny, nx = a.shape
    out = np.empty((ny, nx, nz), a.dtype)
    for y in range(ny):
        for z in range(nz):
            for x in range(nx):
                out[y, x, z] = a[z, y, x]
    return out
