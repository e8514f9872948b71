"""SINR volumes (DESIGN 2.5, 2.6): the map spec, its voxel grid, and the per-tile computation.

For every voxel and cell ``c`` (one per site with ``omni`` antennas, one per sector with ``sector3``),
the received power is ``P_c = P_tx + G_c - PL_c`` (dBm; ``PL`` from :mod:`covpath.propagation` with
the LoS state of :mod:`covpath.los`, ``G_c`` from :mod:`covpath.antennas`, UAV antenna 0 dBi). The
serving cell is the one with the highest ``P_c``; with every cell transmitting at full load,

    SINR = P_serv / (sum_{c != serv} P_c + N),      N = -174 dBm/Hz + 10 log10(BW) + NF     (linear mW).

The grid: 1 m voxels over the evaluation area, altitudes ``z0 + k`` for ``k = 0 .. nz-1`` with
``z0 = floor(lowest ground in the area)`` and the top at least ``top_agl`` (120 m) above the highest
ground. Voxels below the surface are NaN with serving cell -1. The volume is cut into tiles of
``tile x tile`` columns (whole zarr chunks): each tile is computed independently of the others.

:func:`compute_tile` is the fast float32 kernel; :func:`sinr_reference` is the same model in float64
numpy, against which the tests measure the kernel (bar: 0.05 dB).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from pydantic import Field

from covpath import _kernels
from covpath.antennas import AntennaModel, sector_gain_db
from covpath.bands import BandConfig
from covpath.city import Area, City, Frozen
from covpath.propagation import path_loss_db

MODEL_VERSION = "2"
"""Bumped whenever a change alters computed values; part of every map id."""


class MapSpec(Frozen):
    """Everything a map's content depends on; hashed into the map id."""

    city_id: Annotated[str, Field(pattern=r"^[0-9a-f]{16}$")]
    bands: tuple[BandConfig, ...] = Field(min_length=1)
    antenna: AntennaModel = AntennaModel()
    area: Area
    top_agl: Annotated[float, Field(gt=10.0, le=500.0)] = 120.0
    tile: Annotated[int, Field(ge=8, le=1024)] = 128
    model_version: str = MODEL_VERSION

    @property
    def map_id(self) -> str:
        """Content address of the map (16 hex digits)."""
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(b"covpath-map-v1" + blob).hexdigest()[:16]

    def band(self, band_id: str) -> BandConfig:
        """The config of ``band_id`` (``KeyError`` when the map lacks it)."""
        for b in self.bands:
            if b.id == band_id:
                return b
        raise KeyError(band_id)


