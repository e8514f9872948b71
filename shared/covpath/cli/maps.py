"""``covpath`` commands for cities and maps: demo-city, import-city, cities, build-map, maps, info,
city-figure, export-slice, warm-up."""

from __future__ import annotations

import argparse
import json
import sys

from covpath import specs
from covpath.city import DEFAULT_MARGIN_M
from covpath.cli._common import (
    DEFAULT_BANDS,
    command,
    open_store,
    parse_numbers,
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
    src = p.add_argument_group("the city (one of --dsm, --footprints, --osm)")
    src.add_argument("--dsm", help="GeoTIFF surface model (any EPSG projected CRS in metres)")
    src.add_argument("--dtm", help="GeoTIFF terrain model (optional; with --dsm estimated without it, "
                     "with --osm flat at 0 m without it)")
    src.add_argument("--footprints", help="GeoJSON building footprints")
    src.add_argument("--footprints-epsg", type=int, help="map CRS (EPSG) for footprints given in lon/lat")
    src.add_argument("--osm", help="OpenStreetMap extract (.osm.pbf, .osm, ...): its buildings")
    src.add_argument("--bbox", help="with --osm: LON0,LAT0,LON1,LAT1 to cut (default: all its buildings)")
    src.add_argument("--crs", type=int, help="with --osm: the map CRS (EPSG; default: the local UTM zone)")
    st = p.add_argument_group("the sites")
    st.add_argument("--sites", required=True, help="sites: CSV, GeoJSON or an OpenCelliD export")
    st.add_argument("--sites-format", choices=["csv", "geojson", "opencellid"],
                    help="format of --sites (default: from its name and content)")
    st.add_argument("--sites-columns", help="CSV columns by field, e.g. id=name,x=east,y=north,height=ant_h")
    st.add_argument("--sites-radios", help="OpenCelliD radios to keep (default LTE,NR)")
    st.add_argument("--sites-operator", help="OpenCelliD operator to keep, MCC-NET (e.g. 244-91)")
    st.add_argument("--sites-merge-m", type=float, help="OpenCelliD: cells this close are one site (50)")
    p.add_argument("--name", default="city", help="the city's name")
    _area_options(p, "the city's evaluation area (default: the grid minus a 250 m margin)")
    b = p.add_argument_group("build a map of it at once")
    b.add_argument("--build", action="store_true", help="build a map after the import; prints its id last")
    _build_options(b)


def _area_options(p: argparse.ArgumentParser | argparse._ArgumentGroup, what: str) -> None:
    p.add_argument("--area", help=f"{what}: XMIN,YMIN,XMAX,YMAX in the map CRS")
    p.add_argument("--area-lonlat", help="the same as LON0,LAT0,LON1,LAT1 (WGS 84)")


def _build_options(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    p.add_argument("--bands", default=DEFAULT_BANDS, help="comma-separated band ids")
    p.add_argument("--antenna", choices=["omni", "sector3"], default="omni", help="antenna model")
    p.add_argument("--top-agl", type=float, default=120.0, help="volume top above the highest ground, m")
    p.add_argument("--exact", action="store_true",
                   help="every cell exactly at every voxel (no far-field aggregation; the reference)")
    p.add_argument("--resolution", type=int, choices=[1, 2, 5], default=1,
                   help="horizontal voxel size, m (obstacles kept as the maximum they cover)")


def _bounds(text: str | None, name: str) -> tuple[float, float, float, float] | None:
    if not text:
        return None
    v = parse_numbers(text, name)
    if len(v) != 4:
        raise InvalidInput(f"{text!r} is not four comma-separated numbers", name)
    return v  # type: ignore[return-value]


def _area(city, args: argparse.Namespace):  # noqa: ANN001, ANN202 - City -> Area | None
    """The area of ``--area`` or ``--area-lonlat`` on ``city``'s grid (None: neither given)."""
    box, ll = _bounds(args.area, "area"), _bounds(args.area_lonlat, "area_lonlat")
    return None if box is None and ll is None else specs.map_area(city.meta, box, ll)


def map_spec_of(city, args: argparse.Namespace):  # noqa: ANN001, ANN201 - City -> MapSpec
    """The map of ``build-map``'s options on ``city``: :func:`covpath.specs.map_spec`, as ``POST /v1/maps``
    makes it from the same options."""
    return specs.map_spec(city.city_id, city.meta, args.bands, args.antenna, args.top_agl, args.exact,
                          args.resolution, area=_bounds(args.area, "area"),
                          area_lonlat=_bounds(args.area_lonlat, "area_lonlat"))


@command("import-city", _cfg_import)
def _import_city(args: argparse.Namespace) -> int:
    """Store a real city from a DSM GeoTIFF, building footprints or an OpenStreetMap extract and a site
    list; prints what the import did and the city id (with --build, then builds a map and prints its id
    last).

    Examples:
      covpath import-city --dsm helsinki_dsm.tif --sites sites.csv
      covpath import-city --osm helsinki.osm.pbf --bbox 24.93,60.16,24.96,60.18 \
          --sites cells.csv --sites-operator 244-91 --build --bands nr3500
    """
    from covpath.city import City
    from covpath.loaders import load_footprints_city, load_geotiff_city, load_osm_city, sites_options

    given = [n for n in ("dsm", "footprints", "osm") if getattr(args, n)]
    if len(given) != 1:
        raise InvalidInput("give exactly one of --dsm, --footprints or --osm", "dsm")
    opts = sites_options(args.sites_format, args.sites_columns, args.sites_radios, args.sites_operator,
                         args.sites_merge_m)
    common = {"sites": args.sites, "name": args.name, "sites_options": opts}
    if args.dsm:
        city = load_geotiff_city(args.dsm, dtm=args.dtm, **common)
    elif args.footprints:
        city = load_footprints_city(args.footprints, crs_epsg=args.footprints_epsg, **common)
    else:
        bbox = _bounds(args.bbox, "bbox")
        if bbox is None and args.area_lonlat:  # the area and its margin
            bbox = _widen(_bounds(args.area_lonlat, "area_lonlat"), DEFAULT_MARGIN_M)
        city = load_osm_city(args.osm, bbox=bbox, crs_epsg=args.crs, dtm=args.dtm, **common)
    area = _area(city, args)
    if area is not None:
        notes = tuple(n for n in city.meta.notes if not n.startswith("area:"))
        city = City(meta=city.meta.model_copy(update={"area": area, "notes": notes}), dsm=city.dsm,
                    ground=city.ground)
    for note in city.meta.notes:
        say(note)
    a = city.meta.area
    say(f"city {city.meta.name}: {city.meta.shape[1]} x {city.meta.shape[0]} m in EPSG:{city.meta.crs_epsg}, "
        f"{len(city.meta.sites)} sites, area {a.shape[1]} x {a.shape[0]} m")
    store = open_store(args)
    cid = store.put_city(city)
    say(cid)
    if args.build:
        _build(store, city, specs.map_spec(city.city_id, city.meta, args.bands, args.antenna, args.top_agl,
                                           args.exact, args.resolution))
    return 0


def _widen(box: tuple[float, float, float, float] | None, metres: float) -> tuple[float, float, float, float]:
    """A lon/lat box widened by ``metres`` on every side."""
    import math

    assert box is not None
    dlat = metres / 111_320.0
    dlon = dlat / max(math.cos(math.radians((box[1] + box[3]) / 2)), 1e-6)
    return (max(box[0] - dlon, -180.0), max(box[1] - dlat, -90.0), min(box[2] + dlon, 180.0),
            min(box[3] + dlat, 90.0))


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
    _build_options(p)
    _area_options(p, "the map's area (default: the city's evaluation area)")


@command("build-map", _cfg_build)
def _build_map(args: argparse.Namespace) -> int:
    """Build the SINR volume of every band over a city's area; prints the map id last.

    The id is a content address of the inputs: building the same map twice does nothing.
    """
    store = open_store(args)
    city = resolve_city(store, args.city)
    _build(store, city, map_spec_of(city, args))
    return 0


def _build(store, city, spec) -> None:  # noqa: ANN001 - Store, City, MapSpec
    """Build ``spec`` with a progress bar (on a terminal); print the map id last."""
    from tqdm import tqdm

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


def _cfg_warm_up(p: argparse.ArgumentParser) -> None:
    pass


@command("warm-up", _cfg_warm_up)
def _warm_up(args: argparse.Namespace) -> int:
    """Compile every numba kernel into numba's on-disk cache, so that later processes load them.

    Builds a small map in a temporary store, plans a path with every planner on it and evaluates two
    pairs: ~70 s the first time on 2 cores, ~3 s once the cache holds the kernels. make's setup and
    the service image run it.
    """
    import time

    from covpath.jit import warm_up

    t0 = time.perf_counter()
    say("compiling covpath's numba kernels into numba's cache (about a minute the first time, seconds after)")
    t = warm_up(lambda step: say(f"  [{time.perf_counter() - t0:5.1f} s] {step}"))
    say(f"numba kernels ready: build {t['build_s']:.1f} s, plans {t['plans_s']:.1f} s")
    return 0


def _cfg_info(p: argparse.ArgumentParser) -> None:
    p.add_argument("map_id", help="a map id (covpath maps lists them), or demo")


@command("info", _cfg_info)
def _info(args: argparse.Namespace) -> int:
    """Print a map's metadata as JSON: bands, grid, cells, timings, SINR and outage per height."""
    from covpath.cli._common import open_map_ref

    m = open_map_ref(open_store(args), args.map_id)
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


def _cfg_export_slice(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", required=True, help="map id, or 'demo'")
    p.add_argument("--band", required=True, help="band id")
    h = p.add_mutually_exclusive_group(required=True)
    h.add_argument("--agl", type=float, help="height above the ground of each column, m")
    h.add_argument("--amsl", type=float, help="altitude, m (the map's vertical datum)")
    p.add_argument("--out", help="GeoTIFF output (default: slice-<map>-<band>-<height>.tif here)")


@command("export-slice", _cfg_export_slice)
def _export_slice(args: argparse.Namespace) -> int:
    """Write a horizontal slice as a Cloud-Optimized GeoTIFF: SINR (dB), serving cell and outage bands,
    georeferenced in the map CRS (QGIS, GDAL and rasterio open it); prints the file name."""
    from pathlib import Path

    from covpath.cli._common import open_map_ref
    from covpath.exports import slice_geotiff

    cmap = open_map_ref(open_store(args), args.map)
    body = slice_geotiff(cmap, args.band, agl=args.agl, amsl=args.amsl)
    height = f"agl{args.agl:g}" if args.agl is not None else f"amsl{args.amsl:g}"
    out = Path(args.out or f"slice-{cmap.map_id}-{args.band}-{height}.tif")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(body)
    say(str(out))
    return 0
