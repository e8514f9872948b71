"""``python -m services.api``: uvicorn serving the API, configured from the settings.

The entry point of ``make run`` and of docker-compose's ``api`` service: binds ``COVPATH_HOST``:
``COVPATH_PORT`` (127.0.0.1:8000 by default) with ``COVPATH_API_WORKERS`` processes, uvloop and
httptools when installed.
"""

from __future__ import annotations

import importlib.util

import uvicorn

from services.settings import get_settings


def main() -> None:
    """Run uvicorn."""
    s = get_settings()
    fast = all(importlib.util.find_spec(m) is not None for m in ("uvloop", "httptools"))
    uvicorn.run(
        "services.api.main:app",
        host=s.host,
        port=s.port,
        workers=s.api_workers,
        loop="uvloop" if fast else "asyncio",
        http="httptools" if fast else "h11",
        log_level=s.log_level.lower(),
        access_log=False,
        timeout_graceful_shutdown=5,
    )


if __name__ == "__main__":
    main()
