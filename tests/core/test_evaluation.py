"""The paper's evaluation on a small map: pairs, plan() agreement, tables, figures (docs/design.md 2.9)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from covpath.cli import main
from covpath.coverage import CoverageMap
from covpath.evaluation import (
    VARIANTS,
    Evaluation,
    evaluate,
    sample_pairs,
    write_report,
)
from covpath.planning import plan
from covpath.profile import guard_surface
from covpath.request import PlanRequest
from covpath.store import Store

N = 12


@pytest.fixture(scope="module")
def ev(small_map: CoverageMap) -> Evaluation:
    return evaluate(small_map, N, seed=3, workers=2)


def test_guard_surface_matches_a_brute_force_disc(small_map: CoverageMap) -> None:
    rng = np.random.default_rng(0)
    a = small_map.area
    dsm = small_map.city.dsm
    cols = rng.uniform(a.col0, a.col1 - 1, 400)
    rows = rng.uniform(a.row0, a.row1 - 1, 400)
    cols[:50] = np.round(cols[:50]) + 0.5  # exact half pixels, where rounding matters
    got = guard_surface(dsm, rows, cols, 3.0)
    rr, cc = np.mgrid[0 : dsm.shape[0], 0 : dsm.shape[1]]
    for k in range(400):
        near = np.hypot(rr - rows[k], cc - cols[k]) <= 3.0
        assert got[k] == dsm[near].max()


def test_pairs_are_seeded_feasible_and_far_apart(small_map: CoverageMap, ev: Evaluation) -> None:
    pairs = sample_pairs(small_map, N, seed=3)
    assert np.array_equal(pairs, ev.pairs)
    assert not np.array_equal(pairs, sample_pairs(small_map, N, seed=4))
    a = small_map.area
    assert (np.hypot(pairs[:, 2] - pairs[:, 0], pairs[:, 3] - pairs[:, 1]) >= 100.0).all()
    for c, r in (pairs[:, :2].T, pairs[:, 2:].T):
        assert (c >= a.col0).all() and (c <= a.col1 - 1).all()
        assert (r >= a.row0).all() and (r <= a.row1 - 1).all()
    _, _, floor, ceiling = small_map.column_limits(pairs[:, 0], pairs[:, 1])
    assert (np.ceil(floor) <= ceiling).all()


def test_evaluation_agrees_with_plan(small_map: CoverageMap, ev: Evaluation) -> None:
    """Every number of the evaluation is what :func:`plan` gives for the same pair and planner."""
    for p in (0, 5, N - 1):
        x0, y0, x1, y1 = ev.pairs_xy[p]
        for vi, var in enumerate(ev.variants):
            for bi, band in enumerate(ev.bands):
                req = PlanRequest(band=band, planner=var.planner, start={"x": x0, "y": y0},
                                  goal={"x": x1, "y": y1}, params=var.params.model_dump())
                m = plan(small_map, req).metrics
                assert ev.nodes[vi, bi, p] == m["n_nodes"]
                assert ev.length_m[vi, bi, p] == pytest.approx(m["length_m"])
                assert ev.sinr_sum[vi, bi, p] / m["n_nodes"] == pytest.approx(m["mean_sinr_db"])
                assert ev.outage_nodes[vi, bi, p] == round(m["outage_probability"] * m["n_nodes"])
                assert ev.handovers[vi, bi, p] == m["handovers"]


def test_tables(ev: Evaluation) -> None:
    names = [v.name for v in VARIANTS]
    assert names == ["straight", "agl22", "caastar", "caastar_backward", "och"]
    ln = ev.table("length_normalised")
    assert all(v == pytest.approx(1.0) for v in ln["straight"].values())
    sinr = ev.table("mean_sinr_db")
    op = ev.table("outage_probability")
    for b in ev.bands:
        vi = names.index("och")
        want = ev.sinr_sum[vi, ev.bands.index(b)].sum() / ev.nodes[vi, ev.bands.index(b)].sum()
        assert sinr["och"][b] == pytest.approx(want)
        assert 0.0 <= op["caastar"][b] <= 1.0
        # the coverage-aware planners see more coverage than the straight path
        assert min(sinr["och"][b], sinr["caastar"][b]) > sinr["straight"][b]
        # CAA* may be shorter than straight: its diagonal climbs beat the vertical ones
        assert ln["caastar_backward"][b] > ln["caastar"][b] > 0.9
    assert ev.hist.sum(axis=2).tolist() == ev.nodes.sum(axis=2).tolist()
    runs = sum(r.size for r in ev.runs.values())
    assert runs <= ev.outage_nodes.sum()


def test_workers_do_not_change_results(small_map: CoverageMap, ev: Evaluation) -> None:
    one = evaluate(small_map, N, seed=3, workers=1, bands=("mmw28",), variants=VARIANTS[:3])
    bi = ev.bands.index("mmw28")
    assert np.array_equal(one.nodes[:, 0], ev.nodes[:3, bi])
    assert np.array_equal(one.length_m[:, 0], ev.length_m[:3, bi])
    assert np.array_equal(one.hist[:, 0], ev.hist[:3, bi])
    assert np.array_equal(one.runs[("caastar", "mmw28")], ev.runs[("caastar", "mmw28")])


def test_report_files(ev: Evaluation, tmp_path) -> None:
    files = write_report(ev, tmp_path / "eval")
    for name in ("mean_sinr_db", "mean_outage_length_m", "outage_probability", "length_normalised"):
        assert f"{name}.md" in files and f"{name}.csv" in files
    for png in ("sinr_cdf_lte1800.png", "sinr_cdf_nr3500.png", "sinr_cdf_mmw28.png", "outage_probability.png",
                "outage_length_cdf.png", "length_normalised.png"):
        assert files[png].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "eval" / "mean_sinr_db.md").read_text()
    assert "Table I" in table and "| Straight path |" in table and "1.61" in table and "4.97" in table
    assert "CAA* (allow_backward)" in table
    assert "49.9" in (tmp_path / "eval" / "mean_outage_length_m.md").read_text()
    with open(tmp_path / "eval" / "mean_sinr_db.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["planner", "lte1800", "4G_paper", "nr3500", "5G 3.5 GHz_paper", "mmw28",
                       "5G 28 GHz_paper"]
    assert [r[0] for r in rows[1:]] == [v.label for v in VARIANTS]
    assert float(rows[1][1]) == pytest.approx(ev.table("mean_sinr_db")["straight"]["lte1800"], abs=0.006)
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["pairs"] == N and "length_normalised_per_pair" in summary["tables"]
    with open(tmp_path / "eval" / "paths.csv") as fh:
        assert sum(1 for _ in fh) == 1 + N * len(VARIANTS) * len(ev.bands)


def test_cli_evaluate_and_profile_figure(small_store: Store, small_map: CoverageMap, ev: Evaluation, tmp_path,
                                         capsys) -> None:
    out = tmp_path / "cli-eval"
    args = ["--store", small_store.url, "evaluate", "--map", small_map.map_id, "--pairs", "4", "--seed", "1",
            "--bands", "nr3500", "--no-figures", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "Table I" in text and "Table II" in text
    assert (out / "mean_sinr_db.csv").exists() and not (out / "outage_probability.png").exists()
    x0, y0, x1, y1 = ev.pairs_xy[0]
    png = tmp_path / "profile.png"
    assert main(["--store", small_store.url, "profile-figure", "--map", small_map.map_id, "--band", "mmw28",
                 "--from", f"{x0},{y0}", "--to", f"{x1},{y1}", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    legend = capsys.readouterr().out
    assert all(v.label in legend for v in VARIANTS) and "dB" in legend


def test_cli_pareto_sweep(small_store: Store, small_map: CoverageMap, tmp_path, capsys) -> None:
    out = tmp_path / "pareto"
    args = ["--store", small_store.url, "evaluate", "--map", small_map.map_id, "--pairs", "4", "--seed", "1",
            "--bands", "mmw28", "--pareto", "--weights", "0,1", "--handover-costs", "25", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    assert (out / "pareto_mmw28.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    names = [v["name"] for v in summary["variants"]]
    assert names[-5:] == ["caa3d_w0", "caa3d_w1", "caastar_safe_w0", "caastar_safe_w1", "caa3d_ho25"]
    assert summary["variants"][-1]["params"]["handover_cost"] == 25.0
    tabs = summary["tables"]
    rows = {r.split(" | ")[0].strip("| "): r for r in (out / "sweep.md").read_text().splitlines()
            if r.startswith("| caa")}
    ref = {m: tabs[m]["caastar"]["mmw28"] for m in ("outage_probability", "mean_outage_length_m",
                                                     "length_normalised")}
    for name in ("caa3d_w0", "caa3d_w1", "caa3d_ho25"):
        op, ol, ln = (tabs[m][name]["mmw28"] for m in ("outage_probability", "mean_outage_length_m",
                                                        "length_normalised"))
        reached = op <= ref["outage_probability"] and (ol or 0) <= (ref["mean_outage_length_m"] or 0) \
            and ln <= ref["length_normalised"]
        assert rows[name].rstrip(" |").endswith("yes" if reached else "no")


def test_evaluation_on_2_m_columns_agrees_with_plan(small_store: Store, small_map: CoverageMap,
                                                    tmp_path) -> None:
    # a pixel reads the column that covers it in the evaluation (whole volumes) as in plan() (chunks)
    from covpath.bands import resolve_bands
    from covpath.evaluation import Variant
    from covpath.planners import Caa3dParams
    from covpath.volume import MapSpec

    city = small_map.city
    spec = MapSpec(city_id=city.city_id, bands=resolve_bands(["mmw28"]), area=city.meta.area, resolution_m=2)
    store = Store(str(tmp_path))
    store.build_map(city, spec)
    coarse = store.open_map(spec.map_id)
    variants = (VARIANTS[2], Variant("caa3d", "caa3d", Caa3dParams(corridor_width_m=60.0), "caa3d"))
    ev2 = evaluate(coarse, 4, seed=3, variants=variants, workers=1)
    fresh = store.open_map(spec.map_id)  # plan() reads chunks, the evaluation decoded whole volumes
    for p in range(4):
        x0, y0, x1, y1 = ev2.pairs_xy[p]
        for vi, var in enumerate(variants):
            req = PlanRequest(band="mmw28", planner=var.planner, start={"x": x0, "y": y0},
                              goal={"x": x1, "y": y1}, params=var.params.model_dump())
            m = plan(fresh, req).metrics
            assert ev2.nodes[vi, 0, p] == m["n_nodes"]
            assert ev2.sinr_sum[vi, 0, p] / m["n_nodes"] == pytest.approx(m["mean_sinr_db"])
