"""Planning a path on a built map: the one planning entry of the API, the CLI and the evaluation.

:func:`plan` takes a :class:`~covpath.request.PlanRequest` (what the HTTP API and the queue carry, JSON
round-trip) and a :class:`~covpath.coverage.CoverageMap`, and returns a :class:`~covpath.path.PlannedPath`:

1. the start and goal :class:`~covpath.request.Position` (map x/y or WGS84 lon/lat; altitude AMSL ``z``,
   above ground ``agl``, or by default the lowest feasible one) are located in the map's grid and
   checked (:meth:`CoverageMap.locate`, :func:`endpoint_level`): outside the area, inside a building,
   in the guard zone of an obstacle, below the minimum height or above the ceiling each raise an
   :class:`~covpath.errors.InvalidInput` subclass naming the field and the reason;
2. the path profile of the band along start -> goal is read (:meth:`CoverageMap.profile`);
3. :func:`run_planner` checks that the feasible voxels connect start and goal
   (:func:`~covpath.planners.check_passable`; else :class:`~covpath.errors.NoFeasiblePath`) and runs the
   registered planner (:data:`~covpath.planners.PLANNERS`), with the 3D corridor of the map's volume
   (:func:`plan_space`) for a planner that ``needs_space``;
4. :func:`~covpath.path.build_path` gives the nodes map coordinates, lon/lat, altitudes AMSL and AGL,
   SINR and serving cell, and the metrics of :mod:`covpath.metrics` (the length normalised by the
   ``straight`` path's);
5. :func:`~covpath.simplify.simplify` picks the mission's waypoints (``req.mission``), which keep the
   flight constraints and the coverage the planner bought.

The evaluation (:mod:`covpath.evaluation`) reads its profiles from whole decoded volumes and calls the
same :func:`run_planner`, so the API and the paper's tables cannot drift apart. Altitudes are metres in
the map's vertical datum (AMSL for real data); a requested altitude is snapped to the nearest feasible
1 m level of the volume.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import replace
from datetime import datetime, timedelta

import numpy as np

from covpath.airspace.route import route_around
from covpath.airspace.space import Airspace, compile_airspace
from covpath.airspace.zones import ZoneSet
from covpath.coverage import CoverageMap
from covpath.errors import InfeasiblePosition, InputTooLarge, InvalidInput, NoFeasiblePath, NotFound
from covpath.frozen import Frozen
from covpath.path import PlannedPath, build_path
from covpath.planners import (
    PLANNERS,
    ProfilePath,
    VolumePath,
    check_passable,
    feasible_band,
    passable,
    straight,
)
from covpath.planners._search import Space, area_levels, corridor, route_corridor
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints, Profile
from covpath.request import PlanRequest, Position
from covpath.simplify import simplify

__all__ = [
    "endpoint_level",
    "level_rasters",
    "plan",
    "plan_profile",
    "plan_space",
    "run_planner",
]


# -- endpoints -----------------------------------------------------------------------------------------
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


# -- profile and 3D space ------------------------------------------------------------------------------
def _zone_names(zones: Sequence) -> str:  # noqa: ANN001 - PlacedZone
    return "; ".join(pz.zone.describe() for pz in zones)


def _check_endpoint_zones(cmap: CoverageMap, req: PlanRequest, airspace: Airspace, name: str,
                          at: tuple[float, float]) -> None:
    """:class:`InfeasiblePosition` naming the zone when endpoint ``name`` lies in a zone: its whole
    column (field ``name``), or its requested altitude (``name.z`` / ``name.agl``)."""
    pos = getattr(req, name)
    cols, rows = np.array([at[0]]), np.array([at[1]])
    ground, _s, floor, ceiling = cmap.column_limits(cols, rows, req.constraints)
    _f, _c, closed = airspace.apply(cols, rows, floor, ceiling)
    if closed[0] >= 0:
        zone = airspace.zones[int(closed[0])].zone
        raise InfeasiblePosition(f"the {name} is inside {zone.describe()}", name)
    if pos.z is None and pos.agl is None:
        return
    alt = float(pos.z) if pos.z is not None else float(ground[0]) + float(pos.agl)
    hit = airspace.violations(cols, rows, np.array([alt]), buffered=True)
    if hit:
        fname = f"{name}.z" if pos.z is not None else f"{name}.agl"
        raise InfeasiblePosition(f"{alt:.1f} m is inside {hit[0][1].zone.describe()} (or its "
                                 f"{airspace.buffer_m:g} m buffer)", fname)


def _blocking(cmap: CoverageMap, prof: Profile, req: PlanRequest, airspace: Airspace) -> list:
    """The zones that close columns of ``prof`` (in order along it)."""
    _g, _s, floor, ceiling = cmap.column_limits(prof.cols, prof.rows, req.constraints)
    _f, _c, closed = airspace.apply(prof.cols, prof.rows, floor, ceiling)
    got = airspace.blocking(closed)
    if got:
        return got
    # no column closed by a zone alone: the zones that touch the profile where it is cut
    hit = set()
    for j, pz in enumerate(airspace.zones):
        if pz.at(prof.cols, prof.rows)[0].any():
            hit.add(j)
    return [airspace.zones[j] for j in sorted(hit)]


def plan_profile(cmap: CoverageMap, req: PlanRequest, airspace: Airspace | None = None
                 ) -> tuple[Profile, int, int, tuple[tuple[float, float], ...]]:
    """The validated profile of ``req`` (SINR as float32), its start and goal levels and the route's inner
    points (grid ``(col, row)``; empty for the straight line start -> goal).

    The ground track is ``req.route`` when given; else the line start -> goal when it is passable with
    the zones of ``airspace`` taken out, else a route around them
    (:func:`covpath.airspace.route.route_around`).
    """
    if req.band not in cmap.bands:
        raise NotFound(f"map {cmap.map_id} has no band {req.band!r}; it has {list(cmap.bands)}", "band")
    start = cmap.locate(req.start, "start")
    goal = cmap.locate(req.goal, "goal")
    via = tuple(cmap.locate(p, f"route[{i}]") for i, p in enumerate(req.route))
    if airspace:
        _check_endpoint_zones(cmap, req, airspace, "start", start)
        _check_endpoint_zones(cmap, req, airspace, "goal", goal)
    prof = cmap.profile(req.band, start, goal, req.constraints, airspace, via)
    if airspace and not passable(*feasible_band(prof)):
        blockers = _blocking(cmap, prof, req, airspace)
        if via:
            raise NoFeasiblePath(f"the given route crosses {_zone_names(blockers)}; no feasible height "
                                 "there" if blockers else "the given route has no feasible heights")
        _ground, lo, hi = level_rasters(cmap, req.constraints, airspace)
        a = cmap.area
        try:
            track = route_around(lo, hi, (a.row0, a.col0), start, goal)
        except NoFeasiblePath:
            raise NoFeasiblePath(f"no route around {_zone_names(blockers)}: the zones and the flight "
                                 "constraints close every ground track from the start to the goal") from None
        via = tuple(track[1:-1])
        prof = cmap.profile(req.band, start, goal, req.constraints, airspace, via)
        if not passable(*feasible_band(prof)):  # the smoothed track clipped a corner: the cells' own path
            track = route_around(lo, hi, (a.row0, a.col0), start, goal, smooth=False)
            via = tuple(track[1:-1])
            prof = cmap.profile(req.band, start, goal, req.constraints, airspace, via)
    prof = replace(prof, sinr=np.ascontiguousarray(prof.sinr, dtype=np.float32))
    ks = endpoint_level(prof, 0, req.start, "start", req.constraints)
    kg = endpoint_level(prof, prof.n - 1, req.goal, "goal", req.constraints)
    return prof, ks, kg, via


_LEVELS: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_ZONE_LEVELS: OrderedDict[tuple[str, str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()


def level_rasters(
    cmap: CoverageMap, constraints: FlightConstraints = DEFAULT_CONSTRAINTS, airspace: Airspace | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ground, lo, hi)`` of every area pixel (:func:`~covpath.planners._search.area_levels`), cached per
    map and constraints (about 5 MB for a 1 km^2 area); with ``airspace``, those rasters with its zones
    taken out (:meth:`~covpath.airspace.space.Airspace.apply_levels`), the last 8 kept."""
    a = cmap.area
    if airspace:  # the zones taken out of the map's own rasters, window by window (~ms a zone)
        zkey = (cmap.map_id, constraints.model_dump_json(), airspace.key)
        got = _ZONE_LEVELS.get(zkey)
        if got is None:
            ground, lo, hi = level_rasters(cmap, constraints)
            lo, hi = airspace.apply_levels(lo, hi, cmap.z, (a.row0, a.col0))
            got = _ZONE_LEVELS[zkey] = (ground, lo, hi)
            while len(_ZONE_LEVELS) > 8:
                _ZONE_LEVELS.popitem(last=False)
        else:
            _ZONE_LEVELS.move_to_end(zkey)
        return got
    key = (cmap.map_id, constraints.model_dump_json())
    got = _LEVELS.get(key)
    if got is None:
        got = area_levels(lambda c, r: cmap.column_limits(c, r, constraints), cmap.z, (a.row0, a.col0),
                          a.shape)
        if len(_LEVELS) > 8:
            _LEVELS.clear()
        _LEVELS[key] = got
    return got


