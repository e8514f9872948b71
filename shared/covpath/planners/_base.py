"""What every planner shares: the path types, the planner registration, the feasible band of a profile,
its checks, toy profiles."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from covpath.errors import InfeasiblePosition, NoFeasiblePath
from covpath.frozen import Frozen
from covpath.profile import Profile


@dataclass(frozen=True)
class ProfilePath:
    """A path in a profile: node ``m`` is sample ``sample[m]`` at level ``level[m]``.

    Consecutive nodes are neighbours (8-connectivity); the first node is ``(0, start_level)`` and the
    last ``(n - 1, goal_level)``. ``expanded`` counts the nodes a search expanded (0 for the direct
    planners).
    """

    sample: np.ndarray
    level: np.ndarray
    expanded: int = 0

    @property
    def n_nodes(self) -> int:
        return int(self.sample.shape[0])

    def segment_lengths(self, step: float) -> np.ndarray:
        """(m - 1,) metres between consecutive nodes: ``step`` horizontally, 1 m vertically."""
        di = np.diff(self.sample).astype(np.float64) * step
        dk = np.diff(self.level).astype(np.float64)
        return np.sqrt(di * di + dk * dk)

    def length(self, step: float) -> float:
        """Path length in metres."""
        return float(self.segment_lengths(step).sum())

    def nodes(self, profile: Profile) -> tuple[np.ndarray, ...]:
        """Per node: grid ``cols``, ``rows``, ``level``, ``ground``, ``sinr`` (float32), ``serving``
        (int16)."""
        si, lv = self.sample, self.level
        return (profile.cols[si], profile.rows[si], lv, profile.ground[si],
                profile.sinr[si, lv].astype(np.float32), profile.serving[si, lv].astype(np.int16))


@dataclass(frozen=True)
class VolumePath:
    """A path through the 3D volume (the ``caa3d`` planners): node ``m`` is at grid ``(col[m], row[m])``
    (pixel centres, except the first and last node, which are the exact start and goal), level
    ``level[m]``; consecutive nodes are 26-neighbours. It carries its own per-node ``sinr``, ``serving``
    and ``ground``; ``sample`` is the profile sample nearest to each node's projection on the line.
    ``cost`` is the minimised path cost (m).
    """

    col: np.ndarray
    row: np.ndarray
    level: np.ndarray
    sinr: np.ndarray
    serving: np.ndarray
    ground: np.ndarray
    sample: np.ndarray
    expanded: int = 0
    cost: float = 0.0

    @property
    def n_nodes(self) -> int:
        return int(self.col.shape[0])

    def segment_lengths(self, step: float = 1.0) -> np.ndarray:
        """(m - 1,) metres between consecutive nodes (grid units are metres; ``step`` is unused)."""
        d = np.stack([np.diff(self.col), np.diff(self.row), np.diff(self.level).astype(np.float64)])
        return np.sqrt((d * d).sum(axis=0))

    def length(self, step: float = 1.0) -> float:
        """Path length in metres."""
        return float(self.segment_lengths().sum())

    def nodes(self, profile: Profile | None = None) -> tuple[np.ndarray, ...]:
        """As :meth:`ProfilePath.nodes`."""
        return (self.col, self.row, self.level, self.ground, self.sinr.astype(np.float32),
                self.serving.astype(np.int16))


def feasible_levels(z: np.ndarray, floor: np.ndarray, ceiling: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lowest and highest level of ``z`` within ``[floor, ceiling]``, per column (int64; ``lo > hi``
    when none)."""
    lo = np.searchsorted(z, floor, side="left").astype(np.int64)
    hi = (np.searchsorted(z, ceiling, side="right") - 1).astype(np.int64)
    return lo, hi


def feasible_band(profile: Profile) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the lowest and highest feasible level ``(lo, hi)`` (int64; ``lo > hi`` when none).

    Level ``k`` of sample ``i`` is feasible exactly when ``profile.feasible()[i, k]`` is true.
    """
    return feasible_levels(profile.z, profile.floor, profile.ceiling)


def _where(profile: Profile, i: int) -> str:
    return f"{i * profile.step:.0f} m from the start along the line"


def _blocked(lo: np.ndarray, hi: np.ndarray) -> tuple[str, int] | None:
    """``("empty", i)`` for the first sample without a feasible level, ``("cut", i)`` for the first pair
    ``i, i + 1`` whose feasible intervals neither overlap nor touch, or ``None``."""
    empty = np.flatnonzero(lo > hi)
    if empty.size:
        return "empty", int(empty[0])
    if lo.shape[0] > 1:
        cut = np.flatnonzero((lo[1:] > hi[:-1] + 1) | (lo[:-1] > hi[1:] + 1))
        if cut.size:
            return "cut", int(cut[0])
    return None


def passable(lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether feasible nodes connect the first sample to the last (see :func:`check_passable`)."""
    return _blocked(lo, hi) is None


