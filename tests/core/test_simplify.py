"""Tests of covpath.simplify: mission waypoints that keep the flight constraints and the coverage."""

from __future__ import annotations

import json

import numpy as np
import pytest

from covpath.coverage import CoverageMap
from covpath.errors import InvalidInput
from covpath.path import PlannedPath
from covpath.planning import plan
from covpath.request import PlanRequest
from covpath.simplify import MAX_SINR_DROP_DB, _rdp, simplify


def ends(cmap: CoverageMap) -> tuple[dict[str, float], dict[str, float]]:
    a = cmap.area
    x0, y0 = cmap.city.grid_to_xy(a.col0 + 3, a.row1 - 4)
    x1, y1 = cmap.city.grid_to_xy(a.col1 - 4, a.row0 + 3)
    return {"x": float(x0), "y": float(y0), "agl": 25}, {"x": float(x1), "y": float(y1)}


def planned(cmap: CoverageMap, planner: str, band: str = "nr3500", **mission) -> PlannedPath:  # noqa: ANN003
    s, g = ends(cmap)
    return plan(cmap, PlanRequest(band=band, planner=planner, start=s, goal=g, mission=mission))


def leg_samples(cmap: CoverageMap, p: PlannedPath, i: int, j: int) -> tuple[np.ndarray, ...]:
    """Grid col, row and altitude of 1 m samples of the straight leg node i -> node j (both included)."""
    col, row = (np.asarray(v) for v in cmap.city.xy_to_grid(p.x[[i, j]], p.y[[i, j]]))
    z = p.amsl[[i, j]]
    n = int(np.ceil(max(np.hypot(col[1] - col[0], row[1] - row[0]), abs(z[1] - z[0])))) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))
    return col[0] + t * (col[1] - col[0]), row[0] + t * (row[1] - row[0]), z[0] + t * (z[1] - z[0])


@pytest.mark.parametrize("planner", ["och", "caastar", "agl22", "caa3d"])
def test_missions_keep_the_limits_and_the_coverage(small_map: CoverageMap, planner: str) -> None:
    p = planned(small_map, planner)
    m = p.mission
    nodes = m.nodes
    assert nodes[0] == 0 and nodes[-1] == p.n_nodes - 1 and np.all(np.diff(nodes) > 0)
    assert len(nodes) <= len(p.waypoints())
    for i, j in zip(nodes[:-1], nodes[1:], strict=True):  # every leg within the flight limits, checked here
        c, r, z = leg_samples(small_map, p, int(i), int(j))
        _g, _s, floor, ceiling = small_map.column_limits(c, r, p.request.constraints)
        assert np.all(z >= floor - 1e-6) and np.all(z <= ceiling + 1e-6), (planner, i, j)
    assert m.outage_m_after <= m.outage_m_before + 1e-6
    assert abs(m.mean_sinr_db_after - m.mean_sinr_db_before) <= MAX_SINR_DROP_DB
    # the planned path's own measure is its metrics' (nodes about 1 m apart)
    assert m.mean_sinr_db_before == pytest.approx(p.metrics["mean_sinr_db"], abs=0.5)
    assert m.length_m == pytest.approx(p.metrics["length_m"], rel=0.02)


def test_och_is_simplified_and_tolerance_zero_keeps_every_turn(small_map: CoverageMap) -> None:
    p = planned(small_map, "och")
    assert len(p.mission.nodes) < 0.7 * len(p.waypoints())  # measured: 50-60 % fewer on the demo
    exact = planned(small_map, "och", tolerance_m=0.0)
    assert set(p.waypoints().tolist()) <= set(exact.mission.nodes.tolist())
    assert exact.mission.outage_m_after <= exact.mission.outage_m_before + 1e-6


def test_max_items_widens_the_tolerance_or_says_why_not(small_map: CoverageMap) -> None:
    n = len(planned(small_map, "och", tolerance_m=1.0).mission.nodes)
    k = len(planned(small_map, "och", tolerance_m=4.0).mission.nodes)
    assert k < n
    tight = planned(small_map, "och", tolerance_m=1.0, max_items=k)  # fits at 4 m, not at 1 m
    assert len(tight.mission.nodes) <= k
    assert tight.mission.tolerance_m > 1.0 and "widened" in tight.mission.notes[-1]
    # too few items for the limits: the path stands (GeoJSON, CSV), the mission formats say why
    from covpath import formats

    p = planned(small_map, "och", max_items=2)
    assert p.mission is None and p.mission_error.field == "mission.max_items"
    assert "waypoints" in json.loads(formats.render(p, "geojson"))["properties"]["mission"]["error"]
    assert formats.render(p, "csv").count(b"\n") == p.n_nodes + 2
    for name in ("plan", "waypoints", "wpml", "gpx"):
        with pytest.raises(InvalidInput) as e:
            formats.render(p, name)
        assert e.value.field == "mission.max_items", name


def test_the_volume_path_of_a_profile_path_agrees(small_map: CoverageMap) -> None:
    """Measured through the map's columns (as for 3D paths) or through the profile, the same legs agree."""
    p = planned(small_map, "caastar")
    a = p.mission
    b = simplify(small_map, p, None, p.request.mission.tolerance_m, p.request.mission.max_items)
    assert a.outage_m_before == pytest.approx(b.outage_m_before, abs=1.0)
    assert a.mean_sinr_db_before == pytest.approx(b.mean_sinr_db_before, abs=0.2)
    assert abs(len(a.nodes) - len(b.nodes)) <= 2


def _rdp_one_segment_at_a_time(xyz: np.ndarray, tol: float, ok) -> np.ndarray:  # noqa: ANN001
    """Textbook recursive RDP with a leg veto: the reference of the generation-at-a-time version."""
    keep = {0, len(xyz) - 1}

    def split(i: int, j: int) -> None:
        if j - i < 2:
            return
        ab = xyz[j] - xyz[i]
        pts = xyz[i + 1 : j] - xyz[i]
        L2 = float(ab @ ab)
        t = np.clip(pts @ ab / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(pts))
        d = np.linalg.norm(pts - t[:, None] * ab, axis=1)
        k = int(np.argmax(d))
        if d[k] <= tol and ok(i, j):
            return
        keep.add(i + 1 + k)
        split(i, i + 1 + k)
        split(i + 1 + k, j)

    split(0, len(xyz) - 1)
    return np.array(sorted(keep))


def test_rdp_takes_the_nodes_of_one_segment_at_a_time() -> None:
    """Integer lattice paths (exact distances, many ties: the first farthest node splits), loops that
    return to a node (zero-length chords) and a leg veto, against the recursive reference."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        n = int(rng.integers(3, 400))
        xyz = np.cumsum(rng.integers(-2, 3, size=(n, 3)), axis=0).astype(np.float64)
        if rng.random() < 0.3:
            xyz[-1] = xyz[0]
        tol = float(rng.choice([0.0, 1.0, 2.0, 5.0]))

        def ok(i: int, j: int) -> bool:
            return (i * 7 + j * 3) % 5 != 0

        got = _rdp(xyz, tol, lambda i, j: np.array([ok(a, b) for a, b in zip(i, j, strict=True)], bool))
        np.testing.assert_array_equal(got, _rdp_one_segment_at_a_time(xyz, tol, ok))
