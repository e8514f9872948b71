"""The API in process (no uvicorn), with Redis unreachable: what must work without it, and what must
answer 503 problem+json (never 500); limits, keys, the error table and the OpenAPI document."""

from __future__ import annotations

import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from covpath import errors as ce
from services.api.errors import CODE_STATUS, ERROR_STATUS, status_of
from services.api.main import create_app
from services.procs import free_port
from services.settings import Settings, env_names

KEY = "in-process-key-0123456789"


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    store = str(tmp_path_factory.mktemp("s"))
    settings = Settings(redis_url=f"redis://127.0.0.1:{free_port()}/0", store=store, api_keys=[KEY],
                        max_body_bytes=4096, max_upload_bytes=8192, demo_size=200, demo_sites=2)
    with TestClient(create_app(settings), headers={"X-API-Key": KEY}) as c:
        yield c


def path_body() -> dict:
    return {"map": "0123456789abcdef", "band": "lte1800", "start": {"x": 1, "y": 2}, "goal": {"x": 3, "y": 4}}


def test_redis_down_is_503_not_500(client: TestClient) -> None:
    for r in (client.post("/v1/paths/batch", json={"requests": [path_body()]}), client.get("/v1/jobs"),
              client.get(f"/v1/jobs/{'0' * 32}"), client.get("/readyz")):
        assert r.status_code == 503, r.text
        assert r.headers["content-type"] == "application/problem+json" and r.headers["retry-after"] == "1"
    assert client.get("/healthz").json() == {"status": "ok"}
    assert "covpath_redis_up 0.0" in client.get("/metrics").text


def test_store_only_endpoints_work_without_redis(client: TestClient) -> None:
    assert client.get("/v1/cities").status_code == 200
    assert client.get("/v1/cities/demo").json()["name"] == "demo-200"
    r = client.get("/v1/maps/0123456789abcdef")
    assert r.status_code == 404 and r.json()["field"] == "map"


