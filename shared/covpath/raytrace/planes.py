"""Ray-traced planes: their grid, their storage beside the map, and covpath's model on the same cells.

A plane is a surface ``h`` metres above the ground over the map's area, cut into square cells of
``cell_m`` metres (5 m by default; cell ``(i, j)`` covers area pixels ``[i c, (i + 1) c) x [j c, (j + 1)
c)``). The ray tracer (:mod:`covpath.raytrace.solve`) returns each cell's path gain per map cell (the
mean over the cell's area of the received power per transmitted power, antenna patterns included) and
the mesh's line of sight at the cell's centre; covpath's model is evaluated on the same cells as the
mean of its linear received power over ``samples x samples`` points spread evenly across the cell
(3 x 3 by default; its LoS state at the centre). Altitudes are the pixel's ground plus ``h``.

A cell is *valid* at a height when every pixel it covers has its surface below the plane (cells cut by
a building are left out of every comparison: the ray tracer's mean over them counts the inside).

From per-cell powers ``P_k = P_tx,k + 10 log10(g_k)`` (dBm) both sides take the same SINR
(docs/design.md 2.5): ``SINR = P_serv / (sum_{k != serv} P_k + N)``, serving cell the strongest.

Storage: ``raytrace/<key>/`` under the store root, ``key`` a hash of what the ray tracer sees (city, area,
antennas, the band's radio fields, not its path-loss model: a calibrated map reads its original's
planes): ``path_gain`` (height, cell, y, x) float32,
``los`` (height, cell, y, x) bool, ``valid`` (height, y, x) bool, ``sinr`` (height, y, x) float32 dB and
``serving`` (height, y, x) int16, attrs: the settings, heights, cell ids, tx powers, solver versions and
timings; ``complete`` is written last.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator

from covpath import _kernels
from covpath.bands import BandConfig
from covpath.city import City
from covpath.errors import InvalidInput, NotFound
from covpath.frozen import Frozen
from covpath.volume import Links, MapSpec, cell_tx_power, cells_of, links_at, sinr_of

MAX_HEIGHTS = 8
MAX_VALUES = 200_000_000
"""Largest ``heights x cells x plane cells`` of one solve (800 MB of float32 path gains)."""


class RaytraceSettings(Frozen):
    """How the planes are ray traced (docs/raytrace.md)."""

    heights: tuple[Annotated[float, Field(ge=1.5, le=500.0)], ...] = Field(
        default=(30.0, 60.0, 90.0), min_length=1, max_length=MAX_HEIGHTS,
        description="plane heights above ground, m")
    rays: Annotated[int, Field(ge=1_000, le=10**9, description="rays shot per transmitter")] = 10**7
    depth: Annotated[int, Field(ge=0, le=6, description="reflections per path")] = 2
    cell_m: Annotated[int, Field(ge=1, le=50)] = 5
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 42
    min_height_m: Annotated[float, Field(ge=0.0, le=20.0, description="mesh: lowest building")] = 2.0
    step_m: Annotated[float, Field(gt=0.0, le=20.0, description="mesh: roof regions' height step")] = 1.0
    terrain_cell_m: Annotated[int, Field(ge=1, le=100, description="mesh: terrain sample spacing")] = 10

    @field_validator("heights")
    @classmethod
    def _distinct(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(set(v)) != len(v):
            raise ValueError("heights must be distinct")
        return tuple(sorted(v))


@dataclass(frozen=True)
class PlaneGrid:
    """The cells of the planes over a map's area: ``ny x nx`` cells of ``cell_m`` m from DSM pixel
    ``(row0, col0)``."""

    row0: int
    col0: int
    ny: int
    nx: int
    cell_m: int

    @classmethod
    def of_map(cls, spec: MapSpec, cell_m: int) -> PlaneGrid:
        """Whole cells over ``spec``'s area (a partial last row or column of cells is left out)."""
        a = spec.area
        ny, nx = a.shape[0] // cell_m, a.shape[1] // cell_m
        if ny < 1 or nx < 1:
            raise InvalidInput(f"the area ({a.shape[1]} x {a.shape[0]} m) holds no {cell_m} m cell", "cell_m")
        return cls(a.row0, a.col0, ny, nx, cell_m)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """DSM pixel ``(rows, cols)`` of the cell centres, ``(ny, nx)`` each (the pixel at or just past the
        middle of an even cell)."""
        r = self.row0 + self.cell_m * np.arange(self.ny) + self.cell_m // 2
        c = self.col0 + self.cell_m * np.arange(self.nx) + self.cell_m // 2
        return np.meshgrid(r, c, indexing="ij")

    def samples(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """DSM pixel ``(rows, cols)`` of ``n x n`` points per cell, ``(ny, nx, n * n)`` each."""
        off = np.unique(np.floor((np.arange(n) + 0.5) * self.cell_m / n).astype(np.int64))
        rr = self.row0 + self.cell_m * np.arange(self.ny)[:, None] + off[None, :]
        cc = self.col0 + self.cell_m * np.arange(self.nx)[:, None] + off[None, :]
        r = np.broadcast_to(rr[:, None, :, None], (self.ny, self.nx, len(off), len(off)))
        c = np.broadcast_to(cc[None, :, None, :], (self.ny, self.nx, len(off), len(off)))
        return r.reshape(self.ny, self.nx, -1), c.reshape(self.ny, self.nx, -1)

    def valid(self, city: City, heights: tuple[float, ...]) -> np.ndarray:
        """``(H, ny, nx)``: every pixel of the cell has its surface below ``ground + h``."""
        c = self.cell_m
        sl = (slice(self.row0, self.row0 + self.ny * c), slice(self.col0, self.col0 + self.nx * c))
        top = (city.dsm[sl] - city.ground[sl]).reshape(self.ny, c, self.nx, c)
        clear = top.max(axis=(1, 3))
        return np.stack([clear < h for h in heights])


@dataclass(frozen=True)
class RaytracedPlanes:
    """What :func:`covpath.raytrace.solve.raytrace` computed for one band: see the module docstring."""

    band: BandConfig
    settings: RaytraceSettings
    grid: PlaneGrid
    cell_ids: tuple[str, ...]
    tx_dbm: np.ndarray  # (K,)
    path_gain: np.ndarray  # (H, K, ny, nx) linear
    los: np.ndarray  # (H, K, ny, nx) bool, the mesh's LoS at the cell centre
    valid: np.ndarray  # (H, ny, nx)
    info: dict[str, Any] = field(default_factory=dict)

    def power_dbm(self) -> np.ndarray:
        """``(H, K, ny, nx)`` received power per cell, dBm (``-inf`` where no ray arrived)."""
        with np.errstate(divide="ignore"):
            return self.tx_dbm[None, :, None, None] + 10.0 * np.log10(self.path_gain.astype(np.float64))

    def sinr(self) -> tuple[np.ndarray, np.ndarray]:
        """``(H, ny, nx)`` SINR (dB) and serving cell from the ray-traced powers."""
        return sinr_of(self.power_dbm(), self.band, axis=1)


RADIO_FIELDS = ("fc_ghz", "bandwidth_mhz", "tx_power_dbm", "noise_figure_db", "g_max_dbi")
"""The band fields the ray tracer depends on (not the path-loss model's)."""


def planes_key(spec: MapSpec, band: BandConfig) -> str:
    """Where the planes of ``band`` over ``spec``'s area live: a hash of what the ray tracer sees (city,
    area, antennas, the band's radio fields), so a calibrated map finds its original's planes."""
    blob = {"city_id": spec.city_id, "area": spec.area.model_dump(), "antenna": spec.antenna.model_dump(),
            "band": {k: getattr(band, k) for k in ("id", *RADIO_FIELDS)}}
    return hashlib.sha256(b"covpath-raytrace-v1" + json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


def _group(store: Any, spec: MapSpec, band: BandConfig, create: bool = False) -> Any:  # noqa: ANN401
    path = f"raytrace/{planes_key(spec, band)}"
    if create:
        return store.root.require_group(path)
    if path not in store.root or not store.root[path].attrs.get("complete"):
        raise NotFound(f"no ray-traced planes of band {band.id!r} over this map: run covpath raytrace",
                       "band")
    return store.root[path]


def save_planes(store: Any, spec: MapSpec, planes: RaytracedPlanes) -> None:  # noqa: ANN401 - Store
    """Write ``planes`` for ``spec``'s map (replacing earlier planes of the band; ``complete`` last)."""
    g = _group(store, spec, planes.band, create=True)
    g.attrs["complete"] = False
    sinr, serving = planes.sinr()
    arrays = {"path_gain": planes.path_gain.astype(np.float32), "los": planes.los, "valid": planes.valid,
              "sinr": sinr.astype(np.float32), "serving": serving.astype(np.int16)}
    for name, arr in arrays.items():
        a = g.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=arr.shape, overwrite=True)
        a[...] = arr
    gr = planes.grid
    g.attrs.update({
        "map_id": spec.map_id, "band": planes.band.model_dump(mode="json"),
        "settings": planes.settings.model_dump(mode="json"),
        "grid": {"row0": gr.row0, "col0": gr.col0, "ny": gr.ny, "nx": gr.nx, "cell_m": gr.cell_m},
        "cell_ids": list(planes.cell_ids), "tx_dbm": [float(v) for v in planes.tx_dbm], "info": planes.info,
    })
    g.attrs["complete"] = True


def load_planes(store: Any, spec: MapSpec, band_id: str) -> RaytracedPlanes:  # noqa: ANN401 - Store
    """The stored planes of ``band_id`` over ``spec``'s map (``NotFound`` when there are none)."""
    try:
        band = spec.band(band_id)
    except KeyError:
        raise NotFound(f"the map has no band {band_id!r}; it has {[b.id for b in spec.bands]}",
                       "band") from None
    g = _group(store, spec, band)
    at = g.attrs
    return RaytracedPlanes(
        band=BandConfig.model_validate(at["band"]), settings=RaytraceSettings.model_validate(at["settings"]),
        grid=PlaneGrid(**at["grid"]), cell_ids=tuple(at["cell_ids"]), tx_dbm=np.array(at["tx_dbm"]),
        path_gain=g["path_gain"][...], los=g["los"][...], valid=g["valid"][...], info=dict(at["info"]),
    )


def _horizons_at(city: City, *points: tuple[np.ndarray, np.ndarray]) -> list[np.ndarray]:
    """Horizon heights ``(n_sites, *rows.shape)`` at each ``(rows, cols)`` of DSM pixels, computed once over
    the bounding box of all of them."""
    r0 = min(int(r.min()) for r, _ in points)
    r1 = max(int(r.max()) for r, _ in points) + 1
    c0 = min(int(c.min()) for _, c in points)
    c1 = max(int(c.max()) for _, c in points) + 1
    hor = _kernels.horizon_maps(city.dsm, city.site_grid(), r0, r1, c0, c1)
    return [hor[:, r - r0, c - c0] for r, c in points]


HORIZON_FLOATS = 50_000_000
"""Horizon heights held at once while evaluating the model on the planes (200 MB)."""


def model_links(
    city: City, spec: MapSpec, band: BandConfig, grid: PlaneGrid, heights: tuple[float, ...],
    samples: int = 3,
) -> Iterator[tuple[int, slice, Links, np.ndarray]]:
    """covpath's links on the planes (the exact model at 1 m: no far field, whatever the map's
    ``resolution_m``), a strip of cell rows at a time so that the horizons held stay under
    :data:`HORIZON_FLOATS`: yields ``(height index, cell-row slice, links (K, rows, nx, samples^2), LoS at
    the cell centres (K, rows, nx))``."""
    rs, cs = grid.samples(samples)
    rc, cc = grid.centres()
    sites = cells_of(city, spec.antenna).site
    strip = max(1, HORIZON_FLOATS // (len(city.meta.sites) * grid.cell_m * grid.cell_m * grid.nx))
    for i0 in range(0, grid.ny, strip):
        sl = slice(i0, min(i0 + strip, grid.ny))
        r, c = rs[sl], cs[sl]
        hor, hor_c = _horizons_at(city, (r, c), (rc[sl], cc[sl]))
        hor_c = hor_c[sites]
        g = city.ground[r, c].astype(np.float64)
        gc = city.ground[rc[sl], cc[sl]].astype(np.float64)
        for h, hh in enumerate(heights):
            yield h, sl, links_at(city, spec, band, r, c, g + hh, hor), (gc + hh)[None] >= hor_c


def model_powers_dbm(
    city: City, spec: MapSpec, band: BandConfig, grid: PlaneGrid, heights: tuple[float, ...],
    samples: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """covpath's per-cell power on the planes under ``band``'s model: ``(H, K, ny, nx)`` dBm (the linear
    mean over the samples) and its LoS state at the cell centres ``(H, K, ny, nx)``."""
    k = len(cells_of(city, spec.antenna).site)
    out = np.empty((len(heights), k, grid.ny, grid.nx))
    los = np.empty((len(heights), k, grid.ny, grid.nx), bool)
    for h, sl, links, los_c in model_links(city, spec, band, grid, heights, samples):
        with np.errstate(divide="ignore"):
            out[h, :, sl] = 10.0 * np.log10(np.mean(10.0 ** (links.power_dbm(band) / 10.0), axis=-1))
        los[h, :, sl] = los_c
    return out, los


def cell_tx_dbm(city: City, spec: MapSpec, band: BandConfig) -> np.ndarray:
    """Tx power (dBm) of every cell in ``band`` (``-inf`` where off)."""
    return cell_tx_power(city, cells_of(city, spec.antenna), (band,))[0]
