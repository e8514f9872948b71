"""What a path request is: :class:`Position` (a start or goal) and :class:`PlanRequest` (band, planner,
parameters, endpoints, flight constraints), parsed at the boundary (HTTP, queue, CLI) into frozen models.

``PlanRequest.planner`` takes the names of the planner registry (:data:`covpath.planners.PLANNERS`);
``params`` are checked against that planner's parameter model and stored with every default filled in,
so equal requests have equal JSON and an equal :meth:`PlanRequest.cache_key`. Validation errors become
:class:`~covpath.errors.InvalidInput` naming the field (``start.lon``, ``params.c_norm``, ...).
"""

from __future__ import annotations

import hashlib
from typing import Annotated, Any, Literal

from pydantic import AwareDatetime, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from covpath.airspace.space import DEFAULT_BUFFER_M
from covpath.city import CONTENT_ID
from covpath.errors import InvalidInput
from covpath.frozen import Frozen
from covpath.planners import PLANNERS, PlannerSpec
from covpath.profile import DEFAULT_CONSTRAINTS, FlightConstraints
from covpath.specs import DEFAULT_PLANNER
from covpath.vehicle import VehicleName

PLAN_VERSION = "2"
"""Bumped whenever a change alters planned paths; part of every cache key."""

PlannerName = Literal[tuple(PLANNERS)]  # type: ignore[valid-type]
"""The registered planner names (:data:`covpath.planners.PLANNERS`)."""

Finite = Annotated[float, Field(allow_inf_nan=False)]

__all__ = ["PLAN_VERSION", "MissionOptions", "PlanRequest", "PlannerName", "Position", "problems"]


def _error(field_name: str, message: str) -> PydanticCustomError:
    return PydanticCustomError("covpath", "{field}: {reason}", {"field": field_name, "reason": message})


# The cross-field rules of the validators below, in JSON Schema (2020-12, as OpenAPI 3.1 reads it), so the
# OpenAPI document states them: a field counts as given when present and not null (the validators test
# ``is not None``), so "absent" is ``{"type": "null"}`` under ``properties`` (missing or null).
_NUMBER: dict[str, Any] = {"type": "number"}
_NULL: dict[str, Any] = {"type": "null"}

POSITION_RULES: dict[str, Any] = {"allOf": [
    {"description": "a position is x, y (map CRS) or lon, lat (WGS 84): one pair, both of its members",
     "oneOf": [
         {"title": "x, y", "required": ["x", "y"],
          "properties": {"x": _NUMBER, "y": _NUMBER, "lon": _NULL, "lat": _NULL}},
         {"title": "lon, lat", "required": ["lon", "lat"],
          "properties": {"lon": _NUMBER, "lat": _NUMBER, "x": _NULL, "y": _NULL}},
     ]},
    {"description": "at most one altitude: agl (above ground) or z (AMSL)",
     "anyOf": [{"properties": {"agl": _NULL}}, {"properties": {"z": _NULL}}]},
]}
"""What :meth:`Position._one_form` checks, as JSON Schema (the model's ``json_schema_extra``)."""

YEAR_2000_2200 = r"^(20[0-9]{2}|21[0-9]{2}|2200)-"
"""A date-time string whose year is 2000-2200 (what the departure checks ask), as a JSON Schema pattern."""


