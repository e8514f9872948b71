"""OpenStreetMap buildings: :func:`load_osm_city` rasterises the buildings of an OSM extract to a 1 m DSM.

Input: an OSM file (``.osm.pbf``, ``.osm``, ``.osm.bz2``, ...; read by libosmium through pyosmium).
Buildings are the areas tagged ``building=*`` or ``building:part=*``: closed ways and multipolygon
relations, assembled by libosmium, so a courtyard (an inner ring) stays at ground level.

Height above ground of a building or part (metres), the first rule that applies:

1. ``height`` (``12``, ``12 m``, ``12.5m``; feet as ``40'``, ``40 ft`` converted, x 0.3048);
2. ``building:levels`` x :data:`STOREY_M` (3.0 m) plus the roof: ``roof:height``, else ``roof:levels``
   x :data:`STOREY_M` (OSM counts levels without the roof);
3. a default by ``building`` type (:data:`DEFAULT_HEIGHT_BY_TYPE`; a part without a type, any other
   type: :data:`DEFAULT_HEIGHT_M`, 9 m, three storeys).

A DSM holds one surface per pixel: where shapes overlap the tallest wins, and a part that starts above
the ground (``min_height``, ``building:min_level``: bridges, overhangs) is filled down to it, which is
conservative (no path is planned under it). Heights are capped at 1000 m.

Grid: 1 m north-up in ``crs_epsg`` (default: the WGS 84 UTM zone of the box's centre) over ``bbox``
(``lon0, lat0, lon1, lat1``; default: the buildings' extent), its projected bounds snapped outwards to
whole metres. The ground is flat at 0 m (OSM has no terrain) unless a DTM GeoTIFF is given, which then
fixes the CRS and must cover the grid. The default evaluation area is the grid minus the 250 m margin
(:func:`~covpath.city.import_area`).

The city's ``notes`` report how many buildings and parts were read, how many had a height tag, levels,
or a default (by type), and how many float above the ground.

Limits on an upload (content given as ``bytes``), checked before the work they bound, each an
:class:`~covpath.errors.InputTooLarge` naming ``osm``:

- ``.osm.bz2`` / ``.osm.gz`` are decompressed here, as a stream (every bz2 stream or gzip member in
  turn, data after the last ignored), into a temporary plain ``.osm`` file, and refused as soon as the
  output passes ``max_decompressed_bytes`` (:data:`MAX_DECOMPRESSED_BYTES`, 512 MiB) or, past
  :data:`RATIO_CHECK_BYTES` (16 MiB) of output, is more than :data:`MAX_RATIO` (200) times the
  compressed bytes read so far (OSM XML compresses 5-20 times): a compression bomb stops after about
  16 MiB of output (milliseconds), and no input costs more than decompressing
  ``max_decompressed_bytes`` (seconds: one that hides a bomb behind incompressible data).
- A PBF's blocks are walked before libosmium reads it: their declared sizes after decompression
  (which libosmium holds them to) obey the same two limits, and there are at most
  :data:`MAX_PBF_BLOCKS` of them.

A path is the caller's own file and is read by libosmium as it is, without these limits. The sites
file is counted first (:func:`~covpath.loaders.sites.check_sites_count`) and a DTM's header checked
against ``max_pixels`` before the OSM data is read.
"""

from __future__ import annotations

import bz2
import math
import re
import tempfile
import zlib
from collections import Counter
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import shapely
import shapely.errors
from rasterio.enums import Resampling
from rasterio.transform import Affine

from covpath.city import Area, City
from covpath.crs import WGS84, lonlat_box, transformer, utm_epsg
from covpath.errors import CovpathError, InputTooLarge, InvalidInput
from covpath.loaders._common import SitesInput, SitesOptions, _check_epsg, _local_file, _short
from covpath.loaders.footprints import MAX_BUILDING_HEIGHT_M, buildings_city
from covpath.loaders.geotiff import _check_covers, _check_geotiff_header, _read_geotiff, _resample
from covpath.loaders.sites import MAX_SITES, check_sites_count

STOREY_M = 3.0
"""Height of one storey (``building:levels``, ``roof:levels``, ``building:min_level``)."""

DEFAULT_HEIGHT_M = 9.0
"""Height of a building without height or levels tags whose type is not in the table (3 storeys)."""

