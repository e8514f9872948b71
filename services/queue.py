"""The queue both sides share: the Celery configuration, the queues and the task names and routes.

The API imports this module to send tasks (:func:`make_app` without tasks: a producer); the worker's
app (:mod:`services.worker.app`) is the same configuration with its task modules included.
Task names are the constants below, so the two sides cannot disagree on them.

Reliability, chosen on purpose:

- **Late acks** (``task_acks_late``): a message is acknowledged after its task returns, not when it is
  received. Every covpath task is idempotent -- a tile writes only its own chunks with values that are a
  pure function of the map spec, finalize re-checks the chunks and sets a flag, a plan is a pure function
  of (map, request) cached under its content hash -- so running one twice is harmless, and losing one is
  not.
- **A worker lost mid-task requeues it** (``task_reject_on_worker_lost``): when a pool process dies
  (SIGKILL, OOM) the parent rejects the message with requeue instead of acknowledging it, so another
  process runs the task again. When the whole worker dies, its unacknowledged messages stay reserved in
  Redis and are restored after the visibility timeout.
- **Prefetch 1** (``worker_prefetch_multiplier = 1``): a process reserves one message at a time. A tile
  takes a while; prefetching more would park tiles on a busy worker while an idle one waits, and a dead
  worker would take them with it until the visibility timeout. Plans are short, so the price for them
  is one Redis round trip per task.
- **Visibility timeout longer than the longest task** (``visibility_timeout``, setting
  ``COVPATH_VISIBILITY_TIMEOUT_S``, default 1 h): Redis redelivers a reserved, unacknowledged message to
  another worker after this long, which is how a dead worker's tasks come back -- and also what would
  run a still-running task twice if it were shorter than the task. The longest task is a full batch plan
  (``max_batch`` plans of a few ms) or a tile; both are far below an hour.
- **Retries with backoff and jitter for I/O faults only**: tasks retry on ``OSError`` and Redis
  connection errors (``retry_backoff`` doubles from 1 s up to 60 s, ``retry_jitter`` randomises so a
  crowd of workers does not hammer a recovering store in step), never on covpath's ``CovpathError``
  (invalid input, unknown map, infeasible position): such a task fails at once and its job records the
  problem.
"""

from __future__ import annotations

from celery import Celery

from services.settings import get_settings

QUEUE_BUILDS = "builds"
"""Map builds: create, tiles, finalize (long tasks)."""
QUEUE_PLANS = "plans"
"""Plans, batches, point and slice queries (short tasks)."""

BUILD_MAP = "covpath.build_map"
BUILD_TILE = "covpath.build_tile"
FINALIZE_MAP = "covpath.finalize_map"
PLAN_PATH = "covpath.plan_path"
PLAN_BATCH = "covpath.plan_batch"
PLAN_FLEET = "covpath.plan_fleet"
QUERY_POINT = "covpath.query_point"
QUERY_PROFILE = "covpath.query_profile"
CHECK_ROUTE = "covpath.check_route"
REPAIR_ROUTE = "covpath.repair_route"
RENDER_SLICE = "covpath.render_slice"
RENDER_TILE = "covpath.render_tile"
RENDER_PATH = "covpath.render_path"
DELIVER_CALLBACK = "covpath.deliver_callback"

ROUTES: dict[str, dict[str, str]] = {
    BUILD_MAP: {"queue": QUEUE_BUILDS},
    BUILD_TILE: {"queue": QUEUE_BUILDS},
}
"""A build's first step and its tiles go to their own queue; everything else to :data:`QUEUE_PLANS` (the
default), ``finalize_map`` included: it only checks the chunks and sets a flag, and behind the tiles of
other builds it waited (56 s at 99 % with two builds queued)."""


