"""The read model of a built map: metadata, band volumes read chunk by chunk, flight limits per column.

A :class:`CoverageMap` (from :meth:`covpath.store.Store.open_map`) answers what planning and queries ask:
the SINR and serving cell of columns (:meth:`CoverageMap.columns`, reading only the chunks they touch,
through a byte-bounded LRU of decoded chunks), a path profile between two points, a point, a horizontal
slice, the per-height summary, and the flight limits of docs/design.md 2.7 at any grid point
(:meth:`CoverageMap.column_limits`: ground, surface, the guard floor and the ceiling, see
:mod:`covpath.profile`). :meth:`CoverageMap.volume` decodes a whole band, for the evaluation.
"""

from __future__ import annotations

import functools
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import zarr

from covpath._path_kernels import zyx_to_yxz
from covpath.city import City
from covpath.crs import from_lonlat
from covpath.errors import InvalidInput, NotFound, OutsideArea
from covpath.profile import (
    DEFAULT_CONSTRAINTS,
    FlightConstraints,
    Profile,
    guard_surface,
    sample_polyline,
    sample_segment,
)
from covpath.volume import MapSpec, coarse_rasters

if TYPE_CHECKING:
    from covpath.airspace.space import Airspace
    from covpath.request import Position


_BATCH = 8
"""Chunks a read decodes side by side at most (a batch's chunks are held until it is copied out)."""


@functools.cache
def _pool() -> ThreadPoolExecutor:
    """The threads that decode a read's missing chunks side by side: one per core this process may run
    on, at most 4 (in bursts, beside ``COVPATH_WORKER_THREADS``' numba threads)."""
    n = min(4, len(os.sched_getaffinity(0)))
    return ThreadPoolExecutor(max_workers=n, thread_name_prefix="covpath-chunks")


os.register_at_fork(after_in_child=_pool.cache_clear)  # a forked child (a prefork worker) has no threads


SURFACE_BLOCK = 32
"""Pixels per side of the blocks :meth:`CoverageMap.highest_surface` takes maxima over."""