DEFAULT_HEIGHT_BY_TYPE: dict[str, float] = {
    **dict.fromkeys(("shed", "hut", "kiosk", "garage", "garages", "carport", "roof", "toilets", "cabin",
                     "container", "service", "transformer_tower", "greenhouse", "bunker"), 3.0),
    **dict.fromkeys(("house", "detached", "semidetached_house", "terrace", "bungalow", "farm", "barn",
                     "static_caravan", "houseboat"), 6.0),
    **dict.fromkeys(("industrial", "warehouse", "retail", "supermarket", "farm_auxiliary", "hangar",
                     "train_station", "sports_hall", "sports_centre", "manufacture", "parking"), 8.0),
    **dict.fromkeys(("apartments", "residential", "commercial", "office", "hotel", "school", "university",
                     "college", "hospital", "public", "civic", "government", "block", "dormitory"), 12.0),
    **dict.fromkeys(("church", "cathedral", "mosque", "temple", "synagogue", "chapel"), 15.0),
}
"""Default height (m) of an untagged building by its ``building`` value."""

MAX_DECOMPRESSED_BYTES = 512 * 2**20
"""Default ``max_decompressed_bytes``: the most bytes an uploaded OSM file may decompress to (the XML of a
``.osm.bz2``/``.osm.gz``, the blocks of a PBF)."""

RATIO_CHECK_BYTES = 16 * 2**20
"""Output after which the compression ratio is checked (:data:`MAX_RATIO`)."""

MAX_RATIO = 200
"""Most bytes out per compressed byte read, past :data:`RATIO_CHECK_BYTES` (OSM XML compresses 5-20x with
bz2 or gzip, PBF blocks 2-5x)."""

MAX_PBF_BLOCKS = 100_000
"""Most blocks in an uploaded PBF (a real extract has one per 8000 objects: ~1000 in 64 MiB)."""

_IN_CHUNK = 64 * 2**10
_OUT_CHUNK = 2**20
_PBF_MAX_HEADER = 64 * 2**10
"""libosmium's limit on the size of a PBF block header."""

_FOOT_M = 0.3048
_HEIGHT_RE = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|meters?|metres?|ft|feet|')?\s*$", re.IGNORECASE)


