"""``python -m services.worker``: one Celery worker configured from the settings.

The entry point of ``make run`` and of docker-compose's ``worker`` service. Each pool process computes
tiles and plans on ``COVPATH_WORKER_THREADS`` numba threads (default 1: ``NUMBA_NUM_THREADS`` is set
before numba is imported), so ``N`` workers on ``N`` cores build ``N`` times faster instead of
oversubscribing the cores. Extra arguments go to ``celery worker`` (e.g. ``--hostname w2@%h``).
"""

from __future__ import annotations

import os
import sys

from services.settings import get_settings


def main(argv: list[str] | None = None) -> None:
    """Run ``celery worker`` with the queues, concurrency and log level of the settings."""
    s = get_settings()
    os.environ["NUMBA_NUM_THREADS"] = str(s.worker_threads)
    from services.worker.app import app

    args = [
        "worker",
        f"--queues={','.join(s.queues)}",
        f"--concurrency={s.worker_concurrency}",
        f"--loglevel={s.log_level}",
        "--without-gossip",
        "--without-mingle",
        *(sys.argv[1:] if argv is None else argv),
    ]
    app.worker_main(args)


if __name__ == "__main__":
    main()