class Position(Frozen):
    """A start or goal: ``x``, ``y`` in the map's CRS or ``lon``, ``lat`` (WGS84), and optionally an
    altitude, ``agl`` (m above ground) or ``z`` (m AMSL, the map's vertical datum). Without one the
    lowest feasible altitude is used."""

    model_config = ConfigDict(json_schema_extra=POSITION_RULES)

    x: Finite | None = None
    y: Finite | None = None
    lon: Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)] | None = None
    lat: Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False)] | None = None
    agl: Annotated[float, Field(ge=0.0, le=10_000.0, allow_inf_nan=False)] | None = None
    z: Annotated[float, Field(ge=-1_000.0, le=20_000.0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Position:
        xy = (self.x is not None, self.y is not None)
        ll = (self.lon is not None, self.lat is not None)
        if any(xy) and any(ll):
            raise _error("lon", "give either x, y (map CRS) or lon, lat (WGS84), not both")
        if not any(xy) and not any(ll):
            raise _error("x", "a position needs x, y (map CRS) or lon, lat (WGS84)")
        if any(xy) and not all(xy):
            raise _error("y" if xy[0] else "x", "x and y go together")
        if any(ll) and not all(ll):
            raise _error("lat" if ll[0] else "lon", "lon and lat go together")
        if self.agl is not None and self.z is not None:
            raise _error("z", "give at most one altitude: agl (above ground) or z (AMSL)")
        return self


class MissionOptions(Frozen):
    """How a path becomes a mission (QGroundControl, ArduPilot, DJI WPML, GPX ...; :mod:`covpath.simplify`).

    ``tolerance_m``: the waypoint simplification's 3D tolerance (0 keeps every direction change);
    ``max_items``: at most this many waypoints, the tolerance widened to fit (the autopilot formats add
    up to 3 items: take-off, speed, land or RTL; PX4 keeps 500 mission items by default); ``speed_mps``:
    the cruise speed the mission sets; ``end``: what the vehicle does at the goal (``land``, ``rtl``:
    return to launch, ``hover``: nothing). For the ASTM F3548 operational intent
    (:mod:`covpath.formats.intent`): ``departure`` (take-off time, with a time zone), the buffers around
    the flight (``lateral_buffer_m``, ``vertical_buffer_m``, ``time_buffer_s``), the flight time
    ``volume_s`` one 4D volume covers, and the ``vehicle`` profile that times the flight
    (:data:`covpath.vehicle.VEHICLES`: ``px4-multirotor``, ``ardupilot-copter``, ``dji``)."""

    tolerance_m: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = 2.0
    max_items: Annotated[int, Field(ge=2, le=100_000)] = 500
    speed_mps: Annotated[float, Field(gt=0.0, le=50.0, allow_inf_nan=False)] = 10.0
    end: Literal["land", "rtl", "hover"] = "land"
    departure: Annotated[AwareDatetime | None, Field(
        description="take-off time, RFC 3339 with a time zone, in the years 2000-2200",
        json_schema_extra={"pattern": YEAR_2000_2200})] = None
    lateral_buffer_m: Annotated[float, Field(ge=0.0, le=1000.0, allow_inf_nan=False)] = 20.0
    vertical_buffer_m: Annotated[float, Field(ge=0.0, le=500.0, allow_inf_nan=False)] = 10.0
    time_buffer_s: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)] = 30.0
    volume_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 60.0
    vehicle: VehicleName = "px4-multirotor"

    @model_validator(mode="after")
    def _plausible_departure(self) -> MissionOptions:
        if self.departure is not None and not 2000 <= self.departure.year <= 2200:
            raise _error("departure", "must be between the years 2000 and 2200")
        return self


def _with_params_rules(schema: dict[str, Any]) -> None:
    """Add :func:`params_rules` to :class:`PlanRequest`'s JSON Schema (built when the schema is, from the
    planner registry as it is then)."""
    schema.update(params_rules())


