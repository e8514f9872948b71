"""The ``agl22`` planner: fly 22 m above ground level (the paper, section II-D 2; docs/design.md 2.8).

Rule: at each sample the target altitude is ``max(ground + agl, floor)`` with ``agl = 22`` m, so the
UAV keeps 22 m above the terrain and, over a building higher than ``agl - guard = 19`` m, the 3 m
guard clearance above it (``floor`` is the lowest feasible altitude of docs/design.md 2.7: the surface within
3 m plus 3 m, and 10 m above ground). The target level is the lowest level at or above the target
altitude, clipped to the ceiling. Consecutive target levels are joined by neighbour moves, climbing
before an obstacle and descending after it ("climb early, descend late": vertical moves at the
lower sample, the last metre diagonal). The start and goal levels are the path's first and last nodes.

Source: Colpaert et al. (Sensors 2018) found 22 m AGL to give the best mean SINR over Ghent; the
paper uses it as a baseline. Units: metres; levels 1 m apart, samples ``profile.step`` apart.

Example: ground at 0 m, ``agl = 2`` m, a 4 m obstacle whose floor (its top plus the guard) is 5 m:

>>> import numpy as np
>>> from covpath.planners import Agl22Params, agl22, hand_profile
>>> prof = hand_profile(np.zeros((5, 7)), floor=[1, 1, 5, 1, 1])
>>> p = agl22(prof, start_level=1, goal_level=1, params=Agl22Params(agl=2.0))
>>> list(zip(p.sample.tolist(), p.level.tolist()))
[(0, 1), (1, 2), (1, 3), (1, 4), (2, 5), (3, 4), (3, 3), (3, 2), (4, 1)]
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from covpath.frozen import Frozen
from covpath.planners._base import PlannerSpec, ProfilePath, check_endpoints, check_passable, feasible_band
from covpath.planners._kernels import follow_targets
from covpath.profile import Profile


class Agl22Params(Frozen):
    """Parameters of ``agl22``."""

    agl: Annotated[float, Field(ge=0.0, le=500.0, description="target height above ground, m")] = 22.0


def agl22(
    profile: Profile, start_level: int, goal_level: int, params: Agl22Params | None = None
) -> ProfilePath:
    """Fly ``params.agl`` (22 m) above ground, 3 m above buildings taller than that minus the guard."""
    params = params or Agl22Params()
    lo, hi = feasible_band(profile)
    check_passable(profile, lo, hi)
    check_endpoints(lo, hi, start_level, goal_level)
    target = np.maximum(profile.ground + np.float32(params.agl), profile.floor)
    levels = np.searchsorted(profile.z, target, side="left").astype(np.int64)
    levels = np.clip(levels, lo, hi)
    si, lv, _ = follow_targets(levels, int(start_level), int(goal_level), lo, hi)
    return ProfilePath(si, lv)


PLANNER = PlannerSpec("agl22", agl22, Agl22Params, "22 m AGL",
                      "22 m above ground, 3 m above the buildings it meets", in_paper=True)
"""The registration of ``agl22`` (:data:`covpath.planners.PLANNERS`)."""
