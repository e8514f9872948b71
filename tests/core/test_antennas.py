"""Sector pattern (TR 36.814 / 38.901) against hand-computed values."""

import numpy as np
import pytest

from covpath.antennas import AntennaModel, sector_gain_db

ANT = AntennaModel(kind="sector3")


def test_boresight_is_gmax() -> None:
    assert float(sector_gain_db(ANT, 17.0, 0.0, 10.0, 10.0)) == pytest.approx(17.0)


def test_half_power_points() -> None:
    # phi = phi3dB/2 -> A_H = -12 * 0.25 = -3 dB; theta - tilt = theta3dB/2 -> A_V = -3 dB
    assert float(sector_gain_db(ANT, 17.0, 35.0, 10.0, 10.0)) == pytest.approx(14.0)
    assert float(sector_gain_db(ANT, 17.0, 0.0, 15.0, 10.0)) == pytest.approx(14.0)
    assert float(sector_gain_db(ANT, 17.0, 35.0, 15.0, 10.0)) == pytest.approx(11.0)


def test_floors() -> None:
    # behind the antenna: A_H = -A_m = -25 -> G = 17 - 25
    assert float(sector_gain_db(ANT, 17.0, 180.0, 10.0, 10.0)) == pytest.approx(-8.0)
    # far above the main lobe (UAV above the antenna): A_V = -SLA_V = -20
    assert float(sector_gain_db(ANT, 17.0, 0.0, -60.0, 10.0)) == pytest.approx(-3.0)
    # both: min(-(A_H + A_V), A_m) caps the total attenuation at 25 dB
    assert float(sector_gain_db(ANT, 24.0, 170.0, -60.0, 10.0)) == pytest.approx(-1.0)


def test_phi_wraps() -> None:
    a = sector_gain_db(ANT, 17.0, np.array([350.0, -10.0, 10.0]), 10.0, 10.0)
    assert np.allclose(a, a[0])
