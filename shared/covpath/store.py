"""The zarr v3 store of cities and maps (docs/design.md 3): its layout and the build pipeline of a map.

A built map is read through :class:`covpath.coverage.CoverageMap` (:meth:`Store.open_map`).

Layout under the store root (a local folder, or any fsspec URL such as ``s3://bucket/prefix``)::

    cities/<city_id>/       dsm, ground (y, x) float32; attrs: meta (CityMeta JSON)
    zones/<zone_set_id>/    attrs: zones (ZoneSet JSON, covpath.airspace.zones)
    maps/<map_id>/          dsm, ground (y, x) of the whole city (horizons are computed inside each tile);
                            <band>/sinr (z, y, x) float16 dB, NaN inside the surface;
                            <band>/serving (z, y, x) int8 (int16 above 127 cells), -1 inside;
                            <band>/stats (tile, agl, 3) float64 per-tile sums for per-height summaries;
                            attrs: spec, city meta, z0, nz, dz, transform, crs, area, model version,
                            input digests, timings and ``complete`` (written last)

SINR is stored as float16: its rounding error is at most 2^-11 relative, i.e. <= 0.016 dB below
32 dB and <= 0.031 dB below 64 dB (SINR above 64 dB occurs only within metres of an antenna), which
with the kernel's < 0.001 dB keeps the stored volume within docs/design.md 2.6's 0.05 dB of float64. It halves
the bytes to write, to move and to hold in memory. Compression: Blosc lz4 with byte shuffle.

Volumes are chunked ``(nz, c, c)`` with ``c = min(tile, 128)``: a chunk holds whole columns, which is
what path profiles read, and a tile of the build (512 columns square by default) writes exactly its own
chunks, so tiles are independent and idempotent and can run in any order, in parallel, in different
processes or machines over a shared store. A map whose
``complete`` attribute is not true is never opened as a map (:class:`~covpath.errors.MapNotReady`).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from covpath import _kernels
from covpath.airspace.zones import ZoneSet
from covpath.city import CONTENT_ID, City, CityMeta
from covpath.coverage import CoverageMap
from covpath.crs import cf_grid_mapping
from covpath.errors import InvalidInput, MapNotReady, NotFound
from covpath.metrics import OUTAGE_DB
from covpath.volume import MapSpec, TileContext, VolumeGrid, cells_of, check_map_cost

_CODEC = BloscCodec(cname="lz4", clevel=5, shuffle="shuffle")
_ARRAY_CONFIG = {"write_empty_chunks": True}

_VARIABLE_ATTRS: dict[str, dict[str, Any]] = {
    "sinr": {"long_name": "SINR", "units": "dB", "description": "NaN inside the surface (buildings, ground)"},
    "serving": {"long_name": "serving cell: index into the map's 'cells' attribute",
                "description": "-1 inside the surface"},
    "dsm": {"long_name": "surface height (buildings included)", "units": "m"},
    "ground": {"long_name": "terrain height", "units": "m"},
}
_COORD_ATTRS: dict[str, dict[str, Any]] = {
    "x": {"standard_name": "projection_x_coordinate", "long_name": "x of the cell centre (map CRS)",
          "units": "m", "axis": "X"},
    "y": {"standard_name": "projection_y_coordinate", "long_name": "y of the cell centre (map CRS)",
          "units": "m", "axis": "Y"},
    "z": {"standard_name": "altitude", "long_name": "altitude of the voxel (the heights' datum: AMSL for "
          "real data)", "units": "m", "axis": "Z", "positive": "up"},
}


def _grid_mapping(city: City) -> dict[str, Any]:
    return {} if city.meta.crs_epsg is None else {"grid_mapping": "spatial_ref"}


def _write_coords(g: zarr.Group, city: City, **coords: np.ndarray) -> None:
    """1D coordinate arrays named by their dimension, and the CF ``spatial_ref`` of the map CRS, so that
    ``xarray.open_zarr(store, group=...)`` gives labelled, georeferenced variables."""
    for name, values in coords.items():
        za = g.create_array(name, shape=values.shape, dtype="float64", chunks=values.shape, overwrite=True,
                            dimension_names=(name,), attributes=_COORD_ATTRS[name])
        za[...] = values
    if city.meta.crs_epsg is not None:
        ref = g.create_array("spatial_ref", shape=(), dtype="int32", overwrite=True, dimension_names=(),
                             attributes=cf_grid_mapping(city.meta.crs_epsg))
        ref[...] = 0


def _write_rasters(g: zarr.Group, city: City) -> None:
    """A city's ``dsm`` and ``ground`` (y, x) with their coordinates, in a city's or a map's group."""
    for name, arr in (("dsm", city.dsm), ("ground", city.ground)):
        za = g.create_array(name, shape=arr.shape, dtype="float32", chunks=(512, 512), compressors=_CODEC,
                            overwrite=True, dimension_names=("y", "x"),
                            attributes=_VARIABLE_ATTRS[name] | _grid_mapping(city))
        za[...] = arr
    rows, cols = city.dsm.shape
    _, _, c, _, _, f = city.meta.transform
    _write_coords(g, city, x=c + np.arange(cols) + 0.5, y=f - np.arange(rows) - 0.5)