def plan_space(
    cmap: CoverageMap, band: str, profile: Profile, constraints: FlightConstraints, width: float,
    lattice_m: int = 1, max_nodes: int | None = None, airspace: Airspace | None = None,
    via: tuple[tuple[float, float], ...] = (),
) -> Space:
    """The 3D search space of a ``caa3d`` plan: the corridor of ``width`` m around the profile's line, or
    around its route through ``via`` (:func:`~covpath.planners._search.route_corridor`), zones of
    ``airspace`` taken out.

    With ``max_nodes``, a corridor whose search would visit more than about ``max_nodes`` nodes (its
    feasible voxels / ``lattice_m^3``; an estimate: a lattice with no path falls back to every voxel) is
    refused with :class:`InputTooLarge` before its columns are read.
    """
    a = cmap.area
    ends = ((float(profile.cols[0]), float(profile.rows[0])),
            (float(profile.cols[-1]), float(profile.rows[-1])))
    rasters = level_rasters(cmap, constraints, airspace)
    if via:
        cor = route_corridor((a.row0, a.col0), rasters, np.array([ends[0], *via, ends[1]]), width)
    else:
        cor = corridor((a.row0, a.col0), rasters, ends[0], ends[1], width)
    if max_nodes is not None:
        voxels = int(np.maximum(cor.hi - cor.lo + 1, 0).sum())
        nodes = voxels / float(lattice_m) ** 3
        if nodes > max_nodes:
            raise InputTooLarge(
                f"the search would visit about {nodes:.3g} nodes ({voxels:.3g} feasible voxels in the "
                f"{width:g} m corridor, lattice {lattice_m} m); the limit is {max_nodes:.3g}: a narrower "
                "corridor_width_m or a larger lattice_m", "params.corridor_width_m")
    sinr, serving = cmap.columns(band, cor.vol_r, cor.vol_c)  # the corridor's columns, from their chunks
    n = cor.vol_r.shape[0]
    cor = replace(cor, vol_r=np.zeros(n, np.int64), vol_c=np.arange(n, dtype=np.int64))
    return Space(cor, sinr[None], serving[None])


