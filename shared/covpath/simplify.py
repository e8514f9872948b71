"""Mission waypoints: a planned path simplified for a flight controller, keeping what the planner bought.

A planned path has about one node per metre (a 1.4 km ``och`` path: over 500 nodes, more than PX4
keeps). :func:`simplify` picks the nodes a mission flies through (straight legs between them) by
Ramer-Douglas-Peucker in 3D metres (map x, y and altitude) with tolerance ``tolerance_m``, where a leg
``i -> j`` replaces the nodes between only if

1. every node between lies within ``tolerance_m`` of it (the RDP test);
2. it respects the flight constraints (docs/design.md 2.7) at every 1 m sample: ``floor <= z <=
   ceiling`` with the guard zone around obstacles and the geozones taken out, the same limits the
   planner obeyed (:meth:`covpath.coverage.CoverageMap.column_limits`);
3. it buys no new outage: its outage metres (1 m samples with SINR <= -6 dB, read from the volume at the
   voxel under each sample) are at most those of the nodes it replaces, and its mean SINR is at most
   ``MAX_SINR_DROP_DB`` (0.2 dB) below theirs.

Otherwise the leg is split at its farthest node, so the result always passes all three. Condition 2
is what bounds the simplification of paths that ride the guard floor (``caastar``, ``och``): a straight
leg across the 1 m steps of the floor would dip below it, so those steps stay. Over the whole
mission, outage metres never grow, and the mean SINR (1 m samples of the legs) stays within 0.2 dB of
the planned path's (measured the same way); if the length-weighted mean drifts further, the tolerance is
halved and the path simplified again. ``max_items`` bounds the waypoints (PX4 keeps 500 mission items
by default): with more, the tolerance is doubled until they fit, and :attr:`Simplified.notes` says so;
when the constraints alone need more waypoints, :class:`~covpath.errors.InvalidInput` (field
``mission.max_items``) says how many.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from covpath.coverage import CoverageMap
from covpath.errors import InvalidInput
from covpath.metrics import OUTAGE_DB
from covpath.path import PlannedPath, Simplified
from covpath.profile import FlightConstraints, Profile

if TYPE_CHECKING:
    from covpath.airspace.space import Airspace

MAX_SINR_DROP_DB = 0.2
"""Largest drop of mean SINR (dB) a simplified leg may have, and largest change of the whole mission's."""
_EPS_M = 1e-6


