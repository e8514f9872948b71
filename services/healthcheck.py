"""``python -m services.healthcheck api|worker``: container health checks (exit 0 when healthy).

``api``: ``GET /healthz`` on this container's port answers 200. ``worker``: a worker on this host sent a
heartbeat to Redis within the last ``keys.WORKER_FRESH_S`` (6 s).
"""

from __future__ import annotations

import socket
import sys
import time
import urllib.request

from services import keys
from services.settings import get_settings


def check_api() -> bool:
    s = get_settings()
    host = "127.0.0.1" if s.host in ("0.0.0.0", "::") else s.host
    with urllib.request.urlopen(f"http://{host}:{s.port}/healthz", timeout=3) as r:
        return r.status == 200


def check_worker() -> bool:
    import redis

    client = redis.Redis.from_url(get_settings().redis_url, socket_connect_timeout=2, socket_timeout=3)
    host = socket.gethostname()
    fresh = client.zrangebyscore(keys.WORKERS, time.time() - keys.WORKER_FRESH_S, "+inf")
    return any(m.decode().split("@", 1)[-1].startswith(host) for m in fresh)


def main(argv: list[str] | None = None) -> int:
    what = (sys.argv[1:] if argv is None else argv or ["api"])[0]
    try:
        ok = {"api": check_api, "worker": check_worker}[what]()
    except Exception as e:  # noqa: BLE001 - any failure is unhealthy
        print(f"unhealthy: {type(e).__name__}: {e}")
        return 1
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
