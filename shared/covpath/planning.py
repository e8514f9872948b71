"""Planning a path on a built map: the public entry of the planners (DESIGN 2.7-2.9, 4).

:func:`plan` takes a :class:`PlanRequest` (what the HTTP API and the queue carry, JSON round-trip) and
a :class:`~covpath.store.CoverageMap`, and returns a :class:`PlannedPath`:

1. the start and goal :class:`Position` (map x/y or WGS84 lon/lat; altitude AMSL ``z``, above ground
   ``agl``, or by default the lowest feasible one) are located in the map's grid and checked: outside
   the area, inside a building, in the guard zone of an obstacle, below the minimum height or above the
   ceiling each raise a :class:`~covpath.errors.InvalidInput` subclass naming the field and the reason;
2. the path profile of the band along start -> goal is read (:meth:`CoverageMap.profile`);
3. the planner (:data:`PLANNERS`) runs on it; a line that no feasible path follows raises
   :class:`~covpath.errors.NoFeasiblePath`;
4. the nodes get map coordinates, lon/lat, altitudes AMSL and AGL, SINR and serving cell, and the
   metrics of :mod:`covpath.metrics` (the length is normalised by the ``straight`` path's).

Altitudes are metres in the map's vertical datum (AMSL for real data); a requested altitude is snapped
to the nearest feasible 1 m level of the volume. Outputs: GeoJSON (:meth:`PlannedPath.to_geojson`),
QGroundControl ``.plan`` (:meth:`PlannedPath.to_qgc_plan`) and KML (:meth:`PlannedPath.to_kml`).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Annotated, Any, Literal
from xml.sax.saxutils import escape

import numpy as np
from pydantic import Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from covpath.city import Frozen
from covpath.errors import InfeasiblePosition, InvalidInput, NoFeasiblePath, NotFound, OutsideArea
from covpath.metrics import path_metrics
from covpath.planners import (
    PLANNER_PARAMS,
    PLANNERS,
    ProfilePath,
    VolumePath,
    check_passable,
    feasible_band,
    straight,
)
from covpath.planners.caa3d import Space, area_levels, corridor
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints, Profile
from covpath.store import CoverageMap

PLAN_VERSION = "2"
"""Bumped whenever a change alters planned paths; part of every cache key."""

PlannerName = Literal["straight", "agl22", "och", "caastar", "caastar_safe", "caa3d"]
Finite = Annotated[float, Field(allow_inf_nan=False)]

__all__ = [
    "PLANNERS",
    "PLAN_VERSION",
    "PlanRequest",
    "PlannedPath",
    "PlannerName",
    "Position",
    "build_path",
    "endpoint_level",
    "locate",
    "plan",
    "plan_profile",
    "plan_space",
    "to_lonlat",
]


def _error(field_name: str, message: str) -> PydanticCustomError:
    return PydanticCustomError("covpath", "{field}: {reason}", {"field": field_name, "reason": message})


class Position(Frozen):
    """A start or goal: ``x``, ``y`` in the map's CRS or ``lon``, ``lat`` (WGS84), and optionally an
    altitude, ``agl`` (m above ground) or ``z`` (m AMSL, the map's vertical datum). Without one the
    lowest feasible altitude is used."""

    x: Finite | None = None
    y: Finite | None = None
    lon: Annotated[float, Field(ge=-180.0, le=180.0)] | None = None
    lat: Annotated[float, Field(ge=-90.0, le=90.0)] | None = None
    agl: Annotated[float, Field(ge=0.0, le=10_000.0)] | None = None
    z: Annotated[float, Field(ge=-1_000.0, le=20_000.0)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Position:
        xy = (self.x is not None, self.y is not None)
        ll = (self.lon is not None, self.lat is not None)
        if any(xy) and any(ll):
            raise _error("lon", "give either x, y (map CRS) or lon, lat (WGS84), not both")
        if not any(xy) and not any(ll):
            raise _error("x", "a position needs x, y (map CRS) or lon, lat (WGS84)")
        if any(xy) and not all(xy):
            raise _error("y" if xy[0] else "x", "x and y go together")
        if any(ll) and not all(ll):
            raise _error("lat" if ll[0] else "lon", "lon and lat go together")
        if self.agl is not None and self.z is not None:
            raise _error("z", "give at most one altitude: agl (above ground) or z (AMSL)")
        return self


class PlanRequest(Frozen):
    """One path request: band, planner and its parameters, start, goal, flight constraints.

    ``params`` is validated against the planner's parameter model (:data:`PLANNER_PARAMS`, e.g.
    ``caastar``: ``sinr_threshold_db=-3``, ``c_norm=1.5``, ``allow_backward=False``) and stored with every
    default filled in, so equal requests have equal JSON and equal :meth:`cache_key`.
    """

    band: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[a-z0-9_]+$")]
    planner: PlannerName = "caastar"
    start: Position
    goal: Position
    params: dict[str, Any] = Field(default_factory=dict)
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS

    @model_validator(mode="before")
    @classmethod
    def _normalise_params(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        model = PLANNER_PARAMS.get(data.get("planner", "caastar"))
        if model is None:
            return data  # the planner field reports it
        raw = data.get("params") or {}
        if isinstance(raw, Frozen):
            raw = raw.model_dump()
        try:
            params = model.model_validate(raw).model_dump(mode="json")
        except ValidationError as e:
            err = e.errors()[0]
            where = ".".join(str(p) for p in ("params", *err["loc"]))
            raise _error(where, err["msg"]) from None
        return {**data, "params": params}

    @property
    def planner_params(self) -> Frozen:
        """``params`` as the planner's typed model."""
        return PLANNER_PARAMS[self.planner].model_validate(self.params)

    def cache_key(self, map_id: str) -> str:
        """SHA-256 (hex) of the map id, band, planner, params, start, goal, constraints and versions."""
        blob = json.dumps(
            {
                "plan_version": PLAN_VERSION,
                "map_id": map_id,
                # PlanRequest's own fields only: a subclass's extra fields do not change the key
                **self.model_dump(mode="json", include=set(PlanRequest.model_fields)),
            },
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(blob.encode()).hexdigest()

    @classmethod
    def parse(cls, data: str | bytes | dict[str, Any]) -> PlanRequest:
        """Validate JSON text or a dict; errors become :class:`InvalidInput` naming the field."""
        try:
            if isinstance(data, str | bytes):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as e:
            err = e.errors()[0]
            loc = [str(p) for p in err["loc"]]
            ctx = err.get("ctx") or {}
            if err["type"] == "covpath":
                loc.append(str(ctx["field"]))
                reason = str(ctx["reason"])
            else:
                reason = err["msg"]
            raise InvalidInput(reason, ".".join(loc) or None) from None


# -- coordinates ---------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _transformer(epsg: int, to_wgs84: bool):  # noqa: ANN202 - pyproj.Transformer
    from pyproj import Transformer

    src, dst = (f"EPSG:{epsg}", "EPSG:4326") if to_wgs84 else ("EPSG:4326", f"EPSG:{epsg}")
    return Transformer.from_crs(src, dst, always_xy=True)


def to_lonlat(epsg: int | None, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """WGS84 lon/lat of map coordinates (``None`` for a local grid without CRS)."""
    if epsg is None:
        return None
    lon, lat = _transformer(int(epsg), True).transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon), np.asarray(lat)


def locate(cmap: CoverageMap, pos: Position, name: str) -> tuple[float, float]:
    """Grid coordinates ``(col, row)`` of ``pos``; :class:`OutsideArea` naming ``name`` when outside."""
    city = cmap.city
    if pos.lon is not None:
        epsg = city.meta.crs_epsg
        if epsg is None:
            raise InvalidInput("this map has a local grid without CRS: give x, y", f"{name}.lon")
        x, y = (float(v) for v in _transformer(int(epsg), False).transform(pos.lon, pos.lat))
    else:
        x, y = float(pos.x), float(pos.y)
    col, row = (float(v) for v in city.xy_to_grid(x, y))
    a = cmap.area
    ri, ci = int(np.rint(row)) - a.row0, int(np.rint(col)) - a.col0
    ny, nx = a.shape
    if not (0 <= ri < ny and 0 <= ci < nx):
        x0, y1 = (float(v) for v in city.grid_to_xy(a.col0 - 0.5, a.row0 - 0.5))
        x1, y0 = (float(v) for v in city.grid_to_xy(a.col1 - 0.5, a.row1 - 0.5))
        where = f"({pos.lon}, {pos.lat}) -> " if pos.lon is not None else ""
        raise OutsideArea(
            f"{where}(x, y) = ({x:.1f}, {y:.1f}) is outside the map's area "
            f"x in [{x0:.1f}, {x1:.1f}], y in [{y0:.1f}, {y1:.1f}]",
            name,
        )
    return col, row


def endpoint_level(
    profile: Profile, i: int, pos: Position, name: str, constraints: FlightConstraints = DEFAULT_CONSTRAINTS
) -> int:
    """The level of an endpoint at sample ``i``: its requested altitude, or the lowest feasible one.

    Raises :class:`InfeasiblePosition` naming ``name`` (or ``name.z`` / ``name.agl``) and why.
    """
    ground, surface = float(profile.ground[i]), float(profile.surface[i])
    floor, ceiling = float(profile.floor[i]), float(profile.ceiling[i])
    z = profile.z
    lo = int(np.searchsorted(z, profile.floor[i], side="left"))
    hi = int(np.searchsorted(z, profile.ceiling[i], side="right")) - 1
    if pos.z is None and pos.agl is None:
        if lo > hi:
            raise InfeasiblePosition(
                f"no feasible altitude here: staying {constraints.guard:g} m from the obstacles nearby "
                f"needs {floor:.1f} m, above the ceiling of {constraints.ceiling_agl:g} m above ground "
                f"({ceiling:.1f} m)",
                name,
            )
        return lo
    if pos.z is not None:
        alt, fname, asked = float(pos.z), f"{name}.z", f"{pos.z:g} m AMSL"
    else:
        alt, fname, asked = ground + float(pos.agl), f"{name}.agl", f"{pos.agl:g} m above ground"
    if alt < surface and surface - ground > 0.5 and alt >= ground:
        why = f"is inside a building (its roof is at {surface:.1f} m)"
    elif alt < ground:
        why = f"is below the ground ({ground:.1f} m)"
    elif alt < ground + constraints.min_agl:
        low = ground + constraints.min_agl
        why = f"is below the minimum of {constraints.min_agl:g} m above ground ({low:.1f} m)"
    elif alt < floor:
        why = f"is within the {constraints.guard:g} m guard zone of an obstacle"
    elif alt > ceiling:
        why = f"is above the ceiling of {constraints.ceiling_agl:g} m above ground ({ceiling:.1f} m)"
    else:
        k = profile.level_of(alt)
        return int(min(max(k, lo), hi))
    hint = f"; the feasible altitudes here are {floor:.1f}-{ceiling:.1f} m" if lo <= hi else ""
    raise InfeasiblePosition(f"{asked} ({alt:.1f} m) {why}{hint}", fname)


# -- the planned path ----------------------------------------------------------------------------------
_CELLS: dict[str, tuple[str, ...]] = {}


def _cells(cmap: CoverageMap) -> tuple[str, ...]:
    cells = _CELLS.get(cmap.map_id)
    if cells is None:
        cells = tuple(str(c) for c in cmap.group.attrs.get("cells", []))
        _CELLS[cmap.map_id] = cells
    return cells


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
    """``profile_ms``, ``planner_ms``, ``total_ms`` of :func:`plan`."""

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
    def xyz(self) -> np.ndarray:
        """``(m, 3)`` nodes in map coordinates: x, y (the map's CRS) and z (AMSL)."""
        return np.stack([self.x, self.y, self.amsl], axis=1)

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

    def _lonlat_or_xy(self) -> tuple[np.ndarray, np.ndarray]:
        if self.lon is None or self.lat is None:
            return self.x, self.y
        return self.lon, self.lat

    def to_geojson(self) -> dict[str, Any]:
        """A GeoJSON Feature: a LineString of every node, ``[lon, lat, altitude AMSL]``.

        The vertical reference is stated in ``properties.vertical_reference`` (``"AMSL"``: the map's
        vertical datum); per-node ``agl`` and ``amsl``, ``sinr_db`` and ``serving_cell`` lists follow the
        coordinates. For a map without CRS the coordinates are map x/y (``properties.crs`` says so).
        """
        a, b = self._lonlat_or_xy()
        digits = 7 if self.lon is not None else 2
        coords = [
            [round(float(u), digits), round(float(v), digits), round(float(h), 2)]
            for u, v, h in zip(a, b, self.amsl, strict=True)
        ]
        return {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {
                "map_id": self.map_id,
                "band": self.band,
                "planner": self.planner,
                "params": dict(self.request.params),
                "crs": "EPSG:4326" if self.lon is not None else "local map grid (no CRS)",
                "map_crs": f"EPSG:{self.crs_epsg}" if self.crs_epsg is not None else None,
                "vertical_reference": "AMSL",
                "vertical_reference_note": "coordinate altitudes are metres in the map's vertical datum "
                "(AMSL); 'agl' gives each node's height above the ground below it",
                "amsl": [round(float(v), 2) for v in self.amsl],
                "agl": [round(float(v), 2) for v in self.agl],
                "sinr_db": [round(float(v), 2) for v in self.sinr_db],
                "serving_cell": self.serving_cell,
                "metrics": self.metrics,
                "start": self.request.start.model_dump(exclude_none=True),
                "goal": self.request.goal.model_dump(exclude_none=True),
                "constraints": self.request.constraints.model_dump(),
            },
        }

    def to_qgc_plan(self, altitude: Literal["relative", "amsl"] = "relative") -> dict[str, Any]:
        """A QGroundControl ``.plan`` mission: one ``MAV_CMD_NAV_WAYPOINT`` (16) per :meth:`waypoints`.

        ``altitude="relative"`` (default): frame 3 (``MAV_FRAME_GLOBAL_RELATIVE_ALT``), altitudes in
        metres above the *home* position, which is the ground at the start (``plannedHomePosition``):
        the vehicle takes off from the start, and needs no agreement between its AMSL datum and the
        map's. ``altitude="amsl"``: frame 0 (``MAV_FRAME_GLOBAL``), altitudes in the map's datum.
        """
        if self.lon is None or self.lat is None:
            raise InvalidInput("this map has no CRS: a QGroundControl plan needs lon/lat", "format")
        rel = altitude == "relative"
        frame, mode = (3, 1) if rel else (0, 2)
        items = []
        for n, w in enumerate(self.waypoints(), start=1):
            alt = float(self.amsl[w]) - (self.home_ground_amsl if rel else 0.0)
            items.append(
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": round(alt, 2),
                    "AltitudeMode": mode,
                    "autoContinue": True,
                    "command": 16,
                    "doJumpId": n,
                    "frame": frame,
                    "params": [0, 0, 0, None, round(float(self.lat[w]), 8), round(float(self.lon[w]), 8),
                               round(alt, 2)],
                    "type": "SimpleItem",
                }
            )
        return {
            "fileType": "Plan",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "groundStation": "QGroundControl",
            "mission": {
                "cruiseSpeed": 15,
                "firmwareType": 12,
                "globalPlanAltitudeMode": mode,
                "hoverSpeed": 5,
                "items": items,
                "plannedHomePosition": [round(float(self.lat[0]), 8), round(float(self.lon[0]), 8),
                                        round(self.home_ground_amsl, 2)],
                "vehicleType": 2,
                "version": 2,
            },
            "rallyPoints": {"points": [], "version": 2},
            "version": 1,
        }

    def to_kml(self) -> str:
        """KML: a LineString through the :meth:`waypoints`, ``altitudeMode`` absolute (AMSL)."""
        if self.lon is None or self.lat is None:
            raise InvalidInput("this map has no CRS: KML needs lon/lat", "format")
        w = self.waypoints()
        coords = " ".join(
            f"{float(self.lon[i]):.8f},{float(self.lat[i]):.8f},{float(self.amsl[i]):.2f}" for i in w
        )
        m = self.metrics
        mol = m["mean_outage_length_m"]
        desc = (
            f"band {self.band}, planner {self.planner}: mean SINR {m['mean_sinr_db']:.2f} dB, outage "
            f"{100 * m['outage_probability']:.2f} %, mean outage length "
            f"{'-' if mol is None else f'{mol:.1f} m'}, length {m['length_m']:.1f} m, "
            f"{m['handovers']} handovers"
        )
        name = escape(f"covpath {self.planner} {self.band} ({self.map_id})")
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n'
            '<kml xmlns="http://www.opengis.net/kml/2.2">\n'
            f"<Document><name>{name}</name>\n"
            f"<Placemark><name>{name}</name><description>{escape(desc)}</description>\n"
            "<LineString><extrude>0</extrude><tessellate>0</tessellate>"
            "<altitudeMode>absolute</altitudeMode>\n"
            f"<coordinates>{coords}</coordinates>\n"
            "</LineString></Placemark>\n</Document>\n</kml>\n"
        )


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
        cells=_cells(cmap),
        metrics=metrics,
        crs_epsg=epsg,
        home_ground_amsl=float(profile.ground[0]),
        expanded=path.expanded,
        grid=np.stack([cols, rows, lv.astype(np.float64)], axis=1) if isinstance(path, VolumePath) else None,
    )