@dataclass
class CoverageMap:
    """A complete map: metadata plus band volumes read chunk by chunk, on demand.

    Positions are grid coordinates ``(col, row)`` of the city (see :mod:`covpath.city`); altitudes are
    metres in the city's vertical datum. A point, a column, a path profile or a corridor reads only the
    chunks it touches; decoded chunks (transposed to ``(y, x, z)`` so that a column is contiguous) stay in
    a least-recently-used cache of at most ``cache_bytes`` (the chunk used last always stays).
    :meth:`volume` decodes a whole band at once, for work that reads all of it (the evaluation).
    """

    group: zarr.Group
    map_id: str
    city: City
    spec: MapSpec
    z0: float
    nz: int
    cache_bytes: int = 512 * 2**20
    _vol: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)
    _chunks: OrderedDict = field(default_factory=OrderedDict, repr=False)
    _chunk_bytes: int = 0
    _arrays: dict[str, zarr.Array] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    loads: int = 0  # chunks decoded so far
    on_load: Callable[[], None] | None = field(default=None, repr=False)  # called per chunk decoded

    @property
    def area(self):  # noqa: ANN201 - Area
        return self.spec.area

    @property
    def z(self) -> np.ndarray:
        return (self.z0 + np.arange(self.nz)).astype(np.float32)

    @property
    def bands(self) -> tuple[str, ...]:
        return tuple(b.id for b in self.spec.bands)

    @property
    def attrs(self) -> dict[str, Any]:
        return dict(self.group.attrs)

    @functools.cached_property
    def _surface_blocks(self) -> np.ndarray:
        """The highest DSM value of each :data:`SURFACE_BLOCK` x :data:`SURFACE_BLOCK` pixel block."""
        dsm = self.city.dsm
        b = SURFACE_BLOCK
        ny, nx = -(-dsm.shape[0] // b), -(-dsm.shape[1] // b)
        padded = np.full((ny * b, nx * b), -np.inf, np.float32)
        padded[: dsm.shape[0], : dsm.shape[1]] = dsm
        return padded.reshape(ny, b, nx, b).max(axis=(1, 3))

    def highest_surface(self, rows: np.ndarray, cols: np.ndarray, margin_px: int) -> float:
        """The highest surface (DSM, m in the map's vertical datum) in the bounding box of the pixels
        ``(rows, cols)`` widened by ``margin_px``, by whole :data:`SURFACE_BLOCK` blocks: an upper bound of
        every surface a vehicle flying straight between any two of them, ``margin_px`` wide, passes over
        (what a return-to-home height must clear). Microseconds once the block maxima exist."""
        b = SURFACE_BLOCK
        blocks = self._surface_blocks
        r0 = max(0, (int(np.min(rows)) - margin_px) // b)
        c0 = max(0, (int(np.min(cols)) - margin_px) // b)
        r1 = min(blocks.shape[0], (int(np.max(rows)) + margin_px) // b + 1)
        c1 = min(blocks.shape[1], (int(np.max(cols)) + margin_px) // b + 1)
        return float(blocks[r0:r1, c0:c1].max())

    @functools.cached_property
    def cells(self) -> tuple[str, ...]:
        """The cell ids, in the order of the ``serving`` indices."""
        return tuple(str(c) for c in self.group.attrs.get("cells", []))

    def _band(self, band: str) -> str:
        if band not in self.bands:
            raise NotFound(f"map {self.map_id} has no band {band!r}; it has {list(self.bands)}", "band")
        return band

    def _array(self, band: str, name: str) -> zarr.Array:
        """The band's zarr array ``name`` (``sinr``, ``serving``, ``stats``), opened once: opening one
        reads its metadata from the store (~1.5 ms), which a warm read would otherwise pay per call."""
        key = f"{band}/{name}"
        arr = self._arrays.get(key)
        if arr is None:
            arr = self._arrays[key] = self.group[key]
        return arr

    def volume(self, band: str) -> tuple[np.ndarray, np.ndarray]:
        """``(sinr, serving)`` of ``band`` as whole in-memory ``(y, x, z)`` arrays (decoded once)."""
        band = self._band(band)
        if band not in self._vol:
            # numpy's transposing copy, not zyx_to_yxz: on a whole band (1000 x 1000 columns) it is the
            # faster one (115 against 273 ms; a row no longer fits in cache), unlike on a 128 x 128 chunk
            s = np.ascontiguousarray(np.transpose(self._array(band, "sinr")[...], (1, 2, 0)))
            v = np.ascontiguousarray(np.transpose(self._array(band, "serving")[...], (1, 2, 0)))
            s.setflags(write=False)
            v.setflags(write=False)
            self._vol[band] = (s, v)
        return self._vol[band]

    @property
    def res(self) -> int:
        """Horizontal voxel size (m): a voxel column covers ``res`` x ``res`` pixels of the city."""
        return int(self.spec.resolution_m)

    @property
    def chunk(self) -> int:
        """Edge (columns) of the stored chunks."""
        return int(self._array(self.bands[0], "sinr").chunks[1])

    def _cached(self, key: tuple[str, int, int]) -> tuple[np.ndarray, np.ndarray] | None:
        with self._lock:
            got = self._chunks.get(key)
            if got is not None:
                self._chunks.move_to_end(key)
            return got

    def _decode(self, key: tuple[str, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Chunk ``key`` = (band, chunk row, chunk col) read and decoded, column-major ``(y, x, z)``."""
        band, ci, cj = key
        c = self.chunk
        _nz, ny, nx = self._array(band, "sinr").shape
        sel = (slice(None), slice(ci * c, min(ci * c + c, ny)), slice(cj * c, min(cj * c + c, nx)))
        s = zyx_to_yxz(self._array(band, "sinr")[sel].view(np.uint16)).view(np.float16)
        return s, zyx_to_yxz(self._array(band, "serving")[sel])

    def _keep(self, key: tuple[str, int, int], sv: tuple[np.ndarray, np.ndarray]) -> None:
        with self._lock:
            self.loads += 1
            if key not in self._chunks:
                self._chunks[key] = sv
                self._chunk_bytes += sv[0].nbytes + sv[1].nbytes
            while len(self._chunks) > 1 and self._chunk_bytes > self.cache_bytes:
                _k, (os_, ov) = self._chunks.popitem(last=False)
                self._chunk_bytes -= os_.nbytes + ov.nbytes
        if self.on_load is not None:
            self.on_load()

    def _chunks_of(self, keys: list[tuple[str, int, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """The decoded chunks ``keys``, from the cache or decoded, those missing side by side (the read and
        the Blosc and layout decoding release the GIL): a 4 km ``caa3d`` corridor decodes ~140."""
        got = [self._cached(k) for k in keys]
        missing = [i for i, g in enumerate(got) if g is None]
        decoded = (_pool().map(self._decode, [keys[i] for i in missing]) if len(missing) > 1
                   else [self._decode(keys[i]) for i in missing])
        for i, sv in zip(missing, decoded, strict=True):
            self._keep(keys[i], sv)
            got[i] = sv
        return got  # type: ignore[return-value]

    def columns(self, band: str, ri: np.ndarray, ci: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SINR and serving cell ``(n, nz)`` at area-local pixels ``(ri, ci)`` (1 m), from their chunks.

        With ``resolution_m`` > 1 a pixel reads the voxel column that covers it."""
        return self._gather(band, ri, ci, None)

    def voxels(self, band: str, ri: np.ndarray, ci: np.ndarray,
               k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SINR and serving cell ``(n,)`` of the voxels at area-local pixels ``(ri, ci)`` and levels ``k``
        (one value per point: a path's samples read no whole columns)."""
        return self._gather(band, ri, ci, np.asarray(k, np.int64))

    def at_points(self, band: str, cols: np.ndarray, rows: np.ndarray,
                  z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SINR and serving cell ``(n,)`` of the voxels nearest to grid points ``(cols, rows)`` at altitudes
        ``z``, clipped to the area and the volume (a track's samples: a point off the area reads its
        edge)."""
        a = self.area
        ri = np.clip(np.rint(np.asarray(rows, np.float64)).astype(np.int64) - a.row0, 0, a.shape[0] - 1)
        ci = np.clip(np.rint(np.asarray(cols, np.float64)).astype(np.int64) - a.col0, 0, a.shape[1] - 1)
        k = np.clip(np.rint(np.asarray(z, np.float64) - self.z0).astype(np.int64), 0, self.nz - 1)
        return self.voxels(band, ri, ci, k)

    def _gather(self, band: str, ri: np.ndarray, ci: np.ndarray,
                k: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        band = self._band(band)
        ri = np.asarray(ri, np.int64) // self.res
        ci = np.asarray(ci, np.int64) // self.res
        if band in self._vol:
            s, v = self._vol[band]
            return (s[ri, ci], v[ri, ci]) if k is None else (s[ri, ci, k], v[ri, ci, k])
        c = self.chunk
        arr = self._array(band, "serving")
        shape = (ri.shape[0], self.nz) if k is None else (ri.shape[0],)
        sinr = np.empty(shape, np.float16)
        serv = np.empty(shape, arr.dtype)
        key = (ri // c) * (1 << 20) + ci // c
        order = np.argsort(key, kind="stable")  # the points chunk by chunk: each chunk is read once
        ks = key[order]
        cut = np.flatnonzero(np.diff(ks)) + 1
        groups = np.split(order, cut) if order.shape[0] else []
        for g0 in range(0, len(groups), _BATCH):
            batch = groups[g0 : g0 + _BATCH]
            qs = [int(key[at[0]]) for at in batch]
            for at, (s, v) in zip(batch, self._chunks_of([(band, q >> 20, q & ((1 << 20) - 1)) for q in qs]),
                                  strict=True):
                lr, lc = ri[at] % c, ci[at] % c
                if k is None:
                    sinr[at] = s[lr, lc]
                    serv[at] = v[lr, lc]
                else:
                    sinr[at] = s[lr, lc, k[at]]
                    serv[at] = v[lr, lc, k[at]]
        return sinr, serv

    @property
    def nbytes(self) -> int:
        """Bytes held by decoded volumes and chunks."""
        return sum(s.nbytes + v.nbytes for s, v in self._vol.values()) + self._chunk_bytes

    def _local(self, cols: np.ndarray, rows: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        a = self.area
        ri = np.rint(np.asarray(rows, dtype=np.float64)).astype(np.int64) - a.row0
        ci = np.rint(np.asarray(cols, dtype=np.float64)).astype(np.int64) - a.col0
        ny, nx = a.shape
        bad = (ri < 0) | (ri >= ny) | (ci < 0) | (ci >= nx)
        if bad.any():
            k = int(np.argmax(bad))
            x, y = self.city.grid_to_xy(np.atleast_1d(cols)[k], np.atleast_1d(rows)[k])
            raise OutsideArea(f"({float(x):.1f}, {float(y):.1f}) is outside the map's area", what)
        return ri, ci

    def locate(self, pos: Position, name: str) -> tuple[float, float]:
        """Grid coordinates ``(col, row)`` of a position (map x/y or WGS84 lon/lat); :class:`OutsideArea`
        naming ``name`` when outside the map's area."""
        city = self.city
        if pos.lon is not None:
            epsg = city.meta.crs_epsg
            if epsg is None:
                raise InvalidInput("this map has a local grid without CRS: give x, y", f"{name}.lon")
            x, y = (float(v) for v in from_lonlat(int(epsg), pos.lon, pos.lat))
        else:
            x, y = float(pos.x), float(pos.y)
        col, row = (float(v) for v in city.xy_to_grid(x, y))
        a = self.area
        ri, ci = int(np.rint(row)) - a.row0, int(np.rint(col)) - a.col0
        ny, nx = a.shape
        if not (0 <= ri < ny and 0 <= ci < nx):
            x0, y1 = (float(v) for v in city.grid_to_xy(a.col0 - 0.5, a.row0 - 0.5))
            x1, y0 = (float(v) for v in city.grid_to_xy(a.col1 - 0.5, a.row1 - 0.5))
            where = f"({pos.lon}, {pos.lat}) -> " if pos.lon is not None else ""
            raise OutsideArea(
                f"{where}(x, y) = ({x:.1f}, {y:.1f}) is outside the map's area "
                f"x in [{x0:.1f}, {x1:.1f}], y in [{y0:.1f}, {y1:.1f}]",
                name,
            )
        return col, row

    def column_limits(
        self, cols: np.ndarray, rows: np.ndarray, constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
        airspace: Airspace | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(ground, surface, floor, ceiling)`` at grid points (docs/design.md 2.7, covpath.profile), with
        the geozones of ``airspace`` taken out (:meth:`covpath.airspace.space.Airspace.apply`)."""
        cols = np.atleast_1d(np.asarray(cols, dtype=np.float64))
        rows = np.atleast_1d(np.asarray(rows, dtype=np.float64))
        ri = np.rint(rows).astype(np.int64)
        ci = np.rint(cols).astype(np.int64)
        ground = self.city.ground[ri, ci]
        surface = self.city.dsm[ri, ci]
        guard = guard_surface(self.city.dsm, rows, cols, constraints.guard)
        floor = np.maximum(ground + constraints.min_agl, guard + constraints.guard).astype(np.float32)
        ceiling = (ground + constraints.ceiling_agl).astype(np.float32)
        if airspace:
            floor, ceiling, _ = airspace.apply(cols, rows, floor, ceiling)
        return ground, surface, floor, ceiling

    def profile(
        self,
        band: str,
        start: tuple[float, float],
        goal: tuple[float, float],
        constraints: FlightConstraints = DEFAULT_CONSTRAINTS,
        airspace: Airspace | None = None,
        via: tuple[tuple[float, float], ...] = (),
    ) -> Profile:
        """The path profile of ``band`` from ``start`` to ``goal`` (grid coordinates ``(col, row)``),
        through the grid points ``via`` when given (a route: :func:`covpath.profile.sample_polyline`),
        with the geozones of ``airspace`` taken out of the feasible heights."""
        self._band(band)
        self._local(np.array([start[0]]), np.array([start[1]]), "start")
        self._local(np.array([goal[0]]), np.array([goal[1]]), "goal")
        if via:
            cols, rows, step = sample_polyline([start, *via, goal])
            ri, ci = self._local(cols, rows, "route")
        else:
            cols, rows, step = sample_segment(start, goal)
            ri, ci = self._local(cols, rows, "goal")
        ground, surface, floor, ceiling = self.column_limits(cols, rows, constraints, airspace)
        sinr, serv = self.columns(band, ri, ci)
        return Profile(
            cols=cols, rows=rows, step=step, z=self.z, sinr=sinr, serving=serv,
            ground=ground, surface=surface, floor=floor, ceiling=ceiling,
        )

    def point(self, band: str, col: float, row: float, z: float) -> tuple[float, int]:
        """SINR (dB; NaN inside the surface) and serving cell at the voxel nearest ``(col, row, z)``."""
        self._band(band)
        ri, ci = self._local(np.array([col]), np.array([row]), "position")
        k = int(round(float(z) - self.z0))
        if not 0 <= k < self.nz:
            top = self.z0 + self.nz - 1
            raise OutsideArea(f"altitude {z} m is outside the volume [{self.z0}, {top}]", "z")
        sinr, serv = self.columns(band, ri, ci)
        return float(sinr[0, k]), int(serv[0, k])

    @functools.cached_property
    def column_ground(self) -> np.ndarray:
        """Ground (m) of every voxel column of the area, ``(rows, cols)`` of columns: the city's ground at
        1 m, the columns' mean ground (:func:`covpath.volume.coarse_rasters`) at ``resolution_m`` > 1."""
        a, r = self.area, self.res
        if r == 1:
            return self.city.ground[a.row0 : a.row1, a.col0 : a.col1]
        ny, nx = -(-a.shape[0] // r), -(-a.shape[1] // r)
        return coarse_rasters(self.city, r)[1][a.row0 // r : a.row0 // r + ny, a.col0 // r : a.col0 // r + nx]

    def horizontal_slice(self, band: str, agl: float | None = None, *, amsl: float | None = None,
                         array: str = "sinr") -> np.ndarray:
        """``array`` (``"sinr"``: dB, NaN inside surfaces; ``"serving"``: cell index, -1 inside) over the
        area at ``agl`` m above the ground of each column, or at the altitude ``amsl`` (the level nearest
        to it; exactly one of the two)."""
        band = self._band(band)
        if (agl is None) == (amsl is None):
            raise InvalidInput("give a height above ground or an altitude, not both", "agl")
        which = {"sinr": 0, "serving": 1}[array]
        _nz, ny, nx = self._array(band, array).shape
        if amsl is not None:
            k = np.full((ny, nx), int(np.clip(np.rint(amsl - self.z0), 0, self.nz - 1)), np.int64)
        else:
            k = np.clip(np.rint(self.column_ground + agl - self.z0).astype(np.int64), 0, self.nz - 1)
        if band in self._vol:
            return np.take_along_axis(self._vol[band][which], k[:, :, None], axis=2)[:, :, 0]
        arr = self._array(band, array)
        out = np.empty(k.shape, arr.dtype)
        c = self.chunk
        for r0 in range(0, k.shape[0], c):  # chunk by chunk, through zarr only (the cache stays as it is)
            for c0 in range(0, k.shape[1], c):
                blk = arr[:, r0 : r0 + c, c0 : c0 + c]
                kk = k[r0 : r0 + c, c0 : c0 + c]
                out[r0 : r0 + c, c0 : c0 + c] = np.take_along_axis(blk, kk[None], axis=0)[0]
        return out

    def height_summary(self, band: str) -> list[dict[str, float]]:
        """Per height above ground (1 m bins): voxel count, mean SINR (dB) and outage share."""
        st = self._array(self._band(band), "stats")[...].sum(axis=0)
        out = []
        for h in range(st.shape[0]):
            n = st[h, 1]
            if n > 0:
                out.append({"agl": float(h), "voxels": int(n), "mean_sinr_db": float(st[h, 0] / n),
                            "outage_share": float(st[h, 2] / n)})
        return out

    def info(self) -> dict[str, Any]:
        """JSON-ready metadata."""
        at = self.attrs
        return {
            "map_id": self.map_id,
            "city_id": self.spec.city_id,
            "city": self.city.meta.name,
            "bands": [b.model_dump(mode="json") for b in self.spec.bands],
            "antenna": self.spec.antenna.model_dump(mode="json"),
            "area": self.area.model_dump(),
            "grid": {"z0": self.z0, "nz": self.nz, "dz": 1.0, "resolution_m": self.res,
                     "shape": list(self._array(self.bands[0], "sinr").shape),
                     "transform": at["transform"], "crs_epsg": at["crs_epsg"]},
            "cells": at.get("cells", []),
            "model_version": self.spec.model_version,
            "timings": at.get("timings", {}),
        }

