"""The API's answers as pydantic models: the OpenAPI document types every response with them, so a
generated client (openapi-python-client, ...) parses paths, jobs, points and the rest into objects.

They describe what the routes return (the documents of :mod:`services.api.views`, :mod:`services.jobs`
and :mod:`covpath.query`, the GeoJSON of :mod:`covpath.formats.geojson`); every model allows extra
members, so a field added to a document never disappears from an answer.
"""

from __future__ import annotations

from typing import Any, Literal

from geojson_pydantic import Feature, FeatureCollection, LineString
from pydantic import BaseModel, ConfigDict, Field


class Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Link(Open):
    href: str
    rel: str
    type: str | None = None
    title: str | None = None
    templated: bool | None = None


class Tiles(Open):
    total: int
    done: int


class StatusInfo(Open):
    """OGC API - Processes statusInfo of a job."""

    jobID: str  # noqa: N815 - the OGC names
    processID: str  # noqa: N815
    type: Literal["process"] = "process"
    status: Literal["accepted", "running", "successful", "failed", "dismissed"]
    message: str | None = None
    progress: int = Field(ge=0, le=100)
    created: str | None = None
    started: str | None = None
    finished: str | None = None
    updated: str | None = None
    links: list[Link]
    mapID: str | None = None  # noqa: N815
    tiles: Tiles | None = None
    error: dict[str, Any] | None = None


class JobList(Open):
    jobs: list[StatusInfo]
    numberMatched: int  # noqa: N815
    numberReturned: int  # noqa: N815
    links: list[Link]


class PointAnswer(Open):
    """SINR, serving cell and feasibility at one point (``covpath.query.point``)."""

    map_id: str
    band: str
    x: float
    y: float
    agl: float
    z_amsl: float
    ground: float
    surface: float
    sinr_db: float | None = Field(description="null inside a building or the ground")
    serving_cell: str | None
    outage: bool | None = Field(description="SINR <= -6 dB")
    inside_obstacle: bool
    feasible: bool = Field(description="within the flight limits (floor, guard, ceiling)")


class Section(Open):
    """The vertical section along a line (``covpath.query.section``)."""

    map_id: str
    band: str
    samples: int
    step_m: float
    z0: float
    dz: float
    levels: int
    cells: list[str]
    x: list[float]
    y: list[float]
    lon: list[float] | None
    lat: list[float] | None
    ground: list[float]
    surface: list[float]
    floor: list[float]
    ceiling: list[float]
    sinr_db: list[list[float | None]]
    serving: list[list[int]]


class Metrics(Open):
    mean_sinr_db: float
    outage_probability: float = Field(description="share of the nodes with SINR <= -6 dB (0-1)")
    outage_lengths_m: list[float]
    mean_outage_length_m: float | None
    length_m: float
    length_normalised: float | None
    handovers: int
    n_nodes: int


class MissionSummary(Open):
    waypoints: list[int]
    items: int
    tolerance_m: float
    items_per_km: float
    outage_m: dict[str, float]
    mean_sinr_db: dict[str, float]
    notes: list[str]


class PathProperties(Open):
    map_id: str
    band: str
    planner: str
    params: dict[str, Any]
    map_crs: str | None = None
    vertical_reference: str
    vertical_reference_note: str
    vertical_datum: str
    amsl: list[float]
    agl: list[float]
    sinr_db: list[float]
    serving_cell: list[str]
    metrics: Metrics
    start: dict[str, Any]
    goal: dict[str, Any]
    constraints: dict[str, Any]
    mission: MissionSummary | None = None


class PathFeature(Feature[LineString, PathProperties]):
    """A planned path: a GeoJSON Feature (RFC 7946), a LineString of every node."""


class PathCollection(FeatureCollection[Feature[LineString | None, dict[str, Any]]]):
    """A batch's result: one Feature per request (``geometry: null`` and ``properties.error`` for one that
    failed)."""