def load_osm_city(
    osm: str | Path | bytes,
    *,
    sites: SitesInput,
    bbox: tuple[float, float, float, float] | None = None,
    crs_epsg: int | None = None,
    dtm: str | Path | bytes | None = None,
    name: str = "city",
    max_pixels: int = 25_000_000,
    max_sites: int = MAX_SITES,
    area: Area | None = None,
    sites_options: SitesOptions | None = None,
    max_decompressed_bytes: int = MAX_DECOMPRESSED_BYTES,
) -> City:
    """Build a city from the buildings of an OpenStreetMap file (the module docstring gives the rules).

    Parameters
    ----------
    osm
        Path of an OSM file (PBF, or XML optionally compressed), or its content.
    sites
        :class:`~covpath.city.Site` objects or a sites file (:func:`~covpath.loaders.load_sites`), read
        against the rasterised city.
    bbox
        ``(lon0, lat0, lon1, lat1)``, WGS 84 degrees; buildings are kept when they intersect it and cut
        at its edges. Default: the extent of all the buildings in the file.
    crs_epsg
        Map CRS (projected, metres). Default: the DTM's CRS, else the UTM zone of the box's centre.
    dtm
        Optional GeoTIFF terrain model covering the grid (its CRS is the map's).
    name, max_pixels, max_sites, area, sites_options
        As for :func:`~covpath.loaders.load_geotiff_city`.
    max_decompressed_bytes
        For content (``bytes``): the most bytes it may decompress to (a ``.osm.bz2``/``.osm.gz``, or the
        blocks of a PBF), besides the compression ratio limit (module docstring).

    Raises
    ------
    InvalidInput
        ``field="osm"``: unreadable, no buildings (in the box); ``"bbox"``, ``"crs_epsg"``, ``"dtm"``
        and the sites' fields; ``"max_decompressed_bytes"`` below 1.
    InputTooLarge
        The grid has more than ``max_pixels`` pixels (``"bbox"``, or ``"osm"`` without a box), the DTM
        more than ``max_pixels`` (``"dtm"``), the sites more than ``max_sites`` (``"sites"``); the OSM
        content decompresses past ``max_decompressed_bytes``, past the ratio limit, or has more than
        :data:`MAX_PBF_BLOCKS` blocks (``"osm"``).
    """
    field = "osm"
    limit = max_decompressed_bytes
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise InvalidInput(f"must be an integer >= 1, got {limit!r}", "max_decompressed_bytes")
    box = lonlat_box(bbox, "bbox") if bbox is not None else None
    check_sites_count(sites, max_sites, sites_options)
    if dtm is not None:
        _check_geotiff_header(dtm, "dtm", max_pixels)
    if isinstance(osm, bytes | bytearray | memoryview):
        buildings = _read_bytes(bytes(osm), box, field, limit)
    else:
        buildings = _read_buildings(_local_file(osm, field), box, field)
    if not buildings:
        where = f" in {list(box)}" if box else ""
        raise InvalidInput(f"has no buildings (building=* or building:part=*){where}", field)
    terr = _read_geotiff(dtm, "dtm", max_pixels) if dtm is not None else None
    if terr is not None and crs_epsg is not None and terr.epsg != _check_epsg(crs_epsg, "crs_epsg"):
        raise InvalidInput(f"is in EPSG:{terr.epsg}, not crs_epsg EPSG:{crs_epsg}", "dtm")
    lon0, lat0, lon1, lat1 = box or tuple(shapely.total_bounds([g for g, _ in buildings]))
    if terr is not None:
        epsg = terr.epsg
    elif crs_epsg is not None:
        epsg = _check_epsg(crs_epsg, "crs_epsg")
    else:
        epsg = utm_epsg((lon0 + lon1) / 2, (lat0 + lat1) / 2)
    to_map = transformer(WGS84, epsg)
    xmin, ymin, xmax, ymax = to_map.transform_bounds(lon0, lat0, lon1, lat1, densify_pts=21)
    bounds = (math.floor(xmin), math.floor(ymin), math.ceil(xmax), math.ceil(ymax))
    if not all(math.isfinite(v) for v in bounds):
        raise InvalidInput(f"has no position in EPSG:{epsg}", "bbox")
    cols, rows = bounds[2] - bounds[0], bounds[3] - bounds[1]
    if rows * cols > max_pixels:
        raise InputTooLarge(f"gives a grid of {rows} x {cols} = {rows * cols} pixels at 1 m, more than "
                            f"{max_pixels}; give a smaller bbox", "bbox" if box else field)

    def project(xy: np.ndarray) -> np.ndarray:
        x, y = to_map.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    shapes, notes = [], _report(buildings)
    for geom, tags in buildings:
        shapes.append((shapely.transform(geom, project), _height(tags)[0]))
    terrain: np.ndarray | float = 0.0
    if terr is not None:
        grid = Affine(1.0, 0.0, float(bounds[0]), 0.0, -1.0, float(bounds[3]))
        _check_covers(terr, grid, (rows, cols))
        terrain = _resample(terr, grid, (rows, cols), "dtm", fine=Resampling.average)
    else:
        notes.append("osm: ground flat at 0 m (OpenStreetMap has no terrain; give a DTM for one)")
    return buildings_city(
        shapes, sites=sites, terrain=terrain, bounds=bounds, margin_m=0.0, crs_epsg=epsg, name=name,
        max_pixels=max_pixels, max_sites=max_sites, area=area, sites_options=sites_options,
        ground_source="osm" if terr is None else "osm+dtm", field=field, notes=tuple(notes),
    )


def _read_bytes(data: bytes, box: tuple[float, float, float, float] | None, field: str,
                max_decompressed_bytes: int = MAX_DECOMPRESSED_BYTES) -> list[tuple[Any, dict[str, str]]]:
    """:func:`_read_buildings` of a file's content (an upload), through a temporary file named by its
    format (libosmium tells formats by name): bz2 and gzip are decompressed here, within the limits of
    the module docstring, a PBF's block sizes are checked first."""
    head = data[:64].lstrip()
    if b"OSMHeader" in data[:32]:
        suffix = ".osm.pbf"
    elif head.startswith((b"<?xml", b"<osm")):
        suffix = ".osm"
    elif data[:3] == b"BZh":
        suffix = ".osm.bz2"
    elif data[:2] == b"\x1f\x8b":
        suffix = ".osm.gz"
    else:
        raise InvalidInput("is not an OSM file (PBF, or XML plain, .bz2 or .gz)", field)
    if suffix == ".osm.pbf":
        _check_pbf(data, field, max_decompressed_bytes)
    with tempfile.TemporaryDirectory(prefix="covpath-osm-") as tmp:
        if suffix in (".osm.bz2", ".osm.gz"):
            path = Path(tmp) / "upload.osm"
            kind = "bz2" if suffix == ".osm.bz2" else "gz"
            with path.open("wb") as sink:
                _decompress(data, kind, sink, field, max_decompressed_bytes)
        else:
            path = Path(tmp) / f"upload{suffix}"
            path.write_bytes(data)
        return _read_buildings(path, box, field)


