"""The path and query caches in Redis, bounded: each cache keeps at most N entries, oldest out.

An entry is a hash (a path's formats or its error; a query's body) with the cache TTL, and its key is
indexed in a sorted set by the time it was written (:data:`services.keys.PATHS_INDEX`,
:data:`~services.keys.QUERIES_INDEX`). :func:`put` writes the entry, indexes it and deletes the oldest
entries beyond ``max_entries``, in one script, so the caches cannot grow until Redis is full
(``COVPATH_CACHE_MAX_PATHS`` x ~27 KB for paths; job records and the broker's queues are not in them).
"""

from __future__ import annotations

import time
from typing import Any

import redis

# KEYS: entry, index. ARGV: ttl (s), now, max entries, field, value, ...
_PUT = """
redis.call('HSET', KEYS[1], unpack(ARGV, 4))
redis.call('EXPIRE', KEYS[1], tonumber(ARGV[1]))
redis.call('ZADD', KEYS[2], tonumber(ARGV[2]), KEYS[1])
local n = redis.call('ZCARD', KEYS[2]) - tonumber(ARGV[3])
if n > 0 then
  local old = redis.call('ZRANGE', KEYS[2], 0, n - 1)
  redis.call('ZREMRANGEBYRANK', KEYS[2], 0, n - 1)
  for _, k in ipairs(old) do redis.call('DEL', k) end
end
return math.max(n, 0)
"""


def put(client: redis.Redis, key: str, index: str, fields: dict[str, Any], ttl_s: int,
        max_entries: int) -> int:
    """Write the hash ``key`` with ``fields`` and TTL ``ttl_s``, index it in ``index``, and delete the
    oldest entries beyond ``max_entries``; returns how many were deleted."""
    args: list[Any] = [int(ttl_s), f"{time.time():.6f}", int(max_entries)]
    for k, v in fields.items():
        args += [k, v]
    return int(client.eval(_PUT, 2, key, index, *args))
