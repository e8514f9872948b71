"""The base of covpath's specs and requests: immutable pydantic models with no unknown fields."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Frozen(BaseModel):
    """Base for covpath's specs: immutable, no unknown fields, JSON round-trip."""

    model_config = ConfigDict(frozen=True, extra="forbid")