class PlanRequest(Frozen):
    """One path request: band, planner and its parameters, start, goal, flight constraints, mission options.

    ``params`` is validated against the planner's parameter model (``PLANNERS[planner].params``, e.g.
    ``caastar``: ``sinr_threshold_db=-3``, ``c_norm=1.5``, ``allow_backward=False``) and stored with every
    default filled in, so equal requests have equal JSON and equal :meth:`cache_key`.
    """

    model_config = ConfigDict(json_schema_extra=_with_params_rules)

    band: Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[a-z0-9_]+$")]
    planner: PlannerName = DEFAULT_PLANNER
    start: Position
    goal: Position
    params: dict[str, Any] = Field(default_factory=dict)
    constraints: FlightConstraints = DEFAULT_CONSTRAINTS
    mission: MissionOptions = MissionOptions()
    zones: Annotated[tuple[Annotated[str, Field(pattern=f"^{CONTENT_ID}$")], ...], Field(max_length=16)] = ()
    """Zone set ids (``POST /v1/zones``) whose geozones the path must respect (:mod:`covpath.airspace`)."""
    authorisations: Annotated[tuple[Annotated[str, Field(min_length=1, max_length=128)], ...],
                              Field(max_length=256)] = ()
    """Ids of the ``REQ_AUTHORISATION`` / ``CONDITIONAL`` zones the operator holds an authorisation for."""
    zone_buffer_m: Annotated[float, Field(ge=0.0, le=500.0, allow_inf_nan=False)] = DEFAULT_BUFFER_M
    """Lateral buffer kept around every zone, m."""
    route: Annotated[tuple[Position, ...], Field(max_length=200)] = ()
    """Waypoints between start and goal that the ground track follows (fleet software's corridor); the
    planners then plan heights (and ``caa3d`` its 3D path in a corridor) along start -> route -> goal."""

    @model_validator(mode="before")
    @classmethod
    def _normalise_params(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        name = data.get("planner", DEFAULT_PLANNER)
        spec = PLANNERS.get(name) if isinstance(name, str) else None
        if not isinstance(spec, PlannerSpec):
            return data  # the planner field reports it
        raw = data.get("params")
        raw = {} if raw is None else raw
        if isinstance(raw, Frozen):
            raw = raw.model_dump()
        try:
            params = spec.params.model_validate(raw).model_dump(mode="json")
        except ValidationError as e:
            err = e.errors()[0]
            where = ".".join(str(p) for p in ("params", *err["loc"]))
            raise _error(where, err["msg"]) from None
        return {**data, "params": params}

    @property
    def has_airspace(self) -> bool:
        """Whether the request names zone sets or a route."""
        return bool(self.zones or self.route)

    @property
    def planner_params(self) -> Frozen:
        """``params`` as the planner's typed model."""
        return PLANNERS[self.planner].params.model_validate(self.params)

    def cache_key(self, map_id: str) -> str:
        """SHA-256 (hex) of the map id, band, planner, params, start, goal, constraints, mission options and
        versions."""
        # PlanRequest's own fields only, in their declared order: a subclass's extra fields do not change it
        body = self.model_dump_json(include=_KEY_FIELDS)
        if self.has_airspace:  # requests without zones or route keep the keys they always had
            body += self.model_dump_json(include=_AIRSPACE_FIELDS)
        return hashlib.sha256(f"{PLAN_VERSION}:{map_id}:".encode() + body.encode()).hexdigest()

    @classmethod
    def parse(cls, data: str | bytes | dict[str, Any]) -> PlanRequest:
        """Validate JSON text or a dict; errors become :class:`InvalidInput` naming the field."""
        try:
            if isinstance(data, str | bytes):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as e:
            field, reason = problems(e, 1)[0]
            raise InvalidInput(reason, field) from None


def params_rules() -> dict[str, Any]:
    """What :meth:`PlanRequest._normalise_params` checks, as JSON Schema: ``params`` is an object of the
    parameters of ``planner`` (``caastar`` when no planner is given), one ``anyOf`` branch per planner."""
    branches = []
    for name, spec in PLANNERS.items():
        params = spec.params.model_json_schema()
        branch: dict[str, Any] = {"title": name, "properties": {"planner": {"const": name}, "params": params}}
        if name != PlanRequest.model_fields["planner"].default:
            branch["required"] = ["planner"]
        branches.append(branch)
    return {"allOf": [{"description": "params are the parameters of the planner (GET /v1/planners)",
                       "anyOf": branches}]}


def problems(e: ValidationError, limit: int = 50) -> list[tuple[str | None, str]]:
    """``(field, reason)`` of the first ``limit`` errors of a validation: the field a dotted path with list
    indices in brackets (``missions[3].latest``, ``params.c_norm``), covpath's own errors (raised with
    :func:`_error`) with the field and reason they name."""
    out: list[tuple[str | None, str]] = []
    for err in e.errors()[:limit]:
        loc = [str(p) for p in err["loc"]]
        ctx = err.get("ctx") or {}
        if err["type"] == "covpath":
            loc.append(str(ctx["field"]))
            reason = str(ctx["reason"])
        else:
            reason = err["msg"]
        path = ""
        for part in loc:
            path += f"[{part}]" if part.isdigit() else (f".{part}" if path else part)
        out.append((path or None, reason))
    return out


_AIRSPACE_FIELDS = {"zones", "authorisations", "zone_buffer_m", "route"}
_KEY_FIELDS = set(PlanRequest.model_fields) - _AIRSPACE_FIELDS
