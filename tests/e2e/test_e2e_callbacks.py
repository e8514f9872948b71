"""Job callbacks end to end: a real HTTP receiver gets signed POSTs when jobs run, succeed and fail, and a
receiver that fails first is called again (services/callbacks.py)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import httpx
import pytest
from e2e_support import SESSION_SETTINGS, pair, wait_job

from services.callbacks import verify

SECRET = str(SESSION_SETTINGS["callback_secret"])


class Receiver:
    """An HTTP server on 127.0.0.1 recording every POST; ``/flaky/...`` answers 500 to its first call."""

    def __init__(self) -> None:
        self.calls: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - the http.server API
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                with outer.lock:
                    seen = sum(c["path"] == self.path for c in outer.calls)
                    outer.calls.append({"path": self.path, "headers": dict(self.headers), "body": body,
                                        "at": time.monotonic()})
                status = 500 if self.path.startswith("/flaky") and seen == 0 else 204
                self.send_response(status)
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def wait(self, path: str, n: int = 1, timeout: float = 60.0) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                got = [c for c in self.calls if c["path"] == path]
            if len(got) >= n:
                return got
            time.sleep(0.05)
        raise AssertionError(f"{path}: {len(got)} of {n} calls within {timeout} s; calls: "
                             f"{[c['path'] for c in self.calls]}")


@pytest.fixture(scope="module")
def receiver() -> Iterator[Receiver]:
    r = Receiver()
    yield r
    r.server.shutdown()


def test_success_and_progress_callbacks_are_signed_status_documents(client: httpx.Client, built: dict,
                                                                     receiver: Receiver) -> None:
    start, goal = pair(built, 0.17)
    body = {"map": built["map_id"], "band": "mmw28", "planner": "och", "start": start, "goal": goal,
            "subscriber": {"successUri": f"{receiver.url}/ok/1", "inProgressUri": f"{receiver.url}/run/1",
                           "failedUri": f"{receiver.url}/failed/1"}}
    r = client.post("/v1/paths", json=body, headers={"Prefer": "respond-async"})
    assert r.status_code == 201, r.text
    job_id = r.json()["jobID"]
    (ok,) = receiver.wait("/ok/1")
    (run,) = receiver.wait("/run/1")
    assert ok["headers"]["X-Covpath-Event"] == "successful" and run["headers"]["X-Covpath-Event"] == "running"
    for call in (ok, run):
        assert call["headers"]["X-Covpath-Job"] == job_id
        assert verify(call["body"], call["headers"]["X-Covpath-Signature"], SECRET)
        assert not verify(call["body"] + b" ", call["headers"]["X-Covpath-Signature"], SECRET)
    doc = json.loads(ok["body"])
    assert doc["jobID"] == job_id and doc["status"] == "successful"
    results = next(lk["href"] for lk in doc["links"] if lk["rel"].endswith("/results"))
    assert client.get(results).json()["type"] == "Feature"
    assert json.loads(run["body"])["status"] == "running"
    time.sleep(0.5)
    assert not [c for c in receiver.calls if c["path"] == "/failed/1"]  # only what happened is called


def test_a_failed_job_calls_failed_uri_and_a_failing_receiver_is_retried(client: httpx.Client, built: dict,
                                                                         receiver: Receiver) -> None:
    start, goal = pair(built, 0.23)
    bad = {"map": built["map_id"], "band": "mmw28", "planner": "straight", "start": {**start, "agl": 400},
           "goal": goal, "subscriber": {"failedUri": f"{receiver.url}/flaky/fail"}}
    r = client.post("/v1/paths", json=bad, headers={"Prefer": "respond-async"})
    assert r.status_code == 201, r.text
    assert wait_job(client, r.headers["location"])["status"] == "failed"
    first, second = receiver.wait("/flaky/fail", n=2, timeout=30)
    assert first["headers"]["X-Covpath-Delivery"] == second["headers"]["X-Covpath-Delivery"]  # one delivery
    assert second["at"] - first["at"] >= 0.9  # after the 1 s backoff
    doc = json.loads(second["body"])
    assert doc["status"] == "failed" and doc["error"]["field"].startswith("start")


def test_map_builds_and_ogc_executions_take_subscribers(client: httpx.Client, receiver: Receiver) -> None:
    body = {"inputs": {"city": "demo", "bands": ["lte1800"], "tile": 64, "top_agl": 40},
            "subscriber": {"successUri": f"{receiver.url}/ok/map"}}
    r = client.post("/v1/processes/build-map/execution", json=body)
    assert r.status_code == 201, r.text
    (ok,) = receiver.wait("/ok/map", timeout=120)
    doc = json.loads(ok["body"])
    assert doc["processID"] == "build-map" and doc["status"] == "successful" and doc["mapID"]
    r = client.post("/v1/maps", json={**body["inputs"], "subscriber": {"successUri": "ftp://x.example/y"}})
    assert r.status_code == 422 and r.json()["field"] == "subscriber.successUri"
