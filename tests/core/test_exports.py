"""Tests of covpath.exports: a slice as a Cloud-Optimized GeoTIFF, opened back with rasterio."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio
from rasterio.io import MemoryFile

from covpath.errors import InvalidInput
from covpath.exports import BANDS, slice_geotiff
from covpath.metrics import OUTAGE_DB
from covpath.query import point
from covpath.request import Position


def test_slice_geotiff_is_georeferenced_and_holds_the_map(small_map) -> None:  # noqa: ANN001
    city, a = small_map.city, small_map.area
    c, f = city.meta.transform[2], city.meta.transform[5]
    with MemoryFile(slice_geotiff(small_map, "nr3500", agl=30)) as mem, mem.open() as src:
        assert src.crs == rasterio.crs.CRS.from_epsg(31370) and src.descriptions == BANDS
        assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
        assert src.transform == rasterio.transform.from_origin(c + a.col0, f - a.row0, 1, 1)
        assert (src.height, src.width) == a.shape
        sinr, serving, outage = src.read()
        tags = src.tags()
    assert tags["band"] == "nr3500" and tags["agl"] == "30" and tags["map_id"] == small_map.map_id
    cells = json.loads(tags["cells"])
    np.testing.assert_array_equal(sinr, small_map.horizontal_slice("nr3500", 30).astype(np.float32))
    finite = np.isfinite(sinr)
    assert finite.mean() > 0.5
    np.testing.assert_array_equal(np.isfinite(serving), finite)
    np.testing.assert_array_equal(outage[finite], (sinr[finite] <= OUTAGE_DB).astype(np.float32))
    rng = np.random.default_rng(1)
    for _ in range(20):  # pixels against the point query at the same place
        j, i = int(rng.integers(0, a.shape[0])), int(rng.integers(0, a.shape[1]))
        x, y = src.xy(j, i)
        answer = point(small_map, "nr3500", Position(x=x, y=y), 30)
        if answer["sinr_db"] is None:
            assert not finite[j, i]
        else:
            assert abs(float(sinr[j, i]) - answer["sinr_db"]) < 6e-4
            assert cells[int(serving[j, i])] == answer["serving_cell"]


def test_slice_geotiff_at_an_altitude(small_map) -> None:  # noqa: ANN001
    z = small_map.z0 + 40
    with MemoryFile(slice_geotiff(small_map, "mmw28", amsl=z)) as mem, mem.open() as src:
        sinr = src.read(1)
        assert src.tags()["amsl"] == f"{z:g}"
    vol = small_map.volume("mmw28")[0]
    np.testing.assert_array_equal(sinr, vol[:, :, 40].astype(np.float32))
    with pytest.raises(InvalidInput):
        slice_geotiff(small_map, "mmw28", agl=30, amsl=z)
