"""Helpers of the end-to-end tests (settings of the session stack, polling jobs, building maps)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

from services.procs import Stack

API_KEY = "e2e-test-key-0123456789"
SMALL = {"demo_size": 300, "demo_sites": 4}
SESSION_SETTINGS: dict[str, Any] = {
    **SMALL,
    "api_keys": API_KEY,
    "path_wait_s": 20,
    "max_upload_bytes": 2 * 1024 * 1024,
    "max_body_bytes": 256 * 1024,
    "max_batch": 50,
    "callback_secret": "e2e-callback-secret",
    "callback_allow_private": 1,  # the test's receiver listens on 127.0.0.1
}
MAP_REQUEST = {"city": "demo", "bands": ["lte1800", "mmw28"], "tile": 32}


@contextmanager
def session_stack(root: Path) -> Iterator[Stack]:
    """One worker's stack with the session settings, started; its logs printed if anything fails."""
    with started_stack(root, **SESSION_SETTINGS) as s:
        yield s


@contextmanager
def started_stack(root: Path, workers: int = 1, **settings: Any) -> Iterator[Stack]:
    """A stack with ``settings``, started; its logs printed if anything fails; stopped at the end."""
    s = Stack(root, workers=workers, **settings)
    try:
        s.start()
        yield s
    except Exception:
        print(s.logs())
        raise
    finally:
        s.stop()


def wait_job(client: httpx.Client, location: str, timeout: float = 120.0,
             seen: list[int] | None = None) -> dict[str, Any]:
    """Poll a job until it is final; ``seen`` collects the progress values observed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        doc = client.get(location).json()
        if seen is not None:
            seen.append(doc["progress"])
        if doc["status"] in ("successful", "failed", "dismissed"):
            return doc
        time.sleep(0.05)
    raise TimeoutError(f"{location} did not finish in {timeout} s")


def build(client: httpx.Client, body: dict[str, Any], seen: list[int] | None = None) -> dict[str, Any]:
    """Build a map through the API; returns its metadata."""
    r = client.post("/v1/maps", json=body)
    if r.status_code == 201:
        job = wait_job(client, r.headers["location"], seen=seen)
        assert job["status"] == "successful", job
        r = client.get(f"/v1/maps/{job['mapID']}")
    assert r.status_code == 200, r.text
    return r.json()


def redis_client(stack: Stack):  # noqa: ANN201 - redis.Redis
    import redis

    return redis.Redis.from_url(stack.redis_url)


def pair(info: dict[str, Any], f: float = 0.1) -> tuple[dict[str, float], dict[str, float]]:
    """A start and a goal on a diagonal of the map's area, ``f`` of the way in from the corners."""
    x0, y0, x1, y1 = info["bounds"]["bbox"]
    return ({"x": x0 + f * (x1 - x0), "y": y0 + f * (y1 - y0)},
            {"x": x1 - f * (x1 - x0), "y": y1 - f * (y1 - y0)})


def geotiff(values, c: float, f: float, epsg: int = 31370) -> bytes:  # noqa: ANN001 - 2D array
    """GeoTIFF bytes of a north-up 1 m raster whose top-left corner is ``(c, f)``."""
    import numpy as np
    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin

    arr = np.asarray(values, dtype=np.float32)
    with MemoryFile() as mem:
        with mem.open(driver="GTiff", height=arr.shape[0], width=arr.shape[1], count=1, dtype="float32",
                      crs=f"EPSG:{epsg}", transform=from_origin(c, f, 1.0, 1.0), nodata=np.nan) as dst:
            dst.write(arr, 1)
        return mem.read()


def sites_csv(sites) -> bytes:  # noqa: ANN001 - iterable of covpath Site
    return ("id,x,y,height\n" + "".join(f"{s.id},{s.x},{s.y},{s.height_agl}\n" for s in sites)).encode()
