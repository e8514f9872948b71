"""Planners on hand-made profiles with known answers, and their invariants (docs/design.md 2.8)."""

from __future__ import annotations

import doctest
import importlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covpath.errors import InfeasiblePosition, NoFeasiblePath
from covpath.planners import (
    PLANNERS,
    Agl22Params,
    CaaStarParams,
    ProfilePath,
    agl22,
    caastar,
    check_passable,
    feasible_band,
    hand_profile,
    och,
    straight,
)
from covpath.profile import Profile

BACKWARD = CaaStarParams(allow_backward=True)


def nodes(p: ProfilePath) -> list[tuple[int, int]]:
    return list(zip(p.sample.tolist(), p.level.tolist(), strict=True))


def last_level_per_sample(p: ProfilePath, n: int) -> list[int]:
    """The level at which the path leaves each sample."""
    out = [-1] * n
    for i, k in nodes(p):
        out[i] = k
    return out


def levels_at(p: ProfilePath, i: int) -> set[int]:
    return {k for j, k in nodes(p) if j == i}


def assert_valid(
    p: ProfilePath, prof: Profile, ks: int, kg: int, forward_only: bool = True, simple: bool = False
) -> None:
    feas = prof.feasible()
    assert nodes(p)[0] == (0, ks) and nodes(p)[-1] == (prof.n - 1, kg)
    assert feas[p.sample, p.level].all(), "every node is feasible"
    di, dk = np.diff(p.sample), np.diff(p.level)
    assert (np.maximum(np.abs(di), np.abs(dk)) == 1).all(), "consecutive nodes are 8-neighbours"
    if forward_only:
        assert (di >= 0).all()
    if simple:  # A* paths follow a parent tree; the direct planners may pass a node twice (a spike)
        assert len(set(nodes(p))) == p.n_nodes, "no node twice"


@pytest.mark.parametrize("name", ["straight", "agl22", "och", "caastar"])
def test_docstring_examples(name: str) -> None:
    mod = importlib.import_module(f"covpath.planners.{name}")
    res = doctest.testmod(mod)
    assert res.attempted > 0 and res.failed == 0


def test_registry() -> None:
    from typing import get_args

    from covpath.planners import register
    from covpath.request import PlannerName

    assert list(PLANNERS) == ["straight", "agl22", "och", "caastar", "caastar_safe", "caa3d"]
    assert get_args(PlannerName) == tuple(PLANNERS)  # the request's choices come from the registry
    assert [n for n, p in PLANNERS.items() if p.in_paper] == ["straight", "agl22", "och", "caastar"]
    assert [n for n, p in PLANNERS.items() if p.needs_space] == ["caa3d"]
    assert PLANNERS["caastar"].params is CaaStarParams
    assert CaaStarParams() == CaaStarParams(sinr_threshold_db=-3.0, c_norm=1.5, allow_backward=False)
    for name, spec in PLANNERS.items():
        d = spec.describe()
        assert d["name"] == name and d["label"] and d["summary"] and d["params"]["type"] == "object"
    with pytest.raises(ValueError, match="twice"):
        register(PLANNERS["och"])


# -- straight -----------------------------------------------------------------------------------------
def test_straight_climbs_to_the_highest_floor_on_the_line() -> None:
    # floors (clearance) 1, 1, 4, 2, 1: cruise level 4 although the obstacle is at one sample only
    prof = hand_profile(np.zeros((5, 8)), floor=[1, 1, 4, 2, 1])
    p = straight(prof, 1, 1)
    assert nodes(p) == [(0, 1), (0, 2), (0, 3), (1, 4), (2, 4), (3, 4), (4, 3), (4, 2), (4, 1)]
    assert p.length(1.0) == pytest.approx(4 + 2 + 2 * np.sqrt(2))


def test_straight_from_above_descends_to_cruise() -> None:
    prof = hand_profile(np.zeros((4, 8)), floor=2.0)
    # "descend late": the diagonal comes first, the rest of the descent at the next sample
    assert nodes(straight(prof, 5, 2)) == [(0, 5), (1, 4), (1, 3), (1, 2), (2, 2), (3, 2)]


def test_straight_without_a_single_altitude_raises_but_caastar_passes() -> None:
    # the floor rises to 5 where the ceiling elsewhere is 3: no level is feasible at every sample
    prof = hand_profile(np.zeros((5, 8)), floor=[1, 1, 1, 5, 5], ceiling=[3, 3, 7, 7, 7])
    with pytest.raises(NoFeasiblePath, match="no single altitude"):
        straight(prof, 1, 5)
    assert_valid(caastar(prof, 1, 5), prof, 1, 5)
    assert_valid(och(prof, 1, 5), prof, 1, 5)