def check_passable(profile: Profile, lo: np.ndarray, hi: np.ndarray) -> None:
    """Raise :class:`NoFeasiblePath` unless feasible nodes connect sample 0 to the last sample.

    The feasible nodes of each sample are one interval; consecutive intervals connect when they overlap
    or touch (a diagonal move), and then every feasible node reaches every other one.
    """
    blocked = _blocked(lo, hi)
    if blocked is None:
        return
    kind, i = blocked
    if kind == "empty":
        raise NoFeasiblePath(
            f"no feasible altitude {_where(profile, i)}: the lowest allowed "
            f"({float(profile.floor[i]):.1f} m, obstacle clearance) is above the ceiling "
            f"({float(profile.ceiling[i]):.1f} m)"
        )
    raise NoFeasiblePath(f"the feasible corridor is cut {_where(profile, i)}")


def check_endpoints(lo: np.ndarray, hi: np.ndarray, start_level: int, goal_level: int) -> None:
    """Raise :class:`InfeasiblePosition` when an endpoint level is not feasible in its sample."""
    for name, i, k in (("start", 0, start_level), ("goal", lo.shape[0] - 1, goal_level)):
        if not lo[i] <= k <= hi[i]:
            raise InfeasiblePosition(f"level {k} is not feasible (feasible: {lo[i]}..{hi[i]})", name)


def hand_profile(
    sinr: np.ndarray,
    floor: np.ndarray | float | None = None,
    ceiling: np.ndarray | float | None = None,
    ground: np.ndarray | float = 0.0,
    step: float = 1.0,
    z0: float = 0.0,
) -> Profile:
    """A profile from a hand-written ``(n, nz)`` SINR table (tests, examples).

    Levels are ``z0, z0 + 1, ...``; samples lie on the grid row 0 at ``col = i * step``. ``floor`` and
    ``ceiling`` default to the whole column (every voxel feasible); the serving cell is 0 everywhere.
    """
    sinr = np.asarray(sinr, dtype=np.float32)
    n, nz = sinr.shape
    z = (z0 + np.arange(nz)).astype(np.float32)

    def per_sample(v: np.ndarray | float | None, default: float) -> np.ndarray:
        v = default if v is None else v
        return np.broadcast_to(np.asarray(v, dtype=np.float32), (n,)).copy()

    g = per_sample(ground, 0.0)
    return Profile(
        cols=np.arange(n, dtype=np.float64) * step,
        rows=np.zeros(n),
        step=float(step) if n > 1 else 0.0,
        z=z,
        sinr=sinr,
        serving=np.zeros((n, nz), np.int16),
        ground=g,
        surface=g.copy(),
        floor=per_sample(floor, float(z[0])),
        ceiling=per_sample(ceiling, float(z[-1])),
    )


def sinr32(profile: Profile) -> np.ndarray:
    """The profile's SINR as C-contiguous float32 (a no-op when it already is)."""
    return np.ascontiguousarray(profile.sinr, dtype=np.float32)


@dataclass(frozen=True)
class PlannerSpec:
    """A planner as the registry (:data:`covpath.planners.PLANNERS`) knows it.

    ``fn(profile, start_level, goal_level, params)`` returns a :class:`ProfilePath`; with ``needs_space``
    it takes a ``space=`` keyword too (:class:`~covpath.planners._search.Space`, the 3D corridor of
    ``params.corridor_width_m`` that :func:`covpath.planning.plan` builds) and returns a
    :class:`VolumePath`. ``params`` is its parameter model (every field with a default); ``label`` the
    name in tables and figures; ``summary`` one line for ``GET /v1/planners`` and the CLI; ``in_paper``
    whether the paper has it (the evaluation runs those by default).
    """

    name: str
    fn: Callable[..., ProfilePath | VolumePath]
    params: type[Frozen]
    label: str
    summary: str
    needs_space: bool = False
    in_paper: bool = False

    def __call__(self, profile: Profile, start_level: int, goal_level: int, params: Frozen | None = None,
                 **kw: Any) -> ProfilePath | VolumePath:
        """Run the planner (``params`` default: the model's defaults)."""
        return self.fn(profile, start_level, goal_level, params or self.params(), **kw)

    def describe(self) -> dict[str, Any]:
        """The planner as JSON: name, label, summary, flags and the JSON schema of its parameters."""
        return {"name": self.name, "label": self.label, "summary": self.summary,
                "needs_space": self.needs_space, "in_paper": self.in_paper,
                "params": self.params.model_json_schema()}