class _Legs:
    """Samples straight legs between points of a leg space at most 1 m apart and measures them.

    The space is a planner's profile (``(sample, z)``: the path stays in the vertical plane of start ->
    goal, whose flight limits and SINR the profile holds) or the map's grid (``(col, row, z)``, for 3D
    paths: limits from :meth:`~covpath.coverage.CoverageMap.column_limits`, SINR from the volume)."""

    def __init__(self, cmap: CoverageMap, band: str, constraints: FlightConstraints,
                 profile: Profile | None = None, airspace: Airspace | None = None) -> None:
        self.cmap, self.band, self.constraints, self.profile = cmap, band, constraints, profile
        self.airspace = airspace

    def _horizontal(self, d: np.ndarray) -> np.ndarray:
        if self.profile is not None:
            return np.abs(d[:, 0]) * self.profile.step
        return np.hypot(d[:, 0], d[:, 1])

    def _lookup(self, pts: np.ndarray, mid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Floor and ceiling at ``pts``, SINR (dB) at ``mid``."""
        cm, pr = self.cmap, self.profile
        if pr is not None:
            n = len(pr.cols)
            k = np.clip(np.rint(pts[:, 0]).astype(np.int64), 0, n - 1)
            km = np.clip(np.rint(mid[:, 0]).astype(np.int64), 0, n - 1)
            lv = np.clip(np.rint(mid[:, -1] - pr.z[0]).astype(np.int64), 0, len(pr.z) - 1)
            return pr.floor[k], pr.ceiling[k], pr.sinr[km, lv].astype(np.float64)
        _g, _s, floor, ceiling = cm.column_limits(pts[:, 0], pts[:, 1], self.constraints, self.airspace)
        a = cm.area
        ny, nx = a.shape
        ri = np.clip(np.rint(mid[:, 1]).astype(np.int64) - a.row0, 0, ny - 1)
        ci = np.clip(np.rint(mid[:, 0]).astype(np.int64) - a.col0, 0, nx - 1)
        lv = np.clip(np.rint(mid[:, -1] - cm.z0).astype(np.int64), 0, cm.nz - 1)
        sinr, _serv = cm.voxels(self.band, ri, ci, lv)
        return floor, ceiling, sinr.astype(np.float64)

    def per_leg(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per straight leg ``p[k] -> q[k]``: feasible at every sample, length (m), SINR-dB x metres and
        outage metres (SINR at the samples' midpoints)."""
        d = q - p
        h = self._horizontal(d)
        n = np.maximum(1, np.ceil(np.maximum(h, np.abs(d[:, -1])))).astype(np.int64)
        leg = np.repeat(np.arange(len(p)), n + 1)
        t = (np.arange(len(leg)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / np.repeat(n, n + 1)
        pts = p[leg] + t[:, None] * d[leg]
        same = leg[1:] == leg[:-1]
        mid = ((pts[1:] + pts[:-1]) / 2.0)[same]
        mleg = leg[1:][same]
        floor, ceiling, s = self._lookup(pts, mid)
        z = pts[:, -1]
        bad = (z < floor - _EPS_M) | (z > ceiling + _EPS_M)
        ok = np.bincount(leg, weights=bad, minlength=len(p)) == 0
        length = np.hypot(h, d[:, -1])
        wm = (length / n)[mleg]  # metres per sample
        s = np.where(np.isfinite(s), s, -50.0)  # a sample inside a surface is infeasible anyway
        ss = np.bincount(mleg, weights=s * wm, minlength=len(p))
        out = np.bincount(mleg, weights=wm * (s <= OUTAGE_DB), minlength=len(p))
        return ok, length, ss, out

    def measure(self, p: np.ndarray, q: np.ndarray) -> tuple[bool, float, float, float]:
        """:meth:`per_leg` summed over the legs (feasible: all are)."""
        ok, length, ss, out = self.per_leg(p, q)
        return bool(ok.all()), float(length.sum()), float(ss.sum()), float(out.sum())


def _farthest(xyz: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per segment ``i[k] -> j[k]`` (``j - i >= 2``, disjoint): the node between farthest from the chord
    (the first of equals) and its distance, all segments in one vectorised pass."""
    n = j - i - 1
    start = np.cumsum(n) - n
    seg = np.repeat(np.arange(len(i)), n)
    idx = np.arange(int(n.sum())) - start[seg] + i[seg] + 1
    a = xyz[i]
    ab = xyz[j] - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    pts = xyz[idx] - a[seg]
    abs_ = ab[seg]
    t = np.clip(np.einsum("ij,ij->i", pts, abs_) / np.where(L2 > 0, L2, 1.0)[seg], 0.0, 1.0)
    dist = np.linalg.norm(pts - t[:, None] * abs_, axis=1)
    dist[np.isnan(dist)] = np.inf  # as argmax did: a NaN node is the farthest, and no leg stands over it
    top = np.maximum.reduceat(dist, start)
    hit = np.flatnonzero(dist == top[seg])  # each segment's farthest nodes, in order
    _, first = np.unique(seg[hit], return_index=True)
    return idx[hit[first]], top


def _rdp(xyz: np.ndarray, tol: float, legs_ok) -> np.ndarray:  # noqa: ANN001 - (I, J) -> bool array
    """RDP nodes of ``xyz`` (first and last kept): a leg ``i -> j`` stands when every node between is
    within ``tol`` of it and ``legs_ok``, else it splits at its farthest node. Each segment's outcome is
    its own, so the segments are taken a generation at a time: one vectorised pass finds every
    segment's farthest node and ``legs_ok`` checks the generation's candidate legs in one call. That
    gives the nodes of one segment at a time, except where two nodes are equally far up to a rounding:
    the vectorised dot products round differently from a per-segment ``@`` and may pick the other one
    (on paths of exact coordinates, e.g. lattice points, the same nodes)."""
    keep = np.zeros(len(xyz), bool)
    keep[[0, -1]] = True
    i, j = np.array([0], np.int64), np.array([len(xyz) - 1], np.int64)
    while True:
        wide = j - i >= 2
        i, j = i[wide], j[wide]
        if not len(i):
            break
        m, d = _farthest(xyz, i, j)
        near = d <= tol
        stands = np.zeros(len(i), bool)
        stands[near] = legs_ok(i[near], j[near])
        m, i, j = m[~stands], i[~stands], j[~stands]
        keep[m] = True
        i, j = np.concatenate([i, m]), np.concatenate([m, j])
    return np.flatnonzero(keep)


def simplify(cmap: CoverageMap, path: PlannedPath, profile: Profile | None = None, tolerance_m: float = 2.0,
             max_items: int = 500, airspace: Airspace | None = None) -> Simplified:
    """The mission nodes of ``path`` on ``cmap`` (see the module docstring). ``profile``: the profile the
    path was planned on (its limits and SINR; faster), for a path that stays on its straight line (not
    ``caa3d``, not a route). ``airspace``: the geozones a leg must stay out of (through
    :meth:`~covpath.coverage.CoverageMap.column_limits`; a profile already has them taken out)."""
    xyz = np.stack([path.x, path.y, path.amsl], axis=1).astype(np.float64)  # RDP in metres
    if profile is not None and path.grid is None:
        g = np.stack([path.sample.astype(np.float64), path.amsl], axis=1)
    else:
        profile = None
        col, row = (np.asarray(v, np.float64) for v in cmap.city.xy_to_grid(path.x, path.y))
        g = np.stack([col, row, path.amsl], axis=1)
    legs = _Legs(cmap, path.band, path.request.constraints, profile, airspace)
    m = len(g)
    if m <= 2:
        ok, L, ss, out = legs.measure(g[:-1], g[1:]) if m == 2 else (True, 0.0, 0.0, 0.0)
        mean = ss / L if L > 0 else 0.0
        return Simplified(np.arange(m), float(tolerance_m), out, out, mean, mean, L)
    # the planned path measured on its own legs: prefix sums per node
    _ok, Lk, Sk, Ok = legs.per_leg(g[:-1], g[1:])
    cum = np.zeros((m, 3))
    cum[1:] = np.cumsum(np.stack([Lk, Sk, Ok], axis=1), axis=0)
    L0, S0, O0 = cum[-1]
    notes: list[str] = []

    def legs_ok(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        if i.shape[0] == 0:
            return np.zeros(0, bool)
        ok, L, ss, out = legs.per_leg(g[i], g[j])
        Lo, So, Oo = (cum[j] - cum[i]).T
        mean, mean_o = ss / np.maximum(L, 1e-9), So / np.maximum(Lo, 1e-9)
        return ok & (out <= Oo + 1e-6) & (mean >= mean_o - MAX_SINR_DROP_DB)

    tol = float(tolerance_m)
    while True:  # halve the tolerance while the whole mission's mean drifts (rare); 0 keeps every turn
        nodes = _rdp(xyz, tol, legs_ok)
        _ok, L1, S1, O1 = legs.measure(g[nodes[:-1]], g[nodes[1:]])
        if abs(S1 / L1 - S0 / L0) <= MAX_SINR_DROP_DB or tol == 0.0:
            break
        notes.append(f"tolerance {tol:g} m moved the mean SINR by {S1 / L1 - S0 / L0:+.2f} dB: halved")
        tol = tol / 2 if tol >= 0.1 else 0.0
    if len(nodes) > max_items:
        first = tol
        while len(nodes) > max_items and tol < 1000.0:
            tol *= 2
            nodes = _rdp(xyz, tol, legs_ok)
        if len(nodes) > max_items:
            raise InvalidInput(f"the flight constraints and the coverage need {len(nodes)} waypoints; "
                               f"max_items is {max_items}", "mission.max_items")
        _ok, L1, S1, O1 = legs.measure(g[nodes[:-1]], g[nodes[1:]])
        notes.append(f"tolerance widened from {first:g} m to {tol:g} m to fit max_items = {max_items}")
        if abs(S1 / L1 - S0 / L0) > MAX_SINR_DROP_DB:
            notes.append(f"at that tolerance the mean SINR moved by {S1 / L1 - S0 / L0:+.2f} dB (every leg "
                         "still drops it by at most 0.2 dB)")
    return Simplified(nodes, tol, O0, O1, S0 / L0, S1 / L1, L0, tuple(notes))
