"""Point queries of a built map: what the SINR volume and the flight constraints say at one place.

:func:`point` answers ``GET /v1/maps/{id}/point``: at map ``x, y`` (or WGS84 ``lon, lat``) and ``agl``
metres above the ground there, the voxel's SINR (dB, float16 as stored), its serving cell, whether it is
in outage (SINR <= :data:`~covpath.metrics.OUTAGE_DB`), inside an obstacle (no SINR: the voxel is below
the surface) and feasible for flight (between the column's floor and ceiling, docs/design.md 2.7).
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
