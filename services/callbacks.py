"""Job callbacks (OGC API - Processes ``subscriber``): who to call when a job runs, succeeds or fails.

A request that creates a job (a map build, a path, a batch, or an OGC execution) may carry
``subscriber: {successUri, failedUri, inProgressUri}``. The API checks the URIs (:func:`check_uri`) and
attaches the subscriber to the job (a request that joins a running identical job joins its callbacks
too); the worker, on each state change, queues one delivery per URI that wants it:
``inProgressUri`` when the job starts running, ``successUri`` when it is successful, ``failedUri`` when
it fails. A dismissed job calls nobody.

A delivery is an HTTP ``POST`` of the job's OGC ``statusInfo`` (JSON, with the links to its results) and
the headers

- ``X-Covpath-Event``: ``running``, ``successful`` or ``failed``; ``X-Covpath-Job``: the job id;
- ``X-Covpath-Delivery``: an id, the same on every retry of one delivery (receivers deduplicate on it);
- ``X-Covpath-Signature: t=<unix time>,v1=<hex>``: HMAC-SHA256 with ``COVPATH_CALLBACK_SECRET`` of
  ``"<t>." + body`` (check it, and that ``t`` is recent, to know the call is ours and fresh); absent when
  no secret is configured.

A 2xx answer ends it; anything else (another status, a timeout of ``COVPATH_CALLBACK_TIMEOUT_S``, a
refused connection) is retried with exponential backoff (1, 2, 4, ... s, at most 5 min apart) up to
``COVPATH_CALLBACK_RETRIES`` times. Redirects are not followed. URIs must be ``http`` or ``https`` and
every address their host resolves to must be public: loopback, private, link-local, multicast and
reserved addresses are refused at submission and again at each delivery, unless
``COVPATH_CALLBACK_ALLOW_PRIVATE`` is set (tests, or a receiver inside the deployment). Limits, stated:
the connection resolves the host once more, so a host that answers DNS differently from one lookup to
the next (DNS rebinding) is not stopped by the check alone -- put callbacks behind an egress proxy where
that matters; and ``COVPATH_CALLBACK_TIMEOUT_S`` bounds each phase of a call (connect, each read), not
the whole call.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import socket
import time
import uuid
from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator

from covpath.errors import InvalidInput

EVENTS: dict[str, str] = {"running": "inProgressUri", "successful": "successUri", "failed": "failedUri"}
"""Job status -> the subscriber URI called on it."""

Uri = Annotated[str, Field(min_length=8, max_length=2048)]


class Subscriber(BaseModel):
    """OGC API - Processes ``subscriber``: the URIs to call on a job's state changes."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    successUri: Uri | None = None  # noqa: N815 - the OGC names
    failedUri: Uri | None = None  # noqa: N815
    inProgressUri: Uri | None = None  # noqa: N815

    @field_validator("successUri", "failedUri", "inProgressUri")
    @classmethod
    def _http(cls, v: str | None) -> str | None:
        if v is not None:
            _syntax(v)
        return v

    def uris(self) -> dict[str, str]:
        """``{field: uri}`` of the URIs given."""
        return {k: v for k, v in self.model_dump().items() if v}


def _syntax(uri: str) -> None:
    if not uri.isprintable() or any(c.isspace() for c in uri):
        raise ValueError("the URL has white space or control characters")
    parts = urlsplit(uri)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ValueError(f"{uri!r} is not an http(s) URL")
    if parts.username or parts.password:
        raise ValueError("credentials in the URL are not accepted; the calls are signed instead")
    _ = parts.port  # ValueError for a port that is not a number in 0..65535


def check_uri(uri: str, allow_private: bool, field: str = "subscriber") -> str:
    """``uri`` when it may be called; :class:`InvalidInput` naming ``field`` otherwise (see the module
    docstring)."""
    try:
        _syntax(uri)
    except ValueError as e:
        raise InvalidInput(str(e), field) from None
    parts = urlsplit(uri)
    if allow_private:
        return uri
    try:
        infos = socket.getaddrinfo(parts.hostname, parts.port or (443 if parts.scheme == "https" else 80),
                                   type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        raise InvalidInput(f"the host {parts.hostname!r} does not resolve", field) from None
    for info in infos:
        addr = ipaddress.ip_address(info[4][0].split("%", 1)[0])
        if not addr.is_global:
            raise InvalidInput(f"{parts.hostname} resolves to {addr}, which is not a public address "
                               "(loopback, private, link-local or reserved)", field)
    return uri


def check_subscriber(sub: Subscriber | None, allow_private: bool, prefix: str = "subscriber") -> None:
    """Check every URI of ``sub`` (:func:`check_uri`, the field ``subscriber.<name>``)."""
    if sub is None:
        return
    for name, uri in sub.uris().items():
        check_uri(uri, allow_private, f"{prefix}.{name}")


def deliveries(subscribers: list[dict[str, str]], status: str, doc: dict[str, object]
               ) -> list[tuple[str, str, dict[str, str]]]:
    """The ``(uri, body, headers)`` to POST for a job now in ``status`` (``doc``: its statusInfo)."""
    field = EVENTS.get(status)
    if field is None:
        return []
    body = json.dumps(doc, separators=(",", ":"))
    return [(sub[field], body, {"X-Covpath-Event": status, "X-Covpath-Job": str(doc["jobID"]),
                                "X-Covpath-Delivery": uuid.uuid4().hex})
            for sub in subscribers if sub.get(field)]


def signature(body: bytes, secret: str, t: int | None = None) -> str:
    """The ``X-Covpath-Signature`` header value of ``body``: ``t=<unix time>,v1=<HMAC-SHA256 hex>``."""
    t = int(time.time()) if t is None else int(t)
    mac = hmac.new(secret.encode(), f"{t}.".encode() + body, hashlib.sha256).hexdigest()
    return f"t={t},v1={mac}"


def verify(body: bytes, header: str, secret: str, max_age_s: float = 300.0) -> bool:
    """Whether ``header`` signs ``body`` with ``secret`` within ``max_age_s`` (what a receiver does)."""
    try:
        parts = dict(p.split("=", 1) for p in header.split(","))
        t = int(parts["t"])
    except (KeyError, ValueError):
        return False
    if abs(time.time() - t) > max_age_s:
        return False
    return hmac.compare_digest(signature(body, secret, t), header)


Outcome = Literal["delivered", "refused", "retry"]


def deliver(uri: str, body: bytes, headers: dict[str, str], secret: str, timeout_s: float,
            allow_private: bool) -> tuple[Outcome, str]:
    """POST ``body`` to ``uri`` once: ``("delivered", status)``, ``("refused", why)`` for a URI that may
    no longer be called (no retry), or ``("retry", why)``."""
    import httpx

    try:
        check_uri(uri, allow_private)
    except InvalidInput as e:
        return "refused", e.reason or str(e)
    h = {"Content-Type": "application/json", "User-Agent": "covpath-callbacks/1", **headers}
    if secret:
        h["X-Covpath-Signature"] = signature(body, secret)
    try:
        r = httpx.post(uri, content=body, headers=h, timeout=timeout_s, follow_redirects=False)
    except httpx.InvalidURL as e:
        return "refused", str(e)
    except httpx.HTTPError as e:
        return "retry", f"{type(e).__name__}: {e}"
    if 200 <= r.status_code < 300:
        return "delivered", str(r.status_code)
    return "retry", f"HTTP {r.status_code}"