# -- agl22 -------------------------------------------------------------------------------------------
def test_agl22_keeps_22m_and_3m_above_tall_buildings() -> None:
    # ground 0..2 m, a 25 m building at samples 3-4 (floor = roof + 3 = 28 m), a 15 m one at 7 (floor 18)
    ground = np.array([0, 0, 1, 1, 1, 2, 2, 2, 2, 2], np.float32)
    floor = ground + 10
    floor[3:5] = 28.0
    floor[7] = 18.0
    prof = hand_profile(np.zeros((10, 40)), floor=floor, ceiling=ground + 35, ground=ground)
    p = agl22(prof, 10, 12)
    assert_valid(p, prof, 10, 12)
    # per sample: ground + 22, except 28 over the tall building; the 15 m building changes nothing
    targets = [22, 23, 28, 28, 24, 24, 24, 24]
    assert all(t in levels_at(p, i) for i, t in enumerate(targets, start=1))
    # climb early (at sample 2, before the building), descend late (at sample 5, after it)
    assert levels_at(p, 2) == set(range(23, 28)) and levels_at(p, 3) == {28} == levels_at(p, 4)
    assert levels_at(p, 5) == {27, 26, 25, 24}


def test_agl22_is_clipped_by_the_ceiling() -> None:
    prof = hand_profile(np.zeros((4, 40)), floor=10.0, ceiling=20.0)
    p = agl22(prof, 10, 10, Agl22Params())
    assert levels_at(p, 1) == {20} == levels_at(p, 2) and p.level.max() == 20


# -- och ---------------------------------------------------------------------------------------------
def test_och_flies_the_best_feasible_level_lowest_on_ties() -> None:
    sinr = np.zeros((5, 6))
    sinr[1, 4] = 9.0
    sinr[2, 0] = 50.0  # best, but infeasible (floor 1)
    sinr[2, 2] = 7.0
    sinr[3, [1, 5]] = 3.0  # a tie: the lower level wins
    prof = hand_profile(sinr, floor=1.0)
    p = och(prof, 1, 1)
    assert_valid(p, prof, 1, 1)
    assert last_level_per_sample(p, 5) == [3, 4, 2, 1, 1]
    assert nodes(p) == [(0, 1), (0, 2), (0, 3), (1, 4), (2, 3), (2, 2), (3, 1), (4, 1)]


# -- caastar ------------------------------------------------------------------------------------------
def test_caastar_without_coverage_differences_is_the_shortest_path() -> None:
    prof = hand_profile(np.full((6, 5), -3.0))  # c(n) = 0 everywhere
    assert nodes(caastar(prof, 2, 2)) == [(i, 2) for i in range(6)]


def test_caastar_flies_over_a_low_sinr_region() -> None:
    # level 0 infeasible; level 1 of samples 1..5 has SINR -18 dB: c = (-3 + 18) / 1.5 = +10 per node
    sinr = np.full((7, 4), -3.0)
    sinr[1:6, 1] = -18.0
    p = caastar(hand_profile(sinr, floor=1.0), 1, 1)
    assert nodes(p) == [(0, 1), (1, 2), (2, 2), (3, 2), (4, 2), (5, 2), (6, 1)]


def test_caastar_rewards_exactly_as_the_paper() -> None:
    # traced by hand: level 3 at 12 dB (c = -10); the path takes it at once, keeps it to the last
    # sample and descends there (f of (8, 3) is lower than the goal's via the diagonal)
    sinr = np.full((9, 5), -3.0)
    sinr[:, 3] = 12.0
    assert nodes(caastar(hand_profile(sinr), 2, 2)) == [(0, 2)] + [(i, 3) for i in range(1, 9)] + [(8, 2)]


def test_caastar_backward_moves_wander_through_rewards() -> None:
    sinr = np.full((10, 6), -3.0)
    sinr[:, 3:5] = 12.0  # two rewarded levels
    prof = hand_profile(sinr)
    fwd = caastar(prof, 2, 2)
    back = caastar(prof, 2, 2, BACKWARD)
    assert nodes(fwd) == [(0, 2)] + [(i, 3) for i in range(1, 10)] + [(9, 2)]
    # forward on level 3, back on level 4, forward on level 2: every rewarded node collected once
    assert nodes(back) == (
        [(0, 2)] + [(i, 3) for i in range(1, 10)] + [(i, 4) for i in range(9, -1, -1)] + [(0, 3)]
        + [(i, 2) for i in range(1, 10)]
    )
    assert_valid(back, prof, 2, 2, forward_only=False, simple=True)


