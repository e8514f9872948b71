"""A triangle mesh of a city from its surface model, for ray tracing (docs/raytrace.md).

Coordinates are the city's pixel grid: ``X = col`` (east), ``Y = -row`` (north), ``Z`` altitude (m,
the city's vertical datum); pixel ``(r, c)`` covers ``X in [c - 0.5, c + 0.5]``, ``Y in [-r - 0.5,
-r + 0.5]``, as in the horizon kernels (a site at grid ``(col, row)`` stands at ``(col, -row)``).

The mesh has three parts, each one material:

* **roofs**: a pixel is built where ``dsm - ground > min_height_m`` (2 m). Built pixels are grouped into
  regions: 4-connected pixels whose surface rounds to the same multiple of ``step_m`` (1 m). Each region
  gets one flat roof at the mean surface of its pixels, meshed as the fewest axis-aligned rectangles a
  row-run merge finds (two triangles each);
* **walls**: vertical quads along every pixel edge where the mesh height changes: between two regions,
  from the lower roof to the higher; between a region and open ground, from ``base_m`` (1 m) below the
  city's lowest ground up to its roof, so that no gap can open between a wall's foot and the coarse
  terrain (the part below the terrain is hidden). Edges with the
  same bottom and top along one grid line are merged into one quad;
* **terrain**: the ground raster sampled every ``terrain_cell_m`` (10 m) on the pixel grid, two
  triangles per cell.

Approximations (stated in docs/raytrace.md): surfaces up to ``min_height_m`` above the ground (cars, low
walls, hedges) are left out; roofs are flat per region (a sloped roof becomes ``step_m`` terraces); the
terrain is linear between samples ``terrain_cell_m`` apart. Normals face outwards (up for roofs and
terrain, away from the higher side for walls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from covpath.city import City


@dataclass(frozen=True)
class CityMesh:
    """Triangles of each part: ``vertices[part]`` ``(n, 3)`` float64 in grid coordinates (see the module
    docstring), ``faces[part]`` ``(m, 3)`` int32 indices into them; ``roof_height`` ``(rows, cols)`` the
    mesh's roof altitude per pixel (NaN on open ground)."""

    vertices: dict[str, np.ndarray]
    faces: dict[str, np.ndarray]
    roof_height: np.ndarray

    @property
    def n_triangles(self) -> int:
        """Triangles over all parts."""
        return sum(len(f) for f in self.faces.values())


