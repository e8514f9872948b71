"""``covpath raytrace``, ``compare`` and ``calibrate`` on a small city: planes stored beside the map,
compared on the same cells, a calibrated map built; bad input exits 2 naming the field."""

import json
from pathlib import Path

import pytest

from covpath.city import City
from covpath.cli import main
from covpath.raytrace.planes import load_planes
from covpath.specs import map_spec
from covpath.store import Store


def _run(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_raytrace_compare_calibrate(llvm19: str, small_city: City, tmp_path: Path,
                                    capsys: pytest.CaptureFixture) -> None:
    store = Store(str(tmp_path / "store"))
    store.put_city(small_city)
    spec = map_spec(small_city.city_id, small_city.meta, "nr3500")
    store.build_map(small_city, spec)
    s = ["--store", str(tmp_path / "store")]
    m = ["--map", spec.map_id, "--band", "nr3500"]
    code, out, _ = _run(capsys, *s, "raytrace", *m, "--heights", "90,30,60", "--rays", "1e5")
    assert code == 0 and "ray-traced 3 plane(s) of 40 x 40 cells, 4 transmitters" in out
    planes = load_planes(store, spec, "nr3500")
    assert planes.settings.heights == (30.0, 60.0, 90.0) and planes.info["versions"]["sionna-rt"]
    assert planes.path_gain.shape == (3, 4, 40, 40) and (planes.path_gain.max(axis=1) > 0).mean() > 0.99

    code, out, _ = _run(capsys, *s, "compare", *m, "--json")
    rows = json.loads(out)
    assert code == 0 and [r["height_m"] for r in rows] == [30.0, 60.0, 90.0]
    for r in rows:
        # the mesh's exact LoS against covpath's 1 m horizon, and the 3GPP model against the ray tracer
        assert r["los_agree_pct"] >= 99.0 and r["same_serving_pct"] >= 70.0
        assert abs(r["power_median_db"]) < 3.0
    fig = tmp_path / "cmp.png"
    code, out, _ = _run(capsys, *s, "compare", *m, "--figure", str(fig))
    assert code == 0 and "| LoS agreement (%) |" in out and fig.stat().st_size > 10_000
    code, _, err = _run(capsys, *s, "compare", *m, "--figure", str(tmp_path / "no" / "such" / "x.png"))
    assert code == 2 and err.startswith("error: figure: ")
    code, _, err = _run(capsys, *s, "calibrate", *m, "--fit", "30,60", "--test", "60")
    assert code == 2 and err.startswith("error: test: ")

    code, out, _ = _run(capsys, *s, "calibrate", *m, "--json")  # fits on 30 and 90 m, checks on 60 m
    res = json.loads(out)
    cal_id = res["map_id"]
    assert code == 0 and res["band"]["model"] == "log_distance" and res["test_rows"][0]["height_m"] == 60.0
    cal = store.open_map(cal_id)
    assert cal_id != spec.map_id and cal.spec.band("nr3500").model == "log_distance"
    # the calibrated map reads its original's planes, under its own model
    code, out, _ = _run(capsys, *s, "compare", "--map", cal_id, "--band", "nr3500")
    assert code == 0 and "(log_distance)" in out


def test_bad_input_names_the_field(small_store: Store, small_city: City,
                                   capsys: pytest.CaptureFixture) -> None:
    spec = map_spec(small_city.city_id, small_city.meta)
    s = ["--store", str(small_store.url)]
    for args, field in (
        (("raytrace", "--map", spec.map_id, "--band", "nr3500", "--rays", "1.5"), "rays"),
        (("raytrace", "--map", spec.map_id, "--band", "nr3500", "--heights", "30,x"), "heights"),
        (("raytrace", "--map", spec.map_id, "--band", "nr3500", "--cell", "0"), "cell"),
        (("raytrace", "--map", spec.map_id, "--band", "nr3500", "--seed", "-1"), "seed"),
        (("raytrace", "--map", spec.map_id, "--band", "nr3500", "--heights", "30,30"), "heights"),
        (("compare", "--map", spec.map_id, "--band", "lte1800"), "band"),
        (("compare", "--map", spec.map_id, "--band", "wifi"), "band"),
        (("calibrate", "--map", spec.map_id, "--band", "mmw28"), "band"),
        (("compare", "--map", "0123456789abcdef", "--band", "nr3500"), "map"),
    ):
        code, _, err = _run(capsys, *s, *args)
        assert code == 2 and err.startswith(f"error: {field}: "), (args, err)
