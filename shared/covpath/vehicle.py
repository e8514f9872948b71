"""Time as the vehicle flies it: a vehicle profile gives every point of a mission its time.

A :class:`VehicleProfile` holds what an autopilot does with a mission: the cruise speed (the mission's,
capped at ``max_speed_mps``), the horizontal acceleration ``accel_mps2``, the vertical rates
(``climb_mps``, ``descent_mps``; ``takeoff_mps`` and ``landing_mps`` for the vertical take-off and landing
legs) and whether it stops at every waypoint (``stop_at_waypoints``: DJI's ``toPointAndStop...`` turn
modes) or flies through them.

:func:`fly` moves along the mission's 3D legs with a trapezoidal speed profile (Craig, *Introduction to
Robotics*, ch. 7; what PX4's and ArduPilot's position controllers approximate), leg by leg:

- a leg's cruise speed is the cruise speed, lowered so that neither vertical rate is exceeded:
  ``v_leg = min(v, climb_mps * L / dz)`` on a climb of ``dz`` over the 3D length ``L`` (``descent_mps``
  for a descent);
- the speed at a waypoint is 0 where the vehicle stops (the first and last point, every point with
  ``stop_at_waypoints``), else ``min(v_in, v_out) * cos(a / 2)`` for a turn of angle ``a`` between the
  legs (0 for a U-turn), capped at what the acceleration can reach or shed over the adjacent legs;
- on a leg of length ``L`` from speed ``v0`` to ``v1`` with peak ``vm``: accelerate at ``a`` to ``vm``,
  cruise, decelerate to ``v1``; when ``L`` is too short to reach ``vm``, the peak is
  ``sqrt(a L + (v0^2 + v1^2) / 2)``. The position along the leg at time ``t`` follows the same profile;
- the take-off climbs vertically from the ground at ``takeoff_mps`` and the landing descends at
  ``landing_mps`` (constant speed: both are slow, their acceleration negligible).

The result is sampled densely (every ``step_m`` metres of track and at least every ``step_s`` seconds),
so that a position is known at any time within one sample: the operational intent's volumes and the
fleet's deconfliction use these samples. Defaults of each autopilot's parameters are in
:data:`VEHICLES`; the time it takes is an *approximation* of the real controller (jerk limits, wind and
turn geometry are not modelled): the operational intent's ``time_buffer_s`` covers the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from covpath.frozen import Frozen

__all__ = ["VEHICLES", "Flight", "VehicleName", "VehicleProfile", "fly"]

Rate = Annotated[float, Field(gt=0.0, le=50.0, allow_inf_nan=False)]


class VehicleProfile(Frozen):
    """How a vehicle flies a mission (see the module docstring); speeds m/s, acceleration m/s^2."""

    name: str = "px4-multirotor"
    max_speed_mps: Rate = 15.0
    accel_mps2: Annotated[float, Field(gt=0.0, le=50.0, allow_inf_nan=False)] = 3.0
    climb_mps: Rate = 3.0
    descent_mps: Rate = 1.0
    takeoff_mps: Rate = 1.5
    landing_mps: Rate = 0.7
    stop_at_waypoints: bool = False


VEHICLES: dict[str, VehicleProfile] = {
    # PX4 v1.14 multirotor defaults: MPC_XY_VEL_MAX 12 (15 cap here), MPC_ACC_HOR 3, MPC_Z_VEL_MAX_UP 3,
    # MPC_Z_VEL_MAX_DN 1, MPC_TKO_SPEED 1.5, MPC_LAND_SPEED 0.7; waypoints flown through
    "px4-multirotor": VehicleProfile(),
    # ArduPilot Copter 4.5: WPNAV_SPEED up to 20 (15 cap), WPNAV_ACCEL 2.5, WPNAV_SPEED_UP 2.5,
    # WPNAV_SPEED_DN 1.5, PILOT_TKOFF / take-off climb 2.5, LAND_SPEED 0.5; waypoints flown through
    "ardupilot-copter": VehicleProfile(name="ardupilot-copter", max_speed_mps=15.0, accel_mps2=2.5,
                                       climb_mps=2.5, descent_mps=1.5, takeoff_mps=2.5, landing_mps=0.5),
    # DJI Matrice 30 / Mavic 3 Enterprise waypoint missions (WPML toPointAndStop...: stops at each waypoint;
    # 15 m/s waypoint speed limit, 6 / 5 m/s vertical, ~2 m/s^2; lands at ~1 m/s)
    "dji": VehicleProfile(name="dji", max_speed_mps=15.0, accel_mps2=2.0, climb_mps=6.0, descent_mps=5.0,
                          takeoff_mps=3.0, landing_mps=1.0, stop_at_waypoints=True),
}
"""Documented defaults per autopilot (their parameter names and values in the comments)."""

VehicleName = Literal[tuple(VEHICLES)]  # type: ignore[valid-type]


@dataclass(frozen=True)
class Flight:
    """Dense samples of a flight: map ``x``, ``y`` (m), altitude ``z`` (m, the map's datum), seconds
    after departure ``t``, and ``node`` (the index of the mission point a sample is at, -1 between;
    the take-off and landing feet are -1 too)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    t: np.ndarray
    node: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    def node_times(self) -> np.ndarray:
        """The time of every mission point (in mission order)."""
        at = self.node >= 0
        return self.t[at][np.argsort(self.node[at], kind="stable")]


def _turn_speed(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, v: float) -> float:
    a = p1 - p0
    b = p2 - p1
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9 or nb < 1e-9:
        return 0.0
    cos_turn = float(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))
    half = math.acos(cos_turn) / 2.0
    return max(0.0, v * math.cos(half))