def _runs(values: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of the runs of equal consecutive values of a 1D array."""
    if len(values) == 0:
        return []
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [len(values)]))
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def _regions(city: City, min_height_m: float, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Region label per pixel (0: open ground) and each region's roof altitude (indexed by label; entry 0
    unused)."""
    dsm = city.dsm.astype(np.float64)
    built = dsm - city.ground > min_height_m
    level = np.where(built, np.rint(dsm / step_m), np.nan)
    labels = np.zeros(dsm.shape, np.int64)
    n = 0
    for value in np.unique(level[built]):
        lab, k = ndimage.label(level == value)
        labels[lab > 0] = lab[lab > 0] + n
        n += k
    idx = np.arange(1, n + 1)
    roof = np.zeros(n + 1)
    if n:
        roof[1:] = ndimage.mean(dsm, labels, idx)
    return labels, roof


def _triangulate(quads: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of quads ``(4, 3)`` given counter-clockwise as seen from their front."""
    if not quads:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    q = np.stack(quads)
    verts = q.reshape(-1, 3)
    base = 4 * np.arange(len(q), dtype=np.int32)[:, None]
    faces = np.concatenate((base + [0, 1, 2], base + [0, 2, 3]))
    return verts, faces.astype(np.int32)


def _roofs(labels: np.ndarray, roof: np.ndarray) -> list[np.ndarray]:
    """Rectangles of equal label: runs along each row, merged with identical runs of the rows below."""
    quads: list[np.ndarray] = []
    open_: dict[tuple[int, int, int], int] = {}  # (label, c0, c1) -> first row
    rows = labels.shape[0]

    def close(key: tuple[int, int, int], r0: int, r1: int) -> None:
        lab, c0, c1 = key
        z = roof[lab]
        x0, x1, y0, y1 = c0 - 0.5, c1 - 0.5, -r1 + 0.5, -r0 + 0.5
        quads.append(np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]))

    for r in range(rows + 1):
        now: set[tuple[int, int, int]] = set()
        if r < rows:
            row = labels[r]
            for c0, c1 in _runs(row):
                if row[c0]:
                    now.add((int(row[c0]), c0, c1))
        for key in [k for k in open_ if k not in now]:
            close(key, open_.pop(key), r)
        for key in now:
            open_.setdefault(key, r)
    return quads


def _wall_line(quads: list[np.ndarray], lo: np.ndarray, hi: np.ndarray, flip: np.ndarray,
               at: float, vertical: bool) -> None:
    """Walls along one grid line: ``lo``/``hi`` (NaN: none) per pixel edge along it; ``flip`` where the
    wall faces the other way than the default winding's (west, or south). ``vertical``: the line runs along
    rows at ``X = at``."""
    key = np.stack((np.nan_to_num(lo, nan=-1e9), np.nan_to_num(hi, nan=-1e9), flip), axis=1)
    change = np.flatnonzero((key[1:] != key[:-1]).any(axis=1)) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [len(lo)]))
    for s0, s1 in zip(starts.tolist(), stops.tolist(), strict=True):
        if np.isnan(hi[s0]):
            continue
        z0, z1, f = lo[s0], hi[s0], bool(flip[s0])
        if vertical:  # along rows s0..s1 at X = at: Y from -s0 + 0.5 down to -s1 + 0.5
            ya, yb = -s0 + 0.5, -s1 + 0.5
            pts = np.array([[at, ya, z0], [at, yb, z0], [at, yb, z1], [at, ya, z1]])
            # this winding faces west (-X); ``flip`` turns it east
            if f:
                pts = pts[::-1]
        else:  # along columns s0..s1 at Y = at
            xa, xb = s0 - 0.5, s1 - 0.5
            pts = np.array([[xa, at, z0], [xb, at, z0], [xb, at, z1], [xa, at, z1]])
            # this winding faces south (-Y); ``flip`` turns it north
            if f:
                pts = pts[::-1]
        quads.append(pts)


def _walls(labels: np.ndarray, roof: np.ndarray, base: float) -> list[np.ndarray]:
    """Walls between neighbouring pixels of different mesh heights (see the module docstring)."""
    top = np.where(labels > 0, roof[labels], -np.inf)
    bottom = np.where(labels > 0, base, np.inf)
    quads: list[np.ndarray] = []

    def edges(a_top: np.ndarray, b_top: np.ndarray, a_bot: np.ndarray, b_bot: np.ndarray, a_lab: np.ndarray,
              b_lab: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        differ = (a_lab != b_lab) & (np.maximum(a_top, b_top) > -np.inf)
        differ &= a_top != b_top
        hi = np.maximum(a_top, b_top)
        low_side = np.minimum(a_top, b_top)
        # open ground on the low side: the wall goes down to the built side's base
        lo = np.where(np.isinf(low_side), np.where(a_top > b_top, a_bot, b_bot), low_side)
        return np.where(differ, lo, np.nan), np.where(differ, hi, np.nan), b_top > a_top

    rows, cols = labels.shape
    pad_t = np.full((rows, 1), -np.inf)
    pad_b = np.full((rows, 1), np.inf)
    pad_l = np.zeros((rows, 1), np.int64)
    t = np.hstack((pad_t, top, pad_t))
    b = np.hstack((pad_b, bottom, pad_b))
    lab = np.hstack((pad_l, labels, pad_l))
    for c in range(cols + 1):  # the line between grid columns c - 1 and c, at X = c - 0.5
        lo, hi, flip = edges(t[:, c], t[:, c + 1], b[:, c], b[:, c + 1], lab[:, c], lab[:, c + 1])
        if np.isfinite(hi).any():
            # the wall faces away from the higher side: east when the west side is higher
            _wall_line(quads, lo, hi, ~flip, c - 0.5, vertical=True)
    pad_t = np.full((1, cols), -np.inf)
    pad_b = np.full((1, cols), np.inf)
    pad_l = np.zeros((1, cols), np.int64)
    t = np.vstack((pad_t, top, pad_t))
    b = np.vstack((pad_b, bottom, pad_b))
    lab = np.vstack((pad_l, labels, pad_l))
    for r in range(rows + 1):  # the line between grid rows r - 1 and r, at Y = -r + 0.5
        lo, hi, flip = edges(t[r], t[r + 1], b[r], b[r + 1], lab[r], lab[r + 1])
        if np.isfinite(hi).any():
            # north when the south side (larger row) is higher
            _wall_line(quads, lo, hi, flip, -r + 0.5, vertical=False)
    return quads


def _terrain(city: City, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = city.ground.shape
    rr = np.unique(np.concatenate((np.arange(0, rows, cell_m), [rows - 1]))).astype(np.int64)
    cc = np.unique(np.concatenate((np.arange(0, cols, cell_m), [cols - 1]))).astype(np.int64)
    # nodes at the pixel centres of the sampled rows/columns, the outer ones moved to the DSM's edge
    x = cc.astype(np.float64)
    y = -rr.astype(np.float64)
    x[0], x[-1] = -0.5, cols - 0.5
    y[0], y[-1] = 0.5, -(rows - 0.5)
    z = city.ground[np.ix_(rr, cc)].astype(np.float64)
    gx, gy = np.meshgrid(x, y)
    verts = np.stack((gx, gy, z), axis=-1).reshape(-1, 3)
    ny, nx = len(rr), len(cc)
    i = np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]
    i = i.ravel()
    # counter-clockwise seen from above (+Z): (i, i + nx, i + nx + 1) runs south, then east, then north
    faces = np.concatenate((np.stack((i, i + nx, i + nx + 1), 1), np.stack((i, i + nx + 1, i + 1), 1)))
    return verts, faces.astype(np.int32)


def city_mesh(city: City, *, min_height_m: float = 2.0, step_m: float = 1.0, base_m: float = 1.0,
              terrain_cell_m: int = 10) -> CityMesh:
    """The mesh of ``city``'s whole DSM (see the module docstring).

    Examples
    --------
    One 10 m block on flat ground: a roof (2 triangles), four walls (8) and the terrain.

    >>> from covpath.city import City, CityMeta, Area, Site
    >>> dsm = np.zeros((20, 20), np.float32); dsm[5:10, 5:12] = 10.0
    >>> meta = CityMeta(name="block", shape=(20, 20), area=Area(row0=0, row1=20, col0=0, col1=20),
    ...                 sites=(Site(id="a", x=2.5, y=-2.5, height_agl=5.0),))
    >>> m = city_mesh(City(meta, dsm, np.zeros_like(dsm)))
    >>> len(m.faces["roof"]), len(m.faces["wall"]), float(m.vertices["roof"][:, 2].max())
    (2, 8, 10.0)
    """
    labels, roof = _regions(city, min_height_m, step_m)
    rv, rf = _triangulate(_roofs(labels, roof))
    wv, wf = _triangulate(_walls(labels, roof, float(city.ground.min()) - base_m))
    tv, tf = _terrain(city, terrain_cell_m)
    return CityMesh(
        vertices={"terrain": tv, "roof": rv, "wall": wv},
        faces={"terrain": tf, "roof": rf, "wall": wf},
        roof_height=np.where(labels > 0, roof[labels], np.nan),
    )
