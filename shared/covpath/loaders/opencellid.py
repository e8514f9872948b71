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
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from covpath.city import Site
from covpath.crs import from_lonlat
from covpath.errors import InputTooLarge, InvalidInput
from covpath.loaders._common import _short

if TYPE_CHECKING:
    from covpath.loaders.sites import SitesOptions

COLUMNS = ("radio", "mcc", "net", "area", "cell", "unit", "lon", "lat", "range", "samples", "changeable",
           "created", "updated", "averagesignal")
"""OpenCelliD's columns, in order (lower-cased)."""

RADIOS = ("GSM", "UMTS", "CDMA", "LTE", "NR")

ROOF_SEARCH_M = 15.0
"""Radius around a site's estimated position searched for the roof its antennas are on."""

MIN_ROOF_M = 3.0
"""A surface at least this far above the ground under a site is a roof; lower, the site is a mast."""


def looks_like_opencellid(text: str) -> bool:
    """Whether a CSV's first row is OpenCelliD's header or one of its cell rows."""
    first = next((line for line in text.splitlines() if line.strip()), "")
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
    rows = _rows(text, field)
    radios = {r.upper() for r in options.radios}
    unknown = sorted(radios - set(RADIOS))
    if unknown:
        raise InvalidInput(f"unknown radio(s) {unknown}; OpenCelliD has {list(RADIOS)}", "sites_radios")
    cells, problems, by_radio = [], [], Counter()
    for k, (line, r) in enumerate(rows):
        where = f"{field}[{k}]"
        try:
            radio = r["radio"].strip().upper()
            by_radio[radio] += 1
            if radio not in radios:
                continue
            mcc, net = int(r["mcc"]), int(r["net"])
            lon, lat = float(r["lon"]), float(r["lat"])
            if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                raise ValueError(f"lon/lat ({lon}, {lat}) out of range")
            samples = max(int(float(r["samples"] or 1)), 1)
            cells.append((mcc, net, r["area"].strip(), r["cell"].strip(), lon, lat, samples))
        except (KeyError, ValueError) as exc:
            problems.append((where, f"line {line}: {_short(exc)}"))
    if problems:
        raise InvalidInput.many(problems)
    notes = [f"OpenCelliD: {len(rows)} cells read ({_counts(by_radio)}); kept radios {sorted(radios)}: "
             f"{len(cells)}"]
    operators = Counter((c[0], c[1]) for c in cells)
    if options.operator is not None:
        cells = [c for c in cells if (c[0], c[1]) == tuple(options.operator)]
        notes.append(f"OpenCelliD: operator {options.operator[0]}-{options.operator[1]}: {len(cells)} cells")
    elif len(operators) > 1:
        ops = ", ".join(f"{m}-{n} ({c} cells)" for (m, n), c in operators.most_common())
        raise InvalidInput(f"holds several operators ({ops}); choose one (sites_operator MCC-NET): a UAV "
                           "sees one network", "sites_operator")
    if not cells:
        raise InvalidInput("has no cells of the chosen radios and operator", field)
    lon = np.array([c[4] for c in cells])
    lat = np.array([c[5] for c in cells])
    x, y = (np.asarray(v, float) for v in from_lonlat(crs_epsg, lon, lat))
    a, _, c0, _, e, f0 = (float(v) for v in tuple(transform)[:6])
    rows_n, cols_n = dsm.shape
    col, row = np.floor((x - c0) / a), np.floor((y - f0) / e)
    inside = (col >= 0) & (col < cols_n) & (row >= 0) & (row < rows_n)
    if not inside.any():
        raise InvalidInput(f"none of its {len(cells)} cells lies on the city's DSM; another city?", field)
    out = int((~inside).sum())
    notes.append(f"OpenCelliD: {out} cells outside the DSM dropped, {len(cells) - out} kept")
    keep = np.flatnonzero(inside)
    cells = [cells[i] for i in keep]
    x, y = x[keep], y[keep]
    labels = _clusters(x, y, options.merge_m)
    n_sites = int(labels.max()) + 1
    if n_sites > max_sites:
        raise InputTooLarge(f"gives {n_sites} sites, more than the limit of {max_sites}", field)
    sites, roofs, merged = [], 0, 0
    for s in range(n_sites):
        members = np.flatnonzero(labels == s)
        w = np.array([cells[i][6] for i in members], float)
        sx, sy = float(np.average(x[members], weights=w)), float(np.average(y[members], weights=w))
        best = cells[members[int(np.argmax(w))]]
        height, on_roof = _height(sx, sy, dsm, ground, (a, c0, e, f0), options)
        roofs += on_roof
        merged += len(members) > 1
        sites.append(Site(id=f"{best[0]}-{best[1]}-{best[2]}-{best[3]}"[:64], x=sx, y=sy,
                          height_agl=height))
    notes.append(f"OpenCelliD: {len(cells)} cells -> {n_sites} sites ({merged} merged from 2 or more cells "
                 f"within {options.merge_m:g} m); antennas {options.roof_offset_m:g} m above the roof at "
                 f"{roofs} sites, {options.mast_height_m:g} m masts at {n_sites - roofs}")
    return tuple(sites), tuple(notes)


def _rows(text: str, field: str) -> list[tuple[int, dict[str, str]]]:
    try:
        reader = csv.reader(io.StringIO(text))
        raw = [(reader.line_num, row) for row in reader if any(c.strip() for c in row)]
    except csv.Error as exc:
        raise InvalidInput(f"is not valid CSV: {_short(exc)}", field) from exc
    if not raw:
        raise InvalidInput("is empty", field)
    header = [c.strip().lower() for c in raw[0][1]]
    if header[:5] == list(COLUMNS[:5]):
        names, body = header, raw[1:]
    elif raw[0][1] and raw[0][1][0].strip().upper() in RADIOS:
        names, body = list(COLUMNS), raw
    else:
        raise InvalidInput(f"is not an OpenCelliD export (columns {','.join(COLUMNS)})", field)
    return [(line, dict(zip(names, row, strict=False))) for line, row in body]


def _counts(c: Counter) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items()))


def _clusters(x: np.ndarray, y: np.ndarray, merge_m: float) -> np.ndarray:
    """Single-linkage clusters of points within ``merge_m`` of each other (labels 0..n-1, in the order of
    their first point)."""
    n = len(x)
    if n == 1 or merge_m <= 0:
        return np.arange(n)
    pairs = cKDTree(np.column_stack([x, y])).query_pairs(merge_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    order = {lab: k for k, lab in enumerate(dict.fromkeys(labels.tolist()))}
    return np.array([order[lab] for lab in labels.tolist()])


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
