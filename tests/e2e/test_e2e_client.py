"""A typed client generated from the live OpenAPI document by openapi-python-client plans a path, reads its
job and a point, all parsed into the client's own models; errors arrive as typed problem+json."""

from __future__ import annotations

import importlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from e2e_support import API_KEY, pair


@pytest.fixture(scope="module")
def generated(client: httpx.Client, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 - a module
    exe = shutil.which("openapi-python-client") or str(Path(sys.executable).parent / "openapi-python-client")
    if not Path(exe).exists():
        pytest.skip("openapi-python-client is not installed (the test extra installs it)")
    root = tmp_path_factory.mktemp("client")
    (root / "openapi.json").write_text(json.dumps(client.get("/openapi.json").json()))
    r = subprocess.run([exe, "generate", "--path", "openapi.json", "--meta", "none", "--output-path",
                        "covpath_client"], cwd=root, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("covpath_client")
    finally:
        sys.path.remove(str(root))
        for name in [n for n in sys.modules if n.startswith("covpath_client")]:
            del sys.modules[name]


def test_the_spec_is_typed(client: httpx.Client) -> None:
    spec = client.get("/openapi.json").json()
    ops = {op["operationId"]: op for ops in spec["paths"].values() for op in ops.values()}
    assert {"plan_path", "get_job", "point", "build_map", "list_jobs", "get_map"} <= set(ops)
    path200 = ops["plan_path"]["responses"]["200"]["content"]
    assert next(iter(path200)) == "application/geo+json"
    assert path200["application/geo+json"]["schema"]["$ref"].endswith("/PathFeature")
    for name, op in ops.items():
        for status, resp in op["responses"].items():
            if status[0] in "45":
                assert list(resp["content"]) == ["application/problem+json"], (name, status)
            elif status[0] == "2" and resp.get("content"):  # the first (main) media type, when JSON
                media, c = next(iter(resp["content"].items()))
                assert not media.endswith("json") or c.get("schema"), (name, status)


def test_plan_read_the_job_and_a_point_through_the_generated_client(generated, built: dict,  # noqa: ANN001
                                                                    client: httpx.Client) -> None:
    from covpath_client import AuthenticatedClient
    from covpath_client.api.jobs import get_job
    from covpath_client.api.maps import point
    from covpath_client.api.paths import plan_path
    from covpath_client.models import PathFeature, PathRequest, PointAnswer, Position, Problem, StatusInfo

    api = AuthenticatedClient(base_url=str(client.base_url), token=API_KEY, prefix="",
                              auth_header_name="X-API-Key", timeout=httpx.Timeout(60.0))
    start, goal = pair(built, 0.27)
    body = PathRequest(map_=built["map_id"], band="lte1800", start=Position(**start), goal=Position(**goal))
    r = plan_path.sync_detailed(client=api, body=body)
    assert r.status_code == 200 and isinstance(r.parsed, PathFeature), r.content[:300]
    feat = r.parsed
    n = len(feat.geometry.coordinates)
    assert n > 50 and len(feat.properties.sinr_db) == n and feat.properties.metrics.length_m > 100
    assert feat.properties.planner == "caastar" and feat.properties.mission.items >= 2
    # the same request answered asynchronously: a job, read through the client
    r = plan_path.sync_detailed(client=api, body=PathRequest.from_dict({**body.to_dict(), "planner": "och"}),
                                prefer="respond-async")
    assert r.status_code in (200, 201)
    if r.status_code == 201:
        assert isinstance(r.parsed, StatusInfo)
        job = get_job.sync(r.parsed.job_id, client=api)
        assert isinstance(job, StatusInfo) and job.job_id == r.parsed.job_id and job.process_id == "plan-path"
    p = point.sync(built["map_id"], client=api, band="lte1800", x=start["x"], y=start["y"], agl=30.0)
    assert isinstance(p, PointAnswer) and p.band == "lte1800" and isinstance(p.feasible, bool)
    bad = point.sync_detailed(built["map_id"], client=api, band="lte1800", x=0.0, y=0.0, agl=30.0)
    assert bad.status_code == 422 and isinstance(bad.parsed, Problem) and bad.parsed.field == "position"


def test_every_typed_answer_matches_its_model(client: httpx.Client, built: dict) -> None:
    from services.api import models as m

    mid = built["map_id"]
    x0, y0, x1, y1 = built["bounds"]["bbox"]
    for url, model in ((f"/v1/maps/{mid}", m.MapInfo), ("/v1/maps", m.MapList), ("/v1/cities", m.CityList),
                       ("/v1/cities/demo", m.CityInfo), ("/v1/jobs", m.JobList),
                       ("/v1/formats", m.FormatList),
                       ("/v1/planners", m.PlannerList), ("/v1/processes", m.ProcessList),
                       ("/v1/processes/plan-batch", m.ProcessDescription), ("/v1", m.LandingPage),
                       ("/v1/conformance", m.Conformance), (f"/v1/ui/maps/{mid}/sites", m.Sites),
                       ("/readyz", m.Ready), ("/healthz", m.Health),
                       (f"/v1/maps/{mid}/profile?band=mmw28&from={x0 + 5},{y0 + 5}&to={x1 - 5},{y1 - 5}",
                        m.Section)):
        r = client.get(url)
        assert r.status_code == 200, (url, r.text[:200])
        model.model_validate(r.json())  # raises, naming the field, when an answer drifts from its model
