"""A planned fleet as documents: JSON (per mission its result, price and F3548 intent), a GeoJSON
FeatureCollection with the time of every point, and a ZIP of every mission in a chosen format.

The F3548 intent of each flight is :func:`covpath.formats.intent.volumes` over the same flight samples the
deconfliction used (heights above the WGS 84 ellipsoid through the EGM96 geoid; without the grid each
mission says why it has no intent). The GeoJSON has one Feature per planned mission: a LineString of
``[lon, lat, altitude AMSL]`` sampled every second of flight (take-off and landing included) with the
UTC ``times`` of its points, so a client can draw who is where when.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import replace
from datetime import timedelta
from typing import Any

import numpy as np

from covpath import geoid
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.fleet.deconflict import FleetResult, MissionResult, conflicts
from covpath.path import PlannedPath

__all__ = ["fleet_document", "fleet_geojson", "flown_path", "missions_zip"]


def flown_path(res: MissionResult) -> PlannedPath:
    """The mission's path with the departure it was given (the request's ``mission.departure``)."""
    p = res.path
    mission = p.request.mission.model_copy(update={"departure": res.departure})
    return replace(p, request=p.request.model_copy(update={"mission": mission}))


def _intent(cmap: CoverageMap, res: MissionResult, fr: Any) -> tuple[dict[str, Any] | None, str | None]:
    from covpath.formats.intent import volumes

    if geoid.available() is None:
        return None, "no EGM96 grid on this server: the intent needs heights above the WGS 84 ellipsoid"
    fl = res.flight
    lon, lat = to_lonlat(int(cmap.city.meta.crs_epsg), fl.x, fl.y)
    h = geoid.ellipsoidal(lon, lat, fl.z)
    sep = fr.separation
    vols = volumes(fl.x, fl.y, h, fl.t, int(cmap.city.meta.crs_epsg), res.departure, sep.volume_s,
                   sep.lateral_m, sep.vertical_m, sep.time_s)
    return {"volumes": vols, "off_nominal_volumes": [], "priority": 0}, None


def fleet_geojson(cmap: CoverageMap, result: FleetResult, every_s: float = 1.0) -> dict[str, Any]:
    """The planned missions as a FeatureCollection with the time of every point (module docstring)."""
    epsg = int(cmap.city.meta.crs_epsg)
    feats = []
    for res in result.results:
        if res.status != "planned":
            continue
        fl = res.flight
        keep = np.unique(np.concatenate([np.searchsorted(fl.t, np.arange(0.0, fl.duration_s, every_s)),
                                         np.flatnonzero(fl.node >= 0), [len(fl.t) - 1]]))
        lon, lat = to_lonlat(epsg, fl.x[keep], fl.y[keep])
        coords = [[round(float(a), 7), round(float(b), 7), round(float(z), 2)]
                  for a, b, z in zip(lon, lat, fl.z[keep], strict=True)]
        times = [(res.departure + timedelta(seconds=float(t))).isoformat().replace("+00:00", "Z")
                 for t in fl.t[keep]]
        feats.append({"type": "Feature", "id": res.id,
                      "geometry": {"type": "LineString", "coordinates": coords},
                      "properties": {"id": res.id, "how": res.how, "departure": times[0],
                                     "arrival": times[-1],
                                     "times": times, "altitude": "AMSL (the map's vertical datum)",
                                     "metrics": {k: v for k, v in res.path.metrics.items()
                                                 if k in ("mean_sinr_db", "outage_probability", "length_m",
                                                          "handovers")}}})
    return {"type": "FeatureCollection", "features": feats}


def fleet_document(cmap: CoverageMap, result: FleetResult) -> dict[str, Any]:
    """The fleet as JSON: per mission its status, how it was deconflicted, departure, metrics, price
    against flying alone and F3548 intent; the final conflict check, the cell load, a summary of the
    price, and the GeoJSON (:func:`fleet_geojson`)."""
    fr = result.request
    missions = []
    for res in result.results:
        doc: dict[str, Any] = {"id": res.id, "status": res.status, "how": res.how, "plans": res.plans}
        if res.status == "planned":
            intent, why = _intent(cmap, res, fr)
            doc.update({"departure": res.departure.isoformat().replace("+00:00", "Z"),
                        "arrival": (res.departure + timedelta(seconds=res.flight.duration_s)).isoformat()
                        .replace("+00:00", "Z"),
                        "metrics": {k: v for k, v in res.path.metrics.items() if k != "airspace"},
                        "airspace": res.path.metrics.get("airspace"),
                        "alone": res.alone, "price": res.price, "intent": intent, "intent_error": why})
        else:
            doc.update({"reason": res.reason, "blocked_by": res.blocked_by, "alone": res.alone})
        missions.append(doc)
    own = [v for r in result.results for v in r.volumes]
    bad = conflicts(own, result.external)
    planned = [r for r in result.results if r.status == "planned"]

    def stat(key: str) -> dict[str, float] | None:
        vals = np.array([r.price[key] for r in planned if r.price is not None], float)
        if not vals.size:
            return None
        return {"mean": round(float(vals.mean()), 4), "p95": round(float(np.percentile(vals, 95)), 4),
                "max": round(float(vals.max()), 4)}

    summary = {"missions": len(result.results), "planned": len(planned),
               "planned_share": round(len(planned) / max(len(result.results), 1), 4),
               "how": {h: sum(r.how == h for r in planned)
                       for h in ("alone", "delayed", "layer", "rerouted", "kept")},
               "conflicts": len(bad), "volumes": len(own), "external_volumes": len(result.external),
               "delay_s": stat("delay_s"), "length_change_m": stat("length_change_m"),
               "outage_change": stat("outage_change"), "flight_change_s": stat("flight_change_s"),
               "plans": sum(r.plans for r in result.results)}
    return {"band": fr.band, "summary": summary, "missions": missions, "cell_load": result.cell_load,
            "timings": result.timings, "geojson": fleet_geojson(cmap, result)}


def missions_zip(result: FleetResult, fmt: str) -> bytes:
    """Every planned mission in the output format ``fmt`` (:data:`covpath.formats.FORMATS`), one file a
    mission (``<id><extension>``); a mission the format cannot give is listed in ``errors.txt``."""
    from covpath.errors import CovpathError
    from covpath.formats import FORMATS

    f = FORMATS[fmt]
    buf = io.BytesIO()
    errors = []
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for res in result.results:
            if res.status != "planned":
                continue
            try:
                z.writestr(f"{res.id}{f.extension}", f.render(flown_path(res)))
            except CovpathError as e:
                errors.append(f"{res.id}: {e}")
        if errors:
            z.writestr("errors.txt", "\n".join(errors) + "\n")
    return buf.getvalue()
