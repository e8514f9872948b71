"""Path loss against values computed by hand from the formulas of docs/design.md 2.3."""

import math

import numpy as np
import pytest

from covpath.bands import DEFAULT_BANDS, BandConfig
from covpath.propagation import C_LIGHT, path_loss_db

LTE, NR, MMW = DEFAULT_BANDS["lte1800"], DEFAULT_BANDS["nr3500"], DEFAULT_BANDS["mmw28"]


def pl(band: BandConfig, d2: float, dz: float, h: float, hbs: float, los: bool) -> float:
    return float(path_loss_db(band, d2, dz, h, hbs, los))


def test_uma_av_los_by_hand() -> None:
    # d3D = 100 m, 1.8 GHz: 28 + 22*2 + 20*log10(1.8) = 77.1055 dB
    assert pl(LTE, 100.0, 0.0, 50.0, 25.0, True) == pytest.approx(77.1055, abs=1e-3)
    # d3D = 500 (300-400-500 triangle), 3.5 GHz
    assert pl(NR, 400.0, 300.0, 50.0, 25.0, True) == pytest.approx(
        28.0 + 22.0 * math.log10(500.0) + 20.0 * math.log10(3.5), abs=1e-9
    )


def test_uma_av_nlos_by_hand() -> None:
    # h = 50 m, d3D = 500 m, 3.5 GHz: -17.5 + (46 - 7 log10 50) log10 500 + 20 log10(40 pi 3.5 / 3)
    expected = (
        -17.5
        + (46.0 - 7.0 * math.log10(50.0)) * math.log10(500.0)
        + 20.0 * math.log10(40.0 * math.pi * 3.5 / 3.0)
    )
    assert expected == pytest.approx(117.88, abs=0.01)
    assert pl(NR, 400.0, 300.0, 50.0, 25.0, False) == pytest.approx(expected, abs=1e-9)


def test_uma_av_nlos_never_below_los_and_capped_at_100m() -> None:
    # very short links: the NLoS formula would go below LoS; max() keeps LoS
    assert pl(LTE, 3.0, 0.0, 80.0, 25.0, False) == pytest.approx(pl(LTE, 3.0, 0.0, 80.0, 25.0, True))
    # above 100 m the TR's NLoS formula is used with h = 100 m
    assert pl(LTE, 800.0, 50.0, 150.0, 25.0, False) == pytest.approx(pl(LTE, 800.0, 50.0, 100.0, 25.0, False))
    assert pl(LTE, 800.0, 50.0, 99.0, 25.0, False) != pytest.approx(pl(LTE, 800.0, 50.0, 100.0, 25.0, False))


def test_switch_at_22_5_m() -> None:
    # 22.5 m: TR 38.901 UMa NLoS 13.54 + 39.08 log10 d3 + 20 log10 fc - 0.6 (h - 1.5); 22.6 m: UMa-AV
    d2, dz = 600.0, 2.0
    d3 = math.hypot(d2, dz)
    low = 13.54 + 39.08 * math.log10(d3) + 20.0 * math.log10(1.8) - 0.6 * (22.5 - 1.5)
    assert pl(LTE, d2, dz, 22.5, 25.0, False) == pytest.approx(low, abs=1e-9)
    high = (
        -17.5 + (46.0 - 7.0 * math.log10(22.6)) * math.log10(d3) + 20.0 * math.log10(40 * math.pi * 1.8 / 3)
    )
    assert pl(LTE, d2, dz, 22.6, 25.0, False) == pytest.approx(high, abs=1e-9)


def test_38901_breakpoint_both_sides() -> None:
    # hBS = 25 m, hUT = 1.5 m: d'BP = 4 * 24 * 0.5 * 1.8e9 / c = 288.2 m
    dbp = 4.0 * 24.0 * 0.5 * 1.8e9 / C_LIGHT
    assert dbp == pytest.approx(288.2, abs=0.1)
    dz = 23.5
    d_in = 200.0
    d3 = math.hypot(d_in, dz)
    assert pl(LTE, d_in, dz, 1.5, 25.0, True) == pytest.approx(
        28.0 + 22.0 * math.log10(d3) + 20.0 * math.log10(1.8), abs=1e-9
    )
    d_out = 400.0
    d3 = math.hypot(d_out, dz)
    pl2 = 28.0 + 40.0 * math.log10(d3) + 20.0 * math.log10(1.8) - 9.0 * math.log10(dbp**2 + 23.5**2)
    assert pl(LTE, d_out, dz, 1.5, 25.0, True) == pytest.approx(pl2, abs=1e-9)
    # below 1.5 m the formulas use 1.5 m; d2D is clamped to 10 m
    assert pl(LTE, d_out, dz, 0.2, 25.0, True) == pytest.approx(pl2, abs=1e-9)
    assert pl(LTE, 2.0, 5.0, 5.0, 25.0, True) == pytest.approx(pl(LTE, 10.0, 5.0, 5.0, 25.0, True))


