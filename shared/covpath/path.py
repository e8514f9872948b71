"""A planned path: the planner's nodes with map coordinates, lon/lat, altitudes, SINR and metrics.

:func:`build_path` turns a planner's :class:`~covpath.planners.ProfilePath` (or 3D
:class:`~covpath.planners.VolumePath`) on a profile into a :class:`PlannedPath`: grid -> map coordinates
(``CityMeta.transform``), map -> WGS 84 (:mod:`covpath.crs`), levels -> altitudes in the map's vertical
datum (AMSL) and above the ground, per-node SINR and serving cell, and the metrics of
:func:`covpath.metrics.path_metrics`. Output formats (GeoJSON, QGroundControl, KML, ...) render a
:class:`PlannedPath`; they are in :mod:`covpath.formats`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.errors import InvalidInput
from covpath.metrics import path_metrics
from covpath.planners import ProfilePath, VolumePath
from covpath.profile import Profile
from covpath.request import PlanRequest

__all__ = ["PlannedPath", "build_path"]


SURFACE_MARGIN_M = 50.0
"""Metres around a path within which :attr:`PlannedPath.surface_max_amsl` takes the highest surface."""


@dataclass(frozen=True)
class Simplified:
    """The mission's nodes (indices into the planned path, first and last included) and what they keep.

    ``outage_m`` and ``mean_sinr_db`` are measured on 1 m samples of the legs, ``before`` on the
    planned path's own legs (node to node) and ``after`` on the mission's."""

    nodes: np.ndarray
    tolerance_m: float
    outage_m_before: float
    outage_m_after: float
    mean_sinr_db_before: float
    mean_sinr_db_after: float
    length_m: float
    notes: tuple[str, ...] = ()

    def describe(self) -> dict[str, object]:
        """JSON-ready summary (the GeoJSON ``mission`` property)."""
        km = max(self.length_m / 1000.0, 1e-9)
        return {"waypoints": [int(i) for i in self.nodes], "items": int(len(self.nodes)),
                "tolerance_m": self.tolerance_m, "items_per_km": round(len(self.nodes) / km, 2),
                "outage_m": {"planned": round(self.outage_m_before, 2),
                             "mission": round(self.outage_m_after, 2)},
                "mean_sinr_db": {"planned": round(self.mean_sinr_db_before, 3),
                                 "mission": round(self.mean_sinr_db_after, 3)},
                "notes": list(self.notes)}


@dataclass(frozen=True)
class PlannedPath:
    """A planned path with per-node data and metrics.

    Per-node arrays (``m`` nodes, start first): ``x``, ``y`` (map CRS), ``lon``, ``lat`` (WGS84; ``None``
    for a map without CRS), ``amsl`` (altitude in the map's vertical datum, m), ``agl`` (above the
    ground below the node, m), ``sinr_db``, ``serving`` (cell index; ids in ``cells``), ``sample`` and
    ``level`` (the node in the profile; for a 3D path (``caa3d``) ``sample`` is the profile sample
    nearest the node's projection on the line, and ``grid`` holds the nodes' grid ``(col, row, level)``).
    ``metrics``: see :func:`covpath.metrics.path_metrics`.
    """

    map_id: str
    request: PlanRequest
    x: np.ndarray
    y: np.ndarray
    lon: np.ndarray | None
    lat: np.ndarray | None
    amsl: np.ndarray
    agl: np.ndarray
    sinr_db: np.ndarray
    serving: np.ndarray
    sample: np.ndarray
    level: np.ndarray
    cells: tuple[str, ...]
    metrics: dict[str, Any]
    crs_epsg: int | None = None
    home_ground_amsl: float = 0.0
    expanded: int = 0
    grid: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)
    """``profile_ms``, ``planner_ms``, ``mission_ms``, ``total_ms`` of :func:`plan`."""
    vertical_crs: str | None = None
    """The city's vertical CRS when its data named one (e.g. ``EPSG:5717``), else ``None``."""
    mission: Simplified | None = None
    """The mission's waypoints (:func:`covpath.simplify.simplify`), set by :func:`covpath.planning.plan`."""
    mission_error: InvalidInput | None = None
    """Why there is no mission within ``mission.max_items`` (the mission formats raise it)."""
    surface_max_amsl: float | None = None
    """The highest surface within :data:`SURFACE_MARGIN_M` of the path's bounding box (blockwise, an upper
    bound; :meth:`covpath.coverage.CoverageMap.highest_surface`): what a return-to-home height clears."""

    @property
    def band(self) -> str:
        return self.request.band

    @property
    def planner(self) -> str:
        return self.request.planner

    @property
    def n_nodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def z(self) -> np.ndarray:
        """Node altitudes in the map's vertical datum (AMSL), m: the same as ``amsl``."""
        return self.amsl

    @property
    def serving_cell(self) -> list[str]:
        """Serving cell id of every node."""
        return [self.cells[int(s)] if 0 <= s < len(self.cells) else str(int(s)) for s in self.serving]

    def waypoints(self) -> np.ndarray:
        """Indices of the nodes where the direction changes, with the first and the last node.

        The nodes between two waypoints lie on the straight segment joining them, so the waypoints
        describe the same flight.
        """
        m = self.n_nodes
        if m <= 2:
            return np.arange(m)
        if self.grid is not None:
            d = np.round(np.diff(self.grid, axis=0), 6)
        else:
            d = np.stack([np.diff(self.sample), np.diff(self.level)], axis=1)
        turn = np.flatnonzero(np.any(d[1:] != d[:-1], axis=1)) + 1
        return np.concatenate([[0], turn, [m - 1]])

    @property
    def vertical_datum(self) -> str:
        """What altitudes AMSL are measured from, in words (every output format names it)."""
        if self.vertical_crs:
            return f"metres above mean sea level in {self.vertical_crs}"
        return "metres in the map's vertical datum (AMSL as the city's data give it)"

    @property
    def distance_m(self) -> np.ndarray:
        """3D distance (m) along the path from the start to every node."""
        steps = np.sqrt(np.diff(self.x) ** 2 + np.diff(self.y) ** 2 + np.diff(self.amsl) ** 2)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def mission_nodes(self) -> np.ndarray:
        """Indices of the nodes a mission flies through: the simplified waypoints when the path has them
        (:attr:`mission`), else :meth:`waypoints`; :attr:`mission_error` when no mission fits."""
        if self.mission_error is not None:
            raise self.mission_error
        return self.mission.nodes if self.mission is not None else self.waypoints()

    def lonlat_or_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """The nodes' lon/lat, or map x/y for a map without CRS."""
        if self.lon is None or self.lat is None:
            return self.x, self.y
        return self.lon, self.lat

    def require_lonlat(self, what: str) -> tuple[np.ndarray, np.ndarray]:
        """The nodes' lon/lat; :class:`InvalidInput` (field ``format``) for a map without CRS."""
        if self.lon is None or self.lat is None:
            raise InvalidInput(f"this map has no CRS: {what} needs lon/lat", "format")
        return self.lon, self.lat