def test_body_limit_and_keys(client: TestClient) -> None:
    big = {**path_body(), "params": {"x": "y" * 5000}}
    r = client.post("/v1/paths", json=big)
    assert r.status_code == 413 and r.json()["code"] == "body-too-large"
    r = client.post("/v1/cities", files={"sites": ("s.csv", b"0" * 10_000)})
    assert r.status_code == 413

    def chunks():  # no Content-Length: counted as it streams
        for _ in range(10):
            yield b" " * 1000

    r = client.post("/v1/paths", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and r.json()["code"] == "body-too-large" and r.json()["field"] == "body"
    assert client.get("/v1/cities", headers={"X-API-Key": ""}).status_code == 401
    assert client.get("/v1/cities", headers={"X-API-Key": "x" * 20}).status_code == 403


def test_malformed_json_is_400(client: TestClient) -> None:
    r = client.post("/v1/maps", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and r.json()["field"] == "body"
    # bodies the JSON parser cannot even read: still 400 naming the body, with the reason
    store = str(Path(tempfile.mkdtemp()))
    roomy = Settings(redis_url=f"redis://127.0.0.1:{free_port()}/0", store=store, demo_size=200, demo_sites=2)
    with TestClient(create_app(roomy)) as c:
        for body, why in ((b'{"city": "\xff\xfe"}', "UTF-8"), (b"[" * 3000 + b"]" * 3000, "nested"),
                          (b'{"top_agl": 1' + b"0" * 5000 + b"}", "digits")):
            r = c.post("/v1/maps", content=body, headers={"Content-Type": "application/json"})
            assert r.status_code == 400, r.text
            p = r.json()
            assert p["field"] == "body" and p["code"] == "malformed-body" and why in p["reason"], p


def test_openapi_documents_everything(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    for p in ("/v1/cities", "/v1/maps", "/v1/maps/{map_id}/point", "/v1/maps/{map_id}/slice.png",
              "/v1/paths", "/v1/paths/batch", "/v1/jobs/{job_id}", "/v1/jobs/{job_id}/results",
              "/healthz", "/readyz", "/metrics"):
        assert p in paths, p
    post = paths["/v1/paths"]["post"]
    assert "application/problem+json" in post["responses"]["422"]["content"]
    assert "201" in post["responses"] and "delete" in paths["/v1/jobs/{job_id}"]
    assert spec["components"]["securitySchemes"]["APIKeyHeader"]["name"] == "X-API-Key"


def test_one_error_table() -> None:
    expected = {ce.InputTooLarge: 413, ce.OutsideArea: 422, ce.InfeasiblePosition: 422, ce.InvalidInput: 422,
                ce.NoFeasiblePath: 422, ce.NotFound: 404, ce.MapNotReady: 409, ce.CovpathError: 400}
    for cls, status in expected.items():
        assert ERROR_STATUS[cls] == status and status_of(cls("x", "f")) == status
        assert CODE_STATUS[cls.code][0] == status  # what a worker records maps through the same table
    assert status_of(KeyError("x")) == 500


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("REDIS_URL", "redis://example:6380/1")
    monkeypatch.setenv("COVPATH_API_KEYS", "aaaaaaaaaaaaaaaa, bbbbbbbbbbbbbbbb")
    monkeypatch.setenv("COVPATH_STORE_OPTIONS", '{"endpoint_url": "http://127.0.0.1:9000"}')
    s = Settings()
    assert s.redis_url == "redis://example:6380/1" and s.api_keys == ["aaaaaaaaaaaaaaaa", "bbbbbbbbbbbbbbbb"]
    assert s.store_options == {"endpoint_url": "http://127.0.0.1:9000"}
    monkeypatch.setenv("COVPATH_API_KEYS", "short")
    with pytest.raises(ValueError, match="16 characters"):
        Settings()
    for no_key in (",,,", " , "):  # set, but naming no key: refused, not authentication turned off
        monkeypatch.setenv("COVPATH_API_KEYS", no_key)
        with pytest.raises(ValueError, match="COVPATH_API_KEYS is set but names nothing"):
            Settings()
    monkeypatch.setenv("COVPATH_API_KEYS", '["                    "]')
    with pytest.raises(ValueError, match="white space"):
        Settings()
    assert {"COVPATH_REDIS_URL", "REDIS_URL", "COVPATH_STORE", "COVPATH_PATH_WAIT_S"} <= env_names()
    monkeypatch.delenv("COVPATH_API_KEYS")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        Settings(host="0.0.0.0")
    assert any("without API keys" in str(x.message) for x in w)


def test_planners_and_formats_come_from_the_core_registries(client: TestClient) -> None:
    from covpath.formats import FORMATS
    from covpath.planners import PLANNERS

    planners = client.get("/v1/planners").json()["planners"]
    assert [p["name"] for p in planners] == list(PLANNERS)
    caa3d = next(p for p in planners if p["name"] == "caa3d")
    assert caa3d["needs_space"] and caa3d["params"]["properties"]["lattice_m"]["default"] == 4
    formats = client.get("/v1/formats").json()["formats"]
    assert [(f["name"], f["extension"]) for f in formats] == [(f.name, f.extension) for f in FORMATS.values()]
    spec = client.get("/openapi.json").json()
    schema = spec["components"]["schemas"]["PathRequest"]["properties"]["planner"]
    assert schema["enum"] == list(PLANNERS)  # what POST /v1/paths accepts is the registry
    fmt = next(p for p in spec["paths"]["/v1/paths"]["post"]["parameters"] if p["name"] == "format")
    assert fmt["schema"]["enum"] == list(FORMATS)
    r = client.post("/v1/paths?format=dxf", json=path_body())
    assert r.status_code == 422 and r.json()["field"] == "format"


def test_ids_and_non_finite_numbers_are_refused_at_the_boundary(client: TestClient) -> None:
    # ids that could name other paths of the store, or that zarr and the OS refuse: 422, never 500
    for bad in ("..", ".", "%00", "a" * 300, "ABCDEF0123456789", "0123456789abcde", "demo2"):
        if "." not in bad:  # a client normalises /v1/cities/.. before sending it; the store refuses it too
            r = client.get(f"/v1/cities/{bad}")
            assert r.status_code == 422 and r.json()["field"] == "city_id", (bad, r.text)
            assert r.headers["content-type"] == "application/problem+json"
        r = client.post("/v1/maps", json={"city": bad})
        assert r.status_code == 422 and r.json()["field"] == "city", (bad, r.text)
    assert client.get("/v1/cities/demo").status_code == 200
    assert client.get("/v1/jobs/../x").status_code in (404, 422)
    r = client.get("/v1/jobs/not-a-job")
    assert r.status_code == 422 and r.json()["field"] == "job_id"
    for area in ("[-Infinity, 0, 10, 10]", "[0, 0, Infinity, 10]", "[0, 0, NaN, 10]"):
        r = client.post("/v1/maps", content=f'{{"area": {area}}}',
                        headers={"Content-Type": "application/json"})
        assert r.status_code == 422 and r.json()["field"].startswith("area"), r.text
    r = client.get("/v1/maps/0123456789abcdef/point", params={"band": "nr3500", "x": 1, "y": 2, "agl": "nan"})
    assert r.status_code == 422 and r.json()["field"] == "agl" and "finite" in r.json()["reason"], r.text
    body = path_body()
    body["start"] = {"lon": "NaN", "lat": 51.0}
    r = client.post("/v1/paths", json=body)
    assert r.status_code == 422 and r.json()["field"] == "start.lon", r.text
    for planner, params in (([], {}), ({}, {}), ("caastar", 0), ("caastar", []), ("caastar", "")):
        r = client.post("/v1/paths", json={**path_body(), "planner": planner, "params": params})
        assert r.status_code == 422, (planner, params, r.text)  # an unhashable planner was a 500
        assert r.json()["field"] in ("planner", "params"), r.text


def test_the_store_refuses_what_is_not_an_id(tmp_path) -> None:  # noqa: ANN001
    from covpath.errors import NotFound
    from covpath.store import Store

    store = Store(str(tmp_path))
    for bad in ("..", "../cities", "", "a" * 300, "\x00"):
        assert not store.has_city(bad) and store.map_state(bad) == "missing"
        with pytest.raises(NotFound):
            store.get_city(bad)
        with pytest.raises(NotFound):
            store.open_map(bad)


def test_cost_limits_are_413_naming_the_field(tmp_path_factory: pytest.TempPathFactory) -> None:
    import numpy as np
    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin

    store = str(tmp_path_factory.mktemp("limits"))
    settings = Settings(redis_url=f"redis://127.0.0.1:{free_port()}/0", store=store, demo_size=200,
                        demo_sites=2, max_cells=5, max_map_voxels=10**6, max_sites=3, max_dsm_pixels=50_000)
    with TestClient(create_app(settings)) as c:
        r = c.post("/v1/maps", json={"antenna": "sector3"})  # 2 sites x 3 cells > 5
        assert r.status_code == 413 and r.json()["field"] == "antenna", r.text
        r = c.post("/v1/maps", json={})  # 100 x 100 columns x 121 levels x 3 bands > 1e6
        assert r.status_code == 413 and r.json()["field"] == "area" and "resolution_m" in r.json()["reason"]

        def tif(n: int) -> bytes:
            with MemoryFile() as mem:
                with mem.open(driver="GTiff", height=n, width=n, count=1, dtype="float32", crs="EPSG:31370",
                              transform=from_origin(100000.0, 200000.0 + n, 1.0, 1.0)) as dst:
                    dst.write(np.full((1, n, n), 10.0, np.float32))
                return mem.read()

        sites = "id,x,y,height\n" + "".join(f"s{k},{100050 + k},200050,20\n" for k in range(4))
        r = c.post("/v1/cities", files={"dsm": ("d.tif", tif(200)), "sites": ("s.csv", sites)})
        assert r.status_code == 413 and r.json()["field"] == "sites", r.text
        three = "".join(sites.splitlines(keepends=True)[:4])
        r = c.post("/v1/cities", files={"dsm": ("d.tif", tif(300)), "sites": ("s.csv", three)})
        assert r.status_code == 413 and r.json()["field"] == "dsm", r.text
        # an array's length is checked before its items are validated: one error, not 100 000
        for url, body in (("/v1/paths/batch", {"requests": [{}] * 100_000}),
                          ("/v1/fleets", {"map": "0" * 24, "band": "lte1800", "missions": [{}] * 600}),
                          ("/v1/processes/plan-batch/execution", {"inputs": {"requests": [{}] * 100_000}})):
            r = c.post(url, json=body)
            assert r.status_code == 413 and r.json()["field"] in ("requests", "missions"), r.text
            assert "errors" not in r.json() and len(r.content) < 2000
        r = c.post("/v1/paths/batch", json={"requests": [{}] * 500})  # within the limit: problems capped
        assert r.status_code == 422 and len(r.json()["errors"]) == 100 and r.json()["errors_total"] > 500


def test_metrics_label_full_route_templates(client: TestClient) -> None:
    client.get("/v1/cities")
    client.get("/v1/cities/demo")
    client.get("/v1/maps/0123456789abcdef/point", params={"band": "nr3500", "x": 1, "y": 2})
    client.get("/v1/no-such-route")
    text = client.get("/metrics").text
    for route in ("/v1/cities", "/v1/cities/{city_id}", "/v1/maps/{map_id}/point"):
        assert f'route="{route}"' in text, route  # the list route is its own label, prefix included
    assert 'route="unmatched",status="404"' in text and 'route="/{city_id}"' not in text


def test_docs_pages_load_only_vendored_assets(client: TestClient) -> None:
    """Swagger UI and ReDoc work offline: every script, style and icon they name is served here."""
    import re

    for page, wanted in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
        r = client.get(page)
        assert r.status_code == 200 and wanted in r.text
        refs = re.findall(r'(?:src|href)="([^"]+)"', r.text) + re.findall(r"url: '([^']+)'", r.text)
        assert refs and not [u for u in refs if "//" in u], refs  # nothing from another host
        for u in refs:
            got = client.get(u)
            assert got.status_code == 200 and len(got.content) > 100, u
    assert "fonts.googleapis" not in client.get("/redoc").text


def test_a_method_not_allowed_says_which_are(client: TestClient) -> None:
    for path in ("/v1/cities", "/v1/zones", "/v1/fleets", "/v1/paths"):
        r = client.request("TRACE", path)
        assert r.status_code == 405 and r.headers["content-type"] == "application/problem+json"
        assert "POST" in r.headers["allow"], (path, r.headers)


def test_ogc_execute_refuses_what_it_would_ignore(client: TestClient) -> None:
    url = "/v1/processes/plan-path/execution"
    r = client.post(url, json={"inputs": path_body(), "response": "document"})
    assert r.status_code == 422 and r.json()["field"] == "response" and "raw" in r.json()["reason"]
    r = client.post(url, json={"inputs": path_body(), "outputs": {"map": {}}})
    assert r.status_code == 422 and r.json()["field"] == "outputs" and "path" in r.json()["reason"]
    assert "oas30" not in str(client.get("/v1/conformance").json())  # the document is OpenAPI 3.1