def test_close_in_28ghz() -> None:
    fspl = 20.0 * math.log10(4.0 * math.pi * 28e9 / C_LIGHT)
    assert fspl == pytest.approx(61.39, abs=0.01)
    assert pl(MMW, 100.0, 0.0, 50.0, 25.0, True) == pytest.approx(fspl + 21.0 * 2.0, abs=1e-9)
    assert pl(MMW, 100.0, 0.0, 50.0, 25.0, False) == pytest.approx(fspl + 34.0 * 2.0, abs=1e-9)
    # d3D clamped to 1 m
    assert pl(MMW, 0.0, 0.3, 50.0, 25.0, True) == pytest.approx(fspl, abs=1e-9)


def test_vectorised_shapes() -> None:
    out = path_loss_db(
        LTE, np.full((4, 3), 300.0), 10.0, np.linspace(5, 90, 3), 25.0, np.array([True, False, True])
    )
    assert out.shape == (4, 3)


@pytest.mark.parametrize(("band", "noise"), [("lte1800", -91.99), ("nr3500", -85.0), ("mmw28", -78.98)])
def test_noise_floor(band: str, noise: float) -> None:
    # -174 dBm/Hz + 10 log10(BW) + 9 dB
    assert DEFAULT_BANDS[band].noise_dbm == pytest.approx(noise, abs=0.01)


def test_band_is_data() -> None:
    b = BandConfig(id="lte800", fc_ghz=0.8, bandwidth_mhz=10, tx_power_dbm=43, model="uma")
    assert BandConfig.model_validate_json(b.model_dump_json()) == b
    assert pl(b, 100.0, 0.0, 50.0, 25.0, True) == pytest.approx(28 + 44 + 20 * math.log10(0.8), abs=1e-9)
    with pytest.raises(ValueError):
        BandConfig(id="x", fc_ghz=-1, bandwidth_mhz=10, tx_power_dbm=43, model="uma")


def test_models_are_one_registry() -> None:
    import pydantic

    from covpath import _kernels
    from covpath.bands import BandConfig
    from covpath.propagation import MODELS

    assert list(MODELS) == ["uma", "close_in", "log_distance"]
    assert MODELS["uma"].kernel_id == _kernels.MODEL_UMA
    assert MODELS["close_in"].kernel_id == MODELS["log_distance"].kernel_id == _kernels.MODEL_CLOSE_IN
    for m in MODELS.values():
        assert all(p in BandConfig.model_fields for p in m.params) and m.source
    with pytest.raises(pydantic.ValidationError, match="uma"):  # the choices are the registry's
        BandConfig(id="x", fc_ghz=2.0, bandwidth_mhz=20.0, tx_power_dbm=40.0, model="cost231")


def test_log_distance_is_the_fitted_family() -> None:
    b = BandConfig(id="cal", fc_ghz=3.5, bandwidth_mhz=100, tx_power_dbm=53, model="log_distance",
                   pl0_los_db=40.0, n_los=2.0, pl0_nlos_db=30.0, n_nlos=3.5)
    # 40 + 20 log10(100) in LoS; NLoS 30 + 35 log10(d) but never below the LoS loss
    assert pl(b, 100.0, 0.0, 50.0, 25.0, True) == pytest.approx(80.0, abs=1e-9)
    assert pl(b, 100.0, 0.0, 50.0, 25.0, False) == pytest.approx(100.0, abs=1e-9)
    assert pl(b, 2.0, 0.0, 50.0, 25.0, False) == pytest.approx(40.0 + 20 * math.log10(2.0), abs=1e-9)
    assert BandConfig.model_validate_json(b.model_dump_json()) == b
    with pytest.raises(ValueError, match="pl0_los_db"):
        BandConfig(id="cal", fc_ghz=3.5, bandwidth_mhz=100, tx_power_dbm=53, model="log_distance")
    with pytest.raises(ValueError, match="log_distance"):
        BandConfig(id="x", fc_ghz=3.5, bandwidth_mhz=100, tx_power_dbm=53, model="uma", pl0_los_db=40.0)
    # the other models' JSON (and so their map ids) has no intercepts
    assert "pl0_los_db" not in DEFAULT_BANDS["nr3500"].model_dump(mode="json")
