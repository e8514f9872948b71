"""Request bodies and the documented error responses of the API.

Path requests are covpath's own :class:`~covpath.request.PlanRequest` plus the map they are planned
on: the API validates exactly what the workers will plan.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Query
from pydantic import BaseModel, ConfigDict, Field

from covpath import specs
from covpath.bands import DEFAULT_BANDS
from covpath.city import CONTENT_ID
from covpath.formats import FORMATS
from covpath.request import PlanRequest
from covpath.volume import CHUNK
from services.api.errors import PROBLEM_JSON
from services.callbacks import Subscriber

SUBSCRIBER_DOC = ("callbacks when the job runs, succeeds or fails (OGC API - Processes; signed POSTs of the "
                  "job's statusInfo, docs/integration.md); not called when the answer needs no job")


MapId = Annotated[str, Field(pattern=f"^{CONTENT_ID}$", description="a map's content-addressed id")]
CityRef = Annotated[str, Field(pattern=f"^(demo|{CONTENT_ID})$", max_length=16,
                               description="'demo' or a city's content-addressed id (16 hex digits)")]
JobId = Annotated[str, Field(pattern=r"^[0-9a-f]{32}$", description="a job's id (32 hex digits)")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
PathFormat = Literal[tuple(FORMATS)]  # type: ignore[valid-type]
"""The registered output formats (:data:`covpath.formats.FORMATS`)."""

FormatQuery = Annotated[
    PathFormat,
    Query(description="output format: " + ", ".join(f"{f.name} ({f.label})" for f in FORMATS.values())
          + "; GET /v1/formats lists them"),
]


class Problem(BaseModel):
    """RFC 9457 problem details, with covpath's ``code``, ``field`` and ``reason``."""

    type: str = Field(examples=["urn:covpath:problem:outside-area"])
    title: str
    status: int
    detail: str
    instance: str | None = None
    code: str = Field(description="stable machine-readable error code")
    field: str | None = Field(None, description="dotted path of the offending input, e.g. start.agl")
    reason: str = Field(description="what is wrong with it")


def _problem(description: str) -> dict[str, Any]:
    return {"model": Problem, "description": description, "content": {PROBLEM_JSON: {}}}


PROBLEMS: dict[int | str, dict[str, Any]] = {
    400: _problem("malformed request (e.g. not JSON)"),
    401: _problem("missing API key"),
    403: _problem("invalid API key"),
    404: _problem("unknown city, map, band or job"),
    409: _problem("the map is still being built"),
    413: _problem("body or upload too large"),
    422: _problem("invalid input: the field and the reason are named"),
    503: _problem("Redis or the store is unavailable; retry"),
}


MAP_RULES: dict[str, Any] = {"allOf": [
    {"description": "the area is area (map CRS) or area_lonlat (WGS 84), not both",
     "anyOf": [{"properties": {"area": {"type": "null"}}},
               {"properties": {"area_lonlat": {"type": "null"}}}]},
    {"description": f"a tile is at most {CHUNK} columns or a multiple of {CHUNK} (covpath.volume.MapSpec)",
     "anyOf": [{"properties": {"tile": {"maximum": CHUNK}}},
               {"properties": {"tile": {"multipleOf": CHUNK}}}]},
    {"description": "bands are built-in band ids (covpath.bands.resolve_bands: others are 404)",
     "properties": {"bands": {"items": {"enum": list(DEFAULT_BANDS)}}}},
]}
"""What ``POST /v1/maps`` checks of :class:`MapRequest` beyond its fields' own schemas, as JSON Schema
(2020-12): the rules across fields (given means present and not null) and those of the map's spec. Kept
out of the properties' schemas, so a generated client keeps their types (``int``, ``list[str]``)."""
LONLAT_BOX = [{"minimum": -180.0, "maximum": 180.0}, {"minimum": -90.0, "maximum": 90.0},
              {"minimum": -180.0, "maximum": 180.0}, {"minimum": -90.0, "maximum": 90.0}]
"""The ranges of ``[lon0, lat0, lon1, lat1]`` (:func:`covpath.crs.lonlat_box`), as ``prefixItems``."""


class MapRequest(BaseModel):
    """What to build: a city, bands, antennas, an optional area (``area`` or ``area_lonlat``, not both) and
    the volume's top."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=MAP_RULES)

    city: CityRef = "demo"
    bands: list[str] = Field(default_factory=lambda: list(specs.DEFAULT_BANDS), min_length=1, max_length=16,
                             description=f"band ids, each once; built in: {', '.join(DEFAULT_BANDS)}",
                             json_schema_extra={"uniqueItems": True})
    antenna: Literal["omni", "sector3"] = specs.DEFAULT_ANTENNA
    area: tuple[Finite, Finite, Finite, Finite] | None = Field(
        None, description="[xmin, ymin, xmax, ymax] in the city's CRS (xmin < xmax, ymin < ymax, inside the "
                          "city, at least 8 m x 8 m); not with area_lonlat; default: the city's evaluation "
                          "area"
    )
    area_lonlat: tuple[Finite, Finite, Finite, Finite] | None = Field(
        None, description="the area as [lon0, lat0, lon1, lat1] (WGS 84, lon0 < lon1, lat0 < lat1): the "
                          "map-CRS box enclosing it; not with area",
        json_schema_extra={"prefixItems": LONLAT_BOX},
    )
    top_agl: float = Field(specs.DEFAULT_TOP_AGL, gt=10.0, le=500.0, allow_inf_nan=False,
                           description="volume top above the highest ground, m")
    tile: int = Field(512, ge=8, le=1024, description="tile edge (columns) of the build's fan-out: at most "
                      "128 or a multiple of 128 (chunks are at most 128 columns). Every multiple of 128 "
                      "gives the same voxels and names the same map; a tile under 128 is also the chunk "
                      "edge and names another map")
    exact: bool = Field(False, description="every cell computed exactly at every voxel (no far-field "
                        "aggregation beyond 500 m): the reference mode, for small cities")
    resolution_m: Literal[1, 2, 5] = Field(specs.DEFAULT_RESOLUTION,
                                           description="horizontal voxel size, m; a voxel column keeps the "
                                           "highest surface it covers (obstacles stay conservative)")
    subscriber: Subscriber | None = Field(None, description=SUBSCRIBER_DOC)


class PathRequest(PlanRequest):
    """One path: a :class:`~covpath.request.PlanRequest` and the map to plan it on."""

    map: MapId
    subscriber: Subscriber | None = Field(None, description=SUBSCRIBER_DOC)

    def plan_request(self) -> dict[str, Any]:
        """The request as the worker plans it (JSON, without ``map`` and ``subscriber``)."""
        return self.model_dump(mode="json", exclude={"map", "subscriber"})

    def key(self) -> str:
        """The path cache key: :meth:`PlanRequest.cache_key` on the map (a hash of every field)."""
        return self.cache_key(self.map)

    @property
    def download_name(self) -> str:
        """The file name (without extension) a download of this path gets: ``<planner>-<band>``."""
        return f"{self.planner}-{self.band}"


class BatchRequest(BaseModel):
    """Many path requests at once (fleet software); the job's result is a FeatureCollection."""

    model_config = ConfigDict(extra="forbid")

    requests: list[PathRequest] = Field(min_length=1)
    subscriber: Subscriber | None = Field(None, description=SUBSCRIBER_DOC)
