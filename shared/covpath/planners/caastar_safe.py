"""The ``caastar_safe`` planner: CAA* with the non-negative cost of ``caa3d``, in the paper's profile.

Same nodes and moves as ``caastar`` (forward and vertical by default, as the paper's; ``allow_backward``
adds the backward moves), but the cost of a move of length ``d`` into node ``v`` is

    d * (1 + w * penalty(SINR_v)) + handover_cost * [serving(v) != serving(u)]

(:mod:`covpath.planners.caa3d`), so A* with the Euclidean heuristic returns a minimum-cost path. It is
the fair 2D comparison for ``caa3d``: the same cost, only the search space differs.
"""

from __future__ import annotations

from covpath.planners._base import PlannerSpec, ProfilePath, check_endpoints, check_passable, feasible_band
from covpath.planners._search import SafeCostParams, profile_corridor, search
from covpath.profile import Profile


class CaaStarSafeParams(SafeCostParams):
    """Parameters of ``caastar_safe`` (see :class:`~covpath.planners._search.SafeCostParams`)."""

    allow_backward: bool = False


def caastar_safe(
    profile: Profile, start_level: int, goal_level: int, params: CaaStarSafeParams | None = None
) -> ProfilePath:
    """Minimum-cost profile path from ``(0, start_level)`` to ``(n - 1, goal_level)``."""
    params = params or CaaStarSafeParams()
    lo, hi = feasible_band(profile)
    check_passable(profile, lo, hi)
    check_endpoints(lo, hi, start_level, goal_level)
    cj, lv, expanded, _ = search(profile_corridor(profile), start_level, goal_level, params,
                                 not params.allow_backward)
    return ProfilePath(cj, lv, int(expanded))


PLANNER = PlannerSpec("caastar_safe", caastar_safe, CaaStarSafeParams, "CAA* safe (non-negative cost)",
                      "A* in the profile with the non-negative cost of caa3d (exact optimum)")
"""The registration of ``caastar_safe`` (:data:`covpath.planners.PLANNERS`)."""