def _add(acc: np.ndarray | None, part: np.ndarray) -> np.ndarray:
    return part if acc is None else acc + part


_WRITERS: dict[int, ThreadPoolExecutor] = {}
"""Per process (a pool's threads do not survive a fork): threads that issue zarr writes together."""


def _write_concurrently(writes: list[tuple[zarr.Array, tuple, np.ndarray]]) -> None:
    """Write several (array, selection, value) at once with zarr's public API: each write is a blocking
    ``arr[sel] = value`` from its own thread, and zarr encodes and stores their chunks concurrently."""
    pool = _WRITERS.get(os.getpid())
    if pool is None:
        pool = _WRITERS[os.getpid()] = ThreadPoolExecutor(max_workers=8, thread_name_prefix="covpath-write")
    for f in [pool.submit(arr.__setitem__, sel, val) for arr, sel, val in writes]:
        f.result()


_CONTENT_ID = re.compile(CONTENT_ID)
"""City and map ids (:data:`covpath.city.CONTENT_ID`): nothing else names a store path."""


def is_content_id(value: object) -> bool:
    """Whether ``value`` is a city or map id (so it can never name another path of the store)."""
    return isinstance(value, str) and _CONTENT_ID.fullmatch(value) is not None


class Store:
    """Cities and maps under one root (a local path or an fsspec URL)."""

    def __init__(self, url: str, storage_options: dict[str, Any] | None = None) -> None:
        self.url = str(url)
        self.storage_options = storage_options
        if "://" in self.url:
            self._store = zarr.storage.FsspecStore.from_url(self.url, storage_options=storage_options)
        else:
            self._store = zarr.storage.LocalStore(self.url)
        self.root = zarr.open_group(store=self._store, mode="a", zarr_format=3)
        # map id -> (group, spec, grid, city, arrays, tiles, TileContext) of the map being built
        self._build_ctx: dict[str, tuple] = {}

    # -- cities --------------------------------------------------------------------------------------
    def put_city(self, city: City) -> str:
        """Store ``city`` under its content address (a no-op when it is already there)."""
        cid = city.city_id
        path = f"cities/{cid}"
        if path in self.root and self.root[path].attrs.get("complete"):
            return cid
        g = self.root.require_group(path)
        _write_rasters(g, city)
        g.attrs.update({"meta": city.meta.model_dump(mode="json")})
        g.attrs["complete"] = True
        return cid

    def has_city(self, city_id: str) -> bool:
        """Whether a complete city ``city_id`` is stored (False for anything that is not an id)."""
        if not is_content_id(city_id):
            return False
        path = f"cities/{city_id}"
        return path in self.root and bool(self.root[path].attrs.get("complete"))

    def get_city(self, city_id: str) -> City:
        """The stored city ``city_id`` (``NotFound`` when absent)."""
        if not self.has_city(city_id):
            raise NotFound(f"no city {city_id!r}", "city")
        g = self.root[f"cities/{city_id}"]
        return City(CityMeta.model_validate(g.attrs["meta"]), g["dsm"][...], g["ground"][...])

    def list_cities(self) -> list[str]:
        """The ids of the stored cities (complete or not), sorted."""
        return sorted(k for k in self.root.require_group("cities").group_keys())

    def city_summary(self, city_id: str) -> dict[str, Any]:
        """``id``, ``name``, ``crs_epsg``, ``shape`` (rows, cols) and ``sites`` of a stored city, without
        reading its rasters."""
        g = self.root[f"cities/{city_id}"]
        meta = g.attrs.get("meta", {})
        return {"city_id": city_id, "name": meta.get("name"), "crs_epsg": meta.get("crs_epsg"),
                "shape": meta.get("shape"), "sites": len(meta.get("sites", [])),
                "complete": bool(g.attrs.get("complete"))}

    # -- zone sets -----------------------------------------------------------------------------------
    def put_zones(self, zones: ZoneSet) -> str:
        """Store a zone set under its content address (a no-op when it is already there)."""
        zid = zones.zone_set_id
        path = f"zones/{zid}"
        if path in self.root and self.root[path].attrs.get("complete"):
            return zid
        g = self.root.require_group(path)
        g.attrs.update({"zones": zones.model_dump(mode="json")})
        g.attrs["complete"] = True
        return zid

    def has_zones(self, zone_set_id: str) -> bool:
        """Whether a zone set ``zone_set_id`` is stored (False for anything that is not an id)."""
        if not is_content_id(zone_set_id):
            return False
        path = f"zones/{zone_set_id}"
        return path in self.root and bool(self.root[path].attrs.get("complete"))

    def get_zones(self, zone_set_id: str) -> ZoneSet:
        """The stored zone set ``zone_set_id`` (``NotFound`` when absent)."""
        if not self.has_zones(zone_set_id):
            raise NotFound(f"no zone set {zone_set_id!r}", "zones")
        return ZoneSet.model_validate(self.root[f"zones/{zone_set_id}"].attrs["zones"])

    def list_zones(self) -> list[str]:
        """The ids of the stored zone sets, sorted."""
        return sorted(k for k in self.root.require_group("zones").group_keys())

    # -- maps: build ---------------------------------------------------------------------------------
    def map_state(self, map_id: str) -> str:
        """``"missing"`` (also for anything that is not an id), ``"building"`` or ``"complete"``."""
        if not is_content_id(map_id):
            return "missing"
        path = f"maps/{map_id}"
        if path not in self.root:
            return "missing"
        return "complete" if self.root[path].attrs.get("complete") else "building"

    def create_map(self, city: City, spec: MapSpec) -> VolumeGrid:
        """Create the map group of ``spec`` (idempotent): the city rasters, empty arrays and attributes.

        Tiles are then computed by :meth:`build_tile` and the map closed by :meth:`finalize`.
        """
        if spec.city_id != city.city_id:
            raise InvalidInput("spec.city_id does not match the city", "city_id")
        check_map_cost(spec, len(city.meta.sites))  # the serving array holds at most MAX_CELLS cells
        a = spec.area
        if a.row1 > city.dsm.shape[0] or a.col1 > city.dsm.shape[1]:
            raise InvalidInput(f"{a} is not inside the DSM of shape {city.dsm.shape}", "area")
        map_id = spec.map_id
        grid = VolumeGrid.for_city(city, spec)
        path = f"maps/{map_id}"
        if path in self.root and self.root[path].attrs.get("created"):
            if self.root[path].attrs.get("abandoned"):  # asked for again: its build is wanted once more
                self.root[path].attrs["abandoned"] = False
            return grid
        t0 = time.perf_counter()
        g = self.root.require_group(path)
        _write_rasters(g, city)
        ny, nx = grid.columns_shape
        t = grid.chunk
        n_tiles = len(grid.tiles())
        cells = cells_of(city, spec.antenna)
        serving_dtype = "int8" if len(cells.ids) <= 127 else "int16"
        for band in spec.bands:
            bg = g.require_group(band.id)
            for name, dtype, fill in (("sinr", "float16", float("nan")), ("serving", serving_dtype, -1)):
                bg.create_array(
                    name,
                    shape=(grid.nz, ny, nx),
                    dtype=dtype,
                    chunks=(grid.nz, t, t),
                    compressors=_CODEC,
                    fill_value=fill,
                    config=_ARRAY_CONFIG,
                    overwrite=True,
                    dimension_names=("z", "y", "x"),
                    attributes=_VARIABLE_ATTRS[name] | _grid_mapping(city),
                )
            bg.create_array(
                "stats", shape=(n_tiles, grid.nz, 3), dtype="float64", chunks=(1, grid.nz, 3),
                fill_value=0.0, config=_ARRAY_CONFIG, overwrite=True, dimension_names=("tile", "z", "stat"),
                attributes={"long_name": "per tile and level: voxels above ground, sum of SINR (dB), voxels "
                                         "in outage"},
            )
            x0, y0 = city.meta.transform[2] + a.col0, city.meta.transform[5] - a.row0
            r = spec.resolution_m
            _write_coords(bg, city, x=x0 + (np.arange(nx) + 0.5) * r, y=y0 - (np.arange(ny) + 0.5) * r,
                          z=np.asarray(grid.z, np.float64))
        g.attrs.update(
            {
                "spec": spec.model_dump(mode="json"),
                "city": city.meta.model_dump(mode="json"),
                "map_id": map_id,
                "z0": grid.z0,
                "nz": grid.nz,
                "dz": 1.0,
                "resolution_m": spec.resolution_m,
                "transform": list(city.meta.transform),
                "crs_epsg": city.meta.crs_epsg,
                "area": a.model_dump(),
                "model_version": spec.model_version,
                "cells": list(cells.ids),
                "input_digests": {"city_id": city.city_id},
                "timings": {"create_s": round(time.perf_counter() - t0, 4)},
                "complete": False,
                "created": True,
            }
        )
        return grid

    def _map_group(self, map_id: str) -> zarr.Group:
        path = f"maps/{map_id}"
        if path not in self.root or not self.root[path].attrs.get("created"):
            raise NotFound(f"no map {map_id!r}", "map")
        return self.root[path]

    def _city_of_map(self, g: zarr.Group) -> City:
        return City(CityMeta.model_validate(g.attrs["city"]), g["dsm"][...], g["ground"][...])

    def tiles(self, map_id: str) -> list[tuple[int, int]]:
        """Tile indices of a created map."""
        g = self._map_group(map_id)
        spec = MapSpec.model_validate(g.attrs["spec"])
        return VolumeGrid(area=spec.area, z0=g.attrs["z0"], nz=g.attrs["nz"], tile=spec.tile,
                          res=spec.resolution_m).tiles()

    def written_tiles(self, map_id: str) -> set[tuple[int, int]]:
        """The tiles of a created map that are written in every band: a tile writes its per-height sums
        (``stats``) last, after all its chunks, and every tile has voxels above ground, so a tile whose
        count of such voxels is not 0 in every band is complete. The store's own record of a build's
        progress, which survives the loss of Redis."""
        g = self._map_group(map_id)
        spec = MapSpec.model_validate(g.attrs["spec"])
        tiles = self.tiles(map_id)
        done = np.ones(len(tiles), bool)
        for band in spec.bands:
            done &= g[f"{band.id}/stats"][...][:, :, 0].sum(axis=1) > 0
        return {t for t, ok in zip(tiles, done, strict=True) if ok}

    def abandon(self, map_id: str) -> None:
        """Record that nobody wants the build of ``map_id`` any more (its job was dismissed), so it is not
        resumed after a loss of Redis (:meth:`unfinished_maps`); :meth:`create_map` clears it."""
        if self.map_state(map_id) == "building":
            self._map_group(map_id).attrs["abandoned"] = True

    def unfinished_maps(self) -> list[tuple[str, dict[str, Any]]]:
        """``(map_id, spec as JSON)`` of every created, unfinished and not abandoned map: the builds to
        resume when the job records that drove them are gone."""
        out = []
        for map_id in self.list_maps():
            if self.map_state(map_id) != "building":
                continue
            at = self.root[f"maps/{map_id}"].attrs
            if at.get("created") and not at.get("abandoned"):
                out.append((map_id, dict(at["spec"])))
        return out

    def _tile_context(self, map_id: str, city: City | None) -> tuple:
        ctx = self._build_ctx.get(map_id)
        if ctx is None:
            g = self._map_group(map_id)
            spec = MapSpec.model_validate(g.attrs["spec"])
            city = city if city is not None else self._city_of_map(g)
            grid = VolumeGrid(area=spec.area, z0=g.attrs["z0"], nz=g.attrs["nz"], tile=spec.tile,
                              res=spec.resolution_m)
            # an array's config is not stored with it: without write_empty_chunks, every chunk write would
            # first compare the chunk with the fill value (numpy's float16 isnan: ~8 ms of a chunk's ~18 ms)
            arrays = {
                (b.id, name): g[f"{b.id}/{name}"].with_config(_ARRAY_CONFIG)
                for b in spec.bands for name in ("sinr", "serving", "stats")
            }
            ctx = (g, spec, grid, city, arrays, grid.tiles(), TileContext(city, spec, grid))
            self._build_ctx = {map_id: ctx}
        return ctx

    def build_tile(self, map_id: str, tile: tuple[int, int], city: City | None = None) -> float:
        """Compute and write one tile of every band (idempotent); returns the compute seconds.

        The tile is computed chunk by chunk; each chunk is encoded and written in a background thread
        while the next one is computed, and the tile's per-height sums are written last."""
        ctx = self._tile_context(map_id, city)[-1]
        tile = (int(tile[0]), int(tile[1]))
        compute = 0.0
        stats = None
        with ThreadPoolExecutor(max_workers=1) as writer:
            pending = None
            t0 = time.perf_counter()
            for bounds, sinr, serv in ctx.parts(tile):
                compute += time.perf_counter() - t0
                if pending is not None:
                    stats = _add(stats, pending.result())
                pending = writer.submit(self._write_part, map_id, bounds, sinr, serv)
                t0 = time.perf_counter()
            if pending is not None:
                stats = _add(stats, pending.result())
        self._write_stats(map_id, tile, stats)
        return compute

    def _write_part(
        self, map_id: str, bounds: tuple[int, int, int, int], sinr: np.ndarray, serv: np.ndarray
    ) -> np.ndarray:
        """Write one chunk's volumes of every band; returns its per-height sums ``(n_bands, nz, 3)``."""
        _g, spec, grid, _city, arrays, _tiles, ctx = self._tile_context(map_id, None)
        r0, r1, c0, c1 = bounds
        ground = ctx.area_ground(bounds)
        # level k of a column is round(z0 + k - ground) = k + round(z0 - ground) m above its ground
        offsets = np.ascontiguousarray(np.rint(grid.z0 - ground).astype(np.int64))
        writes = []
        stats = []
        for b, band in enumerate(spec.bands):
            bits, sums = _kernels.encode_sinr(sinr[b], offsets, OUTAGE_DB)
            stats.append(sums)
            sel = (slice(None), slice(r0, r1), slice(c0, c1))
            writes.append((arrays[(band.id, "sinr")], sel, bits.view(np.float16)))
            writes.append((arrays[(band.id, "serving")], sel, serv[b]))
        _write_concurrently(writes)
        return np.stack(stats)

    def _write_stats(self, map_id: str, tile: tuple[int, int], stats: np.ndarray | None) -> None:
        _g, spec, _grid, _city, arrays, tiles, _ctx = self._tile_context(map_id, None)
        tix = tiles.index(tile)
        _write_concurrently([(arrays[(band.id, "stats")], (slice(tix, tix + 1),), stats[b][None])
                             for b, band in enumerate(spec.bands)])

    def finalize(self, map_id: str, timings: dict[str, float] | None = None) -> None:
        """Check every chunk is written, then set ``complete`` (last). Raises if tiles are missing."""
        g = self._map_group(map_id)
        spec = MapSpec.model_validate(g.attrs["spec"])
        for band in spec.bands:
            for name in ("sinr", "serving"):
                arr = g[f"{band.id}/{name}"]
                if arr.nchunks_initialized != arr.nchunks:
                    missing = arr.nchunks - arr.nchunks_initialized
                    raise MapNotReady(f"{missing} tile(s) of {band.id}/{name} are not built", "map")
        t = dict(g.attrs.get("timings", {}))
        t.update(timings or {})
        g.attrs["timings"] = t
        g.attrs["complete"] = True

    def build_map(
        self,
        city: City,
        spec: MapSpec,
        progress: Callable[[int, int], None] | None = None,
    ) -> str:
        """Build the whole map in this process (no-op when complete); returns the map id."""
        map_id = spec.map_id
        if self.map_state(map_id) == "complete":
            return map_id
        t0 = time.perf_counter()
        self.create_map(city, spec)
        t_create = time.perf_counter() - t0
        tiles = self.tiles(map_id)
        compute = 0.0
        for k, tile in enumerate(tiles):
            compute += self.build_tile(map_id, tile, city)
            if progress is not None:
                progress(k + 1, len(tiles))
        total = time.perf_counter() - t0
        self.finalize(
            map_id,
            {"create_s": round(t_create, 3), "compute_s": round(compute, 3), "total_s": round(total, 3)},
        )
        return map_id

    # -- maps: read ----------------------------------------------------------------------------------
    def list_maps(self) -> list[str]:
        """The ids of the stored maps (in any state), sorted."""
        return sorted(k for k in self.root.require_group("maps").group_keys())

    def map_summary(self, map_id: str) -> dict[str, Any]:
        """``map_id``, ``state``, ``city_id``, ``city``, ``bands``, ``antenna`` and ``resolution_m`` of a
        stored map, from its attributes only."""
        at = self.root[f"maps/{map_id}"].attrs
        spec = at.get("spec", {})
        return {"map_id": map_id, "state": self.map_state(map_id), "city_id": spec.get("city_id"),
                "city": (at.get("city") or {}).get("name"),
                "bands": [b.get("id") for b in spec.get("bands", [])],
                "antenna": spec.get("antenna", {}).get("kind"), "resolution_m": at.get("resolution_m", 1)}

    def open_map(self, map_id: str) -> CoverageMap:
        """The complete map ``map_id`` (``NotFound`` when absent, ``MapNotReady`` while building)."""
        state = self.map_state(map_id)
        if state == "missing":
            raise NotFound(f"no map {map_id!r}", "map")
        if state != "complete":
            raise MapNotReady(f"map {map_id!r} is still being built", "map")
        g = self.root[f"maps/{map_id}"]
        return CoverageMap(group=g, map_id=map_id, city=self._city_of_map(g),
                           spec=MapSpec.model_validate(g.attrs["spec"]), z0=float(g.attrs["z0"]),
                           nz=int(g.attrs["nz"]))
