"""``covpath`` commands for airspace: ``zones import``, ``zones list``, ``check-route``.

Zone sets (ED-269 JSON, GeoJSON, ASTM F3548 volumes; :mod:`covpath.airspace.parse`) are stored
content-addressed beside the cities; ``covpath plan --zones ID`` plans around them.
"""

from __future__ import annotations

import argparse
import json
from datetime import datetime
from pathlib import Path

from covpath.cli._common import command, open_map_ref, open_store, say
from covpath.errors import InvalidInput


def _cfg_zones(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["import", "list", "show"], help="import FILE, list the sets, show ID")
    p.add_argument("target", nargs="?", help="the file to import, or the zone set id to show")
    p.add_argument("--format", choices=["geojson", "ed269", "f3548"], help="the file's format (default: "
                   "detected)")
    p.add_argument("--name", default=None, help="the set's name (default: the file's name)")


@command("zones", _cfg_zones)
def _zones(args: argparse.Namespace) -> int:
    """Import, list or show geozone sets (ED-269 JSON, GeoJSON polygons, ASTM F3548 volumes).

    `covpath zones import FILE` prints the set's id; plan around its zones with `covpath plan --zones ID`.
    """
    store = open_store(args)
    if args.action == "list":
        for zid in store.list_zones():
            zs = store.get_zones(zid)
            say(f"{zid}  {zs.name}  {zs.source}  {len(zs.zones)} zones")
        return 0
    if not args.target:
        raise InvalidInput(f"'zones {args.action}' needs a {'file' if args.action == 'import' else 'set id'}",
                           "target")
    if args.action == "show":
        say(json.dumps(store.get_zones(args.target).to_geojson(), indent=1))
        return 0
    from covpath.airspace.parse import read_zones

    path = Path(args.target)
    if not path.is_file():
        raise InvalidInput(f"no file {str(path)!r}", "file")
    zs = read_zones(path.read_bytes(), args.format, args.name or path.stem)
    zid = store.put_zones(zs)
    say(f"zone set {zid}: {len(zs.zones)} zones from {zs.source} ({zs.name})")
    for z in zs.zones:
        say(f"  {z.describe()}{' (time-limited)' if z.windows else ''}")
    print(zid)
    return 0


def _cfg_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the mission: .plan, .waypoints, .kmz, .kml, .gpx or GeoJSON")
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--band", default="nr3500", help="band id")
    p.add_argument("--format", choices=["qgc", "ardupilot", "wpml", "kml", "gpx", "geojson"],
                   help="the file's format (default: detected)")
    p.add_argument("--zones", action="append", default=[], metavar="ID", help="zone set id, repeatable")
    p.add_argument("--authorise", action="append", default=[], metavar="ZONE", help="authorised zone id")
    p.add_argument("--departure", help="take-off time, RFC 3339 (time-limited zones count when active)")
    p.add_argument("--speed", type=float, default=10.0, help="cruise speed when the file sets none, m/s")
    p.add_argument("--json", action="store_true", help="print the whole check (or repair) as JSON")
    p.add_argument("--repair", metavar="PLANNER", help="re-plan the failing spans with this planner (caa3d, "
                   "caastar, ...) and write the repaired mission (--out)")
    p.add_argument("--out", metavar="FILE", help="where the repaired mission goes (default: "
                   "repaired-PLANNER-BAND.EXT here)")
    p.add_argument("--corridor", type=float, default=120.0, help="repair: caa3d's corridor, m")


@command("check-route", _cfg_check)
def _check_route(args: argparse.Namespace) -> int:
    """Check a mission planned elsewhere: coverage, outage spans, constraint and geozone violations.

    Exit status 0 when the mission has no outage and no violation, 1 when it has some, 2 on bad input.
    """
    from covpath.airspace.check import check_route
    from covpath.airspace.space import compile_airspace
    from covpath.loaders.missions import read_mission

    path = Path(args.file)
    if not path.is_file():
        raise InvalidInput(f"no file {str(path)!r}", "file")
    try:
        dep = datetime.fromisoformat(args.departure) if args.departure else None
    except ValueError:
        raise InvalidInput(f"{args.departure!r} is not an RFC 3339 time", "departure") from None
    if dep is not None and dep.tzinfo is None:
        raise InvalidInput("give the departure's time zone (e.g. 2026-06-01T10:00:00Z)", "departure")
    mission = read_mission(path.read_bytes(), path.name, args.format)
    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    airspace = None
    sets = [(z, store.get_zones(z)) for z in args.zones]
    if args.repair:
        return _repair(args, cmap, mission, sets, dep)
    if sets:
        airspace = compile_airspace(cmap.city, sets, args.authorise, dep, None, 0.0)
    out = check_route(cmap, args.band, mission, airspace=airspace, departure=dep, speed_mps=args.speed)
    if args.json:
        print(json.dumps(out))
    else:
        m = out["metrics"]
        say(f"{mission.format} mission, {out['points']} points, {m['length_m']:.0f} m, "
            f"{m['flight_time_s']:.0f} s on map {cmap.map_id} band {args.band}")
        say(f"  mean SINR           {m['mean_sinr_db']:.2f} dB")
        say(f"  outage              {100 * m['outage_probability']:.2f} % in {len(m['outage_spans'])} spans")
        for s in m["outage_spans"]:
            say(f"    {s['from']['distance_m']:.0f}-{s['to']['distance_m']:.0f} m ({s['length_m']:.0f} m) "
                f"at {s['from']['agl']:.0f} m AGL")
        say(f"  handovers           {m['handovers']}")
        say(f"  violations          {len(out['violations'])}")
        for v in out["violations"]:
            zone = f" {v['zone']} ({v['restriction']}, {v['limits']})" if v["kind"] == "geozone" else ""
            say(f"    {v['kind']}{zone}: {v['from']['distance_m']:.0f}-{v['to']['distance_m']:.0f} m")
    return 0 if not out["violations"] and not out["metrics"]["outage_spans"] else 1


def _repair(args: argparse.Namespace, cmap, mission, sets, dep) -> int:  # noqa: ANN001
    import base64

    from covpath.airspace.repair import repair_route
    from covpath.planners import PLANNERS

    if args.repair not in PLANNERS:
        raise InvalidInput(f"unknown planner {args.repair!r}; the planners are {list(PLANNERS)}", "repair")
    out = repair_route(cmap, args.band, mission, sets, args.authorise, dep, args.speed, args.repair,
                       args.corridor)
    target = Path(args.out or out["mission"]["filename"])
    target.write_bytes(base64.b64decode(out["mission"]["base64"]))
    if args.json:
        print(json.dumps(out))
        return 0
    b, a = out["before"], out["after"]
    say(f"{mission.format} mission on map {cmap.map_id} band {args.band}, repaired with {args.repair}: "
        f"{sum(s['result'] == 're-planned' for s in out['spans'])} of {len(out['spans'])} spans re-planned, "
        f"{100 * out['changed_share']:.1f} % of the track changed")
    for what, c in (("before", b), ("after", a)):
        bad = sum(c["violations"].values())
        say(f"  {what:6s} outage {100 * c['outage_probability']:.2f} % in {c['outage_spans']} spans, "
            f"{bad} violation spans, {c['length_m']:.0f} m, mean SINR {c['mean_sinr_db']:.2f} dB")
    for s in out["spans"]:
        why = f": {s['reason']}" if "reason" in s else ""
        say(f"    {s['from_m']:.0f}-{s['to_m']:.0f} m: {s['result']}{why}")
    say(f"wrote {target}")
    return 0 if not sum(a["violations"].values()) and not a["outage_spans"] else 1