def _leg(length: float, v0: float, v1: float, vm: float, acc: float) -> tuple[float, float, float, float]:
    """``(t_acc, t_cruise, t_dec, peak)`` of a trapezoidal profile over ``length``."""
    d_acc = max(vm * vm - v0 * v0, 0.0) / (2 * acc)
    d_dec = max(vm * vm - v1 * v1, 0.0) / (2 * acc)
    if d_acc + d_dec <= length:
        return (vm - v0) / acc, (length - d_acc - d_dec) / vm, (vm - v1) / acc, vm
    peak = math.sqrt(max(acc * length + (v0 * v0 + v1 * v1) / 2.0, 0.0))
    peak = max(peak, v0, v1)
    return max(peak - v0, 0.0) / acc, 0.0, max(peak - v1, 0.0) / acc, peak


def _distance_at(t: np.ndarray, v0: float, v1: float, acc: float, ta: float, tc: float, td: float,
                 peak: float) -> np.ndarray:
    """Distance covered at times ``t`` along a trapezoidal leg."""
    t = np.asarray(t, np.float64)
    da = v0 * ta + 0.5 * acc * ta * ta
    dc = peak * tc
    s1 = v0 * t + 0.5 * acc * t * t
    s2 = da + peak * (t - ta)
    u = t - ta - tc
    s3 = da + dc + peak * u - 0.5 * acc * u * u
    return np.where(t <= ta, s1, np.where(t <= ta + tc, s2, s3))


