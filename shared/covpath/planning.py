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
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from covpath.city import Frozen
from covpath.coverage import CoverageMap
from covpath.errors import InfeasiblePosition, InputTooLarge, InvalidInput, NoFeasiblePath, NotFound
from covpath.path import PlannedPath, build_path
from covpath.planners import PLANNERS, ProfilePath, VolumePath, check_passable, feasible_band, straight
from covpath.planners._search import Space, area_levels, corridor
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
def plan_profile(cmap: CoverageMap, req: PlanRequest) -> tuple[Profile, int, int]:
    """The validated profile of ``req`` (SINR as float32) and its start and goal levels."""
    if req.band not in cmap.bands:
        raise NotFound(f"map {cmap.map_id} has no band {req.band!r}; it has {list(cmap.bands)}", "band")
    start = cmap.locate(req.start, "start")
    goal = cmap.locate(req.goal, "goal")
    prof = cmap.profile(req.band, start, goal, req.constraints)
    prof = replace(prof, sinr=np.ascontiguousarray(prof.sinr, dtype=np.float32))
    ks = endpoint_level(prof, 0, req.start, "start", req.constraints)
    kg = endpoint_level(prof, prof.n - 1, req.goal, "goal", req.constraints)
    return prof, ks, kg


_LEVELS: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def level_rasters(
    cmap: CoverageMap, constraints: FlightConstraints = DEFAULT_CONSTRAINTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ground, lo, hi)`` of every area pixel (:func:`~covpath.planners._search.area_levels`), cached per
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
    cmap: CoverageMap, band: str, profile: Profile, constraints: FlightConstraints, width: float,
    lattice_m: int = 1, max_nodes: int | None = None,
) -> Space:
    """The 3D search space of a ``caa3d`` plan: the corridor of ``width`` m around the profile's line.

    With ``max_nodes``, a corridor whose search would visit more than about ``max_nodes`` nodes (its
    feasible voxels / ``lattice_m^3``; an estimate: a lattice with no path falls back to every voxel) is
    refused with :class:`InputTooLarge` before its columns are read.
    """
    a = cmap.area
    cor = corridor(
        (a.row0, a.col0), level_rasters(cmap, constraints),
        (float(profile.cols[0]), float(profile.rows[0])), (float(profile.cols[-1]), float(profile.rows[-1])),
        width,
    )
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


def plan(cmap: CoverageMap, req: PlanRequest, max_search_nodes: int | None = None) -> PlannedPath:
    """Plan ``req`` on ``cmap`` (see the module docstring); ``max_search_nodes`` bounds the estimated work
    of a 3D search (:func:`plan_space`).

    Raises
    ------
    NotFound
        The map has no such band.
    OutsideArea, InfeasiblePosition, InvalidInput
        The start or goal is outside the area or not feasible (the error's ``field`` names which).
    NoFeasiblePath
        No feasible path follows the line start -> goal.
    InputTooLarge
        A 3D search over ``max_search_nodes`` (field ``params.corridor_width_m``).
    """
    t0 = time.perf_counter()
    prof, ks, kg = plan_profile(cmap, req)
    params = req.planner_params
    space = None
    if PLANNERS[req.planner].needs_space:  # read the corridor's columns before the planner's clock starts
        check_passable(prof, *feasible_band(prof))  # a blocked line needs no corridor
        sp = plan_space(cmap, req.band, prof, req.constraints, float(params.corridor_width_m),
                        int(getattr(params, "lattice_m", 1)), max_search_nodes)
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
        out = replace(out, mission=simplify(cmap, out, prof, req.mission.tolerance_m, req.mission.max_items))
    except InvalidInput as e:  # no mission within max_items: the mission formats say so, the path stands
        out = replace(out, mission_error=e)
    t4 = time.perf_counter()
    out.timings.update({"profile_ms": 1e3 * (t1 - t0), "planner_ms": 1e3 * (t2 - t1),
                        "mission_ms": 1e3 * (t4 - t3), "total_ms": 1e3 * (t4 - t0)})
    return out