def plan_profile(cmap: CoverageMap, req: PlanRequest) -> tuple[Profile, int, int]:
    """The validated profile of ``req`` (SINR as float32) and its start and goal levels."""
    if req.band not in cmap.bands:
        raise NotFound(f"map {cmap.map_id} has no band {req.band!r}; it has {list(cmap.bands)}", "band")
    start = locate(cmap, req.start, "start")
    goal = locate(cmap, req.goal, "goal")
    prof = cmap.profile(req.band, start, goal, req.constraints)
    prof = replace(prof, sinr=np.ascontiguousarray(prof.sinr, dtype=np.float32))
    ks = endpoint_level(prof, 0, req.start, "start", req.constraints)
    kg = endpoint_level(prof, prof.n - 1, req.goal, "goal", req.constraints)
    return prof, ks, kg


_LEVELS: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def level_rasters(
    cmap: CoverageMap, constraints: FlightConstraints = DEFAULT_CONSTRAINTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ground, lo, hi)`` of every area pixel (:func:`~covpath.planners.caa3d.area_levels`), cached per
    map and constraints (about 5 MB for a 1 km^2 area)."""
    key = (cmap.map_id, constraints.model_dump_json())
    got = _LEVELS.get(key)
    if got is None:
        a = cmap.area
        got = area_levels(lambda c, r: cmap.column_limits(c, r, constraints), cmap.z, (a.row0, a.col0),
                          a.shape)
        if len(_LEVELS) > 8:
            _LEVELS.clear()
        _LEVELS[key] = got
    return got


def plan_space(
    cmap: CoverageMap, band: str, profile: Profile, constraints: FlightConstraints, width: float
) -> Space:
    """The 3D search space of a ``caa3d`` plan: the corridor of ``width`` m around the profile's line."""
    a = cmap.area
    cor = corridor(
        (a.row0, a.col0), level_rasters(cmap, constraints),
        (float(profile.cols[0]), float(profile.rows[0])), (float(profile.cols[-1]), float(profile.rows[-1])),
        width,
    )
    sinr, serving = cmap.columns(band, cor.vol_r, cor.vol_c)  # the corridor's columns, from their chunks
    n = cor.vol_r.shape[0]
    cor = replace(cor, vol_r=np.zeros(n, np.int64), vol_c=np.arange(n, dtype=np.int64))
    return Space(cor, sinr[None], serving[None])