@dataclass(frozen=True)
class VolumeGrid:
    """Voxel grid of a map: the area's columns and ``nz`` 1 m levels from ``z0``."""

    area: Area
    z0: float
    nz: int
    tile: int

    @classmethod
    def for_city(cls, city: City, spec: MapSpec) -> VolumeGrid:
        """The grid of ``spec`` over ``city``: from the lowest ground to ``top_agl`` above the highest."""
        a = spec.area
        g = city.ground[a.row0 : a.row1, a.col0 : a.col1]
        z0 = float(math.floor(float(g.min())))
        nz = int(math.ceil(float(g.max()) + spec.top_agl - z0)) + 1
        return cls(area=a, z0=z0, nz=nz, tile=spec.tile)

    @property
    def z(self) -> np.ndarray:
        """Voxel altitudes (m), float32."""
        return (self.z0 + np.arange(self.nz)).astype(np.float32)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.nz, *self.area.shape)

    def tiles(self) -> list[tuple[int, int]]:
        """Tile indices ``(ti, tj)`` in row-major order."""
        ny, nx = self.area.shape
        return [(i, j) for i in range(-(-ny // self.tile)) for j in range(-(-nx // self.tile))]

    def tile_bounds(self, tile: tuple[int, int]) -> tuple[int, int, int, int]:
        """Area-local ``(r0, r1, c0, c1)`` of a tile."""
        ny, nx = self.area.shape
        ti, tj = tile
        r0, c0 = ti * self.tile, tj * self.tile
        if not (0 <= r0 < ny and 0 <= c0 < nx):
            raise IndexError(f"tile {tile} is outside the grid")
        return r0, min(r0 + self.tile, ny), c0, min(c0 + self.tile, nx)


@dataclass(frozen=True)
class Cells:
    """The cells of a city under an antenna model: owning site, azimuth and tilt (deg) of each."""

    site: np.ndarray
    azimuth: np.ndarray
    tilt: np.ndarray
    ids: tuple[str, ...]


def cells_of(city: City, antenna: AntennaModel) -> Cells:
    """One cell per site (``omni``) or per sector (``sector3``); cell ids ``site`` or ``site/k``."""
    site, az, tilt, ids = [], [], [], []
    for s, st in enumerate(city.meta.sites):
        if antenna.kind == "omni":
            site.append(s)
            az.append(0.0)
            tilt.append(0.0)
            ids.append(st.id)
        else:
            for k, sec in enumerate(st.sectors):
                site.append(s)
                az.append(sec.azimuth_deg)
                tilt.append(sec.downtilt_deg)
                ids.append(f"{st.id}/{k}")
    return Cells(np.array(site, np.int64), np.array(az, np.float64), np.array(tilt, np.float64), tuple(ids))


def cell_tx_power(city: City, cells: Cells, bands: tuple[BandConfig, ...]) -> np.ndarray:
    """``(n_bands, n_cells)`` tx power (dBm) with per-site overrides; ``-inf`` where a band is off."""
    out = np.empty((len(bands), len(cells.site)))
    for b, band in enumerate(bands):
        for k, s in enumerate(cells.site):
            ov = city.meta.sites[s].bands.get(band.id)
            if ov is not None and not ov.enabled:
                out[b, k] = -np.inf
            elif ov is not None and ov.tx_power_dbm is not None:
                out[b, k] = ov.tx_power_dbm
            else:
                out[b, k] = band.tx_power_dbm
    return out


def noise_mw(band: BandConfig) -> float:
    """Noise power of the band in mW."""
    return 10.0 ** (band.noise_dbm / 10.0)


def _site_arrays(city: City) -> tuple[np.ndarray, np.ndarray]:
    sites = city.site_grid()
    hbs = np.array([s.height_agl for s in city.meta.sites], np.float64)
    return sites, hbs


def compute_tile(
    city: City, spec: MapSpec, grid: VolumeGrid, horizon: np.ndarray, tile: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """SINR (dB, float32) and serving cell (int16) of one tile for every band of ``spec``.

    ``horizon``: the tile's horizon heights ``(n_sites, ty, tx)``. Returns arrays of shape
    ``(n_bands, nz, ty, tx)``.
    """
    r0, r1, c0, c1 = grid.tile_bounds(tile)
    a = grid.area
    rows = np.arange(a.row0 + r0, a.row0 + r1, dtype=np.float64)
    cols = np.arange(a.col0 + c0, a.col0 + c1, dtype=np.float64)
    dsm = np.ascontiguousarray(city.dsm[a.row0 + r0 : a.row0 + r1, a.col0 + c0 : a.col0 + c1])
    ground = np.ascontiguousarray(city.ground[a.row0 + r0 : a.row0 + r1, a.col0 + c0 : a.col0 + c1])
    cells = cells_of(city, spec.antenna)
    sites, hbs = _site_arrays(city)
    bands = spec.bands
    ant = spec.antenna
    sectored = ant.kind == "sector3"
    nb, nz = len(bands), grid.nz
    order = np.argsort(cells.site, kind="stable").astype(np.int64)  # cells of each site, contiguous
    cell_ptr = np.searchsorted(cells.site[order], np.arange(len(sites) + 1)).astype(np.int64)
    tx_dbm = cell_tx_power(city, cells, bands)  # per site and band (overrides are per site)
    site_tx = np.full((nb, len(sites)), -1e9)
    for k, s in enumerate(cells.site):
        site_tx[:, s] = np.where(np.isfinite(tx_dbm[:, k]), tx_dbm[:, k], -1e9)
    if not np.array_equal(np.where(np.isfinite(tx_dbm), tx_dbm, -1e9), site_tx[:, cells.site]):
        raise ValueError("the SINR kernel needs one tx power per site and band for all its cells")
    noise = np.array([noise_mw(b) for b in bands], np.float64)
    rep, noise_eff = _kernels.shared_bands(
        [b.model for b in bands],
        np.array([b.fc_ghz for b in bands]),
        np.array([[b.n_los, b.n_nlos] for b in bands]),
        np.array([b.g_max_dbi for b in bands]),
        tx_dbm,
        noise,
        sectored,
    )
    out_sinr = np.empty((nb, nz, r1 - r0, c1 - c0), np.float32)
    out_serv = np.empty((nb, nz, r1 - r0, c1 - c0), np.int16)
    _kernels.sinr_tile(
        dsm,
        ground,
        np.ascontiguousarray(horizon, dtype=np.float32),
        rows,
        cols,
        grid.z,
        sites,
        hbs,
        cell_ptr,
        order,
        cells.azimuth,
        cells.tilt,
        sectored,
        np.array([ant.phi3db_deg, ant.a_m_db, ant.theta3db_deg, ant.sla_v_db], np.float64),
        np.array([0 if b.model == "uma" else 1 for b in bands], np.int64),
        np.array([b.fc_ghz for b in bands], np.float64),
        np.array([[b.n_los, b.n_nlos, b.g_max_dbi, 0.0] for b in bands], np.float64),
        site_tx,
        noise,
        rep,
        noise_eff,
        out_sinr,
        out_serv,
    )
    return out_sinr, out_serv


def sinr_reference(
    city: City, spec: MapSpec, grid: VolumeGrid, horizon: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Float64 numpy evaluation of the same model at area-local pixels ``(rows[i], cols[i])``.

    ``horizon``: ``(n_sites, area rows, area cols)``. Returns SINR (dB) and serving cell, each of shape
    ``(n_bands, nz, n_points)``. Slow; for tests and for documentation of the model.
    """
    a = grid.area
    rr = np.asarray(rows) + a.row0
    cc = np.asarray(cols) + a.col0
    z = grid.z.astype(np.float64)[:, None]
    g = city.ground[rr, cc].astype(np.float64)[None]
    top = city.dsm[rr, cc].astype(np.float64)[None]
    sites, hbs = _site_arrays(city)
    cells = cells_of(city, spec.antenna)
    eirp = cell_tx_power(city, cells, spec.bands)
    sinr = np.empty((len(spec.bands), grid.nz, len(rr)))
    serv = np.empty((len(spec.bands), grid.nz, len(rr)), np.int16)
    for b, band in enumerate(spec.bands):
        p = np.empty((len(cells.site), grid.nz, len(rr)))
        for k, s in enumerate(cells.site):
            sc, sr, zs = sites[s]
            d2 = np.hypot(cc - sc, rr - sr)[None]
            los = z >= horizon[s][np.asarray(rows), np.asarray(cols)].astype(np.float64)[None]
            pl = path_loss_db(band, d2, zs - z, z - g, hbs[s], los)
            gain = 0.0
            if spec.antenna.kind == "sector3":
                bearing = np.degrees(np.arctan2(cc - sc, -(rr - sr)))[None]
                theta = np.degrees(np.arctan2(zs - z, d2))
                gain = sector_gain_db(spec.antenna, band.g_max_dbi, bearing - cells.azimuth[k], theta,
                                      cells.tilt[k])
            p[k] = 10.0 ** ((eirp[b, k] + gain - pl) / 10.0)
        best = p.max(axis=0)
        serv[b] = p.argmax(axis=0)
        sinr[b] = 10.0 * np.log10(best / (p.sum(axis=0) - best + noise_mw(band)))
        inside = z < top
        sinr[b][inside] = np.nan
        serv[b][inside] = -1
    return sinr, serv
