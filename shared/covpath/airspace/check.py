"""Coverage and airspace check of a mission planned elsewhere (QGC, ArduPilot, DJI, KML, GPX, GeoJSON).

:func:`check_route` flies a :class:`~covpath.loaders.missions.Mission` through a built map:

1. *Altitudes* to the map's datum (AMSL), per waypoint reference: ``home`` (relative to the take-off
   point): ``ground(first point) + alt``, the map's ground at home; ``agl``: ``ground(point) + alt``,
   and between two AGL waypoints the height above ground is interpolated, so the track follows the
   terrain as a terrain-following autopilot flies it; ``amsl``: ``alt``; ``ellipsoid``:
   ``alt - N(lon, lat)`` with the EGM96 undulation (:mod:`covpath.geoid`). A take-off item flies
   vertically from the ground at its position (home when it has none); a landing item descends
   vertically to the ground; a return-to-launch item flies back to the first point at the current
   altitude and descends.
2. *Densified* at 1 m: each straight leg (3D, in map metres) cut into ``ceil(max(horizontal, vertical))``
   equal steps; the time of each sample is ``departure + distance / speed`` (the mission's speed, else
   ``speed_mps``) plus the vertical legs at ``CLIMB_MPS``.
3. *Read*: SINR and serving cell of the voxel under each sample (the level nearest its altitude), and the
   same metrics as a planned path (:func:`covpath.metrics.path_metrics`: mean SINR, outage share and
   lengths, handovers) with the outage spans located (distance along the track, lon/lat, altitudes).
4. *Violations*, as spans of consecutive samples: ``surface`` (below the DSM: inside a building or the
   terrain), ``min_agl``, ``guard`` (within ``guard`` m of an obstacle), ``ceiling``, ``outside``
   (outside the map's area) and ``geozone`` (inside a zone's exact shape, within its limits, and active
   at the sample's time when the check has a departure). The vertical take-off and landing legs are
   exempt from ``min_agl`` and ``guard`` (a drone leaves and reaches the ground there).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import numpy as np

from covpath import geoid
from covpath.airspace.space import Airspace
from covpath.coverage import CoverageMap
from covpath.crs import from_lonlat, to_lonlat
from covpath.errors import InvalidInput, NotFound, Unavailable
from covpath.metrics import OUTAGE_DB, outage_runs, path_metrics
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints

CLIMB_MPS = 3.0
"""Vertical speed of take-off and landing legs when the mission does not say, m/s."""
MAX_SAMPLES = 2_000_000
"""Most 1 m samples a check densifies (a 2000 km mission)."""

__all__ = ["Track", "check_route", "mission_track"]


@dataclass(frozen=True)
class Track:
    """A mission as flown: per sample grid ``col``, ``row``, altitude ``z`` (map datum), seconds after
    departure ``t``, the mission point each leg starts at (``leg``) and whether the sample is on a
    vertical take-off or landing leg (``vertical_end``)."""

    col: np.ndarray
    row: np.ndarray
    z: np.ndarray
    t: np.ndarray
    leg: np.ndarray
    vertical_end: np.ndarray
    vertex: np.ndarray
    """Sample index of each vertex of the flown polyline (take-off foot, points, landing foot)."""


def _ground_at(cmap: CoverageMap, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    ny, nx = cmap.city.ground.shape
    ri = np.clip(np.rint(rows).astype(np.int64), 0, ny - 1)
    ci = np.clip(np.rint(cols).astype(np.int64), 0, nx - 1)
    return cmap.city.ground[ri, ci].astype(np.float64)


def mission_track(cmap: CoverageMap, mission: Any, speed_mps: float = 10.0) -> Track:
    """The mission's flight as 1 m samples on ``cmap``'s grid (module docstring, steps 1-2)."""
    epsg = cmap.city.meta.crs_epsg
    if epsg is None:
        raise InvalidInput("this map has a local grid without CRS: a mission's lon/lat cannot be placed",
                           "map")
    pts = mission.points
    lon = np.array([p.lon for p in pts], np.float64)
    lat = np.array([p.lat for p in pts], np.float64)
    x, y = from_lonlat(int(epsg), lon, lat)
    col, row = (np.asarray(v, np.float64) for v in cmap.city.xy_to_grid(x, y))
    ground = _ground_at(cmap, col, row)
    home_ground = float(ground[0])
    z = np.empty(len(pts))
    agl_ref = np.zeros(len(pts), bool)
    for i, p in enumerate(pts):
        if p.kind == "land":
            z[i] = ground[i]
        elif p.kind == "rtl":  # flown back at the altitude it has (below)
            z[i] = np.nan
        elif p.alt is None:
            if p.kind == "takeoff":
                z[i] = ground[i]
                continue
            raise InvalidInput("the waypoint has no altitude (clamped to the ground?): a flight needs one",
                               f"points[{p.index}].alt")
        elif p.ref == "home":
            z[i] = home_ground + p.alt
        elif p.ref == "agl":
            z[i] = ground[i] + p.alt
            agl_ref[i] = True
        elif p.ref == "amsl":
            z[i] = p.alt
        else:
            if geoid.available() is None:
                raise Unavailable("ellipsoidal heights need the EGM96 geoid grid, which is missing (covpath "
                                  "ships one; or Debian proj-data, or COVPATH_GEOID_DIR)",
                                  f"points[{p.index}].alt")
            z[i] = p.alt - float(geoid.undulation(p.lon, p.lat))
    speed = float(mission.speed_mps or speed_mps)
    # the flown polyline: take-off from the ground, the points, landing on the ground
    fc, fr, fz, fv, fs, fleg = [], [], [], [], [], []

    def add(c: float, r: float, zz: float, vertical: bool, v: float, leg: int) -> None:
        fc.append(c)
        fr.append(r)
        fz.append(zz)
        fv.append(vertical)
        fs.append(v)
        fleg.append(leg)

    first = pts[0]
    add(col[0], row[0], ground[0] if first.kind == "takeoff" or first.alt is None else z[0], False, speed, 0)
    for i in range(len(pts)):
        p = pts[i]
        if p.kind == "rtl":
            add(col[0], row[0], fz[-1], False, speed, i)
            add(col[0], row[0], _ground_at(cmap, col[:1], row[:1])[0], True, CLIMB_MPS, i)
            continue
        if i == 0 and p.kind == "takeoff":
            add(col[0], row[0], z[0], True, CLIMB_MPS, 0)
            continue
        if p.kind == "land":
            add(col[i], row[i], fz[-1], False, speed, i)
            add(col[i], row[i], ground[i], True, CLIMB_MPS, i)
            continue
        if i and p.speed_mps:
            speed = float(p.speed_mps)
        add(col[i], row[i], z[i], False, speed, i)
    fc_a, fr_a, fz_a = np.array(fc), np.array(fr), np.array(fz)
    agl_at = fz_a - _ground_at(cmap, fc_a, fr_a)
    out_c, out_r, out_z, out_t, out_leg, out_v = [np.array([fc_a[0]])], [np.array([fr_a[0]])], \
        [np.array([fz_a[0]])], [np.array([0.0])], [np.array([0], np.int64)], [np.array([True])]
    t_now = 0.0
    total = 0
    vertex = [0]
    for k in range(1, len(fc)):
        dc, dr, dz = fc_a[k] - fc_a[k - 1], fr_a[k] - fr_a[k - 1], fz_a[k] - fz_a[k - 1]
        h = float(np.hypot(dc, dr))
        n = max(int(np.ceil(max(h, abs(dz)))), 1)
        total += n
        if total > MAX_SAMPLES:
            raise InvalidInput(f"the mission is longer than {MAX_SAMPLES} m of flight", "file")
        s = np.arange(1, n + 1) / n
        c, r = fc_a[k - 1] + s * dc, fr_a[k - 1] + s * dr
        follow = h > 0 and agl_ref[min(fleg[k], len(pts) - 1)] and agl_ref[max(fleg[k] - 1, 0)]
        if follow:  # terrain following between two AGL waypoints
            zz = _ground_at(cmap, c, r) + agl_at[k - 1] + s * (agl_at[k] - agl_at[k - 1])
        else:
            zz = fz_a[k - 1] + s * dz
        d = float(np.sqrt(h * h + dz * dz))
        v = fs[k] if h > 0 else CLIMB_MPS
        out_c.append(c)
        out_r.append(r)
        out_z.append(zz)
        out_t.append(t_now + s * d / max(v, 1e-6))
        out_leg.append(np.full(n, fleg[k], np.int64))
        out_v.append(np.full(n, bool(fv[k] and h == 0)))
        t_now += d / max(v, 1e-6)
        vertex.append(total)
    return Track(np.concatenate(out_c), np.concatenate(out_r), np.concatenate(out_z), np.concatenate(out_t),
                 np.concatenate(out_leg), np.concatenate(out_v), np.asarray(vertex, np.int64))


def _spans(bad: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` of each run of True."""
    if not bad.any():
        return []
    d = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True))


