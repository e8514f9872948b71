"""The worker's Celery app: the shared configuration (:mod:`services.queue`) with the tasks of
:mod:`services.worker.tasks`.

Run a worker with ``python -m services.worker`` (what ``make run`` and docker-compose do) or
``celery -A services.worker.app worker -Q plans,builds``.
"""

from __future__ import annotations

from services.queue import make_app

app = make_app(include=["services.worker.tasks"])
