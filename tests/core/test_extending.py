"""The worked examples of docs/extending.md run as written: a new planner and a new format, each one
module plus a registration, work through the planning entry (run_planner, plan) and the renderers.
(Registered here at run time, after the request model was built, so they are not parsed from requests;
registered through _MODULES they are: test_planners.test_registry checks that the choices are the
registry's.)"""

from __future__ import annotations

import csv
import io
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from covpath import formats, planners
from covpath.coverage import CoverageMap
from covpath.planners import hand_profile
from covpath.planning import plan, run_planner
from covpath.request import PlanRequest

DOC = Path(__file__).resolve().parents[2] / "docs" / "extending.md"


def example(title: str) -> types.ModuleType:
    """The ```python title=<title>``` block of the doc, imported as a module."""
    text = DOC.read_text()
    m = re.search(rf"```python title={re.escape(title)}\n(.*?)```", text, re.S)
    assert m, f"no example {title} in {DOC}"
    name = title.removeprefix("shared/").removesuffix(".py").replace("/", ".")
    mod = types.ModuleType(name)
    mod.__file__ = title
    sys.modules[name] = mod
    exec(compile(m.group(1), title, "exec"), mod.__dict__)  # noqa: S102 - our own documentation
    return mod


@pytest.fixture
def lowest():  # noqa: ANN201
    mod = example("shared/covpath/planners/lowest.py")
    planners.register(mod.PLANNER)
    yield mod
    del planners.PLANNERS["lowest"]
    sys.modules.pop("covpath.planners.lowest", None)


def test_the_planner_example(lowest) -> None:  # noqa: ANN001
    floor = np.array([0, 2, 5, 5, 1, 0], np.float32)
    prof = hand_profile(np.zeros((6, 12)), floor=floor)
    p = run_planner(prof, 0, 0, "lowest", lowest.LowestParams(margin_m=1))
    assert p.level.min() >= 0 and set(p.sample.tolist()) == set(range(6))
    # the path passes through the lowest feasible level + 1 at every inner sample, never below the floor
    for i in range(1, 5):
        levels = p.level[p.sample == i]
        assert int(floor[i]) + 1 in levels.tolist() and int(levels.min()) >= int(floor[i])
    assert planners.PLANNERS["lowest"].describe()["params"]["properties"]["margin_m"]["maximum"] == 100


def test_the_format_example(small_map: CoverageMap) -> None:
    mod = example("shared/covpath/formats/tsv.py")
    formats.register(mod.FORMAT)
    try:
        a = small_map.area
        x0, y0 = small_map.city.grid_to_xy(a.col0 + 20, a.row0 + 30)
        x1, y1 = small_map.city.grid_to_xy(a.col1 - 20, a.row1 - 30)
        ends = {"start": {"x": float(x0), "y": float(y0)}, "goal": {"x": float(x1), "y": float(y1)}}
        req = PlanRequest.parse({"band": "nr3500", "planner": "agl22", **ends})
        path = plan(small_map, req)
        rows = list(csv.DictReader(io.StringIO(formats.render(path, "tsv").decode()), delimiter="\t"))
        assert len(rows) == path.n_nodes
        assert float(rows[-1]["sinr_db"]) == pytest.approx(float(path.sinr_db[-1]), abs=0.01)
        assert formats.by_extension("out.tsv") is mod.FORMAT
    finally:
        del formats.FORMATS["tsv"]
        sys.modules.pop("covpath.formats.tsv", None)
