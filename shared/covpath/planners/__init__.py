"""Path planners in the path profile (the paper, section II-D; docs/design.md 2.8).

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

``caa3d`` leaves the profile: it takes an extra ``space`` (:class:`~covpath.planners._search.Space`,
the corridor of the map's volume; :func:`covpath.planning.plan` builds it) and returns a
:class:`VolumePath`; planners with ``needs_space`` set are called that way.

The registry :data:`PLANNERS` is the one list of planners: the API's and the CLI's choices,
``GET /v1/planners``, the evaluation's labels and the page's checkboxes come from it. A new planner is a
module that ends with ``PLANNER = PlannerSpec(name, fn, Params, label, summary)`` and one line in
:data:`_MODULES` below (docs/extending.md shows a worked example).
"""

from __future__ import annotations

from covpath.planners import agl22 as _agl22
from covpath.planners import caa3d as _caa3d
from covpath.planners import caastar as _caastar
from covpath.planners import caastar_safe as _caastar_safe
from covpath.planners import och as _och
from covpath.planners import straight as _straight
from covpath.planners._base import (
    PlannerSpec,
    ProfilePath,
    VolumePath,
    check_endpoints,
    check_passable,
    feasible_band,
    feasible_levels,
    hand_profile,
    passable,
)
from covpath.planners.agl22 import Agl22Params, agl22
from covpath.planners.caa3d import Caa3dParams, caa3d
from covpath.planners.caastar import CaaStarParams, caastar
from covpath.planners.caastar_safe import CaaStarSafeParams, caastar_safe
from covpath.planners.och import OchParams, och
from covpath.planners.straight import StraightParams, straight

PLANNERS: dict[str, PlannerSpec] = {}
"""The planners by name, in registration order (the paper's first)."""


def register(spec: PlannerSpec) -> PlannerSpec:
    """Add a planner to :data:`PLANNERS` (a name may be registered once).

    Register at import, through :data:`_MODULES`: the request model's ``planner`` choices (and the
    OpenAPI enum) are fixed when :mod:`covpath.request` is imported, so a planner registered later can be
    called directly (:func:`covpath.planning.run_planner`) but is not accepted in a ``PlanRequest``.
    """
    if spec.name in PLANNERS:
        raise ValueError(f"planner {spec.name!r} is registered twice")
    PLANNERS[spec.name] = spec
    return spec


_MODULES = (_straight, _agl22, _och, _caastar, _caastar_safe, _caa3d)
for _m in _MODULES:
    register(_m.PLANNER)

__all__ = [
    "PLANNERS",
    "Agl22Params",
    "Caa3dParams",
    "CaaStarParams",
    "CaaStarSafeParams",
    "OchParams",
    "PlannerSpec",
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
    "feasible_levels",
    "hand_profile",
    "och",
    "passable",
    "register",
    "straight",
]
