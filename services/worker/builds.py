"""Map builds, fanned out per tile.

A map build is ``build_map`` (create the map group and its empty arrays, enqueue one ``build_tile`` per
tile not yet written -- as Redis counted them and as the store shows them), then ``build_tile`` x N (each
writes its own chunks and counts itself in a Redis set; progress = written / total), and the tile that
completes the set enqueues ``finalize_map``, which sets the map's ``complete`` flag. Every worker's
heartbeat enqueues again the missing tiles of a build that has written no tile for ``build_stall_s``
(:func:`services.worker.heal.heal_builds`). A dismissed job's remaining tiles do nothing. Tiles written by
an earlier, dismissed or lost build of the same map are not redone.
"""

from __future__ import annotations

import json
import time
from typing import Any

from celery import Task

from covpath.errors import CovpathError, MapNotReady
from services import keys, queue
from services.settings import get_settings
from services.worker.base import R, error_record, task


@task(queue.BUILD_MAP)
def build_map(self: Task, job_id: str, spec: dict[str, Any]) -> str:
    """Create the map of ``spec`` (rasters, empty arrays; horizons come per tile), enqueue missing tiles."""
    from covpath.volume import MapSpec

    jobs = R.jobs
    if not jobs.is_live(job_id):
        return "skipped"
    jobs.start(job_id, message="creating the map")
    try:
        spec_ = MapSpec.model_validate(spec)
        map_id = spec_.map_id
        store = R.store
        state = store.map_state(map_id)
        if state == "complete":
            jobs.succeed(job_id, result_key=map_id, message="the map was already built")
            return map_id
        if state == "missing":  # no chunk of an earlier attempt survives: forget its tiles
            R.redis.delete(keys.tiles_done(map_id))
        city = store.get_city(spec_.city_id)
        store.create_map(city, spec_)
        tiles = store.tiles(map_id)
    except CovpathError as e:
        jobs.fail(job_id, error_record(e))
        return "failed"
    # tiles written by an earlier attempt: as Redis counted them, and as the store shows them (Redis may
    # have lost its count, which the last tile compares with the total)
    done = {m.decode() for m in R.redis.smembers(keys.tiles_done(map_id))}
    lost = {f"{a},{b}" for a, b in store.written_tiles(map_id)} - done
    if lost:
        with R.redis.pipeline(transaction=False) as p:
            p.sadd(keys.tiles_done(map_id), *lost)
            p.expire(keys.tiles_done(map_id), get_settings().job_ttl_s)
            p.execute()
        done |= lost
    todo = [t for t in tiles if f"{t[0]},{t[1]}" not in done]
    jobs.start(job_id, tiles_total=len(tiles), tiles_done=len(tiles) - len(todo),
               progress=int(99 * (len(tiles) - len(todo)) / len(tiles)), message="computing tiles")
    watch = {"map_id": map_id, "tiles": [[int(a), int(b)] for a, b in tiles]}
    with R.redis.pipeline(transaction=True) as p:  # from here on heal_builds watches the tiles
        p.hset(keys.BUILDS, job_id, json.dumps(watch))
        p.hdel(keys.WATCH, job_id)
        p.execute()
    if not todo:
        finalize_map.delay(job_id, map_id)
    for ti, tj in todo:
        build_tile.delay(job_id, map_id, int(ti), int(tj), len(tiles))
    return map_id


@task(queue.BUILD_TILE)
def build_tile(self: Task, job_id: str, map_id: str, ti: int, tj: int, total: int) -> str:
    """Compute and write one tile of every band of ``map_id`` (idempotent)."""
    if not R.jobs.is_live(job_id):
        return "skipped"
    try:
        R.store.build_tile(map_id, (ti, tj))
    except CovpathError as e:
        R.jobs.fail(job_id, error_record(e))
        return "failed"
    n = R.jobs.tile_done(job_id, map_id, (ti, tj), total)
    R.count("tiles")
    if n >= total:
        finalize_map.delay(job_id, map_id)
    return f"{n}/{total}"


@task(queue.FINALIZE_MAP)
def finalize_map(self: Task, job_id: str, map_id: str) -> str:
    """Set the map's ``complete`` flag once every chunk is written; the job is then successful."""
    store = R.store
    if store.map_state(map_id) != "complete":
        try:
            store.finalize(map_id, {"tiles_s": _build_seconds(job_id)})
        except MapNotReady as e:
            # A duplicate count (a redelivered tile) can run finalize before the last chunk lands; the
            # real last tile enqueues finalize again, so this one only records nothing.
            if self.request.retries < 3:
                raise self.retry(countdown=2.0, exc=e) from e
            R.jobs.fail(job_id, error_record(e))
            return "failed"
    R.jobs.succeed(job_id, result_key=map_id, message="map built")
    R.redis.delete(keys.tiles_done(map_id))
    R.redis.hdel(keys.BUILDS, job_id)
    return map_id


def _build_seconds(job_id: str) -> float:
    """Seconds since the job started (0 when unknown)."""
    from datetime import UTC, datetime

    started = R.redis.hget(keys.job(job_id), "started")
    if not started:
        return 0.0
    t0 = datetime.strptime(started.decode(), "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC).timestamp()
    return round(time.time() - t0, 3)
