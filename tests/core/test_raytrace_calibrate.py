"""Calibration (covpath.raytrace.calibrate) and the comparison (covpath.raytrace.compare) on planes whose
truth is known: planes made by covpath's own model under a known log_distance band."""

import numpy as np
import pytest

from covpath.bands import DEFAULT_BANDS, BandConfig
from covpath.city import City
from covpath.errors import InvalidInput
from covpath.raytrace.calibrate import calibrate
from covpath.raytrace.compare import metrics, table
from covpath.raytrace.planes import (
    PlaneGrid,
    RaytracedPlanes,
    RaytraceSettings,
    cell_tx_dbm,
    model_powers_dbm,
)
from covpath.volume import MapSpec

TRUTH = BandConfig(id="nr3500", fc_ghz=3.5, bandwidth_mhz=100.0, tx_power_dbm=53.0, model="log_distance",
                   pl0_los_db=46.0, n_los=2.0, pl0_nlos_db=38.0, n_nlos=3.1)


def _planes(city: City, spec: MapSpec, band: BandConfig, heights: tuple[float, ...]) -> RaytracedPlanes:
    settings = RaytraceSettings(heights=heights, rays=1000, cell_m=10)
    grid = PlaneGrid.of_map(spec, settings.cell_m)
    pm, lm = model_powers_dbm(city, spec, band, grid, heights)
    tx = cell_tx_dbm(city, spec, band)
    gain = 10.0 ** ((pm - tx[None, :, None, None]) / 10.0)
    return RaytracedPlanes(band=band, settings=settings, grid=grid, cell_ids=("a",) * len(tx), tx_dbm=tx,
                           path_gain=gain.astype(np.float32), los=lm, valid=grid.valid(city, heights))


def test_calibration_recovers_a_known_model(small_city: City) -> None:
    spec = MapSpec(city_id=small_city.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=small_city.meta.area)
    planes = _planes(small_city, spec.model_copy(update={"bands": (TRUTH,)}), TRUTH, (30.0, 60.0, 90.0))
    res = calibrate(small_city, spec, planes, fit=(30.0, 90.0), test=(60.0,))
    b = res["band"]
    assert b.model == "log_distance" and b.id == "nr3500" and b.tx_power_dbm == 53.0
    # the map's own model (uma) was off before; the fitted one reproduces the truth on the held-out height
    before, after = res["test_rows_before"][0], res["test_rows"][0]
    assert abs(before["power_median_db"]) > 1.0
    assert abs(after["sinr_median_db"]) <= 0.05 and after["sinr_median_abs_db"] <= 0.1
    assert abs(after["power_median_db"]) <= 0.05
    assert abs(after["outage_rt_pct"] - after["outage_model_pct"]) <= 0.5
    assert b.pl0_los_db == pytest.approx(46.0, abs=0.5) and b.n_los == pytest.approx(2.0, abs=0.05)
    # a calibrated map is a new spec: same band id, other model, another map id
    assert res["spec"].bands == (b,) and res["spec"].map_id != spec.map_id
    assert res["spec"].map_id == MapSpec.model_validate(res["spec"].model_dump(mode="json")).map_id


def test_the_comparison_of_identical_planes_is_exact(small_city: City) -> None:
    spec = MapSpec(city_id=small_city.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=small_city.meta.area)
    band = spec.bands[0]
    planes = _planes(small_city, spec, band, (30.0, 60.0))
    pm, lm = model_powers_dbm(small_city, spec, band, planes.grid, (30.0, 60.0))
    rows = metrics(planes, pm, lm, band)
    for r in rows:
        assert r["cells"] > 0 and r["unreached_cells"] == 0
        assert r["same_serving_pct"] == 100.0 and r["los_agree_pct"] == 100.0
        assert abs(r["power_median_db"]) < 1e-4 and abs(r["sinr_median_db"]) < 1e-4
        assert r["outage_rt_pct"] == r["outage_model_pct"]
    assert table(rows).count("\n") == 14 and "| 30 m | 60 m |" in table(rows)
    with pytest.raises(InvalidInput, match="no ray-traced plane") as e:
        calibrate(small_city, spec, planes, fit=(30.0,), test=(45.0,))
    assert e.value.field == "test"
