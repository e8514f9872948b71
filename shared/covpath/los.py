"""Line of sight from the surface model (docs/design.md 2.2).

For a site antenna at ``(xs, ys, zs)`` and a voxel at horizontal distance ``D``, the link is LoS when the
straight segment between them clears the surface everywhere. LoS is monotone in the voxel's height, so
per site it is one 2D map, the *horizon height*

    H_s(x, y) = zs + D * max_{0 < d < D} (dsm(p(d)) - zs) / d,       LoS  <=>  z >= H_s(x, y),

where ``p(d)`` is the point at horizontal distance ``d`` from the site on the way to ``(x, y)``.
Horizon maps do not depend on the band: they are computed once per city and area.

:func:`horizon_heights` evaluates it with a binary tree of rays per site (the ray count doubles each
time the distance doubles, so every tree ray stays within ~0.3 m sideways of the exact rays it stands
for): a target reads the running maximum slope of its nearest tree ray up to its last sample outside
the target's own cell, then finishes exactly. About 4-5 DSM samples per target, whatever the distance.
Where no sample lies between the site and the target (the site's own cell and its 8 neighbours) the
horizon is ``-1e30``: LoS at any height. It approximates :func:`horizon_heights_raymarch` (exact 1 m
ray marching over the nearest-cell DSM, the target's own cell excluded); measured agreement of the
(site, above-surface voxel) LoS states: 99.94-99.98 % on small random cities and 99.976 % on three
sites of the full demo (bar 99.5 %). The tests and ``bench/build_map.py`` measure it.
"""

from __future__ import annotations

import numpy as np

from covpath import _kernels
from covpath.city import Area, City


def horizon_heights(city: City, area: Area | None = None) -> np.ndarray:
    """Horizon heights (m, float32) of every site over ``area``: shape ``(n_sites, rows, cols)``.

    Examples
    --------
    A single 10 m wall two metres east of a 5 m antenna shadows the cells behind it:

    >>> from covpath.city import City, CityMeta, Site, Area
    >>> dsm = np.zeros((1, 8), np.float32); dsm[0, 3] = 10.0
    >>> meta = CityMeta(name="wall", shape=(1, 8), area=Area(row0=0, row1=1, col0=0, col1=8),
    ...                 sites=(Site(id="a", x=1.5, y=-0.5, height_agl=5.0),))
    >>> h = horizon_heights(City(meta, dsm, np.zeros_like(dsm)))
    >>> [round(float(v), 2) for v in h[0, 0, 4:]]
    [12.5, 15.0, 17.5, 20.0]
    """
    area = area or city.meta.area
    return _kernels.horizon_maps(city.dsm, city.site_grid(), area.row0, area.row1, area.col0, area.col1)


def horizon_heights_raymarch(city: City, area: Area | None = None, step: float = 1.0) -> np.ndarray:
    """Reference horizon heights by marching each ray in ``step`` m steps (slow: O(D) per cell)."""
    area = area or city.meta.area
    return _kernels.horizon_raymarch(
        city.dsm, city.site_grid(), area.row0, area.row1, area.col0, area.col1, float(step)
    )


def los_agreement(h_a: np.ndarray, h_b: np.ndarray, dsm: np.ndarray, z: np.ndarray) -> float:
    """Share of above-surface voxels whose LoS state (``z >= H``) agrees between two horizon maps.

    ``h_a``, ``h_b``: ``(n_sites, rows, cols)``; ``dsm``: ``(rows, cols)`` surface of the same cells;
    ``z``: voxel altitudes. Counts every (site, voxel) pair with ``z >= dsm``.
    """
    zz = np.asarray(z, dtype=np.float32)[:, None, None]
    above = zz >= dsm[None]
    agree = 0
    total = 0
    for s in range(h_a.shape[0]):
        la = zz >= h_a[s][None]
        lb = zz >= h_b[s][None]
        agree += int(np.count_nonzero((la == lb) & above))
        total += int(np.count_nonzero(above))
    return agree / max(total, 1)
