"""bench/_results.py: a benchmark rewrites its section of bench/RESULTS.md and keeps the section's history."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import _results  # noqa: E402

HEADER = "| run | x |\n|---|---|"


@pytest.fixture
def results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "RESULTS.md"
    monkeypatch.setattr(_results, "RESULTS", path)
    return path


def test_a_rewritten_section_keeps_its_earlier_runs_and_gains_its_row(results: Path) -> None:
    results.write_text("# Benchmark results\n\n## A\n\nold body\n\n### Earlier runs\n\n" + HEADER
                       + "\n| r1 | 1 |\n\na note by hand\n\n## B\n\nb body\n")
    _results.write_section("## A", "new body", (HEADER, "| r2 | 2 |"))
    text = results.read_text()
    assert "old body" not in text
    a = text.split("## A", 1)[1].split("## B", 1)[0]
    assert a.index("new body") < a.index("### Earlier runs") < a.index("| r2 | 2 |") < a.index("| r1 | 1 |")
    assert "a note by hand" in a
    assert text.endswith("## B\n\nb body\n")


def test_a_new_section_starts_its_history_and_a_plain_one_has_none(results: Path) -> None:
    results.write_text("# Benchmark results\n")
    _results.write_section("## A", "body", (HEADER, "| r1 | 1 |"))
    _results.write_section("## C", "c body")
    _results.write_section("## A", "body 2", (HEADER, "| r2 | 2 |"))
    text = results.read_text()
    assert text.count("### Earlier runs") == 1
    assert text.count(HEADER) == 1
    assert text.index("| r2 | 2 |") < text.index("| r1 | 1 |") < text.index("## C")
    assert "body 2" in text and "\nbody\n" not in text
    assert text.rstrip().endswith("## C\n\nc body")