# -- the entry -----------------------------------------------------------------------------------------
def run_planner(
    profile: Profile, start_level: int, goal_level: int, planner: str, params: Frozen,
    space: Callable[[Frozen], Space] | None = None,
) -> ProfilePath | VolumePath:
    """Run the registered ``planner`` with ``params`` on ``profile`` from ``start_level`` to ``goal_level``.

    Raises :class:`NoFeasiblePath` when the feasible voxels of the profile do not connect start and goal
    (every profile planner checks that itself; for a planner that searches a 3D corridor it is checked
    here, so that its error names the same place on the line). A planner that ``needs_space`` gets
    ``space(params)``, the 3D corridor of its ``corridor_width_m`` (:func:`plan_space`); without ``space``
    it runs on the profile alone.
    """
    spec = PLANNERS[planner]
    if spec.needs_space and space is not None:
        check_passable(profile, *feasible_band(profile))
        return spec(profile, start_level, goal_level, params, space=space(params))
    return spec(profile, start_level, goal_level, params)


def flight_seconds(path: PlannedPath) -> float:
    """The flight time of ``path`` as the vehicle flies it (:func:`covpath.vehicle.fly` with
    ``mission.vehicle``): take-off from the ground, the mission's waypoints (every node when it has no
    mission), landing."""
    from covpath.vehicle import VEHICLES, fly

    opts = path.request.mission
    nodes = path.mission.nodes if path.mission is not None else np.arange(path.n_nodes)
    pts = np.stack([path.x[nodes], path.y[nodes], path.amsl[nodes]], axis=1)
    ground0, ground1 = float(path.amsl[0] - path.agl[0]), float(path.amsl[-1] - path.agl[-1])
    return fly(pts, opts.speed_mps, VEHICLES[opts.vehicle], ground0, ground1, 50.0, 60.0).duration_s


