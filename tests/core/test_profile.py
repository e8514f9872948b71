"""Path-profile sampling (covpath/profile.py), including its docstring examples."""

from __future__ import annotations

import doctest

import pytest

from covpath import profile
from covpath.profile import sample_segment


def test_docstring_examples() -> None:
    assert doctest.testmod(profile).failed == 0


def test_both_ends_are_samples_however_short() -> None:
    for length in (0.01, 0.3, 0.49, 0.51, 1.0, 7.4, 1000.2):
        cols, rows, step = sample_segment((5.0, 7.0), (5.0 + 0.6 * length, 7.0 + 0.8 * length))
        assert (cols[0], rows[0]) == (5.0, 7.0)
        assert (cols[-1], rows[-1]) == pytest.approx((5.0 + 0.6 * length, 7.0 + 0.8 * length), abs=1e-9)
        assert cols.shape[0] >= 2 and abs(step * (cols.shape[0] - 1) - length) < 1e-9
        assert abs(step - 1.0) <= 0.5 or cols.shape[0] == 2  # ~1 m apart
    cols, _, step = sample_segment((3.0, 3.0), (3.0, 3.0))
    assert cols.shape == (1,) and step == 0.0
