"""The store on S3 (moto's standalone server on loopback, through fsspec/s3fs): a map built there by the
service with two worker processes (standing for two machines: they share nothing but Redis and the bucket)
is read back bit for bit identical to a local single-process build."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from e2e_support import SMALL, build, pair

from covpath.bands import resolve_bands
from covpath.demo import demo_city
from covpath.store import Store
from covpath.volume import MapSpec
from services import procs

pytest.importorskip("moto")
pytest.importorskip("s3fs")


@pytest.fixture(scope="module")
def s3(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    port = procs.free_port()
    log = tmp_path_factory.mktemp("moto") / "moto.log"
    p = procs.Proc("moto", [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)], log=log)
    try:
        deadline = time.monotonic() + 30
        while not procs.port_open(port):
            assert p.alive() and time.monotonic() < deadline, p.tail()
            time.sleep(0.1)
        opts = {"key": "testing", "secret": "testing", "endpoint_url": f"http://127.0.0.1:{port}",
                "client_kwargs": {"region_name": "us-east-1"}}
        import boto3

        client = boto3.client("s3", endpoint_url=opts["endpoint_url"], aws_access_key_id="testing",
                              aws_secret_access_key="testing", region_name="us-east-1")
        client.create_bucket(Bucket="covpath-test")
        yield opts
    finally:
        p.stop()


def test_map_built_on_s3_by_two_workers_reads_back_identically(tmp_path: Path, s3: dict) -> None:
    url = "s3://covpath-test/store"
    stack = procs.Stack(tmp_path / "s3", workers=2, store=url, store_options=json.dumps(s3), path_wait_s=30,
                        **SMALL)
    try:
        stack.start()
        c = httpx.Client(base_url=stack.base_url, timeout=60)
        info = build(c, {"city": "demo", "bands": ["lte1800", "mmw28"], "tile": 50})
        start, goal = pair(info)
        r = c.post("/v1/paths", json={"map": info["map_id"], "band": "mmw28", "start": start, "goal": goal})
        assert r.status_code == 200, r.text
    except Exception:
        print(stack.logs())
        raise
    finally:
        stack.stop()
    remote = Store(url, storage_options=s3).open_map(info["map_id"])
    city = demo_city(SMALL["demo_size"], n_sites=SMALL["demo_sites"])
    bands = resolve_bands(["lte1800", "mmw28"])
    spec = MapSpec(city_id=city.city_id, bands=bands, area=city.meta.area, tile=50)
    local = Store(str(tmp_path / "local"))
    local.build_map(city, spec)
    here = local.open_map(spec.map_id)
    assert remote.info()["grid"] == here.info()["grid"] and remote.city.city_id == city.city_id
    for band in ("lte1800", "mmw28"):
        (s1, v1), (s2, v2) = remote.volume(band), here.volume(band)
        assert np.array_equal(s1, s2, equal_nan=True) and np.array_equal(v1, v2)
        assert remote.height_summary(band) == here.height_summary(band)
