"""The path and query caches in Redis, bounded by entries and by bytes (oldest out), and room for the writes
a full Redis refuses.

An entry is a hash (a path's formats or its error; a query's body) with the cache TTL. Its key is indexed
in a sorted set by the time it was written (:data:`services.keys.PATHS_INDEX`,
:data:`~services.keys.QUERIES_INDEX`), its size in bytes (field names and values) in the hash
``<index>:sizes`` and the cache's total in ``<index>:bytes``. :func:`put` writes the entry, indexes it and
deletes the oldest entries while the cache holds more than ``max_entries`` entries or ``max_bytes`` bytes,
in one script, so the caches cannot grow until Redis is full.

**A full Redis heals itself.** With ``maxmemory-policy noeviction`` a Redis at ``maxmemory`` refuses every
write that needs memory (an ``OOM`` error). :func:`make_room` then deletes the oldest cache entries until
``need`` bytes are freed, with only the commands such a Redis still accepts (``DEL`` first: once a script
has written, Redis lets it finish), and :func:`put` and :func:`with_room` retry the write. The byte bound
defaults to a share of Redis' own ``maxmemory`` (:class:`Budget`), read again every
:data:`BUDGET_TTL_S` seconds, so raising ``maxmemory`` takes effect without a restart.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

import redis

from services import keys

log = logging.getLogger("covpath.cache")
T = TypeVar("T")

CACHES = (keys.PATHS_INDEX, keys.QUERIES_INDEX)
"""The indexes of the caches :func:`make_room` frees, in the order it frees them."""

ENTRY_OVERHEAD = 96
"""Bytes counted per entry on top of its key, field names and values (Redis' own bookkeeping)."""

ROOM_BYTES = 2 << 20
"""Bytes :func:`make_room` frees at least when a write was refused: a command needs about twice its size
while Redis parses it (its query buffer and its arguments), and a task its message and watch entry."""

BUDGET_SHARE = 0.25
"""Share of Redis' ``maxmemory`` each cache may hold when ``COVPATH_CACHE_MAX_BYTES`` is 0."""

BUDGET_UNLIMITED = 256 << 20
"""Bytes each cache may hold when Redis has no ``maxmemory`` (or does not say) and no setting is given."""

BUDGET_TTL_S = 5.0
"""Seconds a :class:`Budget` keeps the ``maxmemory`` it read."""


TRANSIENT_ERROR_S = 60.0
"""Seconds a path format's error caused by the server (:class:`~covpath.errors.Unavailable`: a part it
lacks) stays cached (its ``<format>_error_until`` field), so the error does not outlive its cause."""


def error_expired(until: bytes | None) -> bool:
    """Whether a cached ``<format>_error_until`` has passed (the error is then ignored and redone)."""
    return until is not None and float(until) < time.time()


def sizes(index: str) -> str:
    """Hash of the entries of the cache ``index`` -> their size in bytes."""
    return f"{index}:sizes"


def total(index: str) -> str:
    """Counter of the bytes of the entries of the cache ``index``."""
    return f"{index}:bytes"


# Deletes the oldest entries of one cache (KEYS[1] index, KEYS[2] sizes, KEYS[3] total) while the cache holds
# more than ARGV[1] entries or ARGV[2] bytes, or until ARGV[3] bytes are freed. DEL comes before any other
# write: Redis at maxmemory refuses a script's first write when it needs memory, not when it frees some.
_EVICT_LUA = """
local function evict(index, sz, tot, max_n, max_b, need)
  local freed, n = 0, 0
  local count = redis.call('ZCARD', index)
  local bytes = tonumber(redis.call('GET', tot) or '0')
  while count > 0 and (count > max_n or bytes > max_b or freed < need) do
    local old = redis.call('ZRANGE', index, 0, 63)
    if #old == 0 then break end
    for _, k in ipairs(old) do
      if not (count > max_n or bytes > max_b or freed < need) then break end
      redis.call('DEL', k)
      local b = tonumber(redis.call('HGET', sz, k) or '0')
      redis.call('HDEL', sz, k)
      redis.call('ZREM', index, k)
      freed, n, count, bytes = freed + b, n + 1, count - 1, bytes - b
    end
  end
  if n > 0 then redis.call('SET', tot, math.max(bytes, 0)) end
  return {n, freed}
end
"""

# KEYS: entry, index, sizes, total. ARGV: ttl (s), now, max entries, max bytes, entry bytes, field, value...
_PUT = _EVICT_LUA + """
redis.call('HSET', KEYS[1], unpack(ARGV, 6))
redis.call('EXPIRE', KEYS[1], tonumber(ARGV[1]))
redis.call('ZADD', KEYS[2], tonumber(ARGV[2]), KEYS[1])
redis.call('HINCRBY', KEYS[3], KEYS[1], tonumber(ARGV[5]))
redis.call('INCRBY', KEYS[4], tonumber(ARGV[5]))
return evict(KEYS[2], KEYS[3], KEYS[4], tonumber(ARGV[3]), tonumber(ARGV[4]), 0)[1]
"""

# KEYS: (index, sizes, total) per cache. ARGV: bytes to free. Returns {entries deleted, bytes freed}.
_ROOM = _EVICT_LUA + """
local need, n, freed = tonumber(ARGV[1]), 0, 0
for i = 1, #KEYS, 3 do
  if freed >= need then break end
  local got = evict(KEYS[i], KEYS[i + 1], KEYS[i + 2], math.huge, math.huge, need - freed)
  n, freed = n + got[1], freed + got[2]
end
return {n, freed}
"""


def entry_bytes(key: str, fields: dict[str, Any]) -> int:
    """The bytes an entry counts for: its key, field names and values, and :data:`ENTRY_OVERHEAD`."""
    n = len(key) + ENTRY_OVERHEAD
    for k, v in fields.items():
        n += len(k) + (len(v) if isinstance(v, bytes | str) else len(str(v)))
    return n


def is_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or what caused it) is Redis at ``maxmemory`` refusing a write: a command's
    ``OutOfMemoryError``, a script's ``OOM`` error, or kombu's wrapping of either."""
    for _ in range(4):
        if exc is None:
            return False
        if isinstance(exc, redis.exceptions.OutOfMemoryError) or "when used memory > 'maxmemory'" in str(exc):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def make_room(client: Any, need: int = ROOM_BYTES) -> Any:  # noqa: ANN401 - sync or asyncio client
    """Delete the oldest entries of the caches (paths first, then queries) until ``need`` bytes are freed
    or the caches are empty; the commands a full Redis accepts. Returns ``[entries, bytes]`` -- from an
    asyncio client, an awaitable of it."""
    ks = [k for index in CACHES for k in (index, sizes(index), total(index))]
    return client.eval(_ROOM, len(ks), *ks, int(need))


def with_room(client: redis.Redis, write: Callable[[], T], need: int = ROOM_BYTES, tries: int = 3) -> T:
    """``write()``, and when Redis refuses it for memory, :func:`make_room` and again (``tries`` times in
    all); the last refusal propagates when the caches have nothing left to free."""
    for k in range(tries):
        try:
            return write()
        except redis.exceptions.RedisError as e:
            if not is_full(e) or k == tries - 1:
                raise
            n, freed = make_room(client, need * (k + 1))
            log.warning("Redis is full: %d cache entries (%d bytes) deleted to make room", n, freed)
            if n == 0:
                raise
    raise AssertionError("unreachable")


def put(client: redis.Redis, key: str, index: str, fields: dict[str, Any], ttl_s: int,
        max_entries: int, max_bytes: int, room: redis.Redis | None = None) -> int:
    """Write the hash ``key`` with ``fields`` and TTL ``ttl_s``, index it in ``index``, and delete the
    oldest entries while the cache holds more than ``max_entries`` entries or ``max_bytes`` bytes; returns
    how many were deleted. A Redis too full for the write gets room made (:func:`with_room`); ``room``:
    the client whose caches are freed then (``client`` by default)."""
    size = entry_bytes(key, fields)
    args: list[Any] = [int(ttl_s), f"{time.time():.6f}", int(max_entries), int(max_bytes), size]
    for k, v in fields.items():
        args += [k, v]
    return int(with_room(room or client, lambda: client.eval(_PUT, 4, key, index, sizes(index), total(index),
                                                             *args), need=max(ROOM_BYTES, 4 * size)))


class Budget:
    """The byte bound of each cache: ``configured`` when not 0, else :data:`BUDGET_SHARE` of the Redis'
    ``maxmemory`` (:data:`BUDGET_UNLIMITED` when it has none or will not say), re-read every
    :data:`BUDGET_TTL_S` seconds."""

    def __init__(self, configured: int = 0) -> None:
        self.configured = int(configured)
        self._value = 0
        self._at = -1e9

    def bytes(self, client: redis.Redis) -> int:
        """The bound now."""
        if self.configured > 0:
            return self.configured
        now = time.monotonic()
        if now - self._at > BUDGET_TTL_S:
            self._at = now
            try:
                mm = int(client.config_get("maxmemory").get("maxmemory", 0))
            except (redis.exceptions.RedisError, ValueError):  # CONFIG disabled (managed Redis) or away
                mm = 0
            self._value = int(mm * BUDGET_SHARE) if mm > 0 else BUDGET_UNLIMITED
        return self._value
