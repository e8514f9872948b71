"""The covpath CLI end to end: import a GeoTIFF city, build a map, show it; errors exit non-zero."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import from_origin

from covpath.city import default_area
from covpath.demo import demo_city


def run(*args: str, store: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COVPATH_STORE": str(store)}
    return subprocess.run(
        [sys.executable, "-m", "covpath.cli", *args], capture_output=True, text=True, env=env, timeout=300
    )


def write_tif(path: Path, values: np.ndarray, c: float, f: float) -> None:
    with rasterio.open(path, "w", driver="GTiff", height=values.shape[0], width=values.shape[1], count=1,
                       dtype="float32", crs="EPSG:31370", transform=from_origin(c, f, 1.0, 1.0)) as dst:
        dst.write(values, 1)


def test_import_build_info(tmp_path: Path) -> None:
    city = demo_city(200, n_sites=3, seed=2)
    c, f = city.meta.transform[2], city.meta.transform[5]
    tif, dtm = tmp_path / "dsm.tif", tmp_path / "dtm.tif"
    write_tif(tif, city.dsm, c, f)
    write_tif(dtm, city.ground, c, f)
    sites = tmp_path / "sites.csv"
    sites.write_text(
        "id,x,y,height\n" + "".join(f"{s.id},{s.x},{s.y},{s.height_agl}\n" for s in city.meta.sites)
    )
    store = tmp_path / "store"
    r = run("import-city", "--dsm", str(tif), "--dtm", str(dtm), "--sites", str(sites), store=store)
    assert r.returncode == 0, r.stderr
    cid = r.stdout.strip()
    assert len(cid) == 16
    r = run("build-map", "--city", cid, "--bands", "lte1800,mmw28", store=store)
    assert r.returncode == 0, r.stderr
    map_id = r.stdout.strip().splitlines()[-1]
    r2 = run("build-map", "--city", cid, "--bands", "lte1800,mmw28", store=store)
    assert "already built" in r2.stdout and r2.stdout.strip().splitlines()[-1] == map_id
    r = run("info", map_id, store=store)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert [b["id"] for b in info["bands"]] == ["lte1800", "mmw28"]
    assert info["grid"]["shape"][1:] == list(default_area((200, 200)).shape)
    assert np.isfinite(info["height_summary"]["lte1800"][0]["mean_sinr_db"])


def test_errors_exit_2_with_a_message(tmp_path: Path) -> None:
    r = run("build-map", "--city", "demo", "--bands", "lte900", store=tmp_path)
    assert r.returncode == 2 and "bands" in r.stderr and "lte900" in r.stderr and "Traceback" not in r.stderr
    r = run("info", "0123456789abcdef", store=tmp_path)
    assert r.returncode == 2 and "no map" in r.stderr
    r = run("import-city", "--dsm", str(tmp_path / "missing.tif"), "--sites", "x.csv", store=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_demo_city_of_any_size_and_coarse_or_exact_builds(tmp_path: Path) -> None:
    store = tmp_path / "store"
    r = run("demo-city", "--size", "320", "--sites", "4", "--seed", "3", store=store)
    assert r.returncode == 0, r.stderr
    cid = r.stdout.strip().splitlines()[-1]
    assert cid == demo_city(320, 4, seed=3).city_id
    ids = []
    for extra in (["--resolution", "2"], ["--exact"]):
        r = run("build-map", "--city", cid, "--bands", "nr3500", *extra, store=store)
        assert r.returncode == 0, r.stderr
        ids.append(r.stdout.strip().splitlines()[-1])
    assert ids[0] != ids[1]
    info = json.loads(run("info", ids[0], store=store).stdout)
    assert info["grid"]["resolution_m"] == 2
    r = run("demo-city", "--size", "50", store=store)
    assert r.returncode == 2 and "size" in r.stderr and "Traceback" not in r.stderr