def _window(req: PlanRequest, seconds: float) -> tuple[datetime | None, datetime | None]:
    dep = req.mission.departure
    if dep is None:
        return None, None
    buf = timedelta(seconds=float(req.mission.time_buffer_s))
    return dep - buf, dep + timedelta(seconds=seconds) + buf


def _zone_sets(req: PlanRequest, zone_sets: Sequence[tuple[str, ZoneSet]]) -> list[tuple[str, ZoneSet]]:
    have = dict(zone_sets)
    missing = [z for z in req.zones if z not in have]
    if missing:
        raise NotFound(f"no zone set {missing[0]!r}", "zones")
    return [(z, have[z]) for z in dict.fromkeys(req.zones)]


def plan(cmap: CoverageMap, req: PlanRequest, max_search_nodes: int | None = None,
         zone_sets: Sequence[tuple[str, ZoneSet]] = (),
         obstacles: Sequence[tuple[str, ZoneSet]] = ()) -> PlannedPath:
    """Plan ``req`` on ``cmap`` (see the module docstring); ``max_search_nodes`` bounds the estimated work
    of a 3D search (:func:`plan_space`); ``zone_sets``: ``(id, set)`` of the zone sets ``req.zones``
    names (:meth:`covpath.store.Store.get_zones`); ``obstacles``: more zone sets that count as if named
    (the other flights of a fleet, :mod:`covpath.fleet`).

    With zones and a departure time, a time-limited zone counts when it is active at some instant of the
    flight, from departure minus ``time_buffer_s`` to the landing plus ``time_buffer_s``: the flight time
    is first taken as twice the direct distance at the mission's speed plus a 120 m climb and descent;
    when the planned flight (:func:`flight_seconds`) is longer, it is planned again with 1.25 times its
    time (at most 4 times in all). Without a departure every time-limited zone counts.

    Raises
    ------
    NotFound
        The map has no such band, or a zone set is missing.
    OutsideArea, InfeasiblePosition, InvalidInput
        The start, goal or a route point is outside the area or not feasible (inside a zone included; the
        error's ``field`` names which).
    NoFeasiblePath
        No feasible path follows the line (or route) start -> goal; with zones, the blocking zones named.
    InputTooLarge
        A 3D search over ``max_search_nodes`` (field ``params.corridor_width_m``).
    """
    t0 = time.perf_counter()
    sets = [*_zone_sets(req, zone_sets), *obstacles]
    if not sets:
        return _plan_once(cmap, req, max_search_nodes, None, t0)
    a, b = cmap.locate(req.start, "start"), cmap.locate(req.goal, "goal")
    guess = 2.0 * float(np.hypot(a[0] - b[0], a[1] - b[1])) / float(req.mission.speed_mps) + 2 * 120 / 3.0
    for _attempt in range(4):
        w0, w1 = _window(req, guess)
        airspace = compile_airspace(cmap.city, sets, req.authorisations, w0, w1, req.zone_buffer_m)
        out = _plan_once(cmap, req, max_search_nodes, airspace, t0)
        need = flight_seconds(out)
        if w0 is None or need <= guess:
            return out
        guess = 1.25 * need
    return out


