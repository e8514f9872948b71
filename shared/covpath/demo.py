"""The built-in ``demo`` city (docs/design.md 2.1): deterministic, synthetic, mid-size European city.

1.5 km x 1.5 km at 1 m (by default): an irregular street grid (blocks 40-120 m, streets 10-20 m),
perimeter blocks with courtyards whose buildings are 6-30 m tall (a few metres' variation per facade
segment), squares and parks, a few towers of 40-80 m, gentle terrain (a few metres of relief), and
19 sites placed as a real operator's are: a Poisson-disc layout with >= 150 m between sites, each site
moved to the tallest roof within 30 m, antennas >= 4 m above the roof and >= 20 m above the ground.
Everything derives from ``seed``: the same arguments give the same bytes on every run.
"""

from __future__ import annotations

import numpy as np

from covpath.city import City, CityMeta, Sector, Site, default_area
from covpath.errors import InvalidInput

DEMO_EPSG = 31370
"""Belgian Lambert 72 (the paper's city is Ghent); the demo sits near Ghent's coordinates."""
DEMO_ORIGIN = (104_000.0, 196_500.0)
"""Map coordinates (x, y) of the demo DSM's north-west corner."""


def _terrain(n: int, rng: np.random.Generator) -> np.ndarray:
    y, x = np.mgrid[0:n, 0:n].astype(np.float64) / n
    t = np.full((n, n), 8.0)
    for _ in range(3):
        fx, fy = rng.uniform(0.5, 1.6, 2)
        px, py = rng.uniform(0, 2 * np.pi, 2)
        t += rng.uniform(0.6, 1.4) * np.sin(2 * np.pi * fx * x + px) * np.cos(2 * np.pi * fy * y + py)
    return t.astype(np.float32)


def _cuts(n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Blocks along one axis as (start, end) pixel spans separated by streets."""
    spans = []
    p = int(rng.integers(0, 30))
    while p < n:
        street = int(rng.integers(10, 21))
        block = int(rng.integers(40, 121))
        a, b = p + street, min(p + street + block, n)
        if b - a >= 20:
            spans.append((a, b))
        p = b
    return spans


def _perimeter_block(h: np.ndarray, r0: int, r1: int, c0: int, c1: int, rng: np.random.Generator) -> None:
    """Buildings 10-16 m deep along the block's edges, facade segments of their own heights."""
    depth = int(rng.integers(10, 17))
    base = float(np.clip(rng.normal(15.0, 5.0), 6.0, 30.0))

    def seg_heights(length: int) -> np.ndarray:
        out = np.empty(length, np.float32)
        p = 0
        while p < length:
            w = int(rng.integers(8, 31))
            out[p : p + w] = np.clip(base + rng.normal(0.0, 3.0), 6.0, 30.0)
            p += w
        return out

    hh, ww = r1 - r0, c1 - c0
    d = min(depth, hh // 2, ww // 2)
    top = seg_heights(ww)
    bot = seg_heights(ww)
    left = seg_heights(hh)
    right = seg_heights(hh)
    h[r0 : r0 + d, c0:c1] = np.maximum(h[r0 : r0 + d, c0:c1], top[None])
    h[r1 - d : r1, c0:c1] = np.maximum(h[r1 - d : r1, c0:c1], bot[None])
    h[r0:r1, c0 : c0 + d] = np.maximum(h[r0:r1, c0 : c0 + d], left[:, None])
    h[r0:r1, c1 - d : c1] = np.maximum(h[r0:r1, c1 - d : c1], right[:, None])


def _poisson_disc(n: int, count: int, min_dist: float, rng: np.random.Generator) -> np.ndarray:
    pts: list[np.ndarray] = []
    for _ in range(100_000):
        if len(pts) == count:
            break
        p = rng.uniform(40.0, n - 40.0, 2)
        if all(np.hypot(*(p - q)) >= min_dist for q in pts):
            pts.append(p)
    else:
        raise InvalidInput(f"cannot place {count} sites >= {min_dist:.0f} m apart on {n} m", "n_sites")
    return np.array(pts)


def demo_city(size: int = 1500, n_sites: int = 19, seed: int = 7, margin: int | None = None) -> City:
    """Build the demo city (``size`` x ``size`` m). Smaller sizes give small cities for tests.

    ``margin``: evaluation-area margin (default 250 m for the full city, ``size // 6`` below 1 km).
    """
    rng = np.random.default_rng(seed)
    ground = _terrain(size, rng)
    h = np.zeros((size, size), np.float32)
    rows, cols = _cuts(size, rng), _cuts(size, rng)
    for r0, r1 in rows:
        for c0, c1 in cols:
            u = rng.uniform()
            if u < 0.08:
                continue  # square or park
            if u < 0.18:  # solid block of one height (e.g. a hall or a school)
                h[r0:r1, c0:c1] = np.clip(rng.normal(12.0, 4.0), 6.0, 25.0)
                continue
            _perimeter_block(h, r0, r1, c0, c1, rng)
    # a few towers of 40-80 m inside blocks
    n_towers = max(1, round(6 * (size / 1500) ** 2))
    blocks = [(r, c) for r in rows for c in cols]
    for idx in rng.choice(len(blocks), size=min(n_towers, len(blocks)), replace=False):
        (r0, r1), (c0, c1) = blocks[idx]
        w = int(min(rng.integers(18, 32), r1 - r0, c1 - c0))
        rr = r0 + int(rng.integers(0, r1 - r0 - w + 1))
        cc = c0 + int(rng.integers(0, c1 - c0 - w + 1))
        h[rr : rr + w, cc : cc + w] = rng.uniform(40.0, 80.0)
    dsm = (ground + h).astype(np.float32)

    # sites: Poisson disc, moved to the tallest roof within 30 m, antenna >= 4 m over it, >= 20 m AGL
    pts = _poisson_disc(size, n_sites, min(150.0, size / 3.0), rng)
    x0, y0 = DEMO_ORIGIN
    sites = []
    yy, xx = np.mgrid[-30:31, -30:31]
    disc = (yy**2 + xx**2) <= 900
    for k, (pc, pr) in enumerate(pts):
        r, c = int(pr), int(pc)
        win_r = np.clip(r + yy[disc], 0, size - 1)
        win_c = np.clip(c + xx[disc], 0, size - 1)
        m = int(np.argmax(h[win_r, win_c]))
        r, c = int(win_r[m]), int(win_c[m])
        roof = float(h[r, c])
        agl = max(roof + float(rng.uniform(4.0, 8.0)), 20.0)
        az0 = float(rng.uniform(0.0, 120.0))
        sectors = tuple(Sector(azimuth_deg=round((az0 + 120.0 * i) % 360.0, 1)) for i in range(3))
        sites.append(
            Site(
                id=f"S{k + 1:02d}", x=x0 + c + 0.5, y=y0 - r - 0.5, height_agl=round(agl, 2), sectors=sectors
            )
        )
    area = default_area((size, size), margin if margin is not None else (250 if size >= 1000 else size // 6))
    meta = CityMeta(
        name="demo" if size == 1500 else f"demo-{size}",
        crs_epsg=DEMO_EPSG,
        transform=(1.0, 0.0, x0, 0.0, -1.0, y0),
        shape=(size, size),
        sites=tuple(sites),
        area=area,
        ground_source="dtm",
    )
    return City(meta, dsm, ground)
