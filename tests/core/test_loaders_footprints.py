"""Tests of covpath.loaders.footprints: building footprints rasterised onto a terrain (docs/design.md 2.1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from loaders_support import EPSG, assert_invalid, fc, site
from pyproj import Transformer

from covpath.city import Area, Site
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders import load_footprints_city


def feature(coords: list, **props) -> dict:
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [coords]}}


def square(x: float, y: float, side: float) -> list:
    return [[x, y], [x + side, y], [x + side, y + side], [x, y + side], [x, y]]


def test_footprint_rasterised_to_exact_pixels() -> None:
    doc = fc(feature(square(1000, 2000, 20), height=15))
    s = Site(id="a", x=1010, y=2010, height_agl=30)
    city = load_footprints_city(doc, sites=[s], coords="map", crs_epsg=EPSG, margin_m=250)
    # bounds: footprint +- 250 m, whole metres; too small for the default area's margin: all of it
    assert city.meta.transform == (1.0, 0.0, 750.0, 0.0, -1.0, 2270.0)
    assert city.meta.shape == (520, 520)
    assert city.meta.area == Area(row0=0, row1=520, col0=0, col1=520)
    assert any("too small for the default 250 m margin" in n for n in city.meta.notes)
    assert city.meta.ground_source == "footprints"
    assert city.meta.crs_epsg == EPSG
    building = city.dsm > 0
    assert building.sum() == 400
    np.testing.assert_array_equal(city.dsm[building], 15.0)
    np.testing.assert_array_equal(city.dsm[250:270, 250:270], 15.0)
    np.testing.assert_array_equal(city.ground, 0.0)


def test_footprint_levels_overlap_multipolygon_and_terrain() -> None:
    multi = {
        "type": "Feature",
        "properties": {"height": "9 m"},
        "geometry": {"type": "MultiPolygon", "coordinates": [[square(10, 10, 10)], [square(40, 10, 10)]]},
    }
    doc = fc(
        feature(square(10, 40, 10), **{"building:levels": 4}),  # 12 m
        feature(square(10, 40, 5), height=30),  # overlaps the first: the tallest wins
        multi,
    )
    terrain = np.full((80, 70), 50.0, np.float32)
    terrain[:, 35:] = 52.0
    city = load_footprints_city(
        json.dumps(doc),
        sites=[Site(id="a", x=1, y=1, height_agl=20)],
        terrain=terrain,
        bounds=(0, 0, 70, 80),
        coords="map",
    )
    nds = city.dsm - city.ground
    assert (nds == 12).sum() == 100 - 25
    assert (nds == 30).sum() == 25
    assert (nds == 9).sum() == 200
    np.testing.assert_array_equal(city.ground, terrain)
    assert city.meta.crs_epsg is None
    # x in [40, 50), y in [10, 20) -> rows 60..69, cols 40..49, on the 52 m terrain
    np.testing.assert_array_equal(city.dsm[60:70, 40:50], 61.0)


def test_footprints_in_lonlat_are_projected(tmp_path: Path) -> None:
    to_ll = Transformer.from_crs(f"EPSG:{EPSG}", "EPSG:4326", always_xy=True)
    ring = [list(to_ll.transform(x, y)) for x, y in square(150_000, 170_000, 20)]
    path = tmp_path / "b.geojson"
    path.write_text(json.dumps(fc(feature(ring, height=15))))
    city = load_footprints_city(
        path, sites=[Site(id="a", x=150_010, y=170_010, height_agl=30)], crs_epsg=EPSG
    )
    assert abs((city.dsm > 0).sum() - 400) <= 2  # the projected square is not exactly axis-aligned
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(path, sites=[site()])
    assert_invalid(ei, "crs_epsg")


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (b"{not json", "footprints"),
        ('{"type": "Feature"}', "footprints"),
        ({"type": "FeatureCollection", "features": []}, "footprints.features"),
        (fc(feature(square(0, 0, 10))), "footprints.features[0].properties.height"),
        (fc(feature(square(0, 0, 10), height="tall")), "footprints.features[0].properties.height"),
        (fc(feature(square(0, 0, 10), height=-3)), "footprints.features[0].properties.height"),
        (
            fc(feature(square(0, 0, 10), height=5), feature(square(0, 0, 10), **{"building:levels": "x"})),
            "footprints.features[1].properties.building:levels",
        ),
        (
            fc(
                {
                    "type": "Feature",
                    "properties": {"height": 5},
                    "geometry": {"type": "Point", "coordinates": [0, 0]},
                }
            ),
            "footprints.features[0].geometry",
        ),
        (
            fc(
                {
                    "type": "Feature",
                    "properties": {"height": 5},
                    "geometry": {"type": "Polygon", "coordinates": 7},
                }
            ),
            "footprints.features[0].geometry",
        ),
        (
            fc({"type": "Feature", "properties": {"height": 5}, "geometry": None}),
            "footprints.features[0].geometry",
        ),
        (
            fc(
                feature(square(0, 0, 10), height=5), crs={"type": "name", "properties": {"name": "EPSG:3035"}}
            ),
            "footprints.crs",
        ),
    ],
)
def test_bad_footprints(doc, field: str) -> None:
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=[Site(id="a", x=1, y=1, height_agl=20)], coords="map")
    assert_invalid(ei, field)


def test_footprint_parameter_errors() -> None:
    doc = fc(feature(square(0, 0, 10), height=5))
    s = [Site(id="a", x=1, y=1, height_agl=20)]
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", terrain=np.zeros((10, 10)))
    assert_invalid(ei, "bounds")
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", terrain=np.zeros((10, 10)), bounds=(0, 0, 20, 20))
    assert_invalid(ei, "terrain")
    with pytest.raises(InputTooLarge) as ei:
        load_footprints_city(doc, sites=s, coords="map", max_pixels=1000, margin_m=50)
    assert_invalid(ei, "bounds")
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", bounds=(100, 100, 200, 200))
    assert_invalid(ei, "footprints")  # no footprint on the grid
    with pytest.raises(InvalidInput) as ei:
        load_footprints_city(doc, sites=s, coords="map", crs_epsg=4326)
    assert_invalid(ei, "crs_epsg")


def test_dsm_and_footprints_of_one_city_get_one_area(tmp_path) -> None:  # noqa: ANN001
    """The same buildings as footprints and as a DSM GeoTIFF over the same grid: the same area (the grid
    minus the 250 m margin); a grid too small for the margin is taken whole, with a note."""
    import rasterio
    from rasterio.transform import Affine

    from covpath.loaders import load_geotiff_city

    feats = [feature(square(1000 + 90 * k, 2000 + 70 * k, 20), height=10 + k) for k in range(8)]
    feats.append(feature(square(1000, 2000, 700), height=1))  # a podium: the footprints span 700 m
    s = [Site(id="a", x=1300, y=2300, height_agl=30)]
    fp = load_footprints_city(fc(*feats), sites=s, coords="map", crs_epsg=EPSG)
    a, _, c, _, e, f = fp.meta.transform
    path = tmp_path / "dsm.tif"
    with rasterio.open(path, "w", driver="GTiff", width=fp.meta.shape[1], height=fp.meta.shape[0], count=1,
                       dtype="float32", crs=f"EPSG:{EPSG}", transform=Affine(a, 0, c, 0, e, f)) as dst:
        dst.write(fp.dsm, 1)
    dsm = load_geotiff_city(path, sites=s)
    assert fp.meta.shape == dsm.meta.shape == (700, 700)
    assert fp.meta.area == dsm.meta.area == Area(row0=250, row1=450, col0=250, col1=450)
    small = load_footprints_city(fc(feature(square(1000, 2000, 550), height=5)), sites=s, coords="map")
    assert small.meta.area == Area(row0=0, row1=550, col0=0, col1=550)
    assert any(n.startswith("area: the grid (550 x 550 m) is too small") for n in small.meta.notes)