def fly(points: np.ndarray, speed_mps: float, profile: VehicleProfile, ground_start: float | None = None,
        ground_end: float | None = None, step_m: float = 1.0, step_s: float = 0.5) -> Flight:
    """The flight through ``points`` ``(n, 3)`` (map x, y, altitude) at ``speed_mps`` (capped at the
    profile's ``max_speed_mps``), with a vertical take-off from ``ground_start`` and a landing to
    ``ground_end`` when given (see the module docstring)."""
    pts = np.asarray(points, np.float64)
    v = float(min(speed_mps, profile.max_speed_mps))
    acc = float(profile.accel_mps2)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    zs: list[np.ndarray] = []
    ts: list[np.ndarray] = []
    ns: list[np.ndarray] = []
    now = 0.0

    def vertical(x: float, y: float, z0: float, z1: float, rate: float, node_end: int) -> None:
        nonlocal now
        dur = abs(z1 - z0) / rate
        k = max(int(math.ceil(max(abs(z1 - z0) / step_m, dur / step_s))), 1)
        f = np.arange(1, k + 1) / k
        xs.append(np.full(k, x))
        ys.append(np.full(k, y))
        zs.append(z0 + f * (z1 - z0))
        ts.append(now + f * dur)
        node = np.full(k, -1, np.int64)
        node[-1] = node_end
        ns.append(node)
        now += dur

    if ground_start is not None:
        xs.append(np.array([pts[0, 0]]))
        ys.append(np.array([pts[0, 1]]))
        zs.append(np.array([ground_start]))
        ts.append(np.array([0.0]))
        ns.append(np.array([-1]))
        vertical(pts[0, 0], pts[0, 1], ground_start, pts[0, 2], profile.takeoff_mps, 0)
    else:
        xs.append(pts[:1, 0])
        ys.append(pts[:1, 1])
        zs.append(pts[:1, 2])
        ts.append(np.array([0.0]))
        ns.append(np.array([0]))
    n = pts.shape[0]
    d = np.diff(pts, axis=0)
    length = np.linalg.norm(d, axis=1)
    # each leg's cruise speed under the vertical rates
    vleg = np.full(n - 1, v)
    for k in range(n - 1):
        dz = d[k, 2]
        if abs(dz) > 1e-9 and length[k] > 0:
            rate = profile.climb_mps if dz > 0 else profile.descent_mps
            vleg[k] = min(v, rate * length[k] / abs(dz))
    # speed at each point: stops at the ends (and everywhere with stop_at_waypoints), turns slow down
    vp = np.zeros(n)
    for k in range(1, n - 1):
        if not profile.stop_at_waypoints:
            vp[k] = min(_turn_speed(pts[k - 1], pts[k], pts[k + 1], min(vleg[k - 1], vleg[k])),
                        vleg[k - 1], vleg[k])
    # what the acceleration allows: a forward and a backward pass
    for k in range(1, n):
        vp[k] = min(vp[k], math.sqrt(vp[k - 1] ** 2 + 2 * acc * length[k - 1]))
    for k in range(n - 2, -1, -1):
        vp[k] = min(vp[k], math.sqrt(vp[k + 1] ** 2 + 2 * acc * length[k]))
    for k in range(n - 1):
        L = float(length[k])
        if L < 1e-9:
            node = np.array([k + 1])
            xs.append(pts[k + 1 : k + 2, 0])
            ys.append(pts[k + 1 : k + 2, 1])
            zs.append(pts[k + 1 : k + 2, 2])
            ts.append(np.array([now]))
            ns.append(node)
            continue
        v0, v1 = float(vp[k]), float(vp[k + 1])
        ta, tc, td, peak = _leg(L, v0, v1, max(float(vleg[k]), v0, v1, 1e-6), acc)
        dur = ta + tc + td
        m = max(int(math.ceil(max(peak * dur / step_m, dur / step_s))), 1)  # <= step_m apart at the peak
        tt = np.arange(1, m + 1) / m * dur
        s = np.clip(_distance_at(tt, v0, v1, acc, ta, tc, td, peak) / L, 0.0, 1.0)
        s[-1] = 1.0
        xs.append(pts[k, 0] + s * d[k, 0])
        ys.append(pts[k, 1] + s * d[k, 1])
        zs.append(pts[k, 2] + s * d[k, 2])
        ts.append(now + tt)
        node = np.full(m, -1, np.int64)
        node[-1] = k + 1
        ns.append(node)
        now += dur
    if ground_end is not None:
        vertical(pts[-1, 0], pts[-1, 1], pts[-1, 2], ground_end, profile.landing_mps, -1)
    return Flight(np.concatenate(xs), np.concatenate(ys), np.concatenate(zs), np.concatenate(ts),
                  np.concatenate(ns))
