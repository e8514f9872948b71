"""Output formats of a planned path: one registry, one module per format.

A :class:`Format` names a renderer ``render(path) -> bytes`` of a :class:`~covpath.path.PlannedPath`
with its media type and file extension. :data:`FORMATS` is the one list: the API's ``?format=`` choices,
``GET /v1/formats``, the CLI's ``plan --out FILE.<ext>`` and the worker's cache come from it. A renderer
that cannot give the format for a path (a mission needs lon/lat, which a map without CRS lacks) raises
:class:`~covpath.errors.InvalidInput` with field ``format``.

A new format is a module ending with ``FORMAT = Format(name, media_type, extension, label, render)``
plus one line in :data:`_MODULES` (docs/extending.md shows a worked example).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from covpath.errors import InvalidInput
from covpath.formats._base import Format

if TYPE_CHECKING:
    from covpath.path import PlannedPath


FORMATS: dict[str, Format] = {}
"""The formats by name, in registration order (the default, GeoJSON, first)."""


def register(fmt: Format) -> Format:
    """Add a format to :data:`FORMATS` (a name or an extension may be registered once).

    Register at import, through :data:`_MODULES`: the API's ``?format=`` choices are fixed when
    ``services.api.schemas`` is imported; a format registered later renders (:func:`render`) but is not
    offered by the API.
    """
    if fmt.name in FORMATS or any(f.extension == fmt.extension for f in FORMATS.values()):
        raise ValueError(f"format {fmt.name!r} ({fmt.extension}) is registered twice")
    FORMATS[fmt.name] = fmt
    return fmt


def by_extension(filename: str) -> Format:
    """The format whose extension ends ``filename``; :class:`InvalidInput` (field ``out``) otherwise."""
    for f in FORMATS.values():
        if filename.lower().endswith(f.extension):
            return f
    known = ", ".join(f.extension for f in FORMATS.values())
    raise InvalidInput(f"{filename!r} has none of the known extensions ({known})", "out")


def render(path: PlannedPath, name: str) -> bytes:
    """``path`` in format ``name``."""
    fmt = FORMATS.get(name)
    if fmt is None:
        raise InvalidInput(f"unknown format {name!r}; known: {', '.join(FORMATS)}", "format")
    return fmt.render(path)


from covpath.formats import ardupilot as _ardupilot  # noqa: E402 - they need Format, defined above
from covpath.formats import csv as _csv  # noqa: E402
from covpath.formats import geojson as _geojson  # noqa: E402
from covpath.formats import gpx as _gpx  # noqa: E402
from covpath.formats import intent as _intent  # noqa: E402
from covpath.formats import kml as _kml  # noqa: E402
from covpath.formats import qgc as _qgc  # noqa: E402
from covpath.formats import wpml as _wpml  # noqa: E402

_MODULES = (_geojson, _qgc, _ardupilot, _wpml, _kml, _gpx, _csv, _intent)
"""The format modules, registered in this order on import."""

for _m in _MODULES:
    register(_m.FORMAT)

__all__ = ["FORMATS", "Format", "by_extension", "register", "render"]
