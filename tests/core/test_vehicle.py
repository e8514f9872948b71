"""The vehicle profile's flight times (covpath.vehicle) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from covpath.vehicle import VEHICLES, VehicleProfile, fly


def test_a_leg_accelerates_cruises_and_decelerates() -> None:
    p = VehicleProfile(accel_mps2=2.0, max_speed_mps=15.0)
    f = fly(np.array([[0.0, 0, 30], [100.0, 0, 30]]), 10.0, p)
    assert f.duration_s == pytest.approx(10 / 2 * 2 + (100 - 2 * 25) / 10)  # 5 s up, 5 s down, 5 s cruise
    short = fly(np.array([[0.0, 0, 30], [16.0, 0, 30]]), 10.0, p)  # never reaches 10 m/s
    assert short.duration_s == pytest.approx(2 * math.sqrt(16 / 2))
    # positions follow the profile: half way in time is half way in distance (symmetric), a quarter less
    mid = np.interp(f.duration_s / 2, f.t, f.x)
    assert mid == pytest.approx(50.0, abs=0.5)
    assert np.interp(2.5, f.t, f.x) == pytest.approx(0.5 * 2 * 2.5 ** 2, abs=0.3)
    assert np.all(np.diff(f.t) > 0) and np.diff(f.t).max() <= 0.5 + 1e-9
    assert np.hypot(np.diff(f.x), np.diff(f.y)).max() <= 1.0 + 1e-6


def test_climbs_are_limited_by_the_vertical_rate_and_take_off_and_landing_are_vertical() -> None:
    p = VehicleProfile(accel_mps2=50.0, climb_mps=2.0, descent_mps=1.0, takeoff_mps=1.5, landing_mps=0.5)
    f = fly(np.array([[0.0, 0, 10], [10.0, 0, 50]]), 10.0, p)  # 40 m up over 41.2 m
    assert f.duration_s == pytest.approx(40 / 2.0, rel=0.02)
    f = fly(np.array([[0.0, 0, 30], [100.0, 0, 30]]), 10.0, p, ground_start=0.0, ground_end=5.0)
    assert f.t[f.node == 0][0] == pytest.approx(30 / 1.5)
    assert f.duration_s == pytest.approx(30 / 1.5 + 100 / 10 + 10 / 50 + 25 / 0.5, rel=0.01)
    assert f.z[0] == 0.0 and f.z[-1] == 5.0 and f.node[-1] == -1


def test_stops_and_turns() -> None:
    square = np.array([[0.0, 0, 30], [100, 0, 30], [100, 100, 30], [200, 100, 30]])
    through = fly(square, 10.0, VehicleProfile(accel_mps2=2.0))
    stops = fly(square, 10.0, VehicleProfile(accel_mps2=2.0, stop_at_waypoints=True))
    assert stops.duration_s == pytest.approx(3 * 15.0)  # each leg from and to standstill
    assert through.duration_s < stops.duration_s
    straight = fly(np.array([[0.0, 0, 30], [100, 0, 30], [200, 0, 30]]), 10.0, VehicleProfile(accel_mps2=2.0))
    assert straight.duration_s == pytest.approx(200 / 10 + 10 / 2)  # no slow-down on a straight line
    assert list(straight.node_times()) == pytest.approx([0.0, 12.5, 25.0])


def test_the_documented_vehicles() -> None:
    assert set(VEHICLES) == {"px4-multirotor", "ardupilot-copter", "dji"}
    assert VEHICLES["dji"].stop_at_waypoints and not VEHICLES["px4-multirotor"].stop_at_waypoints
    assert VEHICLES["px4-multirotor"].landing_mps == 0.7 and VEHICLES["ardupilot-copter"].landing_mps == 0.5