def plan(cmap: CoverageMap, req: PlanRequest) -> PlannedPath:
    """Plan ``req`` on ``cmap`` (see the module docstring).

    Raises
    ------
    NotFound
        The map has no such band.
    OutsideArea, InfeasiblePosition, InvalidInput
        The start or goal is outside the area or not feasible (the error's ``field`` names which).
    NoFeasiblePath
        No feasible path follows the line start -> goal.
    """
    t0 = time.perf_counter()
    prof, ks, kg = plan_profile(cmap, req)
    lo, hi = feasible_band(prof)
    check_passable(prof, lo, hi)
    fn = PLANNERS[req.planner]
    params = req.planner_params
    if getattr(fn, "needs_space", False):
        space = plan_space(cmap, req.band, prof, req.constraints, float(params.corridor_width_m))
        t1 = time.perf_counter()
        path = fn(prof, ks, kg, params, space=space)
    else:
        t1 = time.perf_counter()
        path = fn(prof, ks, kg, params)
    t2 = time.perf_counter()
    if req.planner == "straight":
        ref: float | None = path.length(prof.step)
    else:
        try:
            ref = straight(prof, ks, kg).length(prof.step)
        except NoFeasiblePath:
            ref = None
    out = build_path(cmap, req, prof, path, ref)
    t3 = time.perf_counter()
    out.timings.update({"profile_ms": 1e3 * (t1 - t0), "planner_ms": 1e3 * (t2 - t1),
                        "total_ms": 1e3 * (t3 - t0)})
    return out
