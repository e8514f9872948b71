"""SINR volumes (docs/design.md 2.5, 2.6): the map spec, its voxel grid, and the per-tile computation.

For every voxel and cell ``c`` (one per site with ``omni`` antennas, one per sector with ``sector3``),
the received power is ``P_c = P_tx + G_c - PL_c`` (dBm; ``PL`` from :mod:`covpath.propagation` with
the LoS state of :mod:`covpath.los`, ``G_c`` from :mod:`covpath.antennas`, UAV antenna 0 dBi). The
serving cell is the one with the highest ``P_c``; with every cell transmitting at full load,

    SINR = P_serv / (sum_{c != serv} P_c + N),      N = -174 dBm/Hz + 10 log10(BW) + NF     (linear mW).

The grid: voxels of ``resolution_m`` (1 m by default; 2 or 5 m columns keep the highest surface they
cover) over the evaluation area, altitudes ``z0 + k`` (1 m apart) for ``k = 0 .. nz-1`` with
``z0 = floor(lowest ground in the area)`` and the top at least ``top_agl`` (120 m) above the highest
ground. Voxels below the surface are NaN with serving cell -1. The volume is cut into tiles of
``tile x tile`` columns (512 by default; whole zarr chunks of at most 128): each tile is computed
independently of the others, horizons included.

City scale (docs/scale.md): cells whose site is within ``FarField.radius_m`` (500 m) of a chunk are
summed exactly at every voxel; the others keep every voxel's own LoS state but take their power at the
centre of a block whose edge grows with the distance (8 m up to 1 km, about 1 % of it), which costs far
less per voxel. Every cell stays in the sum and may serve. Measured against the exact mode
(``far_field=None``) on a 3 km city with 76 sites: median 0.0022 dB, p99 0.014 dB, max 0.31 dB, serving
cell identical at 99.9986 % of voxels.

:class:`TileContext` runs the fast float32 kernels (:func:`compute_tile` for one tile);
:func:`sinr_reference` is the same model in float64 numpy, against which the tests measure the kernel
(bar: 0.05 dB).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from covpath import _kernels
from covpath.antennas import AntennaModel, sector_gain_db
from covpath.bands import BandConfig
from covpath.city import CONTENT_ID, Area, City
from covpath.errors import InputTooLarge
from covpath.frozen import Frozen
from covpath.propagation import MODELS, intercepts_db, path_loss_db

MODEL_VERSION = "6"
"""Bumped whenever a change alters computed values; part of every map id. 4: the SINR kernels without
reassociation and contraction (:data:`covpath._kernels._FAST`), so a map's bits no longer depend on the
JIT cache. 5: a far block evaluates each column's own model only at the levels where its columns (block
centre included) really lie on both sides of the 22.5 m switch, no longer at two or more levels around
it everywhere (the other levels take the block centre's height, as all far levels do). 6: a band that
shares a representative's powers (``nr3500`` with ``lte1800``) takes its far sums too where they are a
constant multiple (every column of the chunk above 22.5 m), not its own (demo, 3 bands: at most 2.8e-5 dB
apart, serving cells the same, 0.12 % of the stored float16 values one unit apart; other bands' bits
unchanged)."""
CHUNK = 128
"""Largest chunk edge (columns): reads of a path, point or slice touch chunks of at most this width."""
TILE = 512
"""Default tile edge (columns) of a build's tasks: a wider tile shares each far site's wedge of horizon
rays among more columns (docs/scale.md)."""


class FarField(Frozen):
    """How cells far from a tile enter its SINR (see the module docstring): every cell stays in the sum.

    Cells whose horizontal distance to a chunk is within ``radius_m`` (and always the ``min_near``
    nearest) are computed exactly at every voxel; the others ("far") keep every voxel's exact LoS state
    but take their received power at the centre of the block the voxel is in: ``block_m`` m up to
    ``2 radius_m``, doubling with every doubling of the distance, at most ``max_block_m``. Beyond
    ``coarse_radius_m`` (off by default) a cell's LoS state comes from its horizon over the
    ``coarse_block_m`` block-maximum DSM instead (the same for every voxel of a coarse block): cost that
    stops growing with the city, at a measured price in accuracy near the ground (docs/scale.md)."""

    radius_m: Annotated[float, Field(ge=50.0, le=100_000.0)] = 500.0
    block_m: Annotated[int, Field(ge=1, le=64)] = 8
    max_block_m: Annotated[int, Field(ge=1, le=256)] = 64
    min_near: Annotated[int, Field(ge=1, le=64)] = 4
    coarse_radius_m: Annotated[float | None, Field(ge=100.0, le=100_000.0)] = None
    coarse_block_m: Annotated[int, Field(ge=2, le=64)] = 8


class MapSpec(Frozen):
    """Everything a map's content depends on; hashed into the map id."""

    city_id: Annotated[str, Field(pattern=f"^{CONTENT_ID}$")]
    bands: tuple[BandConfig, ...] = Field(min_length=1)
    antenna: AntennaModel = AntennaModel()
    area: Area
    top_agl: Annotated[float, Field(gt=10.0, le=500.0)] = 120.0
    tile: Annotated[int, Field(ge=8, le=1024)] = TILE
    far_field: FarField | None = FarField()
    resolution_m: Literal[1, 2, 5] = 1
    model_version: str = MODEL_VERSION

    @model_validator(mode="after")
    def _tile_of_chunks(self) -> MapSpec:
        if self.tile > CHUNK and self.tile % CHUNK:
            raise ValueError(f"tile must be at most {CHUNK} or a multiple of it, got {self.tile}")
        r = self.resolution_m
        if self.area.row0 % r or self.area.col0 % r:
            raise ValueError(f"the area must start on a multiple of resolution_m ({r} m): use snap_area")
        return self

    @property
    def map_id(self) -> str:
        """Content address of the map (16 hex digits): what it contains, not how the build was fanned out.

        A tile of 128 columns or a multiple of it changes only the build's tasks: every 128-column chunk
        chooses its near and far cells and sums them alone, and horizons do not depend on the box they are
        computed over, so every such tile gives the same bits (tested) and is hashed as the default
        (512: the ids of maps built before stay). A tile under 128 is also the chunk edge, which changes
        the near and far cells of its voxels, so it names another map."""
        d = self.model_dump(mode="json")
        if self.tile % CHUNK == 0:
            d["tile"] = TILE
        blob = json.dumps(d, sort_keys=True).encode()
        return hashlib.sha256(b"covpath-map-v1" + blob).hexdigest()[:16]

    def band(self, band_id: str) -> BandConfig:
        """The config of ``band_id`` (``KeyError`` when the map lacks it)."""
        for b in self.bands:
            if b.id == band_id:
                return b
        raise KeyError(band_id)


MAX_CELLS = 32_767
"""Cells a map can hold: the ``serving`` array is int16 above 127 cells (-1 marks the inside)."""


def check_map_cost(spec: MapSpec, n_sites: int, max_cells: int = MAX_CELLS,
                   max_voxels: int | None = None) -> None:
    """Refuse (:class:`~covpath.errors.InputTooLarge`, naming the field) a map of ``n_sites`` sites with
    more cells than ``max_cells`` (sites x 3 for ``sector3``; never more than :data:`MAX_CELLS`) or more
    voxels than ``max_voxels``. Voxels are counted as area columns x ``(top_agl + 1)`` levels x bands:
    the terrain's relief, which adds levels, is not known before the city is read, so this is a lower bound
    of the real count (the real one is ``VolumeGrid``'s)."""
    per_site = 3 if spec.antenna.kind == "sector3" else 1
    cells = n_sites * per_site
    limit = min(max_cells, MAX_CELLS)
    if cells > limit:
        raise InputTooLarge(f"{n_sites} sites x {per_site} cells = {cells} cells; the limit is {limit}",
                            "antenna" if per_site > 1 else "city")
    if max_voxels is None:
        return
    a, r = spec.area, spec.resolution_m
    voxels = (a.shape[0] // r) * (a.shape[1] // r) * (int(spec.top_agl) + 1) * len(spec.bands)
    if voxels > max_voxels:
        raise InputTooLarge(f"about {voxels:.3g} voxels ({a.shape[1]} x {a.shape[0]} m at {r} m, "
                            f"{spec.top_agl:g} m high, {len(spec.bands)} bands); the limit is "
                            f"{max_voxels:.3g}: a smaller area, fewer bands, a lower top or "
                            "resolution_m 2 or 5", "area")


def snap_area(area: Area, resolution_m: int) -> Area:
    """``area`` widened to start on multiples of ``resolution_m`` (what :class:`MapSpec` requires)."""
    r = int(resolution_m)
    return Area(row0=area.row0 - area.row0 % r, row1=area.row1, col0=area.col0 - area.col0 % r,
                col1=area.col1)


def coarse_rasters(city: City, resolution_m: int) -> tuple[np.ndarray, np.ndarray]:
    """Surface and ground of ``resolution_m`` x ``resolution_m`` m columns over the whole city grid.

    Column ``(a, b)`` covers the city pixels ``[a r, (a + 1) r) x [b r, (b + 1) r)`` (partial at the far
    edges). Obstacles are kept conservative: the surface is the maximum of the pixels' DSM; the ground
    (the reference of heights above ground) is their mean. ``resolution_m = 1``: the city's rasters."""
    r = int(resolution_m)
    if r == 1:
        return city.dsm, city.ground
    rows, cols = city.ground.shape
    nr, nc = -(-rows // r), -(-cols // r)
    pad = np.full((nr * r, nc * r), np.nan, np.float32)
    pad[:rows, :cols] = city.ground
    ground = np.nanmean(pad.reshape(nr, r, nc, r), axis=(1, 3)).astype(np.float32)
    return _kernels.max_pool(city.dsm, r), ground


@dataclass(frozen=True)
class VolumeGrid:
    """Voxel grid of a map: the area's columns (``res`` m square) and ``nz`` 1 m levels from ``z0``.

    Tiles and their bounds are in columns of the grid, local to the area."""

    area: Area
    z0: float
    nz: int
    tile: int
    res: int = 1

    @classmethod
    def for_city(cls, city: City, spec: MapSpec) -> VolumeGrid:
        """The grid of ``spec`` over ``city``: from the lowest ground to ``top_agl`` above the highest."""
        a = spec.area
        g = city.ground[a.row0 : a.row1, a.col0 : a.col1]
        z0 = float(math.floor(float(g.min())))
        nz = int(math.ceil(float(g.max()) + spec.top_agl - z0)) + 1
        return cls(area=a, z0=z0, nz=nz, tile=spec.tile, res=spec.resolution_m)

    @property
    def columns_shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of voxel columns over the area."""
        ny, nx = self.area.shape
        return -(-ny // self.res), -(-nx // self.res)

    @property
    def chunk(self) -> int:
        """Edge (columns) of the stored chunks: the tile's up to :data:`CHUNK`, which divides larger tiles."""
        return min(self.tile, CHUNK)

    @property
    def z(self) -> np.ndarray:
        """Voxel altitudes (m), float32."""
        return (self.z0 + np.arange(self.nz)).astype(np.float32)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.nz, *self.columns_shape)

    def tiles(self) -> list[tuple[int, int]]:
        """Tile indices ``(ti, tj)`` in row-major order."""
        ny, nx = self.columns_shape
        return [(i, j) for i in range(-(-ny // self.tile)) for j in range(-(-nx // self.tile))]

    def tile_bounds(self, tile: tuple[int, int]) -> tuple[int, int, int, int]:
        """Area-local ``(r0, r1, c0, c1)`` of a tile, in columns."""
        ny, nx = self.columns_shape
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


class TileContext:
    """What every tile of one map shares: cells, per-site powers, band sharing, the coarse far-field DSM.

    Built once per (city, spec) and reused tile after tile (:meth:`compute`); holds nothing per tile.
    """

    def __init__(self, city: City, spec: MapSpec, grid: VolumeGrid) -> None:
        self.city, self.spec, self.grid = city, spec, grid
        self.cells = cells_of(city, spec.antenna)
        self.sites, self.hbs = _site_arrays(city)
        bands = spec.bands
        self.sectored = spec.antenna.kind == "sector3"
        tx_dbm = cell_tx_power(city, self.cells, bands)
        site_tx = np.full((len(bands), len(self.sites)), -1e9)
        for k, s in enumerate(self.cells.site):
            site_tx[:, s] = np.where(np.isfinite(tx_dbm[:, k]), tx_dbm[:, k], -1e9)
        if not np.array_equal(np.where(np.isfinite(tx_dbm), tx_dbm, -1e9), site_tx[:, self.cells.site]):
            raise ValueError("the SINR kernel needs one tx power per site and band for all its cells")
        self.site_tx = site_tx
        self.noise = np.array([noise_mw(b) for b in bands], np.float64)
        self.band_model = np.array([MODELS[b.model].kernel_id for b in bands], np.int64)
        pl0 = np.array([intercepts_db(b) for b in bands], np.float64)
        self.rep, self.noise_eff = _kernels.shared_bands(
            self.band_model,
            np.array([b.fc_ghz for b in bands]),
            np.array([[b.n_los, b.n_nlos, p[1] - p[0]] for b, p in zip(bands, pl0, strict=True)]),
            np.array([b.g_max_dbi for b in bands]),
            tx_dbm,
            self.noise,
            self.sectored,
            pl0[:, 0],
        )
        ant = spec.antenna
        self.ant = np.array([ant.phi3db_deg, ant.a_m_db, ant.theta3db_deg, ant.sla_v_db], np.float64)
        self.band_fc = np.array([b.fc_ghz for b in bands], np.float64)
        self.band_par = np.array(
            [[b.n_los, b.n_nlos, b.g_max_dbi, 0.0, *p] for b, p in zip(bands, pl0, strict=True)], np.float64)
        self._coarse: np.ndarray | None = None  # block-maximum DSM of the coarse tier, made on first use
        self.res = spec.resolution_m
        self.dsm, self.ground = coarse_rasters(city, self.res)

    def area_ground(self, bounds: tuple[int, int, int, int]) -> np.ndarray:
        """Ground (m) of the voxel columns of area-local column bounds ``(r0, r1, c0, c1)``."""
        a, r = self.grid.area, self.res
        r0, r1, c0, c1 = bounds
        return self.ground[a.row0 // r + r0 : a.row0 // r + r1, a.col0 // r + c0 : a.col0 // r + c1]

    def centre(self, idx: np.ndarray) -> np.ndarray:
        """Grid coordinate (metres) of the centre of voxel columns of index ``idx`` (whole columns)."""
        return np.asarray(idx, np.float64) * self.res + (self.res - 1) / 2.0

    # -- site selection ------------------------------------------------------------------------------
    def split_sites(self, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of the near, far and coarse sites of a pixel box ``(R0, R1, C0, C1)`` of the city.

        Exact mode: every site is near. Distances are from the site to the nearest pixel of the box."""
        ff = self.spec.far_field
        n = len(self.sites)
        none = np.zeros(0, np.int64)
        if ff is None:
            return np.arange(n), none, none
        d = self._box_distance(box)
        near = d <= ff.radius_m
        near[np.argsort(d, kind="stable")[: min(ff.min_near, n)]] = True
        coarse = ~near & (d > ff.coarse_radius_m) if ff.coarse_radius_m is not None else np.zeros(n, bool)
        return np.flatnonzero(near), np.flatnonzero(~near & ~coarse), np.flatnonzero(coarse)

    def _box_distance(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """Horizontal distance (m) from every site to the nearest column centre of a box of columns."""
        R0, R1, C0, C1 = box
        y0, y1 = (float(v) for v in self.centre(np.array([R0, R1 - 1])))
        x0, x1 = (float(v) for v in self.centre(np.array([C0, C1 - 1])))
        sc, sr = self.sites[:, 0], self.sites[:, 1]
        dx = np.maximum(np.maximum(x0 - sc, sc - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - sr, sr - y1), 0.0)
        return np.hypot(dx, dy)

    def _tile_pixels(self, tile: tuple[int, int]) -> tuple[int, int, int, int]:
        """The tile's ``(R0, R1, C0, C1)`` in columns of the whole city grid (pixels at 1 m)."""
        r0, r1, c0, c1 = self.grid.tile_bounds(tile)
        a, r = self.grid.area, self.res
        return a.row0 // r + r0, a.row0 // r + r1, a.col0 // r + c0, a.col0 // r + c1

    # -- kernels ---------------------------------------------------------------------------------------
    def _cells_of_sites(self, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(cell_ptr, cell_idx)`` of the sites ``sel`` (cell indices stay those of the whole map)."""
        cs = self.cells.site
        order = np.concatenate([np.flatnonzero(cs == s) for s in sel] or [[]]).astype(np.int64)
        counts = np.array([np.count_nonzero(cs == s) for s in sel], np.int64)
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), order

    def horizon(self, sel: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """Horizon heights ``(len(sel), rows, cols)`` of sites ``sel`` over a pixel box (:mod:`covpath.los`).

        The ray tree of each site does not depend on the box it serves, so the values (bits) are those of
        :func:`covpath.los.horizon_heights` over the whole area; only the rays towards the box are
        marched. (Coordinates are not shifted into a DSM window: that would move sample positions by
        rounding and change a few LoS states.)"""
        R0, R1, C0, C1 = box
        r = self.res
        if r == 1:
            return _kernels.horizon_maps(self.city.dsm, np.ascontiguousarray(self.sites[sel]), R0, R1, C0, C1)
        # coarse columns: the ray tree on the column grid, heights and distances in column units
        st = self.sites[sel].copy()
        st[:, :2] = (st[:, :2] - (r - 1) / 2.0) / r
        st[:, 2] /= r
        hc = _kernels.horizon_maps(self.dsm / np.float32(r), np.ascontiguousarray(st), R0, R1, C0, C1)
        return np.where(hc < -1e29, np.float32(-1e30), hc * np.float32(r))

    def coarse_horizon(self, sel: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """Horizon heights of sites ``sel`` over a pixel box from the ``coarse_block_m`` block-maximum DSM.

        The ray tree runs on the coarse grid (heights and distances in block units); every pixel takes
        the value of its coarse cell's centre."""
        ff = self.spec.far_field
        assert ff is not None
        Bc = ff.coarse_block_m
        if self._coarse is None:
            self._coarse = _kernels.max_pool(self.city.dsm, Bc) / np.float32(Bc)
        R0, R1, C0, C1 = box
        half = (Bc - 1) / 2.0
        st = self.sites[sel].copy()
        st[:, 0] = (st[:, 0] - half) / Bc
        st[:, 1] = (st[:, 1] - half) / Bc
        st[:, 2] /= Bc
        rr = np.floor(self.centre(np.arange(R0, R1))).astype(np.int64) // Bc  # coarse cell of each column
        cc = np.floor(self.centre(np.arange(C0, C1))).astype(np.int64) // Bc
        a0, a1 = int(rr[0]), int(rr[-1]) + 1
        b0, b1 = int(cc[0]), int(cc[-1]) + 1
        hc = _kernels.horizon_maps(self._coarse, np.ascontiguousarray(st), a0, a1, b0, b1) * np.float32(Bc)
        hc[hc < -1e29] = -1e30
        ri = rr - a0
        ci = cc - b0
        return np.ascontiguousarray(hc[:, ri][:, :, ci])

    def far_field(
        self, sel: np.ndarray, hor: np.ndarray, box: tuple[int, int, int, int]
    ) -> tuple[np.ndarray, ...]:
        """The far sites' strongest power, the others' sum (mW) and the strongest cell, per band and voxel.

        ``hor``: the sites' horizon heights over the box. Each far cell's power is taken at the centre of
        its block (grids of blocks fixed by the city, not the tile) with the LoS state of every voxel's own
        horizon. The block edge grows with the distance: ``block_m`` up to ``2 radius_m``, twice that up
        to ``4 radius_m``, and so on (at most ``max_block_m``), so a block is always about the same small
        share of the distance (a half diagonal below 1.2 % of it by default).

        Returns ``(best, oth, arg, rblk, cstart, blk_best, blk_oth, blk_arg)``: the voxels' sums without
        the block sums of the largest block size, which :func:`covpath._kernels.sinr_tile` joins as it
        reads them (``rblk``: each pixel row's block row; ``cstart``: the first column of each block
        column; ``blk_*``: per block row, band, level and block column)."""
        ff = self.spec.far_field
        assert ff is not None
        d = self._box_distance(box)[sel]
        level = np.clip(np.floor(np.log2(np.maximum(d, ff.radius_m) / ff.radius_m)), 0, 6).astype(np.int64)
        blocks = np.minimum(ff.block_m * 2**level, max(ff.max_block_m, ff.block_m))
        R0, R1, C0, C1 = box
        shape = (len(self.spec.bands), self.grid.nz, R1 - R0, C1 - C0)
        best = np.empty(shape, np.float32)
        oth = np.empty(shape, np.float32)
        arg = np.empty(shape, np.int16)
        sizes = np.unique(blocks)
        grids = [self._block_grid(int(B), box) for B in sizes]
        gmax = max([float(self.ground[R0:R1, C0:C1].max())] + [float(g[-1].max()) for g in grids])
        kshare = self._far_share_levels(gmax)
        for n, B in enumerate(sizes):
            at = np.flatnonzero(blocks == B)
            blk = self._far_blocks(grids[n], sel[at], hor[at], box, kshare, n == 0, n < len(sizes) - 1,
                                   best, oth, arg)
        return (best, oth, arg, kshare, *blk)

    def _far_share_levels(self, gmax: float) -> np.ndarray:
        """Per band, the first level from which its far powers are its representative's times a constant.

        A band that shares a representative's powers (:func:`covpath._kernels.shared_bands`) is not
        computed in the far field from that level up; :func:`covpath._kernels.sinr_tile` takes the
        representative's far sums there, with the band's effective noise, as it does for the near field.
        ``uma``: the levels where every column and block centre of the chunk is above 22.5 m (the float32
        test of the kernels, ``z - ground > 22.5``, on the highest ground ``gmax``), where both bands take
        TR 36.777's aerial formulas, whose path losses differ by ``20 log10(fc)`` alone (below, the
        TR 38.901 breakpoint makes the ratio vary). The log-distance family: every level. Other bands:
        ``nz`` (never)."""
        nz = self.grid.nz
        air = (self.grid.z - np.float32(gmax)) > np.float32(22.5)
        kair = int(np.argmax(air)) if air.any() else nz
        follower = self.rep != np.arange(len(self.rep))
        uma = self.band_model == _kernels.MODEL_UMA
        return np.where(follower, np.where(uma, kair, 0), nz).astype(np.int64)

    def _block_grid(self, B_m: int, box: tuple[int, int, int, int]) -> tuple[np.ndarray, ...]:
        """Blocks of ``B_m`` m over a pixel box: ``(row_start, col_start, blk_r, blk_c, blk_ground)``."""
        R0, R1, C0, C1 = box
        B = max(1, B_m // self.res)  # block edge in columns
        rb = np.arange(R0 // B, (R1 - 1) // B + 1)
        cb = np.arange(C0 // B, (C1 - 1) // B + 1)
        row_start = (np.clip(np.concatenate([rb * B, [R1]]), R0, R1) - R0).astype(np.int64)
        col_start = (np.clip(np.concatenate([cb * B, [C1]]), C0, C1) - C0).astype(np.int64)
        rows, cols = self.dsm.shape
        mid_r = (np.minimum(rb * B + B, rows) + rb * B - 1) / 2.0  # block centres, in columns
        mid_c = (np.minimum(cb * B + B, cols) + cb * B - 1) / 2.0
        blk_ground = np.ascontiguousarray(
            self.ground[np.ix_(np.clip(np.rint(mid_r).astype(np.int64), 0, rows - 1),
                               np.clip(np.rint(mid_c).astype(np.int64), 0, cols - 1))]
        )
        return row_start, col_start, self.centre(mid_r), self.centre(mid_c), blk_ground

    def _far_blocks(
        self, grid: tuple[np.ndarray, ...], sel: np.ndarray, hor: np.ndarray, box: tuple[int, int, int, int],
        kshare: np.ndarray, init: bool, join: bool, best: np.ndarray, oth: np.ndarray, arg: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        R0, R1, C0, C1 = box
        row_start, col_start, blk_r, blk_c, blk_ground = grid
        cell_ptr, order = self._cells_of_sites(sel)
        nblk = (len(blk_r), len(self.spec.bands), self.grid.nz, len(blk_c)) if not join else (1, 1, 1, 1)
        blk_best, blk_oth = np.empty(nblk, np.float32), np.empty(nblk, np.float32)
        blk_arg = np.empty(nblk, np.int32)
        _kernels.far_tile(
            np.ascontiguousarray(hor), row_start, col_start, blk_r, blk_c,
            blk_ground, _kernels.readonly(self.ground[R0:R1, C0:C1]), self.grid.z,
            np.ascontiguousarray(self.sites[sel]),
            np.ascontiguousarray(self.hbs[sel]), cell_ptr, order, self.cells.azimuth, self.cells.tilt,
            self.sectored, self.ant, self.band_model, self.band_fc, self.band_par,
            np.ascontiguousarray(self.site_tx[:, sel]), kshare, init, join, best, oth, arg,
            blk_best, blk_oth, blk_arg,
        )
        rblk = np.searchsorted(row_start, np.arange(R1 - R0), side="right") - 1
        return rblk.astype(np.int64), col_start, blk_best, blk_oth, blk_arg

    def parts(
        self, tile: tuple[int, int]
    ) -> Iterator[tuple[tuple[int, int, int, int], np.ndarray, np.ndarray]]:
        """The tile chunk by chunk: ``(area-local (r0, r1, c0, c1), sinr, serving)``, ``(n_bands, nz, h, w)``.

        The horizons of every site a chunk of the tile needs exactly are computed once for the whole
        tile (a wider tile shares each far site's wedge of rays among more columns); near, far and
        coarse sites are chosen per chunk."""
        box = self._tile_pixels(tile)
        R0, R1, C0, C1 = box
        ff = self.spec.far_field
        n = len(self.sites)
        if ff is None or ff.coarse_radius_m is None:
            exact = np.arange(n)
        else:
            d = self._box_distance(box)
            keep = d <= max(ff.coarse_radius_m, ff.radius_m)
            keep[np.argsort(d, kind="stable")[: min(ff.min_near, n)]] = True
            exact = np.flatnonzero(keep)
        row_of = np.full(n, -1, np.int64)
        row_of[exact] = np.arange(len(exact))
        hor_all = self.horizon(exact, box)
        ch = self.grid.chunk
        r0t, _r1t, c0t, _c1t = self.grid.tile_bounds(tile)
        for cr in range(R0, R1, ch):
            for cc in range(C0, C1, ch):
                sub = (cr, min(cr + ch, R1), cc, min(cc + ch, C1))
                rs, cs = slice(sub[0] - R0, sub[1] - R0), slice(sub[2] - C0, sub[3] - C0)
                near, far, coarse = self.split_sites(sub)
                sinr, serv = self._chunk(sub, near, hor_all[row_of[near], rs, cs], far,
                                         hor_all[row_of[far], rs, cs], coarse)
                local = (sub[0] - R0 + r0t, sub[1] - R0 + r0t, sub[2] - C0 + c0t, sub[3] - C0 + c0t)
                yield local, sinr, serv

    def _chunk(
        self, box: tuple[int, int, int, int], near: np.ndarray, hor_near: np.ndarray, far: np.ndarray,
        hor_far: np.ndarray, coarse: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        R0, R1, C0, C1 = box
        if len(coarse):
            far = np.concatenate([far, coarse])
            hor_far = np.concatenate([hor_far, self.coarse_horizon(coarse, box)])
        if len(far):
            far_best, far_oth, far_arg, *blocks = self.far_field(far, hor_far, box)
        else:
            far_best = far_oth = np.zeros((1, 1, 1, 1), np.float32)
            far_arg = np.zeros((1, 1, 1, 1), np.int16)
            blocks = [np.full(len(self.spec.bands), self.grid.nz, np.int64), np.zeros(1, np.int64),
                      np.zeros(2, np.int64), far_best, far_oth, np.zeros((1, 1, 1, 1), np.int32)]
        cell_ptr, order = self._cells_of_sites(near)
        nb, nz = len(self.spec.bands), self.grid.nz
        out_sinr = np.empty((nb, nz, R1 - R0, C1 - C0), np.float32)
        out_serv = np.empty((nb, nz, R1 - R0, C1 - C0), np.int16)
        _kernels.sinr_tile(
            _kernels.readonly(self.dsm[R0:R1, C0:C1]),
            _kernels.readonly(self.ground[R0:R1, C0:C1]),
            np.ascontiguousarray(hor_near), self.centre(np.arange(R0, R1)),
            self.centre(np.arange(C0, C1)), self.grid.z,
            np.ascontiguousarray(self.sites[near]), np.ascontiguousarray(self.hbs[near]), cell_ptr, order,
            self.cells.azimuth, self.cells.tilt, self.sectored, self.ant, self.band_model, self.band_fc,
            self.band_par, np.ascontiguousarray(self.site_tx[:, near]), self.noise, self.rep, self.noise_eff,
            far_best, far_oth, far_arg, bool(len(far)), *blocks, out_sinr, out_serv,
        )
        return out_sinr, out_serv

    def compute(self, tile: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """SINR (dB, float32) and serving cell (int16) of one whole tile: ``(n_bands, nz, ty, tx)``."""
        r0, r1, c0, c1 = self.grid.tile_bounds(tile)
        nb, nz = len(self.spec.bands), self.grid.nz
        sinr = np.empty((nb, nz, r1 - r0, c1 - c0), np.float32)
        serv = np.empty((nb, nz, r1 - r0, c1 - c0), np.int16)
        for (a0, a1, b0, b1), s_, v_ in self.parts(tile):
            sinr[:, :, a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = s_
            serv[:, :, a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = v_
        return sinr, serv


def compute_tile(
    city: City, spec: MapSpec, grid: VolumeGrid, tile: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """SINR (dB, float32) and serving cell (int16) of one tile for every band of ``spec``.

    Computes the tile's horizon heights itself (:meth:`TileContext.horizon`). Returns arrays of
    shape ``(n_bands, nz, ty, tx)``. Building many tiles: make one :class:`TileContext` and call
    :meth:`TileContext.compute`.
    """
    return TileContext(city, spec, grid).compute(tile)


@dataclass(frozen=True)
class Links:
    """The model's geometry of every (cell, point) link, independent of the path-loss parameters: arrays
    ``(n_cells, *S)`` of horizontal distance ``d2`` and altitude difference ``dz`` (antenna minus point,
    m), the point's height above its ground ``h_ut``, the antenna's ``h_bs`` (m), the LoS state and
    ``base_dbm``, tx power plus antenna gain (dBm; ``-inf`` for cells off)."""

    d2: np.ndarray
    dz: np.ndarray
    h_ut: np.ndarray
    h_bs: np.ndarray
    los: np.ndarray
    base_dbm: np.ndarray

    @property
    def d3(self) -> np.ndarray:
        """3D distance (m), at least 1 m (as every path-loss model takes it)."""
        return np.maximum(np.sqrt(self.d2**2 + self.dz**2), 1.0)

    def power_dbm(self, band: BandConfig) -> np.ndarray:
        """Received power ``P_tx + G - PL`` (dBm) of every link under ``band``'s path-loss model."""
        return self.base_dbm - path_loss_db(band, self.d2, self.dz, self.h_ut, self.h_bs, self.los)


def links_at(
    city: City, spec: MapSpec, band: BandConfig, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
    horizon: np.ndarray,
) -> Links:
    """The :class:`Links` of every cell to DSM pixels ``(rows, cols)`` at altitudes ``z`` (m).

    ``rows``, ``cols`` (integer, absolute in the DSM) and ``z`` broadcast to one shape ``S``; ``horizon``
    ``(n_sites, *S)`` holds each site's horizon height there."""
    rr, cc, zz = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(z, dtype=np.float64))
    g = city.ground[rr, cc].astype(np.float64)
    sites, hbs = _site_arrays(city)
    cells = cells_of(city, spec.antenna)
    eirp = cell_tx_power(city, cells, (band,))[0]
    shape = (len(cells.site), *zz.shape)
    d2, dz, los, base = np.empty(shape), np.empty(shape), np.empty(shape, bool), np.empty(shape)
    for k, s in enumerate(cells.site):
        sc, sr, zs = sites[s]
        d2[k] = np.hypot(cc - sc, rr - sr)
        dz[k] = zs - zz
        los[k] = zz >= horizon[s]
        gain = 0.0
        if spec.antenna.kind == "sector3":
            bearing = np.degrees(np.arctan2(cc - sc, -(rr - sr)))
            theta = np.degrees(np.arctan2(dz[k], d2[k]))
            gain = sector_gain_db(spec.antenna, band.g_max_dbi, bearing - cells.azimuth[k], theta,
                                  cells.tilt[k])
        base[k] = eirp[k] + gain
    h_bs = np.broadcast_to(hbs[cells.site].reshape((-1,) + (1,) * zz.ndim), shape)
    return Links(d2, dz, np.broadcast_to(zz - g, shape), h_bs, los, base)


def cell_powers_dbm(
    city: City, spec: MapSpec, band: BandConfig, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
    horizon: np.ndarray,
) -> np.ndarray:
    """Float64 received power (dBm) of every cell at DSM pixels ``(rows, cols)`` and altitudes ``z`` (m)
    (arguments as :func:`links_at`): ``(n_cells, *S)``, ``P_tx + G - PL`` (the module docstring)."""
    return links_at(city, spec, band, rows, cols, z, horizon).power_dbm(band)


def sinr_of(power_dbm: np.ndarray, band: BandConfig, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """SINR (dB) and serving cell (index of the strongest) over the cell axis ``axis`` of per-cell powers
    (dBm; ``-inf``: no power; SINR ``-inf`` where no cell has any)."""
    p = 10.0 ** (power_dbm / 10.0)
    best = p.max(axis=axis)
    with np.errstate(divide="ignore"):
        sinr = 10.0 * np.log10(best / (p.sum(axis=axis) - best + noise_mw(band)))
    return sinr, p.argmax(axis=axis)


def sinr_reference(
    city: City, spec: MapSpec, grid: VolumeGrid, horizon: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Float64 numpy evaluation of the same model at area-local pixels ``(rows[i], cols[i])``.

    ``horizon``: ``(n_sites, area rows, area cols)``. Returns SINR (dB) and serving cell, each of shape
    ``(n_bands, nz, n_points)``. Slow; for tests and for documentation of the model.
    """
    a = grid.area
    rows, cols = np.asarray(rows), np.asarray(cols)
    rr = (rows + a.row0)[None]
    cc = (cols + a.col0)[None]
    z = grid.z.astype(np.float64)[:, None]
    hor = np.broadcast_to(horizon[:, rows, cols].astype(np.float64)[:, None, :],
                          (horizon.shape[0], grid.nz, len(rows)))
    inside = z < city.dsm[rr, cc].astype(np.float64)
    sinr = np.empty((len(spec.bands), grid.nz, len(rows)))
    serv = np.empty((len(spec.bands), grid.nz, len(rows)), np.int16)
    for b, band in enumerate(spec.bands):
        sinr[b], serv[b] = sinr_of(cell_powers_dbm(city, spec, band, rr, cc, z, hor), band)
        sinr[b][inside] = np.nan
        serv[b][inside] = -1
    return sinr, serv