def check_route(
    cmap: CoverageMap, band: str, mission: Any, constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
    airspace: Airspace | None = None, departure: datetime | None = None, speed_mps: float = 10.0,
    profile_every_m: int = 10,
) -> dict[str, Any]:
    """Check ``mission`` on ``cmap``'s ``band`` (see the module docstring): JSON-ready ``metrics`` (as a
    planned path's, plus ``outage_spans``), ``violations`` (spans by kind), ``track`` (a GeoJSON
    FeatureCollection: the flown line and its outage and violation spans, lon/lat and altitude AMSL) and
    ``profile`` (every ``profile_every_m``-th sample: distance, altitude, ground, surface, SINR)."""
    if band not in cmap.bands:
        raise NotFound(f"map {cmap.map_id} has no band {band!r}; it has {list(cmap.bands)}", "band")
    tr = mission_track(cmap, mission, speed_mps)
    a = cmap.area
    ri = np.rint(tr.row).astype(np.int64) - a.row0
    ci = np.rint(tr.col).astype(np.int64) - a.col0
    ny, nx = a.shape
    outside = (ri < 0) | (ri >= ny) | (ci < 0) | (ci >= nx)
    if outside.all():
        raise InvalidInput("the mission lies entirely outside the map's area", "file")
    inside_idx = np.flatnonzero(~outside)
    sinr = np.full(tr.z.shape, np.nan, np.float64)
    serving = np.full(tr.z.shape, -1, np.int64)
    s_in, v_in = cmap.at_points(band, tr.col[inside_idx], tr.row[inside_idx], tr.z[inside_idx])
    sinr[inside_idx] = s_in.astype(np.float64)
    serving[inside_idx] = v_in
    ground, surface, floor, ceiling = cmap.column_limits(np.clip(tr.col, 0, cmap.city.dsm.shape[1] - 1),
                                                         np.clip(tr.row, 0, cmap.city.dsm.shape[0] - 1),
                                                         constraints)
    z = tr.z
    seg = np.sqrt(np.diff(tr.col) ** 2 + np.diff(tr.row) ** 2 + np.diff(z) ** 2)
    dist = np.concatenate([[0.0], np.cumsum(seg)])
    sinr_m = np.where(np.isfinite(sinr), sinr, -50.0)  # inside a surface or off the map: no link
    metrics = path_metrics(sinr_m, serving, seg)
    epsg = int(cmap.city.meta.crs_epsg)
    xs, ys = cmap.city.grid_to_xy(tr.col, tr.row)
    lon, lat = to_lonlat(epsg, np.asarray(xs), np.asarray(ys))

    def where(i: int) -> dict[str, Any]:
        return {"distance_m": round(float(dist[i]), 1), "lon": round(float(lon[i]), 7),
                "lat": round(float(lat[i]), 7), "amsl": round(float(z[i]), 1),
                "agl": round(float(z[i] - ground[i]), 1), "t_s": round(float(tr.t[i]), 1)}

    first_last, lengths = outage_runs(sinr_m, seg)
    metrics["outage_spans"] = [{"from": where(int(i)), "to": where(int(j)), "length_m": round(float(L), 1)}
                               for (i, j), L in zip(first_last.tolist(), lengths.tolist(), strict=True)]
    free = ~tr.vertical_end
    checks = {
        "outside": outside,
        "surface": ~outside & (z < surface - 1e-6),
        "min_agl": free & (z < ground + constraints.min_agl - 1e-6),
        "guard": free & (z >= surface - 1e-6) & (z < floor - 1e-6),
        "ceiling": z > ceiling + 1e-6,
    }
    violations: list[dict[str, Any]] = []
    for kind, bad in checks.items():
        for i, j in _spans(bad):
            violations.append({"kind": kind, "from": where(i), "to": where(j),
                               "length_m": round(float(dist[j] - dist[i]), 1)})
    if airspace:
        hits = airspace.violations(tr.col, tr.row, z)
        by_zone: dict[str, np.ndarray] = {}
        for i, pz in hits:
            if departure is not None and pz.zone.windows:
                t = departure + timedelta(seconds=float(tr.t[i]))
                if not pz.zone.active(t, t):
                    continue
            key = f"{pz.set_id}/{pz.zone.id}"
            by_zone.setdefault(key, np.zeros(z.shape, bool))[i] = True
        for key, bad in by_zone.items():
            zone = next(pz.zone for pz in airspace.zones if f"{pz.set_id}/{pz.zone.id}" == key)
            for i, j in _spans(bad):
                span = {"kind": "geozone", "zone": zone.id, "zone_set": key.split("/")[0],
                        "restriction": zone.restriction, "limits": zone.limits_text(), "from": where(i),
                        "to": where(j), "length_m": round(float(dist[j] - dist[i]), 1)}
                if departure is not None:
                    span["time"] = [(departure + timedelta(seconds=float(tr.t[i]))).isoformat(),
                                    (departure + timedelta(seconds=float(tr.t[j]))).isoformat()]
                violations.append(span)
    violations.sort(key=lambda v: v["from"]["distance_m"])

    def line(i: int, j: int) -> list[list[float]]:
        step = max(1, (j - i) // 2000)
        idx = np.unique(np.concatenate([np.arange(i, j + 1, step), [j]]))
        return [[round(float(lon[q]), 7), round(float(lat[q]), 7), round(float(z[q]), 2)] for q in idx]

    n = z.shape[0]
    feats = [{"type": "Feature", "properties": {"kind": "mission", "format": mission.format},
              "geometry": {"type": "LineString", "coordinates": line(0, n - 1)}}]
    for (i, j) in first_last.tolist():
        feats.append({"type": "Feature", "properties": {"kind": "outage"},
                      "geometry": {"type": "LineString", "coordinates": line(int(i), int(j))}})
    for v in violations:
        i = int(np.searchsorted(dist, v["from"]["distance_m"] - 0.05))
        j = int(np.searchsorted(dist, v["to"]["distance_m"] + 0.05)) - 1
        props = {k2: v2 for k2, v2 in v.items() if k2 not in ("from", "to")}
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": line(i, max(j, i))}})
    every = max(int(profile_every_m), 1)
    idx = np.unique(np.concatenate([np.arange(0, n, every), [n - 1]]))
    profile = {"distance_m": np.round(dist[idx], 1).tolist(), "amsl": np.round(z[idx], 1).tolist(),
               "ground": np.round(ground[idx], 1).tolist(), "surface": np.round(surface[idx], 1).tolist(),
               "sinr_db": [None if not np.isfinite(v) else round(float(v), 2) for v in sinr[idx]]}
    metrics["outage_threshold_db"] = OUTAGE_DB
    metrics["flight_time_s"] = round(float(tr.t[-1]), 1)
    return {"band": band, "format": mission.format, "points": len(mission.points), "samples": int(n),
            "metrics": metrics, "violations": violations,
            "violation_count": {kind: sum(1 for v in violations if v["kind"] == kind)
                                for kind in (*checks, "geozone")},
            "notes": list(mission.notes), "track": {"type": "FeatureCollection", "features": feats},
            "profile": profile}
