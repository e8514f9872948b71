"""OpenCelliD exports as cell sites: :func:`read_opencellid` filters the cells of one network, merges
those of one mast into a site and gives each site an antenna height from the roof under it.

OpenCelliD (https://opencellid.org) publishes one row per cell, in this column order (the full export
has a header, the per-country files do not)::

    radio,mcc,net,area,cell,unit,lon,lat,range,samples,changeable,created,updated,averageSignal

Its positions are estimates averaged from crowd-sourced measurements, typically tens of metres from the
mast and without antenna heights or azimuths. The rules, each with its :class:`~covpath.loaders.sites.
SitesOptions` field and default:

1. **Network.** Rows whose ``radio`` is in ``radios`` (``LTE``, ``NR``) are kept, and of those the
   operator ``operator = (mcc, net)`` when given. When several operators remain and none is chosen the
   file is refused with the list of operators: a UAV sees one network, so the others' cells are not its
   interference.
2. **On the map.** Cells outside the city's DSM are dropped (a country file covers a whole country).
3. **Merge.** Cells within ``merge_m`` = 50 m of each other (single linkage in the map CRS: one chain of
   cells each within 50 m of the next) are one site, at the mean of their positions weighted by their
   ``samples`` (at least 1 each). The sectors and carriers of one mast are estimated tens of metres
   apart; distinct masts of one network are rarely closer than 100 m in a city. The site's id is
   ``<mcc>-<net>-<area>-<cell>`` of its cell with the most samples.
4. **Height.** The roof under a site is the highest DSM pixel within 15 m of its position
   (:data:`ROOF_SEARCH_M`, the positions' error) minus the ground at the site; on a roof of at least
   3 m (:data:`MIN_ROOF_M`) the antenna is ``roof_offset_m`` = 3 m above it, elsewhere it is a mast of
   ``mast_height_m`` = 25 m above ground (TR 36.777's UMa height).
5. **Sectors.** The default three sectors at 0/120/240 degrees, 10 degrees down-tilt (OpenCelliD has no
   azimuths); an ``omni`` map ignores them.

:func:`read_opencellid` returns the sites and notes that say how many rows were read, kept, dropped and
merged, and how the heights were set.

Costs: the rows are read one at a time and only the kept cells are held, in arrays (a country file is
mostly dropped), a few microseconds a row (2.5 s for the 700 000 rows of a 52 MB file). Cells at the
same position are merged first; the single-linkage merge then lists the pairs within ``merge_m`` only
when a bound on their number is at most :data:`MAX_MERGE_PAIRS`, and otherwise joins the cells of each
square of side ``merge_m / sqrt(2)`` and compares neighbouring squares by their nearest cells: the same
sites, without a list of pairs that grows as the square of the cells. More than ``max_sites`` sites
after the merge is an :class:`~covpath.errors.InputTooLarge` naming ``sites``.
"""

from __future__ import annotations

import math
import re
from array import array
from collections import Counter
from collections.abc import Iterator, Sequence
from operator import itemgetter
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from covpath.city import Site
from covpath.crs import from_lonlat
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders._common import _short
from covpath.loaders._text import csv_rows

if TYPE_CHECKING:
    from covpath.loaders._common import SitesOptions

COLUMNS = ("radio", "mcc", "net", "area", "cell", "unit", "lon", "lat", "range", "samples", "changeable",
           "created", "updated", "averagesignal")
"""OpenCelliD's columns, in order (lower-cased)."""

RADIOS = ("GSM", "UMTS", "CDMA", "LTE", "NR")

ROOF_SEARCH_M = 15.0
"""Radius around a site's estimated position searched for the roof its antennas are on."""

MIN_ROOF_M = 3.0
"""A surface at least this far above the ground under a site is a roof; lower, the site is a mast."""

MAX_MERGE_PAIRS = 2_000_000
"""Most pairs of cells within ``merge_m`` listed for the merge (32 MB); past it the grid method is used."""


_LINE = re.compile("[^\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]+")
"""A non-empty line, as :meth:`str.splitlines` splits them."""


def looks_like_opencellid(text: str) -> bool:
    """Whether a CSV's first row is OpenCelliD's header or one of its cell rows."""
    lines = (m.group() for m in _LINE.finditer(text))  # str.splitlines, one line at a time
    first = next((line for line in lines if line.strip()), "")
    cells = [c.strip().lower() for c in first.split(",")]
    return cells[:5] == list(COLUMNS[:5]) or (len(cells) >= 10 and cells[0].upper() in RADIOS)


