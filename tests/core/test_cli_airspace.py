"""``covpath zones``, ``plan --zones``, ``check-route`` and ``evaluate --zones`` (covpath.cli.airspace) as
a user runs them (the CLI's entry in this process: tests/core/test_cli.py runs the installed script)."""

from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covpath.cli import main
from covpath.coverage import CoverageMap
from covpath.crs import to_lonlat
from covpath.store import Store


@dataclass
class Ran:
    returncode: int
    stdout: str
    stderr: str


def run(*args: str, store: Store, cwd: Path) -> Ran:
    """``covpath ARGS`` in this process (the CLI's own entry, :func:`covpath.cli.main`), in ``cwd``."""
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["--store", store.url, *args])
    finally:
        os.chdir(old)
    return Ran(code, out.getvalue(), err.getvalue())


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
