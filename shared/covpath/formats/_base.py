"""The :class:`Format` record every output format module registers (see :mod:`covpath.formats`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from covpath.path import PlannedPath


@dataclass(frozen=True)
class Format:
    """One output format: ``name`` (the ``?format=`` value), ``media_type``, ``extension`` (with the dot),
    ``label`` and ``render(path) -> bytes``; ``attachment``: served as a download."""

    name: str
    media_type: str
    extension: str
    label: str
    render: Callable[[PlannedPath], bytes]
    attachment: bool = True

    def describe(self) -> dict[str, Any]:
        """The format as JSON (``GET /v1/formats``)."""
        return {"name": self.name, "media_type": self.media_type, "extension": self.extension,
                "label": self.label}
