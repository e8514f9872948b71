"""The path profile and the flight constraints (docs/design.md 2.7, 2.8; the paper, section II-C/D).

All planners plan in the *path profile*: the vertical slice of a map's volume along the straight
segment start -> goal, sampled every ~1 m along the segment (``n = round(L) + 1`` evenly spaced samples,
spacing ``step = L / (n - 1)``) and every 1 m in height (the volume's levels). Each sample takes the
values of the voxel column nearest to it.

Flight constraints (one feasibility rule shared by every planner): a voxel at altitude ``z`` above a
sample is feasible when

    z >= ground + min_agl                      (10 m above the terrain)
    z >= max_{|q - p| <= guard} dsm(q) + guard (3 m from any obstacle: the surface dilated by ``guard``
                                                horizontally, a disc, and vertically)
    z <= ground + ceiling_agl                  (120 m regulatory ceiling)

so per sample the feasible heights are the interval ``[floor, ceiling]`` (empty when floor > ceiling).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from covpath.frozen import Frozen


class FlightConstraints(Frozen):
    """Where a UAV may fly (docs/design.md 2.7)."""

    min_agl: Annotated[float, Field(ge=0.0, le=500.0)] = 10.0
    guard: Annotated[float, Field(ge=0.0, le=50.0)] = 3.0
    ceiling_agl: Annotated[float, Field(gt=0.0, le=500.0)] = 120.0


DEFAULT_CONSTRAINTS = FlightConstraints()


@dataclass(frozen=True)
class Profile:
    """A vertical slice of one band's volume along start -> goal.

    Arrays are indexed ``[sample, level]`` (sample-major: each sample's column is contiguous).

    Attributes
    ----------
    cols, rows : (n,) float64 grid coordinates of the samples (start first, goal last).
    step : horizontal distance between consecutive samples, m (~1; exactly L / (n - 1)).
    z : (nz,) float32 altitudes of the levels, m (1 m apart, ascending).
    sinr : (n, nz) float16 SINR in dB as stored (see :mod:`covpath.store`), NaN inside the surface.
    serving : (n, nz) int8/int16 serving cell index (into the map's ``cells``), -1 inside the surface.
    ground, surface : (n,) float32 terrain and surface (DSM) altitude at each sample.
    floor, ceiling : (n,) float32 lowest and highest feasible altitude at each sample.
    """

    cols: np.ndarray
    rows: np.ndarray
    step: float
    z: np.ndarray
    sinr: np.ndarray
    serving: np.ndarray
    ground: np.ndarray
    surface: np.ndarray
    floor: np.ndarray
    ceiling: np.ndarray

    @property
    def n(self) -> int:
        return int(self.cols.shape[0])

    def feasible(self) -> np.ndarray:
        """(n, nz) bool: the feasible voxels of the profile."""
        zz = self.z[None, :]
        return (zz >= self.floor[:, None]) & (zz <= self.ceiling[:, None])

    def level_of(self, altitude: float) -> int:
        """Index of the level nearest to ``altitude`` (clipped to the volume)."""
        return int(np.clip(round(float(altitude) - float(self.z[0])), 0, self.z.shape[0] - 1))


def sample_segment(
    start: tuple[float, float], goal: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, float]:
    """Evenly spaced samples ~1 m apart from ``start`` to ``goal`` (grid coordinates, both included).

    Returns ``(cols, rows, step)``; a zero-length segment gives a single sample and ``step = 0``.

    Examples
    --------
    >>> sample_segment((0.0, 0.0), (0.3, 0.4))[0]  # a 0.5 m segment keeps both ends
    array([0. , 0.3])
    >>> cols, rows, step = sample_segment((0.0, 0.0), (10.2, 0.0)); cols.shape[0], round(step, 3)
    (11, 1.02)
    """
    (c0, r0), (c1, r1) = start, goal
    length = float(np.hypot(c1 - c0, r1 - r0))
    n = max(int(round(length)), 1 if length > 0.0 else 0) + 1  # both ends, however short
    t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    step = length / (n - 1) if n > 1 else 0.0
    return c0 + t * (c1 - c0), r0 + t * (r1 - r0), step


def sample_polyline(points: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray, float]:
    """Evenly spaced samples ~1 m apart *along* a polyline of grid points (both ends included).

    With two points this is :func:`sample_segment`. With more, ``n = round(L) + 1`` samples at equal
    arc-length spacing ``step = L / (n - 1)`` along the polyline of length ``L``, and every inner vertex
    is a sample as well (the sample nearest to it along the arc is moved onto it), so the profile turns
    exactly where the route turns. The arc length between consecutive samples is ``step`` (up to the
    moved vertices, within one step); the chord is shorter by at most ``step * (1 - cos(a / 2))`` at a
    turn of angle ``a``: planners count ``step`` per sample, which overstates a path's length at a turn by
    that much (0.3 mm at 90 degrees per turn and step of 1 m, nothing on straight parts).

    Examples
    --------
    >>> cols, rows, step = sample_polyline([(0.0, 0.0), (3.0, 0.0), (3.0, 4.0)]); cols.tolist(), step
    ([0.0, 1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 3.0], 1.0)
    """
    pts = np.asarray(points, np.float64)
    if pts.shape[0] <= 2:
        return sample_segment(tuple(pts[0]), tuple(pts[-1]))
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 0])
    pts, seg = pts[keep], seg[seg > 0]
    if pts.shape[0] <= 2:
        return sample_segment(tuple(pts[0]), tuple(pts[-1]))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    n = max(int(round(length)), 1) + 1
    s = np.linspace(0.0, length, n)
    for v in cum[1:-1]:  # each inner vertex becomes the sample nearest to it
        i = int(np.clip(np.rint(v / (length / (n - 1))), 1, n - 2))
        s[i] = v
    s = np.maximum.accumulate(s)
    cols = np.interp(s, cum, pts[:, 0])
    rows = np.interp(s, cum, pts[:, 1])
    return cols, rows, length / (n - 1)


def guard_surface(dsm: np.ndarray, rows: np.ndarray, cols: np.ndarray, guard: float) -> np.ndarray:
    """Highest surface within ``guard`` m (a disc, pixel centres) of each point ``(rows[i], cols[i])``.

    ``dsm`` is indexed in the same grid as the points; pixels outside it are ignored.

    Examples
    --------
    >>> dsm = np.zeros((9, 9), np.float32); dsm[4, 7] = 20.0
    >>> guard_surface(dsm, np.array([4.0, 4.0]), np.array([4.0, 3.5]), 3.0).tolist()
    [20.0, 0.0]
    """
    from covpath._path_kernels import guard_surface as _compiled

    return _compiled(
        np.ascontiguousarray(dsm, dtype=np.float32),
        np.ascontiguousarray(rows, dtype=np.float64),
        np.ascontiguousarray(cols, dtype=np.float64),
        float(guard),
    )