def _plan_once(cmap: CoverageMap, req: PlanRequest, max_search_nodes: int | None,
               airspace: Airspace | None, t0: float) -> PlannedPath:
    prof, ks, kg, via = plan_profile(cmap, req, airspace)
    params = req.planner_params
    space = None
    if PLANNERS[req.planner].needs_space:  # read the corridor's columns before the planner's clock starts
        check_passable(prof, *feasible_band(prof))  # a blocked line needs no corridor
        sp = plan_space(cmap, req.band, prof, req.constraints, float(params.corridor_width_m),
                        int(getattr(params, "lattice_m", 1)), max_search_nodes, airspace, via)
        space = lambda _params: sp  # noqa: E731
    t1 = time.perf_counter()
    path = run_planner(prof, ks, kg, req.planner, params, space)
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
    try:
        mission = simplify(cmap, out, None if via else prof, req.mission.tolerance_m, req.mission.max_items,
                           airspace)
        out = replace(out, mission=mission)
    except InvalidInput as e:  # no mission within max_items: the mission formats say so, the path stands
        out = replace(out, mission_error=e)
    if airspace is not None or via:
        out.metrics["airspace"] = airspace_summary(cmap, out, prof, airspace, via)
    t4 = time.perf_counter()
    out.timings.update({"profile_ms": 1e3 * (t1 - t0), "planner_ms": 1e3 * (t2 - t1),
                        "mission_ms": 1e3 * (t4 - t3), "total_ms": 1e3 * (t4 - t0)})
    return out


def airspace_summary(cmap: CoverageMap, path: PlannedPath, prof: Profile, airspace: Airspace | None,
                     via: tuple[tuple[float, float], ...]) -> dict:
    """What the zones did to a path: the zones enforced and ignored (and why), the ground track's route
    points (map x/y) and its length against the direct line, and the nodes inside a zone (checked with
    the zones' exact shapes at every node; 0 unless a planner broke the rules)."""
    x, y = cmap.city.grid_to_xy(np.asarray([p[0] for p in via]), np.asarray([p[1] for p in via]))
    track = float(prof.step) * (prof.n - 1)
    direct = float(np.hypot(prof.cols[-1] - prof.cols[0], prof.rows[-1] - prof.rows[0]))
    out: dict = {"route": [[round(float(a), 2), round(float(b), 2)] for a, b in zip(x, y, strict=True)],
                 "track_length_m": round(track, 2), "direct_length_m": round(direct, 2)}
    if airspace is not None:
        col, row = cmap.city.xy_to_grid(path.x, path.y)
        bad = airspace.violations(np.asarray(col), np.asarray(row), path.amsl)
        out.update({
            "zones": [f"{pz.set_id}/{pz.zone.id}" for pz in airspace.zones],
            "ignored": [{"zone": z.id, "why": why} for z, why in airspace.ignored],
            "buffer_m": airspace.buffer_m,
            "window": None if airspace.t0 is None else [airspace.t0.isoformat(), airspace.t1.isoformat()],
            "violations": len(bad),
        })
    return out
