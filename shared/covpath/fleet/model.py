"""What a fleet job is: many missions with departure windows and priorities, the airspace they share
(zone sets, other operators' ASTM F3548 operational intents) and the separation kept between flights.

Parsed at the boundary (HTTP, queue, CLI) into frozen models; errors name the mission and the field
(``missions[3].latest``, ``intents[0].volumes[2].time_end.value``). See :mod:`covpath.fleet` for the
deconfliction.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AwareDatetime, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from covpath.airspace.zones import ZoneSet
from covpath.city import CONTENT_ID
from covpath.errors import InvalidInput
from covpath.frozen import Frozen
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints
from covpath.request import PlannerName, Position, problems
from covpath.specs import DEFAULT_PLANNER
from covpath.vehicle import VehicleName

MAX_MISSIONS = 500
"""Most missions one fleet job plans (a setting of the service may lower it)."""

__all__ = ["MAX_MISSIONS", "FleetMission", "FleetRequest", "Separation"]


def _error(field_name: str, message: str) -> PydanticCustomError:
    return PydanticCustomError("covpath", "{field}: {reason}", {"field": field_name, "reason": message})


class FleetMission(Frozen):
    """One mission of a fleet: where from and to, when it may leave (``earliest`` .. ``latest``, default
    ``earliest`` alone), how important it is (``priority``: higher is planned first), its speed, planner
    and parameters, an optional ``route`` to follow, and the ``vehicle`` that flies it."""

    id: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:\-]+$")]
    start: Position
    goal: Position
    earliest: AwareDatetime
    latest: AwareDatetime | None = None
    priority: Annotated[int, Field(ge=-1_000_000, le=1_000_000)] = 0
    speed_mps: Annotated[float, Field(gt=0.0, le=50.0, allow_inf_nan=False)] = 10.0
    planner: PlannerName = DEFAULT_PLANNER
    params: dict[str, Any] = Field(default_factory=dict)
    route: Annotated[tuple[Position, ...], Field(max_length=200)] = ()
    vehicle: VehicleName = "px4-multirotor"

    @model_validator(mode="after")
    def _window(self) -> FleetMission:
        if self.latest is not None and self.latest < self.earliest:
            raise _error("latest", "the departure window ends before it starts (latest < earliest)")
        if self.latest is not None and (self.latest - self.earliest).total_seconds() > 24 * 3600:
            raise _error("latest", "a departure window spans at most 24 hours")
        if not 2000 <= self.earliest.year <= 2200:
            raise _error("earliest", "must be between the years 2000 and 2200")
        return self

    @property
    def window_end(self) -> AwareDatetime:
        return self.latest if self.latest is not None else self.earliest


class Separation(Frozen):
    """What separates two flights, the buffers of every operational intent: laterally (m), vertically
    (m) and in time (s); ``volume_s``: the flight time one 4D volume covers."""

    lateral_m: Annotated[float, Field(ge=0.0, le=1000.0, allow_inf_nan=False)] = 20.0
    vertical_m: Annotated[float, Field(ge=0.0, le=500.0, allow_inf_nan=False)] = 10.0
    time_s: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)] = 30.0
    volume_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 15.0


class FleetRequest(Frozen):
    """A fleet job: the band, the missions, the zone sets (``POST /v1/zones``; F3548 intents uploaded
    there are zone sets too) and zones the operator is authorised for, other operators' intents given
    inline (``intents``: each an ``OperationalIntentDetails``, an ``OperationalIntent`` or a bare list of
    ``Volume4D``), the separation, the departure step of the deconfliction, and the cell-load limit
    (``max_uavs_per_cell`` UAVs served by one cell in a ``slot_s`` time slot; none by default)."""

    band: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[a-z0-9_]+$")]
    missions: Annotated[tuple[FleetMission, ...], Field(min_length=1, max_length=MAX_MISSIONS)]
    zones: Annotated[tuple[Annotated[str, Field(pattern=f"^{CONTENT_ID}$")], ...], Field(max_length=16)] = ()
    authorisations: Annotated[tuple[Annotated[str, Field(min_length=1, max_length=128)], ...],
                              Field(max_length=256)] = ()
    intents: Annotated[tuple[Any, ...], Field(max_length=1000)] = ()
    separation: Separation = Separation()
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS
    departure_step_s: Annotated[float, Field(ge=1.0, le=3600.0, allow_inf_nan=False)] = 60.0
    max_uavs_per_cell: Annotated[int, Field(ge=1, le=10_000)] | None = None
    slot_s: Annotated[float, Field(ge=1.0, le=3600.0, allow_inf_nan=False)] = 60.0

    @model_validator(mode="after")
    def _unique(self) -> FleetRequest:
        seen: dict[str, int] = {}
        for i, m in enumerate(self.missions):
            if m.id in seen:
                raise _error(f"missions[{i}].id", f"mission id {m.id!r} is also missions[{seen[m.id]}]")
            seen[m.id] = i
        return self

    def intent_sets(self) -> list[tuple[str, ZoneSet]]:
        """The inline intents as zone sets (:func:`covpath.airspace.parse.read_zones`, format ``f3548``);
        a bad one raises :class:`InvalidInput` naming ``intents[i]`` and its field."""
        import json

        from covpath.airspace.parse import read_zones

        out = []
        for i, doc in enumerate(self.intents):
            try:
                zs = read_zones(json.dumps(doc), "f3548", f"intent-{i}")
            except InvalidInput as e:
                problems = [(f"intents[{i}].{f}" if f else f"intents[{i}]", r) for f, r in e.problems]
                raise InvalidInput.many(problems) from None
            out.append((zs.zone_set_id, zs))
        return out

    @classmethod
    def parse(cls, data: str | bytes | dict[str, Any]) -> FleetRequest:
        """Validate JSON text or a dict; errors become :class:`InvalidInput` naming every field."""
        try:
            if isinstance(data, str | bytes):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as e:
            raise InvalidInput.many(problems(e)) from None
