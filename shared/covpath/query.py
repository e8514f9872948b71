"""Point queries of a built map: what the SINR volume and the flight constraints say at one place.

:func:`point` answers ``GET /v1/maps/{id}/point``: at map ``x, y`` (or WGS84 ``lon, lat``) and ``agl``
metres above the ground there, the voxel's SINR (dB, float16 as stored), its serving cell, whether it is
in outage (SINR <= :data:`~covpath.metrics.OUTAGE_DB`), inside an obstacle (no SINR: the voxel is below
the surface) and feasible for flight (between the column's floor and ceiling, docs/design.md 2.7).

:func:`section` answers ``GET /v1/maps/{id}/profile``: the vertical section along a straight line at
full resolution, one sample per ~1 m (the path profile of docs/design.md 2.8.1): per sample its map
position (and lon/lat), ground, surface, guard floor and ceiling (m, the map's datum), and per sample and
1 m level the SINR (dB, ``null`` inside the surface) and the serving cell (index into ``cells``, -1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from covpath.coverage import CoverageMap
from covpath.metrics import OUTAGE_DB
from covpath.request import Position


def point(cmap: CoverageMap, band: str, position: Position, agl: float) -> dict[str, Any]:
    """The JSON answer at ``position``, ``agl`` m above ground (see the module docstring).

    Raises :class:`~covpath.errors.OutsideArea` (field ``position``) outside the map's area and
    :class:`~covpath.errors.NotFound` for a band the map lacks.
    """
    col, row = cmap.locate(position, "position")
    x, y = (float(v) for v in cmap.city.grid_to_xy(col, row))
    ground = float(cmap.city.ground[int(round(row)), int(round(col))])
    z = ground + float(agl)
    sinr, serving = cmap.point(band, col, row, z)
    _g, surface, floor, ceiling = cmap.column_limits(np.array([col]), np.array([row]))
    cells = cmap.cells
    inside = not np.isfinite(sinr)
    return {
        "map_id": cmap.map_id, "band": band, "x": x, "y": y, "agl": float(agl), "z_amsl": z,
        "ground": ground, "surface": float(surface[0]),
        "sinr_db": None if inside else round(sinr, 3),
        "serving_cell": cells[serving] if 0 <= serving < len(cells) else None,
        "outage": None if inside else bool(sinr <= OUTAGE_DB),
        "inside_obstacle": bool(inside),
        "feasible": bool(float(floor[0]) <= z <= float(ceiling[0])),
    }


MAX_SECTION_M = 20_000.0
"""Longest line :func:`section` answers (a 20 km line is 20,000 samples x the levels)."""


def section(cmap: CoverageMap, band: str, start: Position, goal: Position) -> dict[str, Any]:
    """The JSON vertical section of ``band`` from ``start`` to ``goal`` (see the module docstring).

    Raises :class:`~covpath.errors.OutsideArea` (``from``/``to``) outside the area,
    :class:`~covpath.errors.InputTooLarge` (``to``) for a line over :data:`MAX_SECTION_M`."""
    from covpath.crs import to_lonlat
    from covpath.errors import InputTooLarge

    a = cmap.locate(start, "from")
    b = cmap.locate(goal, "to")
    if float(np.hypot(b[0] - a[0], b[1] - a[1])) > MAX_SECTION_M:
        raise InputTooLarge(f"the line is longer than {MAX_SECTION_M:g} m", "to")
    prof = cmap.profile(band, a, b)
    x, y = cmap.city.grid_to_xy(prof.cols, prof.rows)
    ll = to_lonlat(cmap.city.meta.crs_epsg, x, y)
    sinr = np.round(prof.sinr.astype(np.float64), 2)

    def r2(v: np.ndarray) -> list[float]:
        return [round(float(t), 2) for t in v]

    return {
        "map_id": cmap.map_id, "band": band, "samples": len(prof.cols), "step_m": round(prof.step, 4),
        "z0": float(prof.z[0]), "dz": 1.0, "levels": len(prof.z), "cells": list(cmap.cells),
        "x": r2(x), "y": r2(y),
        "lon": None if ll is None else [round(float(t), 7) for t in ll[0]],
        "lat": None if ll is None else [round(float(t), 7) for t in ll[1]],
        "ground": r2(prof.ground), "surface": r2(prof.surface), "floor": r2(prof.floor),
        "ceiling": r2(prof.ceiling),
        "sinr_db": [[None if not np.isfinite(v) else float(v) for v in row] for row in sinr],
        "serving": prof.serving.astype(int).tolist(),
    }
