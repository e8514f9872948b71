"""Fixtures of the end-to-end tests: a real Redis server, a real Celery worker process and uvicorn.

One stack per session (:func:`stack`) serves most tests; fault tests start their own. The small demo
city (300 m, 4 sites, a 200 m x 200 m area) builds in a couple of seconds.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from e2e_support import API_KEY, MAP_REQUEST, SMALL, build, session_stack

from services.procs import Stack


@pytest.fixture(scope="session")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    # the services use the EGM96 grid covpath ships (no COVPATH_GEOID_DIR), as after `make run`
    with session_stack(tmp_path_factory.mktemp("stack")) as s:
        yield s


@pytest.fixture(scope="session")
def client(stack: Stack) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=stack.base_url, headers={"X-API-Key": API_KEY}, timeout=60) as c:
        yield c


@pytest.fixture(scope="session")
def built(client: httpx.Client) -> dict[str, Any]:
    """The small demo map (lte1800, mmw28), built through the service; ``progress`` lists what was seen."""
    seen: list[int] = []
    info = build(client, MAP_REQUEST, seen=seen)
    info["_progress_seen"] = seen
    return info


@pytest.fixture(scope="session")
def demo_small():  # noqa: ANN201 - covpath.city.City
    from covpath.demo import demo_city

    return demo_city(SMALL["demo_size"], n_sites=SMALL["demo_sites"])


@pytest.fixture(scope="session")
def store_of(stack: Stack):  # noqa: ANN201 - covpath.store.Store
    from covpath.store import Store

    return Store(stack.store)


@pytest.fixture(scope="session")
def tmp_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("e2e")
