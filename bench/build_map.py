"""Benchmark: the demo map build (docs/design.md 5), and horizon maps against gdal_viewshed.

Prints and writes to ``bench/RESULTS.md`` (section "Map build"): horizon maps for all sites, volume
compute per band and for all bands at once, zarr write, total, for ``omni`` and ``sector3``; and one
site's horizon map from ``gdal_viewshed -om GROUND`` (Debian's gdal-bin, when installed) on the same
DSM, both compared with the exact 1 m ray-marching reference on voxels.

Run: ``.venv/bin/python bench/build_map.py [--quick]`` (``--quick``: skip sector3 and per-band runs).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import machine, run_label, write_section  # noqa: E402

from covpath.antennas import AntennaModel
from covpath.bands import DEFAULT_BANDS
from covpath.city import City
from covpath.demo import demo_city
from covpath.jit import warm_up
from covpath.los import horizon_heights, horizon_heights_raymarch, los_agreement
from covpath.store import Store
from covpath.volume import MapSpec, TileContext, VolumeGrid

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Map build (bench/build_map.py)"
HISTORY = "| run | `omni` | `sector3` | horizon maps |\n|---|---|---|---|"
"""The header of the section's earlier runs (:data:`_results.EARLIER`)."""


def compute_only(city: City, spec: MapSpec) -> float:
    grid = VolumeGrid.for_city(city, spec)
    ctx = TileContext(city, spec, grid)
    t0 = time.perf_counter()
    for tile in grid.tiles():
        for _part in ctx.parts(tile):
            pass
    return time.perf_counter() - t0


def build(city: City, antenna: str, root: Path) -> dict[str, float]:
    store = Store(str(root / antenna))
    spec = MapSpec(
        city_id=city.city_id,
        bands=tuple(DEFAULT_BANDS.values()),
        area=city.meta.area,
        antenna=AntennaModel(kind=antenna),
    )
    t0 = time.perf_counter()
    store.build_map(city, spec)
    total = time.perf_counter() - t0
    t = store.open_map(spec.map_id).info()["timings"]
    return {
        "total_s": total,
        "create_s": t["create_s"],
        "compute_s": t["compute_s"],
        "write_s": total - t["create_s"] - t["compute_s"],
    }


def gdal_version() -> str:
    """``gdal_viewshed`` and its GDAL version, or that it is not installed (it is not a dependency)."""
    exe = shutil.which("gdalinfo")
    if shutil.which("gdal_viewshed") is None or exe is None:
        return "gdal_viewshed (not installed: not a dependency)"
    out = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.strip()
    return f"gdal_viewshed of {out.split(',')[0]} (installed by hand: not a dependency)"


