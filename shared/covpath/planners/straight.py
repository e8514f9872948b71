"""The ``straight`` planner (the paper, section II-D 1; docs/design.md 2.8).

Rule: the UAV flies the straight line start -> goal at the *cruise level*, the lowest level that is
feasible at every sample of the profile (``max_i lo[i]``: it clears every obstacle and its guard zone
on the line, and the 10 m minimum above ground). It climbs (or descends) from the start level to the
cruise level at the start's sample, flies level, and descends to the goal level at the goal's sample;
the last metre of the climb and the first of the descent are diagonal moves (the 8-neighbour model:
one ``sqrt(step^2 + 1)`` move instead of a vertical plus a horizontal one).

Units: levels are 1 m apart, samples ``profile.step`` (~1 m) apart. A line that no single altitude
clears under the ceiling raises :class:`~covpath.errors.NoFeasiblePath`.

Example: five samples, ground at 0 m, an obstacle whose clearance floor is 3 m at sample 2:

>>> import numpy as np
>>> from covpath.planners import hand_profile, straight
>>> prof = hand_profile(np.zeros((5, 6)), floor=[1, 1, 3, 1, 1])
>>> p = straight(prof, start_level=1, goal_level=1)
>>> list(zip(p.sample.tolist(), p.level.tolist()))
[(0, 1), (0, 2), (1, 3), (2, 3), (3, 3), (4, 2), (4, 1)]
>>> round(p.length(prof.step), 3)
6.828
"""

from __future__ import annotations

import numpy as np

from covpath.errors import NoFeasiblePath
from covpath.frozen import Frozen
from covpath.planners._base import PlannerSpec, ProfilePath, check_endpoints, check_passable, feasible_band
from covpath.planners._kernels import follow_targets
from covpath.profile import Profile


class StraightParams(Frozen):
    """The ``straight`` planner has no parameters."""


def cruise_level(profile: Profile, lo: np.ndarray, hi: np.ndarray) -> int:
    """The lowest level feasible at every sample (raises :class:`NoFeasiblePath` when there is none)."""
    k = int(lo.max())
    if k > int(hi.min()):
        i_lo, i_hi = int(lo.argmax()), int(hi.argmin())
        raise NoFeasiblePath(
            f"straight: no single altitude clears the line under the ceiling: clearing the obstacles needs "
            f"{float(profile.floor[i_lo]):.1f} m ({i_lo * profile.step:.0f} m along the line), the ceiling "
            f"is {float(profile.ceiling[i_hi]):.1f} m ({i_hi * profile.step:.0f} m along the line)"
        )
    return k


def straight(
    profile: Profile, start_level: int, goal_level: int, params: StraightParams | None = None
) -> ProfilePath:
    """The straight path: climb to the cruise level, fly level, descend (see the module docstring)."""
    lo, hi = feasible_band(profile)
    check_passable(profile, lo, hi)
    check_endpoints(lo, hi, start_level, goal_level)
    targets = np.full(profile.n, cruise_level(profile, lo, hi), np.int64)
    si, lv, _ = follow_targets(targets, int(start_level), int(goal_level), lo, hi)
    return ProfilePath(si, lv)


PLANNER = PlannerSpec("straight", straight, StraightParams, "Straight path",
                      "the lowest altitude that clears the whole line, flown level", in_paper=True)
"""The registration of ``straight`` (:data:`covpath.planners.PLANNERS`)."""
