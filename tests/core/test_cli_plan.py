"""The planning commands of the CLI (covpath.cli.plan): plan writes every format the registry knows."""

from __future__ import annotations

import json

import pytest
from test_planning import ends  # noqa: F401 - the fixture

from covpath.cli import main
from covpath.coverage import CoverageMap
from covpath.store import Store


def test_cli_plan(small_store: Store, small_map: CoverageMap, ends, tmp_path, capsys) -> None:  # noqa: F811
    start, goal = ends
    out = tmp_path / "p.geojson"
    args = ["--store", small_store.url, "plan", "--map", small_map.map_id, "--band", "mmw28", "--planner",
            "caastar", "--from", f"{start['x']},{start['y']}", "--to", f"{goal['x']},{goal['y']},30",
            "--param", "c_norm=2.0", "--out", str(out), "--out", str(tmp_path / "p.plan"),
            "--out", str(tmp_path / "p.kml")]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "mean SINR" in text and "outage probability" in text and "handovers" in text
    g = json.loads(out.read_text())
    assert g["properties"]["params"]["c_norm"] == 2.0 and g["properties"]["band"] == "mmw28"
    assert g["properties"]["agl"][-1] == pytest.approx(30.0, abs=0.5)
    assert json.loads((tmp_path / "p.plan").read_text())["fileType"] == "Plan"
    assert (tmp_path / "p.kml").read_text().startswith("<?xml")
    assert main([*args[:-6], "--out", str(tmp_path / "p.txt")]) == 2
    assert "error: out:" in capsys.readouterr().err and not (tmp_path / "p.txt").exists()
    bad = args.copy()
    bad[bad.index("--from") + 1] = "0,0"
    assert main(bad) == 2
    assert "error: start:" in capsys.readouterr().err


def test_cli_plan_caa3d(small_store: Store, small_map: CoverageMap, ends, tmp_path,  # noqa: F811
                        capsys) -> None:
    start, goal = ends
    out = tmp_path / "c.geojson"
    args = ["--store", small_store.url, "plan", "--map", small_map.map_id, "--band", "mmw28", "--planner",
            "caa3d", "--from", f"{start['x']},{start['y']}", "--to", f"{goal['x']},{goal['y']}",
            "--param", "w=0.5", "--param", "lattice_m=2", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    props = json.loads(out.read_text())["properties"]
    assert props["planner"] == "caa3d" and props["params"]["lattice_m"] == 2 and props["params"]["w"] == 0.5
    assert props["metrics"]["length_normalised"] > 0.5
    bad = [*args[:-4], "--param", "lattice_m=9"]
    assert main(bad) == 2
    assert "params.lattice_m" in capsys.readouterr().err