def make_app(include: list[str] | None = None) -> Celery:
    """The Celery app configured from :class:`~services.settings.Settings`; ``include``: task modules
    (none for a producer such as the API)."""
    s = get_settings()
    app = Celery("covpath", broker=s.redis_url, backend=s.redis_url, include=include or [])
    transport = {
        "visibility_timeout": s.visibility_timeout_s,
        # sweep for the reserved messages of dead workers every few seconds (kombu's default is every
        # 100 s), so they come back soon after the visibility timeout, not minutes later
        "unacked_restore_interval": max(1, min(10, s.visibility_timeout_s // 4)),
        "unacked_restore_throttle": 1,
        # the sweep holds a Redis mutex; a worker killed while holding it would block every sweep for
        # kombu's default 300 s, so it expires within one visibility timeout
        "unacked_mutex_expire": max(5, min(300, s.visibility_timeout_s)),
        "socket_connect_timeout": 2,
        "socket_timeout": 10,
        "retry_on_timeout": True,
    }
    app.conf.update(
        task_serializer="json",
        result_serializer="json",
        accept_content=["json"],
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        broker_transport_options=transport,
        result_backend_transport_options=transport,
        broker_connection_retry_on_startup=True,
        broker_connection_max_retries=None,  # a worker waits for Redis to come back, forever
        task_default_queue=QUEUE_PLANS,
        task_routes=ROUTES,
        # Job state lives in covpath's own records (services.jobs); Celery's results are not read.
        task_ignore_result=True,
        result_expires=3600,
        # The API must answer 503 quickly when Redis is down, not block on publish retries.
        task_publish_retry=True,
        task_publish_retry_policy={"max_retries": 2, "interval_start": 0.0, "interval_step": 0.2,
                                   "interval_max": 0.5},
        worker_send_task_events=False,
        worker_hijack_root_logger=False,
        worker_cancel_long_running_tasks_on_connection_loss=False,
    )
    return app


def _ack_without_transaction() -> None:
    """Make kombu acknowledge Redis messages with a plain pipeline instead of a MULTI/EXEC transaction.

    Redis at ``maxmemory`` refuses every command queued inside a transaction, even deletions, so with a
    full Redis kombu's ``ZREM unacked_index`` + ``HDEL unacked`` failed and the worker exited
    (``OutOfMemoryError`` on the ack, measured by ``bench/redis_full.py``). Outside a transaction both
    commands free memory and a full Redis accepts them; they need no atomicity (restoring unacked
    messages skips an index entry whose message is gone).
    """
    from kombu.transport import redis as kombu_redis

    def _remove_from_indices(self, delivery_tag, pipe=None):  # noqa: ANN001, ANN202 - kombu's signature
        if pipe is not None:
            return pipe.zrem(self.unacked_index_key, delivery_tag).hdel(self.unacked_key, delivery_tag)
        with self.channel.conn_or_acquire() as client:
            return (client.pipeline(transaction=False).zrem(self.unacked_index_key, delivery_tag)
                    .hdel(self.unacked_key, delivery_tag))

    kombu_redis.QoS._remove_from_indices = _remove_from_indices


def _deliver_when_full() -> None:
    """Let the worker take a message even when Redis is too full to record it as unacknowledged.

    kombu writes every delivered message to its ``unacked`` index (so that a dead worker's messages can
    be restored after the visibility timeout); with Redis full that write fails and the worker exited.
    Then the message is kept in memory only and run: if this worker dies before finishing it, the heartbeat
    healer (:func:`services.worker.heal.heal_jobs`) redoes its job instead of the visibility timeout.
    """
    import logging

    import redis
    from kombu.transport import redis as kombu_redis
    from kombu.transport import virtual

    append = kombu_redis.QoS.append

    def append_when_full(self, message, delivery_tag):  # noqa: ANN001, ANN202 - kombu's signature
        try:
            append(self, message, delivery_tag)
        except (redis.exceptions.OutOfMemoryError, redis.exceptions.ExecAbortError):
            logging.getLogger("covpath.worker").warning(
                "Redis is full: message %s runs without its unacked record", delivery_tag)
            virtual.QoS.append(self, message, delivery_tag)

    kombu_redis.QoS.append = append_when_full


_ack_without_transaction()
_deliver_when_full()
