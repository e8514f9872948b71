"""``covpath plan-fleet``: many missions deconflicted in 4D (:mod:`covpath.fleet`) from a JSON file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from covpath.cli._common import command, open_map_ref, open_store, say
from covpath.errors import InvalidInput


def _cfg(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the fleet: JSON with band, missions, zones, intents, separation "
                   "(the body of POST /v1/fleets without map)")
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--out", default="fleet", help="output folder (default: ./fleet)")
    p.add_argument("--zips", default="plan", help="comma-separated mission formats to zip (default plan)")


@command("plan-fleet", _cfg)
def _plan_fleet(args: argparse.Namespace) -> int:
    """Plan a fleet: missions deconflicted in 4D against each other and other operators' intents.

    Writes fleet.json (every mission's result, departure, F3548 intent and price), fleet.geojson (the
    paths with the time of every point) and missions-FORMAT.zip; exit status 1 when a mission cannot fly
    in its window.
    """
    from covpath.fleet import FleetRequest, plan_fleet
    from covpath.fleet.output import fleet_document, missions_zip
    from covpath.formats import FORMATS

    path = Path(args.file)
    if not path.is_file():
        raise InvalidInput(f"no file {str(path)!r}", "file")
    zips = [z.strip() for z in args.zips.split(",") if z.strip()]
    for z in zips:
        if z not in FORMATS:
            raise InvalidInput(f"unknown format {z!r}; the formats are {list(FORMATS)}", "zips")
    req = FleetRequest.parse(path.read_bytes())
    store = open_store(args)
    cmap = open_map_ref(store, args.map)
    res = plan_fleet(cmap, req, [(z, store.get_zones(z)) for z in dict.fromkeys(req.zones)])
    doc = fleet_document(cmap, res)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fleet.json").write_text(json.dumps(doc, indent=1))
    (out / "fleet.geojson").write_text(json.dumps(doc["geojson"]))
    for z in zips:
        (out / f"missions-{z}.zip").write_bytes(missions_zip(res, z))
    sm = doc["summary"]
    say(f"{sm['planned']} of {sm['missions']} missions planned ({sm['how']}), {sm['conflicts']} conflicts, "
        f"{sm['volumes']} volumes against {sm['external_volumes']} external, peak cell load "
        f"{doc['cell_load']['peak']}, {doc['timings']['total_s']:.1f} s")
    if sm["delay_s"]:
        say(f"  delay s: mean {sm['delay_s']['mean']:.1f}, p95 {sm['delay_s']['p95']:.1f}; length change m: "
            f"mean {sm['length_change_m']['mean']:.1f}, p95 {sm['length_change_m']['p95']:.1f}")
    for m in doc["missions"]:
        if m["status"] != "planned":
            say(f"  {m['id']}: not planned: {m['reason']}" + (f" (blocked by {', '.join(m['blocked_by'])})"
                                                                if m["blocked_by"] else ""))
    say(f"wrote {out}/fleet.json, fleet.geojson" + "".join(f", missions-{z}.zip" for z in zips))
    return 0 if sm["planned"] == sm["missions"] else 1
