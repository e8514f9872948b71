"""Radio bands as data (docs/design.md 2.3, 2.5).

A :class:`BandConfig` carries every parameter of a band; adding a band or changing a parameter needs no
code change, only a new config. The defaults are covpath's (the paper's radio parameters are in
Colpaert et al., Sensors 2018, not in the paper):

==========  =======  =========  ====================  ============================
band id     fc       bandwidth  tx power per cell     path-loss model
==========  =======  =========  ====================  ============================
lte1800     1.8 GHz  20 MHz     46 dBm                ``uma`` (TR 36.777 / 38.901)
nr3500      3.5 GHz  100 MHz    53 dBm                ``uma``
mmw28       28 GHz   400 MHz    40 dBm                ``close_in`` n = 2.1 / 3.4
==========  =======  =========  ====================  ============================

Noise power: ``N = -174 dBm/Hz + 10 log10(BW / Hz) + NF``, NF = 9 dB.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, SerializerFunctionWrapHandler, model_serializer, model_validator

from covpath.errors import InvalidInput, NotFound
from covpath.frozen import Frozen
from covpath.propagation import MODELS

THERMAL_NOISE_DBM_HZ = -174.0
Intercept = Annotated[float, Field(ge=0.0, le=200.0, description="log_distance only: path loss at 1 m, dB")]


class BandConfig(Frozen):
    """One radio band: carrier, bandwidth, power, noise figure and path-loss model."""

    id: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[a-z0-9_]+$")]
    fc_ghz: Annotated[float, Field(gt=0.1, le=100.0)]
    bandwidth_mhz: Annotated[float, Field(gt=0.0, le=2000.0)]
    tx_power_dbm: Annotated[float, Field(ge=-30.0, le=80.0, description="per cell")]
    noise_figure_db: Annotated[float, Field(ge=0.0, le=30.0)] = 9.0
    model: Literal[tuple(MODELS)] = Field(  # type: ignore[valid-type]
        description="path-loss model (covpath.propagation.MODELS)")
    n_los: Annotated[float, Field(gt=0.0, le=10.0)] = 2.1
    n_nlos: Annotated[float, Field(gt=0.0, le=10.0)] = 3.4
    g_max_dbi: Annotated[float, Field(ge=0.0, le=40.0, description="sector3 boresight gain")] = 17.0
    pl0_los_db: Intercept | None = None
    pl0_nlos_db: Intercept | None = None

    @model_validator(mode="after")
    def _intercepts(self) -> BandConfig:
        given = (self.pl0_los_db is not None, self.pl0_nlos_db is not None)
        if self.model == "log_distance" and not all(given):
            raise ValueError("the log_distance model needs pl0_los_db and pl0_nlos_db")
        if self.model != "log_distance" and any(given):
            raise ValueError(f"pl0_los_db and pl0_nlos_db belong to the log_distance model, not {self.model}")
        if self.model == "close_in" and self.n_nlos < self.n_los:
            raise ValueError("close_in needs n_nlos >= n_los (NLoS never stronger than LoS)")
        return self

    @model_serializer(mode="wrap")
    def _omit_unused(self, handler: SerializerFunctionWrapHandler) -> dict:
        # the intercepts only exist for log_distance: other bands (and the ids of their maps) stay as
        # they were before the fields existed
        out = handler(self)
        for key in ("pl0_los_db", "pl0_nlos_db"):
            if out.get(key, 0.0) is None:
                del out[key]
        return out

    @property
    def noise_dbm(self) -> float:
        """Thermal noise plus noise figure over the band, dBm."""
        return THERMAL_NOISE_DBM_HZ + 10.0 * math.log10(self.bandwidth_mhz * 1e6) + self.noise_figure_db


DEFAULT_BANDS: dict[str, BandConfig] = {
    b.id: b
    for b in (
        BandConfig(id="lte1800", fc_ghz=1.8, bandwidth_mhz=20.0, tx_power_dbm=46.0, model="uma"),
        BandConfig(id="nr3500", fc_ghz=3.5, bandwidth_mhz=100.0, tx_power_dbm=53.0, model="uma"),
        BandConfig(
            id="mmw28", fc_ghz=28.0, bandwidth_mhz=400.0, tx_power_dbm=40.0, model="close_in", g_max_dbi=24.0
        ),
    )
}


def resolve_bands(ids: list[str] | tuple[str, ...], extra: dict[str, BandConfig] | None = None) -> tuple:
    """Band configs for ``ids`` from the defaults (and ``extra``); unknown ids raise ``NotFound``."""
    table = {**DEFAULT_BANDS, **(extra or {})}
    if not ids:
        raise InvalidInput("at least one band is required", "bands")
    if len(set(ids)) != len(ids):
        raise InvalidInput("duplicate band ids", "bands")
    missing = [b for b in ids if b not in table]
    if missing:
        raise NotFound(f"unknown band(s) {missing}; known: {sorted(table)}", "bands")
    return tuple(table[b] for b in ids)
