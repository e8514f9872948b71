"""Tests of covpath.tiles: web map tiles line up with the map, show its values and refuse costly reads."""

from __future__ import annotations

import io
import math

import matplotlib
import numpy as np
import pytest
from PIL import Image

from covpath.bands import DEFAULT_BANDS
from covpath.crs import transformer
from covpath.errors import InvalidInput, NotFound
from covpath.metrics import OUTAGE_DB
from covpath.tiles import (
    MAX_TILE_CHUNKS,
    SINR_RANGE_DB,
    SIZE,
    check_tile,
    data_tile,
    empty_tile,
    hillshade,
    render_tile,
    tile_bounds,
    zoom_range,
)
from covpath.volume import MapSpec


def rgba(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))


def tile_of(lon: float, lat: float, z: int) -> tuple[int, int]:
    """The XYZ tile containing a WGS 84 position (the OpenStreetMap formula, independent of the module)."""
    n = 2**z
    x = int((lon + 180.0) / 360.0 * n)
    y = int((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * n)
    return x, y


def pixel_positions(z: int, x: int, y: int, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    """Map-CRS x, y of every pixel centre of a tile, through lon/lat (another path than the module's)."""
    n = 2**z
    k = np.arange(SIZE) + 0.5
    lon = (x + k / SIZE) / n * 360.0 - 180.0
    lat = np.degrees(np.arctan(np.sinh(np.pi * (1 - 2 * (y + k / SIZE) / n))))
    lon2, lat2 = np.meshgrid(lon, lat)
    px, py = transformer(4326, epsg).transform(lon2, lat2)
    return np.asarray(px), np.asarray(py)


def centre_tile(cmap, z: int) -> tuple[int, int]:  # noqa: ANN001
    a = cmap.area
    cx, cy = cmap.city.grid_to_xy((a.col0 + a.col1) / 2, (a.row0 + a.row1) / 2)
    lon, lat = transformer(cmap.city.meta.crs_epsg, 4326).transform(float(cx), float(cy))
    return tile_of(lon, lat, z)


def slice_at(cmap, sl: np.ndarray, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """Values of a whole-area slice at map positions, NaN outside the area; and the inside mask."""
    _, _, c, _, _, f = cmap.city.meta.transform
    a = cmap.area
    ci = np.floor(px - c).astype(np.int64) - a.col0
    ri = np.floor(f - py).astype(np.int64) - a.row0
    inside = (ri >= 0) & (ri < a.shape[0]) & (ci >= 0) & (ci < a.shape[1])
    out = np.full(px.shape, np.nan, np.float32)
    out[inside] = sl[ri[inside], ci[inside]]
    return out, inside


def test_tile_numbers_are_checked() -> None:
    check_tile(0, 0, 0)
    for args, field in (((25, 0, 0), "z"), ((3, 8, 0), "x"), ((3, 0, -1), "y")):
        with pytest.raises(InvalidInput) as e:
            check_tile(*args)
        assert e.value.field == field
    x0, y0, x1, y1 = tile_bounds(1, 1, 0)
    assert x0 == 0.0 and y0 == 0.0 and x1 == pytest.approx(20037508.342789244) and y1 == x1


@pytest.mark.parametrize("z", [17, 19])
def test_sinr_tile_shows_the_slice_at_the_right_place(small_map, z: int) -> None:  # noqa: ANN001
    """Every pixel of a tile over the map is the stored SINR of the voxel column under its centre,
    coloured by viridis over the documented range; transparent inside buildings and outside the map."""
    epsg = small_map.city.meta.crs_epsg
    x, y = centre_tile(small_map, z)
    img = rgba(data_tile(small_map, "nr3500", 20.0, "sinr", z, x, y))
    assert img.shape == (SIZE, SIZE, 4)
    px, py = pixel_positions(z, x, y, epsg)
    want, inside = slice_at(small_map, small_map.horizontal_slice("nr3500", 20.0).astype(np.float32), px, py)
    finite = np.isfinite(want)
    assert finite.sum() > 1000 and (inside & ~finite).sum() > 100  # the tile shows air and buildings
    # pixels whose centre is within 1 cm of a pixel edge may fall either way between the two projections
    _, _, c, _, _, f = small_map.city.meta.transform
    sharp = (np.abs((px - c) - np.rint(px - c)) > 0.01) & (np.abs((f - py) - np.rint(f - py)) > 0.01)
    np.testing.assert_array_equal(img[..., 3][sharp], np.where(finite, 255, 0)[sharp])
    lo, hi = SINR_RANGE_DB
    t = np.clip((want[finite & sharp] - lo) / (hi - lo), 0, 1)
    ref = np.asarray(matplotlib.colormaps["viridis"](t))[:, :3] * 255
    assert np.abs(img[..., :3][finite & sharp].astype(float) - ref).max() <= 3.0


def test_outage_and_serving_layers(small_map) -> None:  # noqa: ANN001
    epsg = small_map.city.meta.crs_epsg
    x, y = centre_tile(small_map, 18)
    px, py = pixel_positions(18, x, y, epsg)
    for band in ("mmw28", "lte1800"):
        sl = small_map.horizontal_slice(band, 5.0).astype(np.float32)
        want, _ = slice_at(small_map, sl, px, py)
        img = rgba(data_tile(small_map, band, 5.0, "outage", 18, x, y))
        red = img[..., 3] == 255
        assert np.all(img[red][:, :3] == (220, 20, 20))
        agree = red == (np.nan_to_num(want, nan=np.inf) <= OUTAGE_DB)
        assert agree.mean() > 0.995, band  # all but pixels on column edges
    serv = rgba(data_tile(small_map, "lte1800", 30.0, "serving", 18, x, y))
    colours = {tuple(v) for v in serv[serv[..., 3] == 255][:, :3]}
    assert 1 < len(colours) <= len(small_map.cells)


def test_tiles_off_the_map_are_transparent_and_bad_input_is_named(small_map) -> None:  # noqa: ANN001
    assert data_tile(small_map, "nr3500", 30.0, "sinr", 18, 0, 0) == empty_tile()
    assert render_tile(small_map, "hillshade", 18, 0, 0) == empty_tile()
    x, y = centre_tile(small_map, 18)
    with pytest.raises(NotFound) as e:
        data_tile(small_map, "nope", 30.0, "sinr", 18, x, y)
    assert e.value.field == "band"
    with pytest.raises(InvalidInput) as e:
        render_tile(small_map, "sinr", 18, x, y)
    assert e.value.field == "band"
    with pytest.raises(InvalidInput) as e:
        render_tile(small_map, "terrain", 18, x, y, "nr3500")
    assert e.value.field == "layer"


def test_a_tile_reading_too_many_chunks_is_refused(small_store, small_city) -> None:  # noqa: ANN001
    spec = MapSpec(city_id=small_city.city_id, bands=(DEFAULT_BANDS["lte1800"],), area=small_city.meta.area,
                   tile=16)
    small_store.build_map(small_city, spec)
    cmap = small_store.open_map(spec.map_id)
    lo, hi = zoom_range(cmap)
    assert hi == 24 and lo > 14
    for z in (lo, lo + 3):  # from the advertised minimum zoom on, the tile over the centre is served
        x, y = centre_tile(cmap, z)
        assert rgba(data_tile(cmap, "lte1800", 30.0, "sinr", z, x, y))[..., 3].any()
    x, y = centre_tile(cmap, lo - 2)
    with pytest.raises(InvalidInput) as e:
        data_tile(cmap, "lte1800", 30.0, "sinr", lo - 2, x, y)
    assert e.value.field == "z" and f"at most {MAX_TILE_CHUNKS}" in str(e.value)


def test_hillshade_formula_and_tile(small_map) -> None:  # noqa: ANN001
    """A 45-degree slope facing the sun (north-west) is lit fully, one facing away not at all, and flat
    ground at cos(45 deg); the tile shades the city's DSM and is opaque over it."""
    yy, xx = np.mgrid[0:5, 0:5].astype(float)  # rows run south, columns east
    facing_nw = (xx + yy) / math.sqrt(2)  # rises to the south-east: faces north-west
    assert hillshade(facing_nw, 1.0)[2, 2] == pytest.approx(1.0)
    assert hillshade(-facing_nw, 1.0)[2, 2] == pytest.approx(0.0, abs=1e-12)
    assert hillshade(np.zeros((5, 5)), 1.0)[2, 2] == pytest.approx(math.cos(math.radians(45)))
    x, y = centre_tile(small_map, 18)
    img = rgba(render_tile(small_map, "hillshade", 18, x, y))
    assert (img[..., 3] == 255).all()  # the 300 m city covers the whole 150 m tile
    flat = np.rint(70 + 185 * math.cos(math.radians(45)))
    grey = img[..., 0]
    near_flat = np.abs(grey.astype(float) - flat) <= 6  # streets and roofs on gently sloping terrain
    assert near_flat.mean() > 0.5 and grey.min() < flat - 50 and grey.max() > flat + 20  # and walls
