"""The ``covpath`` command line.

Commands register themselves in :data:`COMMANDS` with :func:`command`; each gets the parsed arguments
and returns an exit code. Domain errors print ``error: <field>: <reason>`` and exit with status 2.
The store root comes from ``--store`` or ``$COVPATH_STORE`` (default ``./data/store``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable

from covpath.errors import CovpathError, InvalidInput

DEFAULT_STORE = "data/store"
Handler = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Handler]] = {}


def command(name: str, configure: Callable[[argparse.ArgumentParser], None]):  # noqa: ANN201
    """Register ``fn(args) -> int`` as subcommand ``name``; ``configure`` adds its arguments."""

    def deco(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        COMMANDS[name] = (configure, fn)
        return fn

    return deco


def open_store(args: argparse.Namespace):  # noqa: ANN201 - covpath.store.Store
    from covpath.store import Store

    return Store(args.store)


def resolve_city(store, ref: str):  # noqa: ANN001, ANN201
    """``demo`` (built in) or the id of a city in the store."""
    if ref == "demo":
        from covpath.demo import demo_city

        city = demo_city()
        store.put_city(city)
        return city
    return store.get_city(ref)


def parse_bands(text: str) -> tuple:
    from covpath.bands import resolve_bands

    return resolve_bands([b.strip() for b in text.split(",") if b.strip()])


def _cfg_build(p: argparse.ArgumentParser) -> None:
    p.add_argument("--city", default="demo", help="'demo' or a stored city id")
    p.add_argument("--bands", default="lte1800,nr3500,mmw28", help="comma-separated band ids")
    p.add_argument("--antenna", choices=["omni", "sector3"], default="omni")
    p.add_argument("--top-agl", type=float, default=120.0, help="volume top above the highest ground, m")
    p.add_argument("--exact", action="store_true",
                   help="every cell exactly at every voxel (no far-field aggregation; the reference)")
    p.add_argument("--resolution", type=int, choices=[1, 2, 5], default=1,
                   help="horizontal voxel size, m (default 1; obstacles kept as the maximum they cover)")


@command("build-map", _cfg_build)
def _build_map(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from covpath.antennas import AntennaModel
    from covpath.volume import FarField, MapSpec, snap_area

    store = open_store(args)
    city = resolve_city(store, args.city)
    spec = MapSpec(
        city_id=city.city_id,
        bands=parse_bands(args.bands),
        antenna=AntennaModel(kind=args.antenna),
        area=snap_area(city.meta.area, args.resolution),
        top_agl=args.top_agl,
        far_field=None if args.exact else FarField(),
        resolution_m=args.resolution,
    )
    if store.map_state(spec.map_id) == "complete":
        print(f"map {spec.map_id} is already built")
    else:
        bar = tqdm(total=0, unit="tile", desc="building", disable=not sys.stderr.isatty())

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        store.build_map(city, spec, progress=progress)
        bar.close()
        t = store.open_map(spec.map_id).info()["timings"]
        print(f"built map {spec.map_id} in {t.get('total_s', 0):.1f} s")
    print(spec.map_id)
    return 0


def _cfg_demo_city(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", type=int, default=1500, help="edge of the square city, m (default 1500)")
    p.add_argument("--sites", type=int, default=19, help="number of sites (default 19)")
    p.add_argument("--seed", type=int, default=7, help="generator seed (default 7, the demo's)")


@command("demo-city", _cfg_demo_city)
def _demo_city(args: argparse.Namespace) -> int:
    """Store a synthetic city made by the demo generator (any size); prints its id last."""
    from covpath.demo import demo_city

    if not 200 <= args.size <= 20_000:
        raise InvalidInput(f"must be between 200 and 20000 m, got {args.size}", "size")
    if not 1 <= args.sites <= 5000:
        raise InvalidInput(f"must be between 1 and 5000, got {args.sites}", "sites")
    city = demo_city(args.size, args.sites, seed=args.seed)
    cid = open_store(args).put_city(city)
    a = city.meta.area
    print(f"city {city.meta.name}: {args.size} m x {args.size} m, {args.sites} sites, area "
          f"{a.shape[1]} x {a.shape[0]} m")
    print(cid)
    return 0


def _cfg_info(p: argparse.ArgumentParser) -> None:
    p.add_argument("map_id")


@command("info", _cfg_info)
def _info(args: argparse.Namespace) -> int:
    m = open_store(args).open_map(args.map_id)
    info = m.info()
    info["height_summary"] = {
        b: [h for h in m.height_summary(b) if h["agl"] in (10, 22, 30, 60, 90, 120)] for b in m.bands
    }
    print(json.dumps(info, indent=2))
    return 0


def _cfg_city_figure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--city", default="demo")
    p.add_argument("--out", default="docs/demo-city.png")


@command("city-figure", _cfg_city_figure)
def _city_figure(args: argparse.Namespace) -> int:
    from covpath.plots import city_figure

    store = open_store(args)
    city = resolve_city(store, args.city)
    city_figure(city, args.out)
    print(args.out)
    return 0


def _cfg_import(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dsm", help="GeoTIFF surface model")
    p.add_argument("--dtm", help="GeoTIFF terrain model (optional)")
    p.add_argument("--footprints", help="GeoJSON building footprints (instead of --dsm)")
    p.add_argument("--footprints-epsg", type=int, help="map CRS for footprints given in lon/lat")
    p.add_argument("--sites", required=True, help="sites CSV or GeoJSON")
    p.add_argument("--name", default="city")


@command("import-city", _cfg_import)
def _import_city(args: argparse.Namespace) -> int:
    from covpath.loaders import load_footprints_city, load_geotiff_city

    if bool(args.dsm) == bool(args.footprints):
        raise InvalidInput("give exactly one of --dsm or --footprints", "dsm")
    if args.dsm:
        city = load_geotiff_city(args.dsm, sites=args.sites, dtm=args.dtm, name=args.name)
    else:
        city = load_footprints_city(
            args.footprints, sites=args.sites, crs_epsg=args.footprints_epsg, name=args.name
        )
    cid = open_store(args).put_city(city)
    print(cid)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered command."""
    import covpath.cli_plan  # noqa: F401 - registers plan/evaluate/profile-figure

    parser = argparse.ArgumentParser(prog="covpath", description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=os.environ.get("COVPATH_STORE", DEFAULT_STORE))
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (configure, fn) in COMMANDS.items():
        p = sub.add_parser(name, help=(fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else None)
        configure(p)
        p.set_defaults(_fn=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``covpath`` script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._fn(args))
    except CovpathError as e:
        where = f"{e.field}: " if e.field else ""
        print(f"error: {where}{e.reason}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
