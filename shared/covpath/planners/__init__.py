"""Path planners in the path profile (the paper, section II-D; DESIGN 2.8).

Every planner is a pure function ``planner(profile, start_level, goal_level, params) -> ProfilePath``
of a :class:`~covpath.profile.Profile`: it uses only the profile's feasible voxels (``floor <= z <=
ceiling`` per sample, :func:`feasible_band`), starts at ``(0, start_level)``, ends at
``(n - 1, goal_level)`` and moves between 8-neighbours (1 m vertical, ``step`` horizontal,
``sqrt(step^2 + 1)`` diagonal). When the feasible voxels do not connect start and goal every planner
raises :class:`~covpath.errors.NoFeasiblePath` (never an empty path).

============  ====================================================  =====================
name          rule                                                  params
============  ====================================================  =====================
straight      lowest altitude clearing the whole line, level        :class:`StraightParams`
agl22         22 m above ground, 3 m above buildings over 19 m      :class:`Agl22Params`
och           feasible level of highest SINR at every sample        :class:`OchParams`
caastar       A*, ``g += d + (SINR_thr - SINR_n) / c_norm``         :class:`CaaStarParams`
caastar_safe  A*, ``g += d (1 + w penalty(SINR_n))`` (exact)         :class:`CaaStarSafeParams`
caa3d         the same cost in a 3D corridor, 26 neighbours         :class:`Caa3dParams`
============  ====================================================  =====================

``caa3d`` leaves the profile: it takes an extra ``space`` (:class:`~covpath.planners.caa3d.Space`, the
corridor of the map's volume; :func:`covpath.planning.plan` builds it) and returns a
:class:`VolumePath`; planners with ``needs_space`` set are called that way.
"""

from __future__ import annotations

from collections.abc import Callable

from covpath.city import Frozen
from covpath.planners._base import (
    ProfilePath,
    VolumePath,
    check_endpoints,
    check_passable,
    feasible_band,
    hand_profile,
)
from covpath.planners.agl22 import Agl22Params, agl22
from covpath.planners.caa3d import Caa3dParams, caa3d
from covpath.planners.caastar import CaaStarParams, caastar
from covpath.planners.caastar_safe import CaaStarSafeParams, caastar_safe
from covpath.planners.och import OchParams, och
from covpath.planners.straight import StraightParams, straight

Planner = Callable[..., ProfilePath | VolumePath]

PLANNERS: dict[str, Planner] = {
    "straight": straight, "agl22": agl22, "och": och, "caastar": caastar, "caastar_safe": caastar_safe,
    "caa3d": caa3d,
}
"""The planners by name."""

PLANNER_PARAMS: dict[str, type[Frozen]] = {
    "straight": StraightParams,
    "agl22": Agl22Params,
    "och": OchParams,
    "caastar": CaaStarParams,
    "caastar_safe": CaaStarSafeParams,
    "caa3d": Caa3dParams,
}
"""The parameter model of each planner."""

__all__ = [
    "PLANNERS",
    "PLANNER_PARAMS",
    "Agl22Params",
    "Caa3dParams",
    "CaaStarParams",
    "CaaStarSafeParams",
    "OchParams",
    "Planner",
    "ProfilePath",
    "StraightParams",
    "VolumePath",
    "agl22",
    "caa3d",
    "caastar",
    "caastar_safe",
    "check_endpoints",
    "check_passable",
    "feasible_band",
    "hand_profile",
    "och",
    "straight",
    "warm_up",
]


def warm_up() -> None:
    """Run every planner once on a tiny profile, so that numba loads (or compiles) its kernels now
    rather than on the first request (about 0.5 s from the on-disk cache, longer the first time)."""
    import numpy as np

    from covpath.metrics import path_metrics
    from covpath.planners._kernels import guard_surface, path_summary

    prof = hand_profile(np.zeros((3, 4)))
    for name, fn in PLANNERS.items():
        p = fn(prof, 0, 0, PLANNER_PARAMS[name]())
    # caa3d on a map volume: float16 SINR, int8 cells, the lattice heuristic
    from dataclasses import replace

    from covpath.planners.caa3d import Space, profile_corridor, search

    sp = profile_corridor(prof)
    lattice = replace(sp.corridor, lattice=True)
    for cells in (np.int8, np.int16):
        search(Space(lattice, sp.sinr.astype(np.float16), sp.serving.astype(cells)), 0, 0, Caa3dParams())
    path_metrics(np.zeros(p.n_nodes), np.zeros(p.n_nodes, np.int16), p.segment_lengths(prof.step))
    path_summary(prof.sinr, prof.serving, p.sample, p.level, 1.0, -6.0, np.zeros(2, np.int64), 0.0, 1.0)
    guard_surface(np.zeros((2, 2), np.float32), np.zeros(1), np.zeros(1), 1.0)