def _check_output(out: int, read: int, field: str, max_bytes: int) -> None:
    """Refuse ``out`` bytes decompressed from the first ``read`` compressed bytes past the limits."""
    if out > max_bytes:
        raise InputTooLarge(f"decompresses to more than {max_bytes} bytes, the limit "
                            "(max_decompressed_bytes); send a smaller extract", field)
    if out > RATIO_CHECK_BYTES and out > MAX_RATIO * read:
        raise InputTooLarge(
            f"decompresses to more than {MAX_RATIO} times its size ({out} bytes from the first {read}), the "
            f"limit past {RATIO_CHECK_BYTES // 2**20} MiB; refused as a compression bomb (OSM XML compresses "
            "5-20 times)", field)


def _decompress(data: bytes, kind: str, sink: BinaryIO, field: str, max_bytes: int) -> int:
    """Write the decompression of ``data`` (``kind`` ``"bz2"`` or ``"gz"``; every stream or member in turn,
    data after the last that does not start another ignored, as libosmium did) to ``sink``, in chunks of
    at most 1 MiB, within the limits of :func:`_check_output`. Returns the bytes written."""
    magic = b"BZh" if kind == "bz2" else b"\x1f\x8b"
    view, n, pos, out = memoryview(data), len(data), 0, 0
    try:
        while True:
            dec: Any = bz2.BZ2Decompressor() if kind == "bz2" else zlib.decompressobj(16 + zlib.MAX_WBITS)
            pending: bytes | memoryview = b""  # input not yet taken (zlib gives it back, bz2 keeps it)
            while not dec.eof:
                if not pending and (kind == "gz" or dec.needs_input):
                    pending, pos = view[pos:pos + _IN_CHUNK], min(pos + _IN_CHUNK, n)
                piece = dec.decompress(pending, _OUT_CHUNK)
                pending = dec.unconsumed_tail if kind == "gz" else b""
                starved = not pending and (kind == "gz" or dec.needs_input)
                if not piece and starved and not dec.eof and pos >= n:
                    raise InvalidInput(f"cannot be read as an OSM file: its {kind} data ends early", field)
                out += len(piece)
                _check_output(out, pos, field, max_bytes)
                sink.write(piece)
            pos -= len(dec.unused_data)  # where the next stream would start
            if view[pos:pos + len(magic)] != magic:
                return out
    except (OSError, EOFError, ValueError, zlib.error) as exc:
        raise InvalidInput(f"cannot be decompressed ({kind}): {_short(exc)}", field) from exc


