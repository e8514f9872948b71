"""The ``caa3d`` planner: coverage-aware search in the full 3D volume (beyond the paper).

The paper's planners only change altitude along the straight line. ``caa3d`` searches the feasible voxels
(docs/design.md 2.7) of a *corridor*: the map columns whose centre lies within ``corridor_width_m / 2`` of the
segment start -> goal (horizontally), each between its floor and ceiling. A path is a chain of unit
steps to one of the 26 neighbours (1 m, 1.41 m or 1.73 m), each step ``a -> b`` costing

    c(a -> b) = d(a, b) * (1 + w * penalty(SINR_b)) + handover_cost * [serving(b) != serving(a)]

with ``penalty(s) = max(0, thr - s)`` (``shape="linear"``), ``max(0, thr - s)^2`` (``"quadratic"``) or
``1[s < thr]`` (``"step"``): 0 above the threshold ``thr`` (``sinr_threshold_db``). Costs are
non-negative and every step costs at least its length, so the 26-neighbour octile distance to the goal is
a consistent A* heuristic and A* with a closed set returns a minimum-cost path of the graph it searches
(checked against scipy's Dijkstra in the tests). ``w = 0`` and ``handover_cost = 0`` give a shortest
feasible path. The serving cell is a property of the voxel, so the handover term is a plain edge cost.

The graph: with ``lattice_m = 1`` every feasible voxel of the corridor (the exact 1 m optimum). With
``lattice_m = m > 1`` the search nodes are the voxels ``m`` apart on each axis from the start, a move goes
``m`` unit steps straight to one of the 26 lattice neighbours (every voxel on the way feasible and
charged, so a path's cost is the cost above of its unit steps), and the goal, when off the lattice, is
reached from any node at most ``m`` voxels away on each axis along the rounded digital line. This is the
exact optimum over the paths through that lattice, an *approximation* of the 1 m optimum: m^3 fewer
nodes. Measured on the demo map (80 plans, the evaluation's first 40 pairs x nr3500, mmw28; corridor
300 m, w = 1): cost above the 1 m optimum by mean +0.28 % / p95 +1.1 % / max +2.0 % (m = 2), +0.54 % /
+2.0 % / +3.1 % (m = 3), +0.86 % / +3.3 % / +7.9 % (m = 4); mean search time 2402 / 324 / 103 / 50 ms
for m = 1 / 2 / 3 / 4. Where the lattice has no path (a passage narrower than ``m``) the 1 m search runs.

Defaults (chosen on the demo map so that ``caa3d`` has no more outage, no longer outages and no longer
paths than the paper's CAA*, and the evaluation of 3000 pairs runs in minutes; see ``docs/pareto``):
``w = 1``, ``thr = -3`` dB, linear, no handover cost, corridor 300 m, ``lattice_m = 4``.

Without a corridor (``space=None``, e.g. a bare profile) the search runs on the profile itself, as a
1-column-wide corridor with the moves of the paper's CAA* (forward and vertical) and ``lattice_m = 1``:
``caastar_safe`` (:mod:`covpath.planners.caastar_safe`) with its defaults.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from covpath.planners._base import PlannerSpec, VolumePath, check_endpoints, check_passable, feasible_band
from covpath.planners._search import SafeCostParams, Space, profile_corridor, search, volume_path
from covpath.profile import Profile


class Caa3dParams(SafeCostParams):
    """Parameters of ``caa3d``."""

    corridor_width_m: Annotated[
        float, Field(ge=0.0, le=2000.0, description="width of the search corridor around the line, m")
    ] = 300.0
    lattice_m: Annotated[
        int, Field(ge=1, le=4, description="spacing of the search lattice, m (1: every voxel, exact at 1 m)")
    ] = 4


def caa3d(
    profile: Profile, start_level: int, goal_level: int, params: Caa3dParams | None = None,
    space: Space | None = None,
) -> VolumePath:
    """Minimum-cost path from ``(start, start_level)`` to ``(goal, goal_level)`` in ``space`` (see the
    module docstring); without ``space``, on ``profile`` (a 1-column corridor)."""
    params = params or Caa3dParams()
    if space is None:
        lo, hi = feasible_band(profile)
        check_passable(profile, lo, hi)
        check_endpoints(lo, hi, start_level, goal_level)
        one_m = params.model_copy(update={"lattice_m": 1})
        space = profile_corridor(profile)
        cj, lv, expanded, cost = search(space, start_level, goal_level, one_m, True)
        return volume_path(space, profile, cj, lv, expanded, cost)
    lo, hi = feasible_band(profile)
    ends = ((int(lo[0]), int(hi[0])), (int(lo[-1]), int(hi[-1])))
    cj, lv, expanded, cost = search(space, start_level, goal_level, params, ends=ends)
    return volume_path(space, profile, cj, lv, expanded, cost)


PLANNER = PlannerSpec("caa3d", caa3d, Caa3dParams, "CAA 3D",
                      "the non-negative coverage cost, searched in a 3D corridor around the line",
                      needs_space=True)
"""The registration of ``caa3d`` (:data:`covpath.planners.PLANNERS`)."""
