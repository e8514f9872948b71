"""Waiting for jobs and queries to finish, without polling.

One pub/sub connection per API process listens on :data:`services.keys.DONE_CHANNEL`, where workers
publish the id of every job or query that reaches a final state, and wakes the requests waiting for
it. A waiter always re-checks the state itself after registering and after timing out, so a message
missed while Redis was away costs at most the wait, never a wrong answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable

import redis.asyncio as aioredis

from services import keys

log = logging.getLogger("covpath.api")


class DoneWaiter:
    """Futures keyed by job or query id, resolved from the done channel."""

    def __init__(self, redis_url: str) -> None:
        self.redis_url = redis_url
        self._futures: dict[str, set[asyncio.Future]] = {}
        self._task: asyncio.Task | None = None
        self.subscribed = asyncio.Event()

    async def start(self) -> None:
        self._task = asyncio.create_task(self._listen(), name="covpath-done-listener")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.subscribed.wait(), 2.0)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task

    async def _listen(self) -> None:
        delay = 0.2
        while True:
            client = aioredis.Redis.from_url(self.redis_url, socket_connect_timeout=2)
            try:
                async with client.pubsub(ignore_subscribe_messages=True) as ps:
                    await ps.subscribe(keys.DONE_CHANNEL)
                    self.subscribed.set()
                    delay = 0.2
                    while True:
                        msg = await ps.get_message(timeout=30.0)
                        if msg is None or msg.get("type") != "message":
                            continue
                        ident = msg["data"].decode() if isinstance(msg["data"], bytes) else msg["data"]
                        for fut in self._futures.pop(ident, ()):
                            if not fut.done():
                                fut.set_result(True)
            except asyncio.CancelledError:
                raise
            except Exception as e:  # noqa: BLE001 - Redis away: reconnect with backoff
                self.subscribed.clear()
                log.warning("done listener lost Redis (%s); reconnecting", type(e).__name__)
                await asyncio.sleep(delay)
                delay = min(delay * 2, 2.0)
            finally:
                with contextlib.suppress(Exception):
                    await client.aclose()

    async def wait(self, ident: str, timeout: float, check: Callable[[], Awaitable[bool]]) -> bool:
        """Wait until ``check()`` is true (re-checked when ``ident`` is published), at most ``timeout`` s."""
        fut = asyncio.get_running_loop().create_future()
        self._futures.setdefault(ident, set()).add(fut)
        try:
            if await check():
                return True
            if timeout <= 0:
                return False
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(fut, timeout)
            return await check()
        finally:
            waiting = self._futures.get(ident)
            if waiting is not None:
                waiting.discard(fut)
                if not waiting:
                    self._futures.pop(ident, None)
