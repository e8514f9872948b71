"""The worker's Celery app: the shared configuration (:mod:`services.queue`) with the tasks, one module
per job kind (:data:`TASK_MODULES`), and the heartbeat (:mod:`services.worker.heal`).

Run a worker with ``python -m services.worker`` (what ``make run`` and docker-compose do) or
``celery -A services.worker.app worker -Q plans,builds``.
"""

from __future__ import annotations

from services.queue import make_app

TASK_MODULES = ["services.worker.builds", "services.worker.paths", "services.worker.queries",
                "services.worker.deliveries", "services.worker.heal"]
"""The modules the worker imports: its tasks and its heartbeat's signal handlers."""

app = make_app(include=TASK_MODULES)
