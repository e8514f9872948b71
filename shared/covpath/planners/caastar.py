"""The ``caastar`` planner: Coverage-Aware A* (the paper, section II-D 4; docs/design.md 2.8).

Cost model. Nodes are the feasible voxels ``(i, k)`` of the profile (sample ``i``, level ``k``); a move
goes to one of the 8 neighbours and has length ``d`` = 1 m (vertical), ``step`` (horizontal, ~1 m) or
``sqrt(step^2 + 1)`` (diagonal). A* (Hart, Nilsson and Raphael 1968) orders the open set by

    f(n) = g(n) + h(n),      h(n) = sqrt(((n_goal - i) * step)^2 + (k_goal - k)^2)   (Euclidean, m)
    g(n) = g(parent) + d(parent, n) + c(n),      c(n) = (SINR_thr - SINR_n) / c_norm

with ``SINR_thr = -3`` dB and ``c_norm = 1.5`` (dB per metre of equivalent length), the paper's
values. Above the threshold ``c(n)`` is negative, a reward: this is the paper's rule, implemented as
written, so A* is not guaranteed to return the minimum of ``g``; it returns the path A* finds.

Search. Standard A* with a closed set: the start is opened with ``g = 0``; repeatedly the open node of
lowest ``f`` (ties: the highest ``g``) is closed and its feasible, not yet closed neighbours are opened
or, when the new ``g`` is lower, re-parented. The search stops when the goal is *selected* (closed),
and the path follows the parents back. A closed node is never reopened, so every node is expanded at
most once and the search ends even where rewards would make cycles of negative cost.

``allow_backward`` (default False): whether moves may go back along the profile (``di = -1``). With
False the UAV only moves forward or vertically (5 moves), as the paper's +7-8 % path lengths imply;
with True all 8 moves are allowed and the reward makes paths wander back and forth through high-SINR
regions (docs/design.md 2.8: ~2.3x the straight length on a prototype). The evaluation reports both.

Example: level 3 has SINR 12 dB (``c = -10``), the rest -3 dB (``c = 0``); the path climbs to the
rewarded level at once, stays on it to the goal's sample, and descends there:

>>> import numpy as np
>>> from covpath.planners import CaaStarParams, caastar, hand_profile
>>> sinr = np.full((9, 5), -3.0)
>>> sinr[:, 3] = 12.0
>>> p = caastar(hand_profile(sinr), start_level=2, goal_level=2, params=CaaStarParams())
>>> list(zip(p.sample.tolist(), p.level.tolist()))
[(0, 2), (1, 3), (2, 3), (3, 3), (4, 3), (5, 3), (6, 3), (7, 3), (8, 3), (8, 2)]
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from covpath.errors import NoFeasiblePath
from covpath.frozen import Frozen
from covpath.planners._base import (
    PlannerSpec,
    ProfilePath,
    check_endpoints,
    check_passable,
    feasible_band,
    sinr32,
)
from covpath.planners._kernels import caastar_search
from covpath.profile import Profile


class CaaStarParams(Frozen):
    """Parameters of ``caastar`` (the paper's values by default)."""

    sinr_threshold_db: Annotated[
        float, Field(ge=-50.0, le=50.0, description="SINR_thr: above it a node is a reward, dB")
    ] = -3.0
    c_norm: Annotated[float, Field(gt=0.0, le=1000.0, description="c_normalisation, dB per metre")] = 1.5
    allow_backward: bool = False


def caastar(
    profile: Profile, start_level: int, goal_level: int, params: CaaStarParams | None = None
) -> ProfilePath:
    """Coverage-Aware A* from ``(0, start_level)`` to ``(n - 1, goal_level)`` (see the module docstring)."""
    params = params or CaaStarParams()
    lo, hi = feasible_band(profile)
    check_passable(profile, lo, hi)
    check_endpoints(lo, hi, start_level, goal_level)
    si, lv, expanded = caastar_search(
        sinr32(profile), lo, hi, float(profile.step), int(start_level), int(goal_level),
        float(params.sinr_threshold_db), float(params.c_norm), bool(params.allow_backward),
    )
    if si.shape[0] == 0:
        raise NoFeasiblePath("caastar: the search exhausted the feasible nodes without reaching the goal")
    return ProfilePath(si, lv, int(expanded))


PLANNER = PlannerSpec("caastar", caastar, CaaStarParams, "CAA*",
                      "coverage-aware A* in the profile (the paper's cost)", in_paper=True)
"""The registration of ``caastar`` (:data:`covpath.planners.PLANNERS`)."""