def _varint(data: bytes, pos: int, end: int) -> tuple[int, int]:
    """A protobuf varint at ``pos`` and the position after it (ValueError past ``end``)."""
    value = shift = 0
    while pos < end and shift < 64:
        b = data[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos
        shift += 7
    raise ValueError("bad varint")


def _pb_fields(data: bytes, pos: int, end: int) -> dict[int, int]:
    """Of a protobuf message: each varint field's value and each length-delimited field's length (the
    last occurrence); ValueError for a malformed one."""
    out: dict[int, int] = {}
    while pos < end:
        key, pos = _varint(data, pos, end)
        wire = key & 7
        if wire == 0:
            out[key >> 3], pos = _varint(data, pos, end)
        elif wire == 2:
            length, pos = _varint(data, pos, end)
            out[key >> 3], pos = length, pos + length
        elif wire in (1, 5):
            pos += 8 if wire == 1 else 4
        else:
            raise ValueError("bad wire type")
    if pos > end:
        raise ValueError("truncated field")
    return out


def _check_pbf(data: bytes, field: str, max_bytes: int) -> None:
    """Refuse a PBF whose blocks decompress past the limits of :func:`_check_output` (their declared
    ``raw_size``, to which libosmium holds them) or that has more than :data:`MAX_PBF_BLOCKS` blocks.
    A malformed file stops the walk: libosmium then says what is wrong, having decompressed no more than
    the blocks walked."""
    n, pos, total, blocks = len(data), 0, 0, 0
    while pos + 4 <= n:
        size = int.from_bytes(data[pos:pos + 4], "big")
        start = pos + 4 + size
        if size > _PBF_MAX_HEADER or start > n:
            return
        try:
            header = _pb_fields(data, pos + 4, start)
            end = start + header.get(3, 0)  # BlobHeader.datasize
            if end > n:
                return
            blob = _pb_fields(data, start, end)  # Blob: raw (1), raw_size (2), compressed data (3-7)
        except ValueError:
            return
        total += max(blob.get(1, 0), blob.get(2, 0))
        blocks += 1
        if blocks > MAX_PBF_BLOCKS:
            raise InputTooLarge(f"has more than {MAX_PBF_BLOCKS} PBF blocks, the limit (a real extract has "
                                "one per 8000 objects)", field)
        _check_output(total, end, field, max_bytes)
        pos = end


def _read_buildings(path: Path, box: tuple[float, float, float, float] | None, field: str
                    ) -> list[tuple[Any, dict[str, str]]]:
    """``(lon/lat polygon, tags)`` of every building and part (cut to ``box``)."""
    import osmium

    keep = ("building", "building:part", "height", "min_height", "building:levels", "building:min_level",
            "roof:height", "roof:levels")
    clip = shapely.box(*box) if box else None
    wkb = osmium.geom.WKBFactory()
    out = []
    try:
        fp = osmium.FileProcessor(str(path)).with_areas(osmium.filter.KeyFilter("building", "building:part"))
        for obj in fp.with_filter(osmium.filter.EntityFilter(osmium.osm.AREA)):
            tags = {k: obj.tags[k] for k in keep if k in obj.tags}
            if "building" not in tags and "building:part" not in tags:
                continue
            if tags.get("building") == "no" or tags.get("building:part") == "no":
                continue
            try:
                geom = shapely.from_wkb(wkb.create_multipolygon(obj))
            except (RuntimeError, shapely.errors.ShapelyError):  # an area libosmium could not close
                continue
            if not geom.is_valid:  # a self-touching ring, say: the area it encloses
                geom = shapely.make_valid(geom)
            if clip is not None:
                if not geom.intersects(clip):
                    continue
                geom = geom.intersection(clip)
            geom = _polygonal(geom)
            if not geom.is_empty:
                out.append((geom, tags))
    except CovpathError:
        raise
    except (RuntimeError, OSError, ValueError) as exc:
        raise InvalidInput(f"cannot be read as an OSM file: {_short(exc)}", field) from exc
    return out


def _polygonal(geom: Any) -> Any:
    """The polygons of a geometry (a cut or a repaired ring can add lines and points: they cover no area)."""
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [g for g in getattr(geom, "geoms", []) if g.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def _metres(text: str | None) -> float | None:
    """Metres of an OSM length (``12``, ``12 m``, ``40'``, ``40 ft``), None when absent or unreadable."""
    if text is None:
        return None
    m = _HEIGHT_RE.match(text)
    if not m:
        return None
    value = float(m.group(1).replace(",", "."))
    return value * _FOOT_M if (m.group(2) or "").lower() in ("ft", "feet", "'") else value


def _height(tags: dict[str, str]) -> tuple[float, str]:
    """Height above ground of a building (module docstring) and where it came from."""
    h = _metres(tags.get("height"))
    source = "height"
    if h is None or h <= 0:
        levels = _metres(tags.get("building:levels"))
        if levels is not None and levels > 0:
            roof = _metres(tags.get("roof:height"))
            if roof is None:
                roof = (_metres(tags.get("roof:levels")) or 0.0) * STOREY_M
            h, source = levels * STOREY_M + roof, "levels"
        else:
            kind = tags.get("building", "")
            h = DEFAULT_HEIGHT_BY_TYPE.get(kind, DEFAULT_HEIGHT_M)
            source = f"default:{kind if kind in DEFAULT_HEIGHT_BY_TYPE else 'other'}"
    return min(max(h, 0.5), MAX_BUILDING_HEIGHT_M), source


def _report(buildings: list[tuple[Any, dict[str, str]]]) -> list[str]:
    """The notes of an import: counts of buildings and parts by where their height came from."""
    n_parts = sum("building" not in t for _, t in buildings)
    sources = Counter(_height(t)[1] for _, t in buildings)
    floating = sum(("min_height" in t) or ("building:min_level" in t) for _, t in buildings)
    defaults = {k.split(":", 1)[1]: v for k, v in sources.items() if k.startswith("default:")}
    filled = ", ".join(f"{k} {v} ({DEFAULT_HEIGHT_BY_TYPE.get(k, DEFAULT_HEIGHT_M):g} m)"
                       for k, v in sorted(defaults.items(), key=lambda kv: -kv[1]))
    notes = [
        f"osm: {len(buildings) - n_parts} buildings and {n_parts} building parts; height from a height tag: "
        f"{sources['height']}, from levels x {STOREY_M:g} m: {sources['levels']}, default: "
        f"{sum(defaults.values())}" + (f" ({filled})" if filled else "")
    ]
    if floating:
        notes.append(f"osm: {floating} parts start above the ground (min_height); filled down to it")
    return notes
