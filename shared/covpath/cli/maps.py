"""``covpath`` commands for cities and maps: demo-city, import-city, cities, build-map, maps, info,
city-figure."""

from __future__ import annotations

import argparse
import json
import sys

from covpath.cli._common import (
    DEFAULT_BANDS,
    command,
    map_spec,
    open_store,
    resolve_city,
    say,
)
from covpath.errors import InvalidInput


def _cfg_demo_city(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", type=int, default=1500, help="edge of the square city, m (200-20000)")
    p.add_argument("--sites", type=int, default=19, help="number of sites (1-5000)")
    p.add_argument("--seed", type=int, default=7, help="generator seed (7: the demo's)")


@command("demo-city", _cfg_demo_city)
def _demo_city(args: argparse.Namespace) -> int:
    """Store a synthetic city made by the demo generator, of any size; prints its id last.

    Same rules as the built-in demo (blocks, streets, buildings, sites on roofs); the defaults give the
    demo itself.
    """
    from covpath.demo import demo_city

    if not 200 <= args.size <= 20_000:
        raise InvalidInput(f"must be between 200 and 20000 m, got {args.size}", "size")
    if not 1 <= args.sites <= 5000:
        raise InvalidInput(f"must be between 1 and 5000, got {args.sites}", "sites")
    city = demo_city(args.size, args.sites, seed=args.seed)
    cid = open_store(args).put_city(city)
    a = city.meta.area
    say(f"city {city.meta.name}: {args.size} m x {args.size} m, {args.sites} sites, area "
        f"{a.shape[1]} x {a.shape[0]} m")
    say(cid)
    return 0


def _cfg_import(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dsm", help="GeoTIFF surface model (projected CRS in metres)")
    p.add_argument("--dtm", help="GeoTIFF terrain model (optional; estimated from the DSM without it)")
    p.add_argument("--footprints", help="GeoJSON building footprints (instead of --dsm)")
    p.add_argument("--footprints-epsg", type=int, help="map CRS (EPSG code) for footprints given in lon/lat")
    p.add_argument("--sites", required=True, help="sites CSV or GeoJSON")
    p.add_argument("--name", default="city", help="the city's name")


@command("import-city", _cfg_import)
def _import_city(args: argparse.Namespace) -> int:
    """Store a real city from a DSM GeoTIFF (or building footprints) and a site list; prints its id.

    Give exactly one of --dsm or --footprints.
    """
    from covpath.loaders import load_footprints_city, load_geotiff_city

    if bool(args.dsm) == bool(args.footprints):
        raise InvalidInput("give exactly one of --dsm or --footprints", "dsm")
    if args.dsm:
        city = load_geotiff_city(args.dsm, sites=args.sites, dtm=args.dtm, name=args.name)
    else:
        city = load_footprints_city(
            args.footprints, sites=args.sites, crs_epsg=args.footprints_epsg, name=args.name
        )
    say(open_store(args).put_city(city))
    return 0


def _cfg_list(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="one JSON document instead of a table")


def _table(rows: list[dict], cols: list[str], as_json: bool) -> None:
    if as_json:
        say(json.dumps(rows, indent=2))
        return
    cells = [[str(r.get(c) if not isinstance(r.get(c), list) else ",".join(map(str, r[c]))) for c in cols]
             for r in rows]
    width = [max([len(c), *(len(x[i]) for x in cells)]) for i, c in enumerate(cols)]
    say("  ".join(c.ljust(w) for c, w in zip(cols, width, strict=True)).rstrip())
    for x in cells:
        say("  ".join(v.ljust(w) for v, w in zip(x, width, strict=True)).rstrip())


@command("cities", _cfg_list)
def _cities(args: argparse.Namespace) -> int:
    """List the stored cities: id, name, CRS, size and number of sites."""
    store = open_store(args)
    rows = [store.city_summary(c) for c in store.list_cities()]
    _table(rows, ["city_id", "name", "crs_epsg", "shape", "sites", "complete"], args.json)
    return 0


@command("maps", _cfg_list)
def _maps(args: argparse.Namespace) -> int:
    """List the stored maps: id, state (building or complete), city, bands, antenna, resolution."""
    store = open_store(args)
    rows = [store.map_summary(m) for m in store.list_maps()]
    _table(rows, ["map_id", "state", "city_id", "city", "bands", "antenna", "resolution_m"], args.json)
    return 0


def _cfg_build(p: argparse.ArgumentParser) -> None:
    p.add_argument("--city", default="demo", help="'demo' or a stored city id")
    p.add_argument("--bands", default=DEFAULT_BANDS, help="comma-separated band ids")
    p.add_argument("--antenna", choices=["omni", "sector3"], default="omni", help="antenna model")
    p.add_argument("--top-agl", type=float, default=120.0, help="volume top above the highest ground, m")
    p.add_argument("--exact", action="store_true",
                   help="every cell exactly at every voxel (no far-field aggregation; the reference)")
    p.add_argument("--resolution", type=int, choices=[1, 2, 5], default=1,
                   help="horizontal voxel size, m (obstacles kept as the maximum they cover)")


@command("build-map", _cfg_build)
def _build_map(args: argparse.Namespace) -> int:
    """Build the SINR volume of every band over a city's area; prints the map id last.

    The id is a content address of the inputs: building the same map twice does nothing.
    """
    from tqdm import tqdm

    store = open_store(args)
    city = resolve_city(store, args.city)
    spec = map_spec(city, args.bands, args.antenna, args.top_agl, args.exact, args.resolution)
    if store.map_state(spec.map_id) == "complete":
        say(f"map {spec.map_id} is already built")
    else:
        bar = tqdm(total=0, unit="tile", desc="building", disable=not sys.stderr.isatty())

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        store.build_map(city, spec, progress=progress)
        bar.close()
        t = store.open_map(spec.map_id).info()["timings"]
        say(f"built map {spec.map_id} in {t.get('total_s', 0):.1f} s")
    say(spec.map_id)
    return 0


def _cfg_info(p: argparse.ArgumentParser) -> None:
    p.add_argument("map_id", help="a map id (covpath maps lists them)")


@command("info", _cfg_info)
def _info(args: argparse.Namespace) -> int:
    """Print a map's metadata as JSON: bands, grid, cells, timings, SINR and outage per height."""
    m = open_store(args).open_map(args.map_id)
    info = m.info()
    info["height_summary"] = {
        b: [h for h in m.height_summary(b) if h["agl"] in (10, 22, 30, 60, 90, 120)] for b in m.bands
    }
    say(json.dumps(info, indent=2))
    return 0


def _cfg_city_figure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--city", default="demo", help="'demo' or a stored city id")
    p.add_argument("--out", help="PNG output (default: city-<city id>.png here)")


@command("city-figure", _cfg_city_figure)
def _city_figure(args: argparse.Namespace) -> int:
    """Draw a city: surface heights, the evaluation area and the sites (PNG)."""
    from covpath.plots import city_figure

    store = open_store(args)
    city = resolve_city(store, args.city)
    out = args.out or f"city-{city.city_id}.png"
    city_figure(city, out)
    say(out)
    return 0