def test_caastar_parameters_matter() -> None:
    sinr = np.full((9, 5), -3.0)
    sinr[:, 3] = 12.0
    prof = hand_profile(sinr)
    # a huge normalisation makes the coverage term negligible: the shortest path
    assert nodes(caastar(prof, 2, 2, CaaStarParams(c_norm=1000.0))) == [(i, 2) for i in range(9)]
    # a threshold above every SINR makes level 3 the least penalised, not a reward: still preferred
    p = caastar(prof, 2, 2, CaaStarParams(sinr_threshold_db=20.0))
    assert nodes(p) == [(0, 2)] + [(i, 3) for i in range(1, 8)] + [(8, 2)]


# -- infeasible cases ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_no_feasible_path_raises_never_empty(name: str) -> None:
    blocked = hand_profile(np.zeros((6, 8)), floor=[1, 1, 9, 1, 1, 1], ceiling=7.0)  # floor > ceiling
    with pytest.raises(NoFeasiblePath, match="no feasible altitude 2 m from the start"):
        PLANNERS[name](blocked, 1, 1, None)
    cut = hand_profile(np.zeros((6, 12)), floor=[1, 1, 1, 8, 8, 8], ceiling=[5, 5, 5, 11, 11, 11])
    with pytest.raises(NoFeasiblePath, match="cut"):
        PLANNERS[name](cut, 1, 8, None)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_infeasible_endpoint_level_is_refused(name: str) -> None:
    prof = hand_profile(np.zeros((4, 8)), floor=2.0, ceiling=6.0)
    with pytest.raises(InfeasiblePosition) as e:
        PLANNERS[name](prof, 1, 3, None)
    assert e.value.field == "start"
    with pytest.raises(InfeasiblePosition) as e:
        PLANNERS[name](prof, 3, 7, None)
    assert e.value.field == "goal"


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_single_sample_profile_is_a_vertical_path(name: str) -> None:
    prof = hand_profile(np.zeros((1, 8)), floor=1.0)
    p = PLANNERS[name](prof, 2, 5, None)
    assert nodes(p) == [(0, 2), (0, 3), (0, 4), (0, 5)]


# -- properties on random profiles ---------------------------------------------------------------------
@st.composite
def profiles(draw: st.DrawFn) -> tuple[Profile, int, int]:
    n = draw(st.integers(1, 40))
    nz = draw(st.integers(3, 16))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    # a random walk of floors and ceilings: sometimes cut, sometimes with no feasible level at all
    floor = np.clip(np.cumsum(rng.integers(-2, 3, n)) + rng.integers(0, nz // 2), 0, nz - 1).astype(float)
    ceiling = np.clip(floor + rng.integers(-1, nz, n), 0, nz - 1).astype(float)
    sinr = rng.normal(0.0, 8.0, (n, nz))
    step = draw(st.sampled_from([1.0, 0.97, 1.02]))
    prof = hand_profile(sinr, floor=floor, ceiling=ceiling, step=step)
    lo, hi = feasible_band(prof)
    ks = int(rng.integers(lo[0], hi[0] + 1)) if lo[0] <= hi[0] else 0
    kg = int(rng.integers(lo[-1], hi[-1] + 1)) if lo[-1] <= hi[-1] else 0
    return prof, ks, kg


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profiles())
def test_every_planner_gives_a_feasible_connected_path_or_says_none_exists(case) -> None:
    prof, ks, kg = case
    lo, hi = feasible_band(prof)
    try:
        check_passable(prof, lo, hi)
        passable = True
    except NoFeasiblePath:
        passable = False
    for name, fn in PLANNERS.items():
        for params in ([None, BACKWARD] if name == "caastar" else [None]):
            if not passable:
                with pytest.raises(NoFeasiblePath):
                    fn(prof, ks, kg, params)
                continue
            try:
                p = fn(prof, ks, kg, params)
            except NoFeasiblePath:
                assert name == "straight" and lo.max() > hi.min()
                continue
            assert_valid(p, prof, ks, kg, forward_only=params is not BACKWARD, simple=name == "caastar")
