"""Path metrics on hand-made SINR sequences (docs/design.md 2.9)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import covpath.metrics as metrics_module
from covpath._path_kernels import path_summary
from covpath.metrics import OUTAGE_DB, handovers, node_shares, outage_runs, path_metrics
from covpath.planners import ProfilePath, hand_profile

R2 = float(np.sqrt(2.0))


def test_docstring_example() -> None:
    res = doctest.testmod(metrics_module)
    assert res.attempted > 0 and res.failed == 0


def test_node_shares_split_every_segment_between_its_nodes() -> None:
    shares = node_shares(np.array([1.0, R2, 1.0]))
    assert shares.tolist() == pytest.approx([0.5, 0.5 + R2 / 2, R2 / 2 + 0.5, 0.5])
    assert node_shares(np.array([])).tolist() == [0.0]


@pytest.mark.parametrize(
    ("sinr", "runs", "lengths"),
    [
        ([0, 0, 0, 0], [], []),
        ([0, -7, -8, 0, 0], [[1, 2]], [2.0]),  # inside: each node 1 m
        ([-7, -7, 0, 0], [[0, 1]], [1.5]),  # at the start: the first node has half a segment
        ([0, 0, -7, -9], [[2, 3]], [1.5]),  # at the end
        ([-7, -7, -7], [[0, 2]], [2.0]),  # the whole path: its length
        ([0, -6.0, 0], [[1, 1]], [1.0]),  # exactly -6 dB is an outage
        ([0, -5.99, 0], [], []),
        ([-9, 0, -9, 0, -9], [[0, 0], [2, 2], [4, 4]], [0.5, 1.0, 0.5]),
    ],
)
def test_outage_runs_on_level_flight(sinr: list[float], runs: list[list[int]], lengths: list[float]) -> None:
    s = np.array(sinr, dtype=float)
    first_last, ln = outage_runs(s, np.ones(s.size - 1))
    assert first_last.tolist() == runs
    assert ln.tolist() == pytest.approx(lengths)


def test_outage_length_counts_diagonal_and_vertical_segments() -> None:
    # segments: 1 (horizontal), sqrt(2) (diagonal), 1 (vertical), 1; nodes 1..3 in outage
    s = np.array([0.0, -7.0, -7.0, -7.0, 0.0])
    _, ln = outage_runs(s, np.array([1.0, R2, 1.0, 1.0]))
    assert ln.tolist() == pytest.approx([0.5 + R2 + 1.0 + 0.5])


def test_outage_runs_need_matching_segments() -> None:
    with pytest.raises(ValueError, match="segments"):
        outage_runs(np.zeros(4), np.ones(4))


def test_handovers_count_changes() -> None:
    assert handovers(np.array([3, 3, 1, 1, 3, 2])) == 3
    assert handovers(np.array([5])) == 0


def test_path_metrics_dict() -> None:
    s = np.array([2.0, -7.0, -7.0, 4.0, -6.5, 1.0])
    m = path_metrics(s, np.array([0, 0, 1, 1, 1, 0]), np.ones(5), reference_length_m=4.0)
    assert set(m) == {"mean_sinr_db", "outage_probability", "outage_lengths_m", "mean_outage_length_m",
                      "length_m", "length_normalised", "handovers", "n_nodes"}
    assert m["mean_sinr_db"] == pytest.approx(s.mean())
    assert m["outage_probability"] == pytest.approx(3 / 6)
    assert m["outage_lengths_m"] == pytest.approx([2.0, 1.0])
    assert m["mean_outage_length_m"] == pytest.approx(1.5)
    assert m["length_m"] == 5.0 and m["length_normalised"] == 1.25
    assert m["handovers"] == 2 and m["n_nodes"] == 6
    clean = path_metrics(np.zeros(3), np.zeros(3, int), np.ones(2))
    assert clean["mean_outage_length_m"] is None and clean["outage_lengths_m"] == []
    assert clean["length_normalised"] is None
    single = path_metrics(np.array([-10.0]), np.zeros(1, int), np.empty(0), reference_length_m=0.0)
    assert single["outage_probability"] == 1.0 and single["length_m"] == 0.0
    assert single["length_normalised"] is None
    with pytest.raises(ValueError):
        path_metrics(np.empty(0), np.empty(0), np.empty(0))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 60))
def test_evaluation_kernel_agrees_with_path_metrics(seed: int, m: int) -> None:
    """The evaluation's one-pass kernel computes exactly what :func:`path_metrics` does."""
    rng = np.random.default_rng(seed)
    n, nz = 30, 12
    prof = hand_profile(rng.normal(-3.0, 5.0, (n, nz)), step=0.98)
    serving = rng.integers(0, 3, (n, nz)).astype(np.int16)
    # a random walk of 8-neighbour moves inside the profile
    si, lv = [0], [int(rng.integers(0, nz))]
    for _ in range(m - 1):
        si.append(int(np.clip(si[-1] + rng.integers(-1, 2), 0, n - 1)))
        lv.append(int(np.clip(lv[-1] + rng.integers(-1, 2), 0, nz - 1)))
    p = ProfilePath(np.array(si), np.array(lv))
    sinr = prof.sinr[p.sample, p.level]
    want = path_metrics(sinr, serving[p.sample, p.level], p.segment_lengths(prof.step))
    hist = np.zeros(100, np.int64)
    tot, n_out, length, ho, runs = path_summary(prof.sinr, serving, p.sample, p.level, prof.step, OUTAGE_DB,
                                                hist, -20.0, 0.5)
    assert tot / m == pytest.approx(want["mean_sinr_db"], rel=1e-9, abs=1e-9)
    assert n_out / m == want["outage_probability"]
    assert length == pytest.approx(want["length_m"])
    assert ho == want["handovers"]
    assert runs.tolist() == pytest.approx(want["outage_lengths_m"])
    assert hist.sum() == m
