"""``covpath zones``, ``plan --zones`` and ``check-route`` (covpath.cli.airspace) as a user runs them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.store import Store


def run(*args: str, store: Store, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COVPATH_STORE": store.url}
    return subprocess.run([sys.executable, "-m", "covpath.cli", *args], capture_output=True, text=True,
                          env=env, timeout=300, cwd=cwd)


def test_zones_plan_around_check_and_repair(small_store: Store, small_map: CoverageMap,
                                            tmp_path: Path) -> None:
    a, city = small_map.area, small_map.city
    r = (a.row0 + a.row1) / 2
    (x0, x1), (y0, y1) = city.grid_to_xy(np.array([a.col0 + 8.0, a.col1 - 9.0]), np.array([r, r]))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ring = np.array([[cx - 15, cy - 15], [cx + 15, cy - 15], [cx + 15, cy + 15], [cx - 15, cy + 15],
                     [cx - 15, cy - 15]])
    lon, lat = to_lonlat(city.meta.crs_epsg, ring[:, 0], ring[:, 1])
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"id": "school", "upper_m": 200},
        "geometry": {"type": "Polygon", "coordinates": [[[float(u), float(v)] for u, v in zip(lon, lat,
                                                                                             strict=True)]]}}]}))
    got = run("zones", "import", str(zones), store=small_store, cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    zid = got.stdout.strip().splitlines()[-1]
    assert "geozone 'school'" in got.stdout and len(zid) == 16
    assert zid in run("zones", "list", store=small_store, cwd=tmp_path).stdout
    ends = ["--from", f"{x0},{y0}", "--to", f"{x1},{y1}", "--band", "lte1800", "--map", small_map.map_id]
    got = run("plan", *ends, "--zones", zid, "--out", "around.geojson", "--out", "around.plan",
              store=small_store, cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    assert "geozones            1 enforced, 0 ignored, 0 nodes inside one" in got.stdout
    # a straight mission planned without the zones crosses it: check-route says so (exit 1)
    got = run("plan", *ends, "--planner", "straight", "--out", "straight.plan", store=small_store,
              cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    check = ["check-route", "--map", small_map.map_id, "--band", "lte1800", "--zones", zid]
    got = run(*check, "straight.plan", store=small_store, cwd=tmp_path)
    assert got.returncode == 1 and "geozone school (PROHIBITED" in got.stdout, got.stdout + got.stderr
    got = run(*check, "around.plan", store=small_store, cwd=tmp_path)
    assert "violations          0" in got.stdout, got.stdout
    got = run(*check, "--repair", "caa3d", "--out", "fixed.plan", "straight.plan", store=small_store,
              cwd=tmp_path)
    assert "wrote fixed.plan" in got.stdout, got.stdout + got.stderr
    got = run(*check, "fixed.plan", "--json", store=small_store, cwd=tmp_path)
    assert json.loads(got.stdout)["violation_count"]["geozone"] == 0
    got = run("evaluate", "--map", small_map.map_id, "--pairs", "30", "--bands", "lte1800", "--no-figures",
              "--no-backward", "--zones", zid, "--out", "ev", store=small_store, cwd=tmp_path)
    assert got.returncode == 0, got.stderr
    assert "nodes inside a zone: 0" in got.stdout and " of 30 pairs flown" in got.stdout, got.stdout
    # bad input: a clear message, exit 2
    (tmp_path / "bad.json").write_text('{"type": "FeatureCollection", "features": []}')
    got = run("zones", "import", "bad.json", store=small_store, cwd=tmp_path)
    assert got.returncode == 2 and "error:" in got.stderr and "Traceback" not in got.stderr
    got = run(*check, "nothere.plan", store=small_store, cwd=tmp_path)
    assert got.returncode == 2 and "no file" in got.stderr