def read_opencellid(
    text: str,
    *,
    crs_epsg: int | None,
    dsm: np.ndarray | None,
    ground: np.ndarray | None,
    transform: Sequence[float] | None,
    options: SitesOptions,
    max_sites: int,
) -> tuple[tuple[Site, ...], tuple[str, ...]]:
    """Sites from an OpenCelliD CSV on a city's rasters (module docstring); returns ``(sites, notes)``.

    Raises
    ------
    InvalidInput
        ``field="sites"``: not OpenCelliD, no cells of the chosen network on the map, several
        operators and none chosen; ``"sites[k].<column>"`` for bad rows (every one reported);
        ``"crs_epsg"`` without a map CRS or rasters.
    """
    field = "sites"
    if crs_epsg is None or dsm is None or ground is None or transform is None:
        raise InvalidInput("OpenCelliD sites need the city's CRS and rasters (import them with a city)",
                           "crs_epsg")
    names, body = _rows(text, field)
    radios = {r.upper() for r in options.radios}
    unknown = sorted(radios - set(RADIOS))
    if unknown:
        raise InvalidInput(f"unknown radio(s) {unknown}; OpenCelliD has {list(RADIOS)}", "sites_radios")
    mccs, nets = array("q"), array("q")
    lons, lats, samples = array("d"), array("d"), array("d")
    areas: list[str] = []
    cell_ids: list[str] = []
    shared: dict[str, str] = {}  # one string per distinct area code
    problems: list[tuple[str | None, str]] = []
    by_radio: Counter = Counter()
    n_rows = 0
    where = {name: i for i, name in enumerate(names)}  # the last of a repeated name, as a dict of the row
    index = [where.get(name) for name in _FIELDS]
    pick = itemgetter(*index) if None not in index else None
    width = max(i for i in index if i is not None) + 1 if pick else 0
    for k, (line, values) in enumerate(body):
        n_rows += 1
        if pick is not None and len(values) >= width:
            fields = pick(values)
        else:  # a short row or header: its fields as a dict of it has them
            r = dict(zip(names, values, strict=False))
            fields = tuple(r.get(name) for name in _FIELDS)
        try:
            radio, cell_fields = _cell_fields(fields, radios)
            by_radio[radio] += 1
            if cell_fields is None:
                continue
            mcc, net, lon, lat, n_samples, area, cell = cell_fields
        except (KeyError, ValueError, OverflowError) as exc:
            problems.append((f"{field}[{k}]", f"line {line}: {_short(exc)}"))
            continue
        mccs.append(mcc)
        nets.append(net)
        lons.append(lon)
        lats.append(lat)
        samples.append(n_samples)
        areas.append(shared.setdefault(area, area))
        cell_ids.append(cell)
    if problems:
        raise InvalidInput.many(problems)
    mcc_a, net_a = np.frombuffer(mccs, np.int64), np.frombuffer(nets, np.int64)
    notes = [f"OpenCelliD: {n_rows} cells read ({_counts(by_radio)}); kept radios {sorted(radios)}: "
             f"{len(mcc_a)}"]
    keep = np.arange(len(mcc_a))
    if options.operator is not None:
        keep = np.flatnonzero((mcc_a == options.operator[0]) & (net_a == options.operator[1]))
        notes.append(f"OpenCelliD: operator {options.operator[0]}-{options.operator[1]}: {len(keep)} cells")
    else:
        operators = Counter(zip(mccs, nets, strict=True))
        if len(operators) > 1:
            ops = ", ".join(f"{m}-{n} ({c} cells)" for (m, n), c in operators.most_common())
            raise InvalidInput(f"holds several operators ({ops}); choose one (sites_operator MCC-NET): a UAV "
                               "sees one network", "sites_operator")
    if not len(keep):
        raise InvalidInput("has no cells of the chosen radios and operator", field)
    lon = np.frombuffer(lons, np.float64)[keep]
    lat = np.frombuffer(lats, np.float64)[keep]
    x, y = (np.asarray(v, float) for v in from_lonlat(crs_epsg, lon, lat))
    a, _, c0, _, e, f0 = (float(v) for v in tuple(transform)[:6])
    rows_n, cols_n = dsm.shape
    col, row = np.floor((x - c0) / a), np.floor((y - f0) / e)
    inside = (col >= 0) & (col < cols_n) & (row >= 0) & (row < rows_n)
    if not inside.any():
        raise InvalidInput(f"none of its {len(keep)} cells lies on the city's DSM; another city?", field)
    out = int((~inside).sum())
    notes.append(f"OpenCelliD: {out} cells outside the DSM dropped, {len(keep) - out} kept")
    on_map = np.flatnonzero(inside)
    keep, x, y = keep[on_map], x[on_map], y[on_map]
    weights = np.frombuffer(samples, np.float64)[keep]
    labels = _clusters(x, y, options.merge_m)
    n_sites = int(labels.max()) + 1
    if n_sites > max_sites:
        raise InputTooLarge(f"gives {n_sites} sites, more than the limit of {max_sites}", field)
    by_site = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[by_site], np.arange(n_sites + 1))
    sites, roofs, merged = [], 0, 0
    for s in range(n_sites):
        members = by_site[starts[s]:starts[s + 1]]
        w = weights[members]
        sx, sy = float(np.average(x[members], weights=w)), float(np.average(y[members], weights=w))
        best = int(keep[members[int(np.argmax(w))]])
        height, on_roof = _height(sx, sy, dsm, ground, (a, c0, e, f0), options)
        roofs += on_roof
        merged += len(members) > 1
        sites.append(Site(id=f"{mccs[best]}-{nets[best]}-{areas[best]}-{cell_ids[best]}"[:64], x=sx, y=sy,
                          height_agl=height))
    notes.append(f"OpenCelliD: {len(keep)} cells -> {n_sites} sites ({merged} merged from 2 or more cells "
                 f"within {options.merge_m:g} m); antennas {options.roof_offset_m:g} m above the roof at "
                 f"{roofs} sites, {options.mast_height_m:g} m masts at {n_sites - roofs}")
    return tuple(sites), tuple(notes)


