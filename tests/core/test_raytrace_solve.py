"""Sionna RT planes (covpath.raytrace.solve) against closed forms: free space, covpath's sector pattern,
the mesh's line of sight. Needs the raytrace extra and libLLVM 19 (the ``llvm19`` fixture)."""

import numpy as np
import pytest

from covpath.antennas import AntennaModel, sector_gain_db
from covpath.bands import DEFAULT_BANDS
from covpath.city import Area, City, CityMeta, Site
from covpath.errors import InvalidInput, Unavailable
from covpath.propagation import C_LIGHT
from covpath.raytrace.planes import RaytraceSettings
from covpath.volume import MapSpec, cells_of


def _flat_city(building_m: float = 0.0) -> City:
    n = 200
    meta = CityMeta(name="flat", shape=(n, n), area=Area(row0=0, row1=n, col0=0, col1=n),
                    sites=(Site(id="s", x=100.5, y=-100.5, height_agl=30.0),))
    z = np.zeros((n, n), np.float32)
    dsm = z.copy()
    dsm[90:110, 90:110] = building_m  # around the site
    return City(meta, dsm, z)


@pytest.mark.parametrize("kind", ["omni", "sector3"])
def test_line_of_sight_is_free_space_with_the_antenna_pattern(llvm19: str, kind: str) -> None:
    from covpath.raytrace.solve import raytrace

    city = _flat_city()
    band = DEFAULT_BANDS["nr3500"]
    spec = MapSpec(city_id=city.city_id, bands=(band,), area=city.meta.area, antenna=AntennaModel(kind=kind))
    settings = RaytraceSettings(heights=(60.0,), rays=400_000, depth=0, cell_m=10)
    planes = raytrace(city, spec, "nr3500", settings)
    assert planes.los.all(), "nothing stands between the plane and the antenna"
    cells = cells_of(city, spec.antenna)
    rc, cc = planes.grid.centres()
    sc, sr, zs = city.site_grid()[0]
    d2 = np.hypot(cc - sc, rc - sr)
    d3 = np.hypot(d2, zs - 60.0)
    lam = C_LIGHT / (band.fc_ghz * 1e9)
    for k in range(len(cells.site)):
        want = 20 * np.log10(lam / (4 * np.pi * d3))
        if kind == "sector3":
            bearing = np.degrees(np.arctan2(cc - sc, -(rc - sr)))
            theta = np.degrees(np.arctan2(zs - 60.0, d2))
            want = want + sector_gain_db(spec.antenna, band.g_max_dbi, bearing - cells.azimuth[k], theta,
                                         cells.tilt[k])
        got = 10 * np.log10(planes.path_gain[0, k])
        near = want > want.max() - 15  # cells the ray lattice samples densely enough for a mean
        err = (got - want)[near]
        assert np.median(np.abs(err)) < 0.4 and abs(np.median(err)) < 0.2, (k, np.median(err))


def test_refusals_name_the_field(llvm19: str, small_city: City, monkeypatch: pytest.MonkeyPatch) -> None:
    from covpath.raytrace.solve import raytrace

    inside = _flat_city(building_m=29.8)  # the antenna 0.2 m above the roof: it would start inside it
    with pytest.raises(InvalidInput, match="inside it") as e:
        spec_in = MapSpec(city_id=inside.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=inside.meta.area)
        raytrace(inside, spec_in, "nr3500", RaytraceSettings())
    assert e.value.field == "city"

    spec = MapSpec(city_id=small_city.city_id, bands=(DEFAULT_BANDS["nr3500"],), area=small_city.meta.area)
    with pytest.raises(InvalidInput) as e:
        raytrace(small_city, spec, "nr3500", RaytraceSettings(heights=(150.0,)))
    assert e.value.field == "heights"
    with pytest.raises(InvalidInput) as e:
        raytrace(small_city, spec, "lte1800", RaytraceSettings())
    assert e.value.field == "band"
    far = spec.model_copy(update={"bands": (DEFAULT_BANDS["nr3500"].model_copy(update={"fc_ghz": 60.0}),)})
    with pytest.raises(InvalidInput, match="material") as e:
        raytrace(small_city, far, "nr3500", RaytraceSettings())
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    with pytest.raises(Unavailable, match="libllvm19") as e:
        raytrace(small_city, spec, "nr3500", RaytraceSettings())
    assert e.value.field == "raytrace"