def gdal_viewshed(city: City, site_index: int, tmp: Path) -> tuple[np.ndarray, float] | None:
    """Horizon heights of one site from gdal_viewshed -om GROUND (None when gdal is not installed)."""
    exe = shutil.which("gdal_viewshed")
    if exe is None:
        return None
    import rasterio
    from rasterio.transform import from_origin

    a, _b, c, _d, _e, f = city.meta.transform
    src = tmp / "dsm.tif"
    with rasterio.open(
        src,
        "w",
        driver="GTiff",
        height=city.dsm.shape[0],
        width=city.dsm.shape[1],
        count=1,
        dtype="float32",
        crs=f"EPSG:{city.meta.crs_epsg}",
        transform=from_origin(c, f, a, a),
    ) as d:
        d.write(city.dsm, 1)
    site = city.meta.sites[site_index]
    col, row, zs = city.site_grid()[site_index]
    oz = zs - float(city.dsm[int(round(row)), int(round(col))])
    out = tmp / "vs.tif"
    cmd = [
        exe,
        "-q",
        "-om",
        "GROUND",
        "-ox",
        str(site.x),
        "-oy",
        str(site.y),
        "-oz",
        f"{oz:.3f}",
        "-tz",
        "0",
        "-cc",
        "1.0",
        "-f",
        "GTiff",
        str(src),
        str(out),
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    dt = time.perf_counter() - t0
    with rasterio.open(out) as ds:
        above = ds.read(1).astype(np.float32)  # min target height above the surface for visibility
    return city.dsm + above, dt


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    city = demo_city()
    a = city.meta.area
    lines: list[str] = []

    def say(s: str) -> None:
        print(s, flush=True)
        lines.append(s)

    label = run_label()
    say(f"Machine: {machine()}")
    say("")
    # every kernel loaded (or compiled) before timing; the 200 m city of before had no far cells, so the
    # demo build loaded the far-field kernel inside its timing
    warm_up()
    t0 = time.perf_counter()
    horizon_heights(city)
    t_hor_area = time.perf_counter() - t0
    from covpath.city import Area

    full = Area(row0=0, row1=city.dsm.shape[0], col0=0, col1=city.dsm.shape[1])
    t0, c0 = time.perf_counter(), time.process_time()
    horizon_heights(city, full)
    t_hor_full, cpu_hor_full = time.perf_counter() - t0, time.process_time() - c0
    per_site = t_hor_full / len(city.meta.sites)
    say("| step | seconds | target |")
    say("|---|---|---|")
    say(f"| horizon maps, 19 sites, 1500 x 1500 (wall; CPU {cpu_hor_full:.2f} s) | {t_hor_full:.2f} | <= 1 |")
    say(f"| horizon maps, 19 sites, 1000 x 1000 area | {t_hor_area:.2f} | |")

    totals: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        kinds = ["omni"] if args.quick else ["omni", "sector3"]
        for kind in kinds:
            r = build(city, kind, Path(d))
            totals[kind] = r["total_s"]
            target = {"omni": "<= 6", "sector3": "<= 15"}[kind]
            say(f"| `{kind}` 3 bands: create (rasters, empty arrays) | {r['create_s']:.2f} | |")
            say(f"| `{kind}` 3 bands: volume compute (horizons per tile included) | {r['compute_s']:.2f} | |")
            say(f"| `{kind}` 3 bands: zarr write + stats | {r['write_s']:.2f} | |")
            say(f"| **`{kind}` 3 bands: total** | **{r['total_s']:.2f}** | {target} |")
    if not args.quick:
        for bid, band in DEFAULT_BANDS.items():
            spec = MapSpec(city_id=city.city_id, bands=(band,), area=a)
            t_c = compute_only(city, spec)
            say(f"| volume compute, `{bid}` alone (omni, horizons included) | {t_c:.2f} | ~1 |")

    # LoS accuracy and gdal_viewshed, against exact 1 m ray marching, on 3 sites
    say("")
    say("LoS classification vs exact 1 m ray marching (share of above-surface voxels, 1000 x 1000 area), "
        f"against {gdal_version()}:")
    say("")
    say(f"covpath time per site in the 19-site run above: {per_site:.3f} s (1500 x 1500).")
    say("")
    say("| site | covpath horizon | gdal_viewshed -om GROUND | covpath, 1 site alone | gdal, 1 site |")
    say("|---|---|---|---|---|")
    z = np.arange(np.floor(city.ground.min()), city.ground.max() + 121, dtype=np.float32)
    dsm_a = city.dsm[a.row0 : a.row1, a.col0 : a.col1]
    for k in (0, 4, 9):
        one = City(city.meta.model_copy(update={"sites": (city.meta.sites[k],)}), city.dsm, city.ground)
        t0 = time.perf_counter()
        ours = horizon_heights(one, full)
        t_ours = time.perf_counter() - t0
        ref = horizon_heights_raymarch(one)
        acc_ours = los_agreement(ours[:, a.row0 : a.row1, a.col0 : a.col1], ref, dsm_a, z)
        with tempfile.TemporaryDirectory() as d:
            g = gdal_viewshed(city, k, Path(d))
        if g is None:
            say(f"| {city.meta.sites[k].id} | {acc_ours:.4%} | gdal-bin not installed | {t_ours:.3f} s | - |")
        else:
            gh, t_g = g
            acc_g = los_agreement(gh[None, a.row0 : a.row1, a.col0 : a.col1], ref, dsm_a, z)
            say(f"| {city.meta.sites[k].id} | {acc_ours:.4%} | {acc_g:.4%} | {t_ours:.3f} s | {t_g:.3f} s |")
    row = (f"| {label} | {totals['omni']:.2f} s | "
           + (f"{totals['sector3']:.2f} s" if "sector3" in totals else "-")
           + f" | {t_hor_full:.2f} s ({cpu_hor_full:.2f} s CPU) |")
    write_section(SECTION, "\n".join(lines), (HISTORY, row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