_FIELDS = ("radio", "mcc", "net", "lon", "lat", "samples", "area", "cell")
"""The columns read, in the order they are checked."""


def _cell_fields(fields: Sequence[str | None], radios: set[str]
                 ) -> tuple[str, tuple[int, int, float, float, float, str, str] | None]:
    """A row's radio and, when it is one of ``radios``, its ``(mcc, net, lon, lat, samples, area, cell)``;
    a missing column (None) is a KeyError naming it, a bad value a ValueError or OverflowError, each
    raised in the order of :data:`_FIELDS`."""
    radio_s, mcc_s, net_s, lon_s, lat_s, samples_s, area_s, cell_s = fields
    if radio_s is None:
        raise KeyError("radio")
    radio = radio_s.strip().upper()
    if radio not in radios:
        return radio, None
    mcc, net = int(_need(mcc_s, "mcc")), int(_need(net_s, "net"))
    if not (abs(mcc) < 2**62 and abs(net) < 2**62):
        raise ValueError(f"mcc/net ({mcc}, {net}) out of range")
    lon, lat = float(_need(lon_s, "lon")), float(_need(lat_s, "lat"))
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise ValueError(f"lon/lat ({lon}, {lat}) out of range")
    samples = float(max(int(float(_need(samples_s, "samples") or 1)), 1))
    if area_s is None or cell_s is None:
        raise KeyError("area" if area_s is None else "cell")
    return radio, (mcc, net, lon, lat, samples, area_s.strip(), cell_s.strip())


def _need(value: str | None, column: str) -> str:
    """``value``, or ``KeyError(column)`` when the row lacks that column."""
    if value is None:
        raise KeyError(column)
    return value


def _rows(text: str, field: str) -> tuple[list[str], Iterator[tuple[int, list[str]]]]:
    """The column names of an OpenCelliD CSV (its header, or :data:`COLUMNS` without one) and its
    non-blank data rows with their line numbers, read one at a time."""
    body = csv_rows(text, field)
    first = next(body, None)
    if first is None:
        raise InvalidInput("is empty", field)
    header = [c.strip().lower() for c in first[1]]
    if header[:5] == list(COLUMNS[:5]):
        return header, body
    if first[1] and first[1][0].strip().upper() in RADIOS:

        def with_first() -> Iterator[tuple[int, list[str]]]:
            yield first
            yield from body

        return list(COLUMNS), with_first()
    raise InvalidInput(f"is not an OpenCelliD export (columns {','.join(COLUMNS)})", field)


def _counts(c: Counter) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items()))


def _clusters(x: np.ndarray, y: np.ndarray, merge_m: float, *, max_pairs: int = MAX_MERGE_PAIRS
              ) -> np.ndarray:
    """Single-linkage clusters of points within ``merge_m`` of each other (labels 0..n-1, in the order of
    their first point): exact duplicates first, then the list of pairs within ``merge_m`` when a bound
    on their number (:func:`_pairs_bound`) is at most ``max_pairs``, else :func:`_grid_components`."""
    n = len(x)
    if n == 1 or merge_m <= 0:
        return np.arange(n)
    order = np.lexsort((y, x))  # the distinct positions, and the one of each point
    xs, ys = x[order], y[order]
    new = np.ones(n, bool)
    new[1:] = (xs[1:] != xs[:-1]) | (ys[1:] != ys[:-1])
    point_of = np.empty(n, np.int64)
    point_of[order] = np.cumsum(new) - 1
    points = np.column_stack([xs[new], ys[new]])
    if len(points) == 1:
        labels = np.zeros(1, np.int64)
    else:
        squares = _Squares(points, merge_m)
        if squares.pairs_bound() <= max_pairs:
            pairs = cKDTree(points).query_pairs(merge_m, output_type="ndarray")
            graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
            _, labels = connected_components(graph, directed=False)
        else:
            labels = squares.components()
    _, first, inverse = np.unique(labels[point_of], return_index=True, return_inverse=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.reshape(-1)]


