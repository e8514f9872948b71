"""Strategic deconfliction of a fleet: prioritised planning in space-time (ASTM F3548-21 section 4.3's
"operational intents shall not intersect"), coverage-aware.

Every flight is represented by its 4D volumes (:func:`pieces`): the flight as the vehicle flies it
(:mod:`covpath.vehicle`), cut into pieces of at most ``volume_s`` seconds, each the piece's track buffered
by ``lateral_m`` (a polygon in the map's CRS), its altitudes +- ``vertical_m`` (the map's datum) and its
times +- ``time_s``: exactly the volumes of the operational intent it files. Two volumes *conflict* when
their polygons intersect, their altitude intervals overlap and their time intervals overlap; two
flights conflict when any of their volumes do.

The strategy (:func:`plan_fleet`), missions taken by priority (highest first; then earliest departure,
then id), each against everything accepted before it and the other operators' intents:

1. **alone**: the mission planned by itself at its earliest departure (with the static zones); this is
   also the reference its price is measured against;
2. **delay**: the same path at later departures, every ``departure_step_s`` up to ``latest``, until its
   volumes conflict with none (the path is re-planned where a time-limited zone differs at that time);
3. **layer**: the mission planned with its floor raised to each of :data:`LAYERS_AGL` (50, 80 m above
   the ground: above the flights that cruise low), at each departure of the window;
4. **re-route**: at up to :data:`REROUTE_TRIES` departures spread over the window, the path planned
   with every volume active during the flight as a forbidden zone (its polygon widened by ``lateral_m``
   + 1 m, its altitudes by ``vertical_m`` + 1 m, its times by ``time_s`` + 1 s, so the new volumes
   cannot touch it): the planners route around it (a detour, or a climb or descent over or under it: a
   change of altitude layer) as they route around any zone;
5. otherwise the mission is not planned, with the flights whose volumes blocked its departures
   (``blocked_by``).

With ``max_uavs_per_cell``, a flight is also refused while it would make more than that many UAVs be
served by one cell in one ``slot_s`` slot (the serving cell of each sample of the flight); delays then
resolve it. What it guarantees: the output is conflict-free (every accepted flight is checked against
every earlier one and every external intent; :func:`conflicts` checks the whole output again), every
path respects every zone as :func:`covpath.planning.plan` does, and the cell limit holds. It is not
optimal (a mission never displaces an earlier one) and not complete (a mission refused could fly if
others moved).

Re-planning (:func:`plan_fleet` with ``previous``): a mission whose previous flight is still
conflict-free against the flights accepted before it (and still inside its window) keeps it without any
planning; only the others are planned again. Cancelling a mission re-plans nothing; delaying or adding
one re-plans that one and those it then blocks.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import shapely
from shapely import STRtree
from shapely.geometry import LineString, Point

from covpath.airspace.zones import TimeWindow, Zone, ZoneSet
from covpath.coverage import CoverageMap
from covpath.errors import CovpathError, InvalidInput, NoFeasiblePath
from covpath.fleet.model import FleetMission, FleetRequest, Separation
from covpath.path import PlannedPath
from covpath.request import PlanRequest
from covpath.vehicle import VEHICLES, Flight, fly

REROUTE_TRIES = 8
"""Departures of the window at which a mission is re-routed around the others, at most."""
LAYERS_AGL = (50.0, 80.0)
"""The altitude layers tried (the flight's floor raised to each, m above ground), lowest first."""

__all__ = ["LAYERS_AGL", "REROUTE_TRIES", "FleetResult", "MissionResult", "Volume", "conflicts", "pieces",
           "plan_fleet"]


@dataclass(frozen=True)
class Volume:
    """A 4D volume: polygon in the map's CRS, altitudes ``lo``..``hi`` (the map's datum, m), times
    ``t0``..``t1``, and whose it is (``owner``: a mission id, or ``intent:<set id>/<zone id>``)."""

    polygon: shapely.Geometry
    lo: float
    hi: float
    t0: datetime
    t1: datetime
    owner: str


def pieces(flight: Flight, departure: datetime, sep: Separation, owner: str) -> list[Volume]:
    """The volumes of ``flight`` leaving at ``departure`` (see the module docstring); the polygons are
    the tracks simplified within 0.25 m and buffered by ``lateral_m`` + 0.25 m."""
    t, n = flight.t, len(flight.t)
    bounds = []
    i = 0
    while i < n - 1:
        j = int(np.searchsorted(t, t[i] + sep.volume_s, side="right")) - 1
        j = min(max(j, i + 1), n - 1)
        bounds.append((i, j))
        i = j
    out = []
    for i, j in bounds or [(0, 0)]:
        xy = np.stack([flight.x[i : j + 1], flight.y[i : j + 1]], axis=1)
        distinct = bool(np.ptp(xy, axis=0).max() > 1e-3)
        geom = LineString(xy).simplify(0.25) if distinct else Point(xy[0])
        poly = geom.buffer(max(sep.lateral_m, 0.5) + 0.25, quad_segs=4)
        z = flight.z[i : j + 1]
        out.append(Volume(poly, float(z.min()) - sep.vertical_m, float(z.max()) + sep.vertical_m,
                          departure + timedelta(seconds=float(t[i]) - sep.time_s),
                          departure + timedelta(seconds=float(t[j]) + sep.time_s), owner))
    return out


class _Index:
    """The accepted volumes, spatially indexed (rebuilt lazily after additions)."""

    def __init__(self) -> None:
        self.volumes: list[Volume] = []
        self._tree: STRtree | None = None

    def add(self, vols: Sequence[Volume]) -> None:
        self.volumes.extend(vols)
        self._tree = None

    def hits(self, vols: Sequence[Volume]) -> list[tuple[Volume, Volume]]:
        if not self.volumes or not vols:
            return []
        if self._tree is None:
            self._tree = STRtree([v.polygon for v in self.volumes])
        out = []
        for v in vols:
            for k in self._tree.query(v.polygon, predicate="intersects"):
                w = self.volumes[int(k)]
                if w.owner != v.owner and w.lo <= v.hi and v.lo <= w.hi and w.t0 <= v.t1 and v.t0 <= w.t1:
                    out.append((v, w))
        return out


def conflicts(volumes: Sequence[Volume], external: Sequence[Volume] = ()) -> list[tuple[Volume, Volume]]:
    """Every pair of volumes of different owners that intersect in space, altitude and time, among
    ``volumes`` and between them and ``external`` (other operators' volumes are not checked against each
    other: their conflicts are not ours)."""
    idx = _Index()
    idx.add([*volumes, *external])
    seen = set()
    out = []
    for v, w in idx.hits(volumes):
        key = tuple(sorted((id(v), id(w))))
        if key not in seen:
            seen.add(key)
            out.append((v, w))
    return out


@dataclass
class MissionResult:
    """What became of one mission: ``status`` ``planned`` (``how``: ``alone``, ``delayed``, ``layer``,
    ``rerouted``, ``kept`` from a previous run) or ``unplanned`` (``reason``, ``blocked_by``)."""

    id: str
    status: str
    how: str | None = None
    departure: datetime | None = None
    path: PlannedPath | None = None
    flight: Flight | None = None
    volumes: list[Volume] = field(default_factory=list)
    serving: np.ndarray | None = None
    reason: str | None = None
    blocked_by: list[str] = field(default_factory=list)
    alone: dict[str, Any] | None = None
    price: dict[str, Any] | None = None
    plans: int = 0


@dataclass
class FleetResult:
    """The fleet: one :class:`MissionResult` per mission (request order), the external intents' volumes,
    the cell load and timings."""

    results: list[MissionResult]
    external: list[Volume]
    cell_load: dict[str, Any]
    timings: dict[str, float]
    request: FleetRequest

    def by_id(self) -> dict[str, MissionResult]:
        return {r.id: r for r in self.results}


def _request(fr: FleetRequest, m: FleetMission, i: int, departure: datetime,
             layer_agl: float | None = None) -> PlanRequest:
    sep = fr.separation
    cons = fr.constraints
    if layer_agl is not None:  # cruise in a higher layer: the floor raised to it
        cons = cons.model_copy(update={"min_agl": max(cons.min_agl, layer_agl)})
    body = {"band": fr.band, "planner": m.planner, "params": m.params, "start": m.start, "goal": m.goal,
            "route": m.route, "zones": fr.zones, "authorisations": fr.authorisations, "constraints": cons,
            "mission": {"speed_mps": m.speed_mps, "departure": departure, "vehicle": m.vehicle,
                        "lateral_buffer_m": sep.lateral_m, "vertical_buffer_m": sep.vertical_m,
                        "time_buffer_s": sep.time_s, "volume_s": sep.volume_s, "end": "land"}}
    try:
        return PlanRequest.parse(body)
    except InvalidInput as e:
        raise InvalidInput(e.reason, f"missions[{i}].{e.field}" if e.field else f"missions[{i}]") from None


def _fly(path: PlannedPath, m: FleetMission) -> Flight:
    nodes = path.mission.nodes if path.mission is not None else np.arange(path.n_nodes)
    pts = np.stack([path.x[nodes], path.y[nodes], path.amsl[nodes]], axis=1)
    g0, g1 = float(path.amsl[0] - path.agl[0]), float(path.amsl[-1] - path.agl[-1])
    return fly(pts, m.speed_mps, VEHICLES[m.vehicle], g0, g1)


def _serving(cmap: CoverageMap, band: str, fl: Flight) -> np.ndarray:
    col, row = cmap.city.xy_to_grid(fl.x, fl.y)
    return cmap.at_points(band, col, row, fl.z)[1].astype(np.int64)


class _Load:
    """UAVs per (cell, slot): each flight counts once in every slot and cell it is served by."""

    def __init__(self, origin: datetime, slot_s: float) -> None:
        self.origin, self.slot_s = origin, slot_s
        self.count: dict[tuple[int, int], int] = {}

    def keys(self, departure: datetime, fl: Flight, serving: np.ndarray) -> set[tuple[int, int]]:
        t = (departure - self.origin).total_seconds() + fl.t
        slots = np.floor(t / self.slot_s).astype(np.int64)
        ok = serving >= 0
        return set(zip(serving[ok].tolist(), slots[ok].tolist(), strict=True))

    def fits(self, keys: set[tuple[int, int]], limit: int | None) -> bool:
        return limit is None or all(self.count.get(k, 0) < limit for k in keys)

    def add(self, keys: set[tuple[int, int]]) -> None:
        for k in keys:
            self.count[k] = self.count.get(k, 0) + 1


def _obstacles(cmap: CoverageMap, vols: Sequence[Volume], sep: Separation, owner: str) -> tuple[str, ZoneSet]:
    """The volumes of one owner as a zone set that keeps a new flight's volumes off them."""
    epsg = int(cmap.city.meta.crs_epsg)
    zones = []
    for k, v in enumerate(vols):
        poly = v.polygon.buffer(sep.lateral_m + 1.0, quad_segs=4)
        ring = tuple((round(float(a), 3), round(float(b), 3)) for a, b in poly.exterior.coords)
        win = TimeWindow(start=v.t0 - timedelta(seconds=sep.time_s + 1.0),
                         end=v.t1 + timedelta(seconds=sep.time_s + 1.0))
        zones.append(Zone(id=f"{owner}#{k}", polygons=((ring,),), lower_m=v.lo - sep.vertical_m - 1.0,
                          lower_ref="AMSL", upper_m=v.hi + sep.vertical_m + 1.0, upper_ref="AMSL",
                          windows=(win,)))
    zs = ZoneSet(name=f"flight {owner}", crs_epsg=epsg, zones=tuple(zones))
    return zs.zone_set_id, zs


_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_END = datetime(2200, 1, 1, tzinfo=UTC)


def _external(cmap: CoverageMap, sets: Sequence[tuple[str, ZoneSet]]) -> list[Volume]:
    """Other operators' intents (zone sets read from F3548 documents) as volumes in the map's frame
    (WGS 84 altitudes through the geoid, :mod:`covpath.airspace.space`)."""
    from covpath.airspace.space import compile_airspace

    out: list[Volume] = []
    for pz in compile_airspace(cmap.city, sets, (), None, None, 0.0).zones:
        geom = shapely.transform(pz.shape,
                                 lambda cr: np.stack(cmap.city.grid_to_xy(cr[:, 0], cr[:, 1]), axis=1))
        w = pz.zone.windows[0] if pz.zone.windows else TimeWindow()
        out.append(Volume(geom, float(pz.lower.min()), float(pz.upper.max()), w.start or _EPOCH,
                          w.end or _END, f"intent:{pz.set_id}/{pz.zone.id}"))
    return out


def _summary(p: PlannedPath, fl: Flight) -> dict[str, Any]:
    m = p.metrics
    return {"length_m": round(float(m["length_m"]), 1), "outage_probability": m["outage_probability"],
            "mean_sinr_db": round(float(m["mean_sinr_db"]), 3), "flight_s": round(fl.duration_s, 1)}


def plan_fleet(
    cmap: CoverageMap, req: FleetRequest, zone_sets: Sequence[tuple[str, ZoneSet]] = (),
    previous: FleetResult | None = None, progress: Callable[[int, int], None] | None = None,
) -> FleetResult:
    """Deconflict the fleet ``req`` on ``cmap`` (see the module docstring). ``zone_sets``: ``(id, set)``
    of the sets ``req.zones`` names. ``previous``: a result to re-plan from (missions whose flight still
    fits keep it). Raises :class:`InvalidInput` naming the mission and field for a request that cannot be
    planned as given (a bad planner parameter, an intent in another format)."""
    from covpath.planning import plan

    t_start = time.perf_counter()
    sep = req.separation
    intent_sets = req.intent_sets()
    static = [(z, zs) for z, zs in zone_sets if z in req.zones]
    external = _external(cmap, [*zone_sets_of(zone_sets, req.zones, intents_only=True), *intent_sets])
    idx = _Index()
    idx.add(external)
    obstacles: list[tuple[str, ZoneSet]] = []
    for owner in dict.fromkeys(v.owner for v in external):  # the re-route keeps clear of them too
        obstacles.append(_obstacles(cmap, [v for v in external if v.owner == owner], sep,
                                    owner.replace(":", "-").replace("/", "-")))
    origin = min(m.earliest for m in req.missions)
    load = _Load(origin, req.slot_s)
    order = sorted(range(len(req.missions)),
                   key=lambda i: (-req.missions[i].priority, req.missions[i].earliest, req.missions[i].id))
    prev = previous.by_id() if previous is not None else {}
    before_req = {m.id: m for m in previous.request.missions} if previous is not None else {}
    # flights that are not what they were: removed, added or changed missions, and (as we go) any whose
    # result changes; a mission refused before is tried again only when one of its blockers is among them
    changed = {i for i in before_req if i not in {m.id for m in req.missions}}
    results: dict[int, MissionResult] = {}
    for done, i in enumerate(order):
        m = req.missions[i]
        old = prev.get(m.id) if before_req.get(m.id) == m else None
        if old is None:
            changed.add(m.id)
        res = _plan_one(cmap, req, m, i, static, idx, load, obstacles, old, changed, plan)
        if old is not None and (res.status != old.status or res.departure != old.departure
                                or res.path is not old.path):
            changed.add(m.id)
        results[i] = res
        if res.status == "planned":
            idx.add(res.volumes)
            load.add(load.keys(res.departure, res.flight, res.serving))
            obstacles.append(_obstacles(cmap, res.volumes, sep, m.id))
        if progress is not None:
            progress(done + 1, len(order))
    out = [results[i] for i in range(len(req.missions))]
    counts = list(load.count.values())
    cell_load = {"slot_s": req.slot_s, "max_uavs_per_cell": req.max_uavs_per_cell,
                 "peak": max(counts) if counts else 0,
                 "slots": [{"cell": cmap.cells[c] if 0 <= c < len(cmap.cells) else str(c),
                            "slot_start": (origin + timedelta(seconds=s * req.slot_s)).isoformat(), "uavs": n}
                           for (c, s), n in sorted(load.count.items(), key=lambda kv: (kv[0][1], kv[0][0]))
                           if n > 1]}
    return FleetResult(out, external, cell_load, {"total_s": round(time.perf_counter() - t_start, 3)}, req)


def zone_sets_of(zone_sets: Sequence[tuple[str, ZoneSet]], ids: Sequence[str],
                 intents_only: bool = False) -> list[tuple[str, ZoneSet]]:
    """The sets of ``zone_sets`` named in ``ids`` (only those read from F3548 documents with
    ``intents_only``: other operators' intents are volumes to deconflict from, not only zones)."""
    return [(z, zs) for z, zs in zone_sets if z in ids and (not intents_only or zs.source == "f3548")]


def _plan_one(cmap: CoverageMap, fr: FleetRequest, m: FleetMission, i: int, static: list, idx: _Index,
              load: _Load, obstacles: list, before: MissionResult | None, changed: set[str],
              plan: Callable) -> MissionResult:
    sep = fr.separation
    limit = fr.max_uavs_per_cell
    res = MissionResult(m.id, "unplanned")

    flights: dict[int, tuple[Flight, np.ndarray]] = {}
    blockers: set[str] = set()

    def attempt(path: PlannedPath, dep: datetime) -> tuple[list[Volume], Flight, np.ndarray] | None:
        if id(path) not in flights:  # the same path at another departure: the same flight, shifted
            fl = _fly(path, m)
            flights[id(path)] = (fl, _serving(cmap, fr.band, fl))
        fl, serving = flights[id(path)]
        vols = pieces(fl, dep, sep, m.id)
        hits = idx.hits(vols)
        blockers.update(w.owner for _v, w in hits)
        if hits or not load.fits(load.keys(dep, fl, serving), limit):
            return None
        return vols, fl, serving

    def accept(how: str, path: PlannedPath, dep: datetime, got: tuple) -> MissionResult:
        res.status, res.how, res.departure, res.path = "planned", how, dep, path
        res.volumes, res.flight, res.serving = got[0], got[1], got[2]
        return res

    # a previous flight that still fits is kept as it is; a mission refused before stays refused while
    # none of the flights that blocked it changed
    if before is not None and before.status == "planned" and before.path is not None:
        hits = idx.hits(before.volumes)  # its own volumes as they were: nothing to fly again
        keys = load.keys(before.departure, before.flight, before.serving)
        if not hits and load.fits(keys, limit):
            res.alone, res.price = before.alone, before.price
            got = (before.volumes, before.flight, before.serving)
            return accept("kept", before.path, before.departure, got)
    if before is not None and before.status == "unplanned" and not (set(before.blocked_by) & changed):
        res.how, res.reason, res.blocked_by = "kept", before.reason, before.blocked_by
        res.alone = before.alone
        return res
    departures = [m.earliest]
    t = m.earliest
    while True:
        t = t + timedelta(seconds=fr.departure_step_s)
        if t > m.window_end:
            break
        departures.append(t)
    try:
        alone = plan(cmap, _request(fr, m, i, m.earliest), zone_sets=static)
        res.plans += 1
    except InvalidInput as e:
        if e.field and e.field.startswith("missions["):
            raise
        res.reason = f"{e.field + ': ' if e.field else ''}{e.reason}"
        return res
    except CovpathError as e:
        res.reason = str(e)
        return res
    fl_alone = _fly(alone, m)
    flights[id(alone)] = (fl_alone, _serving(cmap, fr.band, fl_alone))
    res.alone = _summary(alone, fl_alone)
    timed = any(z.windows for _z, zs in static for z in zs.zones)
    # 1-2: alone, then delayed (the same path unless a time-limited zone differs)
    for dep in departures:
        path = alone
        if timed and dep != m.earliest:
            try:
                path = plan(cmap, _request(fr, m, i, dep), zone_sets=static)
                res.plans += 1
            except CovpathError:
                continue
        got = attempt(path, dep)
        if got is not None:
            how = "alone" if dep == m.earliest else "delayed"
            return _priced(accept(how, path, dep, got), alone, fl_alone)
    # 3: another altitude layer (one plan a layer), at every departure of the window
    for layer in LAYERS_AGL:
        if layer <= fr.constraints.min_agl or layer >= fr.constraints.ceiling_agl:
            continue
        try:
            path = plan(cmap, _request(fr, m, i, m.earliest, layer), zone_sets=static)
            res.plans += 1
        except CovpathError:
            continue
        for dep in departures:
            got = attempt(path, dep)
            if got is not None:
                return _priced(accept("layer", path, dep, got), alone, fl_alone)
    # 4: re-routed around every flight active meanwhile, at up to REROUTE_TRIES departures spread over the
    # window (each is a plan, where a delay was only a check)
    picks = np.unique(np.linspace(0, len(departures) - 1, min(REROUTE_TRIES, len(departures))).round())
    for dep in (departures[int(k)] for k in picks):
        try:
            path = plan(cmap, _request(fr, m, i, dep), zone_sets=static, obstacles=obstacles)
            res.plans += 1
        except NoFeasiblePath:
            continue
        except CovpathError:
            continue
        got = attempt(path, dep)
        if got is not None:
            return _priced(accept("rerouted", path, dep, got), alone, fl_alone)
    res.reason = "no departure in the window gives a flight clear of the others" + (
        f" (and of the {limit}-UAV cell limit)" if limit else "")
    res.blocked_by = sorted(blockers)
    return res


def _priced(res: MissionResult, alone: PlannedPath, fl_alone: Flight) -> MissionResult:
    """The price of deconfliction: delay, and the changes of length, outage and flight time."""
    p, a = res.path, alone
    res.price = {
        "delay_s": round((res.departure - a.request.mission.departure).total_seconds(), 1),
        "length_change_m": round(float(p.metrics["length_m"] - a.metrics["length_m"]), 1),
        "outage_change": round(float(p.metrics["outage_probability"] - a.metrics["outage_probability"]), 5),
        "flight_change_s": round(res.flight.duration_s - fl_alone.duration_s, 1),
    }
    return res
