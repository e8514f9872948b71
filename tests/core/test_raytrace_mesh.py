"""The city mesh for ray tracing (covpath.raytrace.mesh): roofs, walls and terrain from the DSM."""

import numpy as np

from covpath.city import Area, City, CityMeta, Site
from covpath.demo import demo_city
from covpath.raytrace.mesh import city_mesh


def _city(dsm: np.ndarray, ground: np.ndarray | None = None) -> City:
    n = dsm.shape[0]
    meta = CityMeta(name="t", shape=dsm.shape, area=Area(row0=0, row1=n, col0=0, col1=dsm.shape[1]),
                    sites=(Site(id="a", x=1.5, y=-1.5, height_agl=5.0),))
    return City(meta, dsm.astype(np.float32), np.zeros_like(dsm, np.float32) if ground is None else ground)


def _normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_a_block_is_a_closed_box_facing_out() -> None:
    dsm = np.zeros((20, 20))
    dsm[5:10, 5:12] = 10.0  # rows 5-9, cols 5-11: x from 4.5 to 11.5, y from -9.5 to -4.5
    m = city_mesh(_city(dsm))
    rv, rf = m.vertices["roof"], m.faces["roof"]
    assert len(rf) == 2 and np.all(rv[:, 2] == 10.0)
    assert np.allclose(_normals(rv, rf), [0, 0, 1])
    assert (rv[:, 0].min(), rv[:, 0].max(), rv[:, 1].min(), rv[:, 1].max()) == (4.5, 11.5, -9.5, -4.5)
    wv, wf = m.vertices["wall"], m.faces["wall"]
    assert len(wf) == 8
    assert wv[:, 2].min() == -1.0 and wv[:, 2].max() == 10.0  # 1 m into the ground: no gap at the foot
    centre = np.array([8.0, -7.0])
    mid = wv[wf].mean(axis=1)[:, :2]
    out = mid - centre
    assert np.all(np.einsum("ij,ij->i", _normals(wv, wf)[:, :2], out) > 0), "walls face outwards"
    assert np.allclose(_normals(m.vertices["terrain"], m.faces["terrain"])[:, 2], 1.0)
    # the terrain covers the DSM's whole extent
    tv = m.vertices["terrain"]
    assert (tv[:, 0].min(), tv[:, 0].max(), tv[:, 1].min(), tv[:, 1].max()) == (-0.5, 19.5, -19.5, 0.5)


def test_a_height_step_is_one_wall_between_the_roofs() -> None:
    dsm = np.zeros((10, 10))
    dsm[2:8, 2:5] = 10.0
    dsm[2:8, 5:8] = 20.0  # the higher half to the east
    m = city_mesh(_city(dsm))
    assert len(m.faces["roof"]) == 4
    wv, wf = m.vertices["wall"], m.faces["wall"]
    tri = wv[wf]
    step = np.all(np.isclose(tri[:, :, 0], 4.5), axis=1)
    assert step.sum() == 2, "one quad on the line between the roofs"
    assert tri[step][:, :, 2].min() == 10.0 and tri[step][:, :, 2].max() == 20.0
    assert np.allclose(_normals(wv, wf)[step], [-1, 0, 0]), "it faces the lower (west) roof"


def test_roofs_follow_the_surface_of_a_generated_city() -> None:
    city = demo_city(240, n_sites=3, seed=5)
    m = city_mesh(city, step_m=1.0)
    built = city.dsm - city.ground > 2.0
    assert np.array_equal(np.isfinite(m.roof_height), built)
    # pixels of one region round to the same metre: the flat roof is within 1 m of each of them
    assert np.abs(m.roof_height[built] - city.dsm[built]).max() <= 1.0
    # rectangles, not pixels: far fewer roof triangles than built pixels
    assert len(m.faces["roof"]) < 0.2 * built.sum()
    for part in ("terrain", "roof", "wall"):
        f = m.faces[part]
        assert f.min() >= 0 and f.max() < len(m.vertices[part])
