"""Domain errors of covpath.

The core raises only these; the API maps each class to an HTTP status in one table and the CLI prints
the message and exits non-zero. Every error names the offending ``field`` (a dotted path into the input,
e.g. ``"start.z"`` or ``"dsm"``) and a human ``reason``.
"""

from __future__ import annotations


class CovpathError(Exception):
    """Base class: a problem with the caller's input or with the state of a stored object."""

    code = "covpath-error"

    def __init__(
        self, reason: str, field: str | None = None, problems: tuple[tuple[str | None, str], ...] = ()
    ) -> None:
        super().__init__(reason if field is None else f"{field}: {reason}")
        self.reason = reason
        self.field = field
        self.problems: tuple[tuple[str | None, str], ...] = problems or ((field, reason),)
        """Every ``(field, reason)`` found, for inputs checked as a whole (a sites file): the first is
        ``field``/``reason``."""

    @classmethod
    def many(cls, problems: list[tuple[str | None, str]]) -> CovpathError:
        """One error for several problems: named by the first, carrying all in :attr:`problems`."""
        field, reason = problems[0]
        if len(problems) > 1:
            reason = f"{reason} (and {len(problems) - 1} more problem(s) in this input)"
        return cls(reason, field, tuple(problems))


class InvalidInput(CovpathError):
    """The input cannot be parsed or violates a documented limit."""

    code = "invalid-input"


class InputTooLarge(InvalidInput):
    """The input exceeds a configured size limit."""

    code = "input-too-large"


class NotFound(CovpathError):
    """A city, map, band or other named object does not exist."""

    code = "not-found"


class MapNotReady(CovpathError):
    """The map exists but its build has not completed (no ``complete`` flag)."""

    code = "map-not-ready"


class OutsideArea(InvalidInput):
    """A position lies outside the map's evaluation area."""

    code = "outside-area"


class InfeasiblePosition(InvalidInput):
    """A start or goal violates the flight constraints (inside a building, guard zone, ceiling)."""

    code = "infeasible-position"


class NoFeasiblePath(CovpathError):
    """No path through feasible voxels connects the start and the goal."""

    code = "no-feasible-path"


class Unavailable(CovpathError):
    """An optional part this request needs is not installed (the ``raytrace`` extra, libLLVM 19)."""

    code = "unavailable"