class _Squares:
    """Points binned on squares of side ``r / sqrt(2)``: the points of one square are all within ``r`` of
    each other, and a point within ``r`` of another lies in a square at most two rows and two columns
    away."""

    OFFSETS = tuple((di, dj) for di in range(3) for dj in range(-2, 3) if di > 0 or dj > 0)
    """Half of the neighbouring squares (the other half sees these)."""

    def __init__(self, points: np.ndarray, r: float) -> None:
        self.points, self.r = points, r
        side = r / math.sqrt(2.0) * (1.0 - 1e-9)
        ij = np.floor((points - points.min(axis=0)) / side).astype(np.int64)
        self.width = int(ij[:, 1].max()) + 1
        self.keys, square_of = np.unique(ij[:, 0] * self.width + ij[:, 1], return_inverse=True)
        self.square_of = square_of.reshape(-1)
        self.by_square = np.argsort(self.square_of, kind="stable")
        self.starts = np.searchsorted(self.square_of[self.by_square], np.arange(len(self.keys) + 1))
        self.counts = np.diff(self.starts)

    def neighbours(self, di: int, dj: int) -> tuple[np.ndarray, np.ndarray]:
        """The squares (indices) whose square at offset ``(di, dj)`` holds points, and those squares."""
        si, sj = np.divmod(self.keys, self.width)
        ok = (sj + dj >= 0) & (sj + dj < self.width)
        want = (si + di) * self.width + sj + dj
        pos = np.minimum(np.searchsorted(self.keys, want), len(self.keys) - 1)
        hit = np.flatnonzero(ok & (self.keys[pos] == want))
        return hit, pos[hit]

    def pairs_bound(self) -> int:
        """An upper bound on the pairs of points within ``r``: those of a square and of two neighbours."""
        c = self.counts.astype(np.int64)
        total = int((c * (c - 1) // 2).sum())
        for di, dj in self.OFFSETS:
            a, b = self.neighbours(di, dj)
            total += int((c[a] * c[b]).sum())
        return total

    def components(self) -> np.ndarray:
        """A label per point: its component of the graph joining points within ``r``, without listing the
        edges (neighbouring squares are joined when their nearest points are within ``r``)."""
        parent = list(range(len(self.keys)))

        def find(s: int) -> int:
            while parent[s] != s:
                parent[s] = parent[parent[s]]
                s = parent[s]
            return s

        near = [self.neighbours(*o) for o in self.OFFSETS]
        first, second = np.concatenate([a for a, _ in near]), np.concatenate([b for _, b in near])
        order = np.lexsort((second, first))
        links = zip(first[order].tolist(), second[order].tolist(), strict=True)
        bound = float(np.nextafter(self.r, np.inf))
        trees: dict[int, Any] = {}
        for s, t in links:
            if find(s) == find(t):
                continue
            if s not in trees:
                trees.clear()  # one square's tree at a time: the links are sorted by their first square
                trees[s] = cKDTree(self.points[self.by_square[self.starts[s]:self.starts[s + 1]]])
            d, _ = trees[s].query(self.points[self.by_square[self.starts[t]:self.starts[t + 1]]], k=1,
                                  distance_upper_bound=bound)
            if (d <= self.r).any():
                parent[find(s)] = find(t)
        roots = np.array([find(s) for s in range(len(self.keys))])
        return roots[self.square_of]


def _height(x: float, y: float, dsm: np.ndarray, ground: np.ndarray, t: tuple[float, float, float, float],
            options: SitesOptions) -> tuple[float, bool]:
    """Antenna height above ground at ``(x, y)`` and whether it is on a roof (module docstring, 4)."""
    a, c0, e, f0 = t
    col, row = int(math.floor((x - c0) / a)), int(math.floor((y - f0) / e))
    r = int(math.ceil(ROOF_SEARCH_M / a))
    r0, r1 = max(row - r, 0), min(row + r + 1, dsm.shape[0])
    q0, q1 = max(col - r, 0), min(col + r + 1, dsm.shape[1])
    rr, cc = np.mgrid[r0:r1, q0:q1]
    disk = (rr - row) ** 2 + (cc - col) ** 2 <= r * r
    roof = float(dsm[r0:r1, q0:q1][disk].max()) - float(ground[row, col])
    if roof >= MIN_ROOF_M:
        return roof + options.roof_offset_m, True
    return options.mast_height_m, False
