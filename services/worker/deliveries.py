"""Job callbacks: one task per delivery (:func:`services.callbacks.deliver`), retried with backoff."""

from __future__ import annotations

import logging

from celery import Task

from services import queue
from services.settings import get_settings
from services.worker.app import app
from services.worker.base import R

log = logging.getLogger("covpath.worker")

@app.task(name=queue.DELIVER_CALLBACK, bind=True, acks_late=True, ignore_result=True)
def deliver_callback(self: Task, uri: str, body: str, headers: dict[str, str]) -> str:
    """POST one callback (:func:`services.callbacks.deliver`), retried with backoff until delivered."""
    from services.callbacks import deliver

    s = get_settings()
    outcome, why = deliver(uri, body.encode(), headers, s.callback_secret, s.callback_timeout_s,
                           s.callback_allow_private)
    if outcome == "retry":
        n = self.request.retries
        if n >= s.callback_retries:
            log.warning("callback %s to %s given up after %d tries: %s", headers.get("X-Covpath-Event"), uri,
                        n + 1, why)
            return "given up"
        raise self.retry(countdown=min(300, 2**n), max_retries=s.callback_retries)
    if outcome == "refused":
        log.warning("callback to %s refused: %s", uri, why)
    R.count(f"callbacks_{outcome}")
    return outcome
