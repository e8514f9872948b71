"""Repair of a mission planned elsewhere: re-plan only its failing spans, keep the rest as it was.

:func:`repair_route` checks the mission (:func:`covpath.airspace.check.check_route`), then:

1. *Failing samples*: in outage (SINR <= -6 dB) or inside a violation span (``surface``, ``min_agl``,
   ``guard``, ``ceiling``, ``geozone``; ``outside`` the map cannot be repaired), on the horizontal part of
   the flight (vertical take-off and landing legs are kept).
2. *Spans*: the failing samples dilated by ``margin_m`` along the track on both sides, merged where they
   touch; a span's ends ``A`` and ``B`` are track samples that are not failing.
3. *Re-plan* each span with a registered planner (default ``caa3d``) from ``A`` to ``B`` at their
   altitudes, its ground track following the original track between them (the original vertices as the
   request's ``route``; ``caa3d`` searches a corridor of ``corridor_m`` around it), with the same zones
   (and their lateral buffer) as hard limits; the planned path's mission waypoints
   (:mod:`covpath.simplify`) replace the span. A span that cannot be re-planned is kept, with the reason.
4. *Check again* the repaired mission, and write it in the format it came in (the mission formats of
   :mod:`covpath.formats`: altitudes AMSL, or relative to home where the format writes them so).

The repair does not move what is not failing, so it is not the optimum of the whole flight: a span is
re-planned between fixed ends, and a failing stretch that no path of the corridor avoids stays failing
(the after-check says so).
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from dataclasses import replace
from datetime import datetime, timedelta
from typing import Any

import numpy as np

from covpath.airspace.check import check_route, mission_track
from covpath.airspace.space import DEFAULT_BUFFER_M, compile_airspace
from covpath.airspace.zones import ZoneSet
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.errors import CovpathError
from covpath.metrics import OUTAGE_DB
from covpath.path import PlannedPath, Simplified
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints
from covpath.request import PlanRequest

OUTPUT_FORMAT = {"qgc": "plan", "ardupilot": "waypoints", "wpml": "wpml", "kml": "kml", "gpx": "gpx",
                 "geojson": "geojson"}
"""The output format (:data:`covpath.formats.FORMATS`) that writes each input format back."""

__all__ = ["OUTPUT_FORMAT", "repair_route"]


def _failing(check: dict[str, Any], dist: np.ndarray, sinr: np.ndarray, free: np.ndarray) -> np.ndarray:
    bad = np.isfinite(sinr) & (sinr <= OUTAGE_DB)
    for v in check["violations"]:
        if v["kind"] == "outside":
            continue
        bad |= (dist >= v["from"]["distance_m"] - 0.05) & (dist <= v["to"]["distance_m"] + 0.05)
    return bad & free


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True))


def repair_route(
    cmap: CoverageMap, band: str, mission: Any, zone_sets: Sequence[tuple[str, ZoneSet]] = (),
    authorisations: Sequence[str] = (), departure: datetime | None = None, speed_mps: float = 10.0,
    planner: str = "caa3d", corridor_m: float = 120.0, margin_m: float = 30.0,
    zone_buffer_m: float = DEFAULT_BUFFER_M, constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
) -> dict[str, Any]:
    """Repair ``mission`` on ``cmap``'s ``band`` (see the module docstring). Returns JSON-ready
    ``before`` and ``after`` (metrics and violation counts of the two checks), ``spans`` (each re-planned
    or kept span: distances along the original track, and what happened), ``changed_share`` (the share
    of the original track's length that was replaced), ``length_m`` before/after, the repaired
    ``check`` and ``mission`` (``format``, ``filename``, ``media_type``, ``base64`` of the file)."""
    from covpath.formats import FORMATS
    from covpath.loaders.missions import Mission, MissionPoint
    from covpath.planning import plan

    far = None if departure is None else departure + timedelta(days=2)
    air = compile_airspace(cmap.city, zone_sets, authorisations, departure, far, 0.0) if zone_sets else None
    before = check_route(cmap, band, mission, constraints, air, departure, speed_mps)
    tr = mission_track(cmap, mission, speed_mps)
    seg = np.sqrt(np.diff(tr.col) ** 2 + np.diff(tr.row) ** 2 + np.diff(tr.z) ** 2)
    dist = np.concatenate([[0.0], np.cumsum(seg)])
    sinr = cmap.at_points(band, tr.col, tr.row, tr.z)[0].astype(np.float64)
    free = ~tr.vertical_end
    horizontal = np.flatnonzero(free)
    bad = _failing(before, dist, sinr, free)
    # dilate by the margin along the track (distance, not samples), within the horizontal part
    grow = np.zeros_like(bad)
    for i, j in _runs(bad):
        lo = int(np.searchsorted(dist, dist[i] - margin_m, side="left"))
        hi = int(np.searchsorted(dist, dist[j] + margin_m, side="right")) - 1
        grow[max(lo, int(horizontal[0])) : min(hi, int(horizontal[-1])) + 1] = True
    epsg = int(cmap.city.meta.crs_epsg)
    xs, ys = (np.asarray(v) for v in cmap.city.grid_to_xy(tr.col, tr.row))
    keep_c, keep_r, keep_z = [], [], []  # the repaired polyline, vertex by vertex
    spans: list[dict[str, Any]] = []
    vtx = tr.vertex
    cursor = 0  # next original vertex to copy
    replaced = 0.0

    def copy_until(limit: int) -> None:
        nonlocal cursor
        while cursor < len(vtx) and vtx[cursor] < limit:
            s = int(vtx[cursor])
            keep_c.append(tr.col[s])
            keep_r.append(tr.row[s])
            keep_z.append(tr.z[s])
            cursor += 1

    zone_ids = tuple(z for z, _ in zone_sets)
    for i, j in _runs(grow):
        span = {"from_m": round(float(dist[i]), 1), "to_m": round(float(dist[j]), 1)}
        route = [{"x": float(xs[int(v)]), "y": float(ys[int(v)])} for v in vtx if i < v < j]
        req = PlanRequest(
            band=band, planner=planner, zones=zone_ids, authorisations=tuple(authorisations),
            zone_buffer_m=zone_buffer_m, constraints=constraints, route=tuple(route[:200]),
            start={"x": float(xs[i]), "y": float(ys[i]), "z": float(tr.z[i])},
            goal={"x": float(xs[j]), "y": float(ys[j]), "z": float(tr.z[j])},
            params={"corridor_width_m": corridor_m} if planner == "caa3d" else {},
            mission={"departure": departure + timedelta(seconds=float(tr.t[i]))} if departure else {},
        )
        try:
            p = plan(cmap, req, zone_sets=zone_sets)
        except CovpathError as e:
            spans.append({**span, "result": "kept", "reason": str(e)})
            continue
        copy_until(i)
        nodes = p.mission_nodes() if p.mission is not None else np.arange(p.n_nodes)
        pc, pr = cmap.city.xy_to_grid(p.x[nodes], p.y[nodes])
        keep_c.extend(np.asarray(pc, np.float64).tolist())
        keep_r.extend(np.asarray(pr, np.float64).tolist())
        keep_z.extend(p.amsl[nodes].tolist())
        while cursor < len(vtx) and vtx[cursor] <= j:  # the span's own vertices are replaced
            cursor += 1
        replaced += float(dist[j] - dist[i])
        spans.append({**span, "result": "re-planned", "planner": planner,
                      "outage_probability": p.metrics["outage_probability"],
                      "length_m": round(float(p.metrics["length_m"]), 1)})
    copy_until(len(tr.z) + 1)
    # back to mission points: the take-off foot and the landing foot become take-off / land items
    gx, gy = cmap.city.grid_to_xy(np.array(keep_c), np.array(keep_r))
    lon, lat = to_lonlat(epsg, np.asarray(gx), np.asarray(gy))
    zz = np.array(keep_z)
    first_vertical = bool(tr.vertical_end[min(1, len(tr.z) - 1)]) and len(zz) > 1
    last_vertical = len(tr.z) > 1 and bool(tr.vertical_end[-1])
    pts = []
    body = range(1 if first_vertical else 0, len(zz) - (1 if last_vertical else 0))
    for n, q in enumerate(body):
        kind = "takeoff" if first_vertical and n == 0 else "waypoint"
        pts.append(MissionPoint(float(lon[q]), float(lat[q]), float(zz[q]), "amsl", kind=kind, index=q))
    if last_vertical:
        pts.append(MissionPoint(float(lon[-1]), float(lat[-1]), 0.0, "agl", kind="land", stop=True,
                                index=len(zz) - 1))
    fixed = Mission(format=mission.format, points=tuple(pts), home=None,
                    speed_mps=mission.speed_mps, notes=("repaired by covpath",))
    after = check_route(cmap, band, fixed, constraints, air, departure, speed_mps)
    out_fmt = FORMATS[OUTPUT_FORMAT.get(mission.format, "geojson")]
    path = _as_planned(cmap, band, planner, fixed, after, speed_mps, last_vertical)
    data = out_fmt.render(path)
    total = float(dist[-1])

    def summary(c: dict[str, Any]) -> dict[str, Any]:
        m = c["metrics"]
        return {"mean_sinr_db": m["mean_sinr_db"], "outage_probability": m["outage_probability"],
                "outage_spans": len(m["outage_spans"]), "length_m": m["length_m"],
                "handovers": m["handovers"], "violations": c["violation_count"]}

    return {"band": band, "planner": planner, "before": summary(before), "after": summary(after),
            "spans": spans, "changed_share": round(replaced / total, 4) if total > 0 else 0.0,
            "check": after,
            "mission": {"format": out_fmt.name, "filename": f"repaired-{planner}-{band}{out_fmt.extension}",
                        "media_type": out_fmt.media_type, "base64": base64.b64encode(data).decode()}}


def _as_planned(cmap: CoverageMap, band: str, planner: str, mission: Any, check: dict[str, Any],
                speed_mps: float, lands: bool) -> PlannedPath:
    """The repaired mission as a :class:`PlannedPath` whose every node is a waypoint, for the writers."""
    epsg = int(cmap.city.meta.crs_epsg)
    lon = np.array([p.lon for p in mission.points if p.kind != "land"])
    lat = np.array([p.lat for p in mission.points if p.kind != "land"])
    amsl = np.array([p.alt for p in mission.points if p.kind != "land"], np.float64)
    from covpath.crs import from_lonlat

    x, y = (np.asarray(v, np.float64) for v in from_lonlat(epsg, lon, lat))
    col, row = cmap.city.xy_to_grid(x, y)
    ny, nx = cmap.city.ground.shape
    ground = cmap.city.ground[np.clip(np.rint(row).astype(np.int64), 0, ny - 1),
                              np.clip(np.rint(col).astype(np.int64), 0, nx - 1)].astype(np.float64)
    n = len(amsl)
    k = np.clip(np.rint(amsl - cmap.z0).astype(np.int64), 0, cmap.nz - 1)
    sinr, serving = cmap.at_points(band, col, row, amsl)
    speed = float(min(max(mission.speed_mps or speed_mps, 0.1), 50.0))
    req = PlanRequest(band=band, planner=planner if planner in ("caa3d", "caastar") else "caa3d",
                      start={"x": float(x[0]), "y": float(y[0])}, goal={"x": float(x[-1]), "y": float(y[-1])},
                      mission={"speed_mps": speed, "end": "land" if lands else "hover"})
    m = check["metrics"]
    simplified = Simplified(np.arange(n), 0.0, 0.0, 0.0, m["mean_sinr_db"], m["mean_sinr_db"], m["length_m"],
                            ("repaired by covpath",))
    path = PlannedPath(map_id=cmap.map_id, request=req, x=x, y=y, lon=lon, lat=lat, amsl=amsl,
                       agl=amsl - ground, sinr_db=sinr.astype(np.float32), serving=serving.astype(np.int16),
                       sample=np.arange(n), level=k, cells=cmap.cells,
                       metrics={k: v for k, v in m.items() if k != "outage_spans"}, crs_epsg=epsg,
                       home_ground_amsl=float(ground[0]), vertical_crs=cmap.city.meta.vertical_crs)
    return replace(path, mission=simplified)
