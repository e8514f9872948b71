"""Request size limits, checked before the work: body bytes (a pure ASGI middleware, so it costs nothing on
bodiless requests) and the length of a body's arrays (before its items are validated).

JSON bodies are limited to ``COVPATH_MAX_BODY_BYTES``, uploads (``POST /v1/cities``) to
``COVPATH_MAX_UPLOAD_BYTES``. A declared ``Content-Length`` over the limit is refused before any byte is
read; a body without one (chunked) is counted as it streams and, when it passes the limit, the app sees
the client disconnect and the answer is the same 413.
"""

from __future__ import annotations

from typing import Any

from fastapi import Depends, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from covpath.errors import InputTooLarge
from services.api.errors import BodyTooLarge, problem


class BodySizeLimit:
    """Refuse request bodies over the limit with 413 problem+json."""

    def __init__(self, app: ASGIApp, max_body: int, max_upload: int, upload_paths: tuple[str, ...]) -> None:
        self.app = app
        self.max_body = max_body
        self.max_upload = max_upload
        self.upload_paths = upload_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS", "DELETE"):
            await self.app(scope, receive, send)
            return
        upload = scope["path"].rstrip("/") in self.upload_paths
        limit = self.max_upload if upload else self.max_body
        what = "upload" if upload else "request body"
        for name, value in scope["headers"]:
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > limit:
                    resp = problem(413, BodyTooLarge.title, BodyTooLarge.code, field="body",
                                   reason=f"the {what} has {declared} bytes; the limit is {limit}",
                                   instance=scope["path"])
                    await resp(scope, receive, send)
                    return
                break
        seen = 0
        over = False
        answered = False

        async def refuse() -> None:
            nonlocal answered
            if not answered:
                answered = True
                resp = problem(413, BodyTooLarge.title, BodyTooLarge.code, field="body",
                               reason=f"the {what} passed the limit of {limit} bytes", instance=scope["path"])
                await resp(scope, receive, send)

        async def counted() -> Message:
            # past the limit the app sees the client go away, and its answer is replaced by the 413
            nonlocal seen, over
            if over:
                return {"type": "http.disconnect"}
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    over = True
                    return {"type": "http.disconnect"}
            return msg

        async def guarded(message: Message) -> None:
            if over:
                await refuse()
                return
            await send(message)

        try:
            await self.app(scope, counted, guarded)
        except Exception:
            if not over:
                raise
        if over:
            await refuse()


ARRAY_LIMITS: dict[str, tuple[str, str]] = {
    "plan-batch": ("requests", "max_batch"),
    "plan-fleet": ("missions", "max_fleet"),
}
"""Process -> (its body's array, the setting that bounds its length)."""


def check_array_length(body: Any, process: str, settings: Any) -> None:  # noqa: ANN401 - parsed JSON
    """Refuse a body whose array (:data:`ARRAY_LIMITS`) is longer than the setting allows, before any
    item is validated (``{"requests": [{}] * 100000}`` took 4.6 s of validation and a 23 MB 422 when the
    limit was checked after it): :class:`~covpath.errors.InputTooLarge` naming the array."""
    field, setting = ARRAY_LIMITS[process]
    items = body.get(field) if isinstance(body, dict) else None
    limit = getattr(settings, setting)
    if isinstance(items, list) and len(items) > limit:
        raise InputTooLarge(f"{len(items)} {field}; the limit is {limit} (COVPATH_{setting.upper()})", field)


def array_limit(process: str) -> Any:  # noqa: ANN401 - a FastAPI Depends
    """A route dependency that runs :func:`check_array_length` on the raw JSON body. FastAPI solves a
    route's dependencies before it validates the body, on the body it has parsed once already."""

    async def guard(request: Request) -> None:
        try:
            body = await request.json()
        except Exception:  # noqa: BLE001 - not JSON: the body's own validation says so
            return
        check_array_length(body, process, request.app.state.services.settings)

    return Depends(guard)