class Bounds(Open):
    crs_epsg: int | None
    bbox: list[float]
    bbox_lonlat: list[float] | None


class MapInfo(Open):
    """A map's metadata (``GET /v1/maps/{id}``)."""

    map_id: str
    city_id: str
    city: str
    state: str
    bands: list[dict[str, Any]]
    antenna: dict[str, Any]
    bounds: Bounds
    vertical: dict[str, Any]
    grid: dict[str, Any]
    height_summary: dict[str, list[dict[str, float]]]
    links: list[Link]
    tiles: dict[str, Any] | None = None


class MapSummary(Open):
    map_id: str
    city_id: str
    city: str
    bands: list[str]
    antenna: str
    links: list[Link]


class MapList(Open):
    maps: list[MapSummary]


class CityInfo(Open):
    """A city's metadata (``GET /v1/cities/{id}``)."""

    id: str
    name: str
    links: list[Link] = []


class CityList(Open):
    cities: list[dict[str, Any]]


class PlannerList(Open):
    planners: list[dict[str, Any]]


class FormatInfo(Open):
    name: str
    media_type: str
    extension: str
    label: str


class FormatList(Open):
    formats: list[FormatInfo]


class Sites(Open):
    map_id: str
    antenna: str
    sites: list[dict[str, Any]]


class LandingPage(Open):
    title: str
    description: str
    links: list[Link]


class Conformance(Open):
    conformsTo: list[str]  # noqa: N815 - the OGC name


class ProcessList(Open):
    processes: list[dict[str, Any]]
    links: list[Link]


class ProcessDescription(Open):
    id: str
    title: str
    version: str
    jobControlOptions: list[str]  # noqa: N815
    inputs: dict[str, Any]
    outputs: dict[str, Any]


class Health(Open):
    status: str


class Ready(Open):
    status: str
    checks: dict[str, Any]


class ZoneSetInfo(Open):
    """A stored zone set: its id, name, source format, zone count and zones as GeoJSON (lon/lat)."""

    id: str
    name: str
    source: Literal["geojson", "ed269", "f3548"]
    zones: int
    geojson: dict[str, Any]
    links: list[Link]


class ZoneSetList(Open):
    zone_sets: list[dict[str, Any]]


class TrackPoint(Open):
    distance_m: float
    lon: float
    lat: float
    amsl: float
    agl: float
    t_s: float


class Span(Open):
    """A stretch of a checked mission: where it starts and ends, its length; a violation's ``kind``
    (``surface``, ``min_agl``, ``guard``, ``ceiling``, ``outside``, ``geozone``) and, for a geozone, its
    ``zone``, ``zone_set``, ``restriction``, ``limits`` and ``time``."""

    kind: str | None = None
    zone: str | None = None
    zone_set: str | None = None
    restriction: str | None = None
    limits: str | None = None
    time: list[str] | None = None
    length_m: float
    from_: TrackPoint = Field(alias="from")
    to: TrackPoint


class CheckMetrics(Open):
    mean_sinr_db: float
    outage_probability: float
    outage_lengths_m: list[float]
    mean_outage_length_m: float | None
    length_m: float
    handovers: int
    n_nodes: int
    outage_spans: list[Span]
    flight_time_s: float


class RouteCheck(Open):
    """A mission planned elsewhere, flown through the map: metrics, violations, track and profile."""

    band: str
    format: str
    points: int
    samples: int
    metrics: CheckMetrics
    violations: list[Span]
    violation_count: dict[str, int]
    notes: list[str]
    track: dict[str, Any]
    profile: dict[str, list[float | None]]


class RepairedFile(Open):
    format: str
    filename: str
    media_type: str
    base64: str


class RouteRepair(Open):
    """A mission with its failing spans re-planned: before / after summaries, spans, the file."""

    band: str
    planner: str
    before: dict[str, Any]
    after: dict[str, Any]
    spans: list[dict[str, Any]]
    changed_share: float
    check: RouteCheck
    mission: RepairedFile