def build_path(
    cmap: CoverageMap,
    req: PlanRequest,
    profile: Profile,
    path: ProfilePath | VolumePath,
    reference_length_m: float | None,
) -> PlannedPath:
    """Attach coordinates, per-node data and metrics to a profile path or a 3D path."""
    cols, rows, lv, ground, sinr, serving = path.nodes(profile)
    x, y = (np.asarray(v, dtype=np.float64) for v in cmap.city.grid_to_xy(cols, rows))
    amsl = profile.z[lv].astype(np.float64)
    agl = amsl - np.asarray(ground, dtype=np.float64)
    epsg = cmap.city.meta.crs_epsg
    ll = to_lonlat(epsg, x, y)
    metrics = path_metrics(sinr, serving, path.segment_lengths(profile.step), reference_length_m)
    return PlannedPath(
        map_id=cmap.map_id,
        request=req,
        x=x,
        y=y,
        lon=None if ll is None else ll[0],
        lat=None if ll is None else ll[1],
        amsl=amsl,
        agl=agl,
        sinr_db=sinr,
        serving=serving,
        sample=path.sample,
        level=lv,
        cells=cmap.cells,
        metrics=metrics,
        crs_epsg=epsg,
        vertical_crs=cmap.city.meta.vertical_crs,
        home_ground_amsl=float(profile.ground[0]),
        surface_max_amsl=cmap.highest_surface(np.asarray(rows), np.asarray(cols),
                                              int(SURFACE_MARGIN_M / abs(cmap.city.meta.transform[0]))),
        expanded=path.expanded,
        grid=np.stack([cols, rows, lv.astype(np.float64)], axis=1) if isinstance(path, VolumePath) else None,
    )
