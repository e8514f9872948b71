"""The ``och`` planner: Optimal Coverage Height (the paper, section II-D 3; docs/design.md 2.8).

Rule: at each sample the UAV flies at the feasible level of highest SINR (``argmax_k SINR[i, k]`` over
``lo[i] <= k <= hi[i]``; the lowest such level on ties). Consecutive levels are joined by neighbour
moves: vertical moves at the sample with the lower target ("climb early, descend late"), the last metre
diagonal; these vertical moves are what lengthens OCH paths (the paper: +38-54 %). The start and goal
levels are the path's first and last nodes.

Units: SINR in dB; levels 1 m apart, samples ``profile.step`` apart.

Example: the best SINR is at level 3, then level 1:

>>> import numpy as np
>>> from covpath.planners import hand_profile, och
>>> sinr = np.zeros((4, 5))
>>> sinr[:2, 3] = 10.0
>>> sinr[2:, 1] = 10.0
>>> p = och(hand_profile(sinr), start_level=0, goal_level=0)
>>> list(zip(p.sample.tolist(), p.level.tolist()))
[(0, 0), (0, 1), (0, 2), (1, 3), (2, 2), (2, 1), (3, 0)]
"""

from __future__ import annotations

from covpath.frozen import Frozen
from covpath.planners._base import (
    PlannerSpec,
    ProfilePath,
    check_endpoints,
    check_passable,
    feasible_band,
    sinr32,
)
from covpath.planners._kernels import best_levels, follow_targets
from covpath.profile import Profile


class OchParams(Frozen):
    """The ``och`` planner has no parameters."""


def och(profile: Profile, start_level: int, goal_level: int, params: OchParams | None = None) -> ProfilePath:
    """At every sample, the feasible level of highest SINR, joined by vertical and diagonal moves."""
    lo, hi = feasible_band(profile)
    check_passable(profile, lo, hi)
    check_endpoints(lo, hi, start_level, goal_level)
    levels = best_levels(sinr32(profile), lo, hi)
    si, lv, _ = follow_targets(levels, int(start_level), int(goal_level), lo, hi)
    return ProfilePath(si, lv)


PLANNER = PlannerSpec("och", och, OchParams, "OCH",
                      "the feasible altitude of highest SINR at every sample (optimal coverage height)",
                      in_paper=True)
"""The registration of ``och`` (:data:`covpath.planners.PLANNERS`)."""
