"""Base-station antenna models (docs/design.md 2.4).

``omni`` (default): one cell per site, 0 dBi, the setting whose numbers match the paper's regime.
``sector3``: one cell per sector of each site, with the TR 36.814 / TR 38.901 pattern (dB)

    A_H = -min(12 (phi / phi3dB)^2, A_m)
    A_V = -min(12 ((theta - theta_tilt) / theta3dB)^2, SLA_V)
    A   = G_max - min(-(A_H + A_V), A_m)

where phi is the horizontal angle from the sector azimuth, theta the angle below the horizontal from
the antenna to the voxel (negative above it) and theta_tilt the sector's electrical downtilt (TR 36.814
Table A.2.1.1-2, TR 38.901 Table 7.3-1). Defaults: phi3dB = 70 deg, A_m = 25 dB, theta3dB = 10 deg,
SLA_V = 20 dB, downtilt 10 deg (per sector), G_max from the band (17 dBi sub-6 GHz, 24 dBi at 28 GHz).
The UAV antenna is omni, 0 dBi.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from covpath.frozen import Frozen


class AntennaModel(Frozen):
    """Which antennas the sites carry, and the pattern's parameters (see the module docstring)."""

    kind: Literal["omni", "sector3"] = "omni"
    phi3db_deg: Annotated[float, Field(gt=0.0, le=360.0)] = 70.0
    a_m_db: Annotated[float, Field(ge=0.0, le=100.0)] = 25.0
    theta3db_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 10.0
    sla_v_db: Annotated[float, Field(ge=0.0, le=100.0)] = 20.0



def sector_gain_db(
    ant: AntennaModel, g_max_dbi: float, phi_deg: np.ndarray, theta_deg: np.ndarray, tilt_deg: float
) -> np.ndarray:
    """Gain (dBi) of a sector towards horizontal angle ``phi`` off boresight and ``theta`` below horizontal.

    Examples
    --------
    >>> float(sector_gain_db(AntennaModel(kind="sector3"), 17.0, 0.0, 10.0, 10.0))
    17.0
    >>> float(sector_gain_db(AntennaModel(kind="sector3"), 17.0, 70.0, 20.0, 10.0))
    -7.0
    """
    phi = (np.asarray(phi_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
    a_h = -np.minimum(12.0 * (phi / ant.phi3db_deg) ** 2, ant.a_m_db)
    a_v = -np.minimum(12.0 * ((np.asarray(theta_deg) - tilt_deg) / ant.theta3db_deg) ** 2, ant.sla_v_db)
    return g_max_dbi - np.minimum(-(a_h + a_v), ant.a_m_db)
