"""Fleets over HTTP: a fleet job planned by a real worker, its document, ZIP and OGC process, a re-plan
from it, and bad fleets answered 422 naming the mission and field."""

from __future__ import annotations

import io
import zipfile
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np
from e2e_support import wait_job

T0 = datetime(2026, 6, 1, 10, 0, tzinfo=UTC)


def missions(info: dict, n: int = 4) -> list[dict]:
    x0, y0, x1, y1 = info["bounds"]["bbox"]
    cx, cy, rad = (x0 + x1) / 2, (y0 + y1) / 2, 0.4 * (x1 - x0)
    out = []
    for k in range(n):
        th = np.pi * k / n
        out.append({"id": f"d{k}", "start": {"x": cx + rad * np.cos(th), "y": cy + rad * np.sin(th)},
                    "goal": {"x": cx - rad * np.cos(th), "y": cy - rad * np.sin(th)},
                    "earliest": T0.isoformat(), "latest": (T0 + timedelta(minutes=15)).isoformat(),
                    "priority": n - k})
    return out


def test_a_fleet_job(client: httpx.Client, built: dict) -> None:
    body = {"map": built["map_id"], "band": "lte1800", "missions": missions(built), "zips": ["plan", "kml"],
            "departure_step_s": 30}
    r = client.post("/v1/fleets", json=body)
    assert r.status_code == 201, r.text
    job = wait_job(client, r.headers["Location"])
    assert job["status"] == "successful", job
    doc = client.get(f"{r.headers['Location']}/results").json()
    sm = doc["summary"]
    assert sm["missions"] == 4 and sm["planned"] == 4 and sm["conflicts"] == 0, sm
    assert sm["how"]["delayed"] + sm["how"]["rerouted"] >= 1  # they all cross the centre
    assert len(doc["geojson"]["features"]) == 4 and doc["missions"][0]["price"]["delay_s"] >= 0
    z = client.get(f"/v1/fleets/{job['jobID']}/missions.zip?format=plan")
    assert z.status_code == 200 and z.headers["content-type"] == "application/zip"
    assert sorted(zipfile.ZipFile(io.BytesIO(z.content)).namelist()) == [f"d{k}.plan" for k in range(4)]
    assert client.get(f"/v1/fleets/{job['jobID']}/missions.zip?format=gpx").status_code == 404
    # re-planned without d3: the others keep their flights
    again = client.post("/v1/fleets", json={**body, "missions": body["missions"][:3],
                                            "previous": job["jobID"]})
    assert wait_job(client, again.headers["Location"])["status"] == "successful"
    doc2 = client.get(f"{again.headers['Location']}/results").json()
    assert doc2["summary"]["how"]["kept"] == 3 and doc2["summary"]["plans"] == 0
    # the same as an OGC process
    assert "plan-fleet" in [p["id"] for p in client.get("/v1/processes").json()["processes"]]
    r = client.post("/v1/processes/plan-fleet/execution", json={"inputs": {**body, "zips": []}})
    assert r.status_code == 201 and wait_job(client, r.headers["Location"])["status"] == "successful"


def test_bad_fleets_are_422_naming_the_mission(client: httpx.Client, built: dict) -> None:
    ms = missions(built, 2)
    cases = [
        ([ms[0], ms[0]], "missions[1].id"),
        ([{**ms[0], "latest": (T0 - timedelta(minutes=5)).isoformat()}], "missions[0].latest"),
        ([{**ms[0], "earliest": "2026-06-01T10:00:00"}], "missions[0].earliest"),
        ([{**ms[0], "planner": "nope"}], "missions[0].planner"),
    ]
    for bad, field in cases:
        r = client.post("/v1/fleets", json={"map": built["map_id"], "band": "lte1800", "missions": bad})
        assert r.status_code == 422, r.text
        got = r.json()["field"]
        assert got.replace("[", ".").replace("]", "") == field.replace("[", ".").replace("]", ""), r.json()
    r = client.post("/v1/fleets", json={"map": built["map_id"], "band": "lte1800", "missions": ms,
                                        "zones": ["0123456789abcdef"]})
    assert r.status_code == 404 and r.json()["field"] == "zones[0]"
    r = client.post("/v1/fleets", json={"map": built["map_id"], "band": "lte1800", "missions": ms,
                                        "intents": [{"volumes": [{"volume": {}}]}]})
    job = wait_job(client, r.headers["Location"])
    assert job["status"] == "failed" and job["error"]["field"].startswith("intents[0]")
