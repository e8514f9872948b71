"""``/v1/planners`` and ``/v1/formats``: the registries of the core, as clients and the page read them.

Both lists come from the core's registries (:data:`covpath.planners.PLANNERS`,
:data:`covpath.formats.FORMATS`), the same ones that validate ``POST /v1/paths``: a planner or format
listed here is accepted there, and nothing else is.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from covpath.formats import FORMATS
from covpath.planners import PLANNERS

router = APIRouter()


@router.get("/planners", summary="The planners: name, label, summary, and the JSON schema of their params")
async def list_planners() -> dict[str, Any]:
    return {"planners": [p.describe() for p in PLANNERS.values()]}


@router.get("/formats", summary="The output formats of a path: name, media type, file extension")
async def list_formats() -> dict[str, Any]:
    return {"formats": [f.describe() for f in FORMATS.values()]}
