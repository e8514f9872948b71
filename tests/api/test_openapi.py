"""The OpenAPI document states every rule the server checks across a request's fields (so a schema-valid
request is not refused for one of them: schemathesis), and every operation behind the API key documents
401 and 403. Each rule is checked both ways: a request that breaks it is schema-invalid under JSON Schema
2020-12 (the dialect of OpenAPI 3.1), one that keeps it is schema-valid, and the server (the model's
validator or the route) agrees."""

from __future__ import annotations

import itertools
import re
import tempfile
from collections.abc import Iterator
from typing import Any

import pydantic
import pytest
from fastapi.testclient import TestClient
from jsonschema import Draft202012Validator

from covpath.planners import PLANNERS
from covpath.request import MissionOptions, PlanRequest, Position
from services.api.main import create_app
from services.procs import free_port
from services.settings import Settings

KEY = "openapi-test-key-0123456789"
PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}
MISSING = object()
"""A field left out of a request (beside ``None``: the field given as null)."""


@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    """The app's OpenAPI document, built in process."""
    return create_app(Settings()).openapi()


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    """The API with a key configured and Redis unreachable (what a route checks before Redis is reached)."""
    settings = Settings(redis_url=f"redis://127.0.0.1:{free_port()}/0", store=tempfile.mkdtemp(),
                        api_keys=[KEY], demo_size=200, demo_sites=2)
    with TestClient(create_app(settings), headers={"X-API-Key": KEY}) as c:
        yield c


def validator(spec: dict[str, Any], name: str) -> Draft202012Validator:
    """A validator of component ``name``, its ``$ref`` resolved against the document's components."""
    return Draft202012Validator({"$ref": f"#/components/schemas/{name}", "components": spec["components"]})


def rule(schema: dict[str, Any], words: str) -> dict[str, Any]:
    """The rule of ``schema``'s ``allOf`` whose description says ``words``."""
    found = [r for r in schema.get("allOf", []) if words in r.get("description", "")]
    assert len(found) == 1, (words, schema.get("allOf"))
    return found[0]


def accepts(model: type[pydantic.BaseModel], data: dict[str, Any]) -> bool:
    """Whether ``model``'s validators accept ``data``."""
    try:
        model.model_validate(data)
    except pydantic.ValidationError:
        return False
    return True


def body(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` without the fields left out (:data:`MISSING`)."""
    return {k: v for k, v in values.items() if v is not MISSING}


# -- the rules of the JSON bodies -------------------------------------------------------------------------


def test_position_states_one_pair_and_at_most_one_altitude(spec: dict[str, Any]) -> None:
    pos = spec["components"]["schemas"]["Position"]
    assert len(rule(pos, "x, y (map CRS) or lon, lat")["oneOf"]) == 2
    assert len(rule(pos, "at most one altitude")["anyOf"]) == 2
    v = validator(spec, "Position")
    assert v.is_valid({"x": 1, "y": 2, "agl": 30}) and v.is_valid({"lon": 3.7, "lat": 51.0, "z": 40})
    for bad in ({"lon": 3.7}, {"x": 1}, {"x": 1, "y": 2, "lon": 3.7, "lat": 51.0}, {"x": 1, "lat": 51.0},
                {"x": 1, "y": 2, "agl": 30, "z": 40}, {}):
        assert not v.is_valid(bad), bad


def test_position_schema_agrees_with_its_validator_on_every_combination(spec: dict[str, Any]) -> None:
    """Each of x, y, lon, lat, agl, z left out, null or a number: 729 positions, the schema's verdict the
    validator's on each (null counts as not given, as ``_one_form`` reads it)."""
    v = validator(spec, "Position")
    numbers = {"x": 1.0, "y": 2.0, "lon": 3.7, "lat": 51.0, "agl": 30.0, "z": 40.0}
    names = list(numbers)
    valid = 0
    for combo in itertools.product((MISSING, None, "number"), repeat=len(names)):
        data = body({n: numbers[n] if c == "number" else c for n, c in zip(names, combo, strict=True)})
        assert v.is_valid(data) == accepts(Position, data), data
        valid += accepts(Position, data)
    assert valid == 2 * 4 * 8  # (x, y or lon, lat) x the other pair left out or null x altitudes: 64
    # the same rule wherever a position is: start, goal and route of a path, in a batch, in a fleet
    path = {"map": "0123456789abcdef", "band": "lte1800", "start": {"x": 1, "y": 2},
            "goal": {"lon": 3, "lat": 4}}
    bad = {"x": 1, "y": 2, "agl": 30, "z": 40}
    assert validator(spec, "PathRequest").is_valid(path)
    for where in ({"start": bad}, {"goal": {"lon": 3}}, {"route": [bad]}):
        assert not validator(spec, "PathRequest").is_valid({**path, **where}), where
    assert not validator(spec, "BatchRequest").is_valid({"requests": [{**path, "start": bad}]})
    mission = {"id": "m1", "start": {"x": 1, "y": 2}, "goal": {"x": 3, "y": 4},
               "earliest": "2030-01-01T00:00:00Z"}
    fleet = {"map": "0123456789abcdef", "band": "lte1800", "missions": [mission]}
    assert validator(spec, "FleetBody").is_valid(fleet)
    assert not validator(spec, "FleetBody").is_valid({**fleet, "missions": [{**mission, "goal": bad}]})


def test_params_are_those_of_the_planner(spec: dict[str, Any]) -> None:
    """``params`` checked against the planner's parameter model (caastar's when no planner is given)."""
    schema = spec["components"]["schemas"]["PathRequest"]
    assert [b["title"] for b in rule(schema, "parameters of the planner")["anyOf"]] == list(PLANNERS)
    v = validator(spec, "PathRequest")
    base = {"map": "0123456789abcdef", "band": "lte1800", "start": {"x": 1, "y": 2}, "goal": {"x": 3, "y": 4}}
    cases = [{}, {"params": {}}, {"params": {"c_norm": 2.0}}, {"params": {"c_norm": -1.0}},
             {"params": {"nope": 1}}, {"params": {"lattice_m": 4}}, {"planner": "straight", "params": {}},
             {"planner": "straight", "params": {"c_norm": 2.0}}, {"planner": "agl22", "params": {"agl": 50}},
             {"planner": "agl22", "params": {"agl": 900}}, {"planner": "caa3d", "params": {"lattice_m": 4}},
             {"planner": "caastar", "params": {"c_norm": 2.0}},
             {"planner": "caastar_safe", "params": {"w": 2}}]
    verdicts = []
    for case in cases:
        data = {**base, **case}
        ok = accepts(PlanRequest, {k: v for k, v in data.items() if k != "map"})
        assert v.is_valid(data) == ok, case
        verdicts.append(ok)
    assert verdicts.count(False) == 5  # c_norm -1, nope, lattice_m for caastar, c_norm for straight, agl 900


def test_mission_departure_is_in_the_years_2000_to_2200(spec: dict[str, Any]) -> None:
    v = validator(spec, "MissionOptions")
    for when, ok in (("2030-06-01T10:00:00Z", True), ("2200-12-31T23:00:00+01:00", True),
                     ("1999-12-31T23:00:00Z", False), ("2201-01-01T00:00:00Z", False)):
        assert accepts(MissionOptions, {"departure": when}) == ok == v.is_valid({"departure": when}), when
    mission = {"id": "m", "start": {"x": 1, "y": 2}, "goal": {"x": 3, "y": 4}}
    fm = validator(spec, "FleetMission")
    assert fm.is_valid({**mission, "earliest": "2030-01-01T00:00:00Z"})
    assert not fm.is_valid({**mission, "earliest": "1990-01-01T00:00:00Z"})
    props = spec["components"]["schemas"]["FleetMission"]["properties"]
    assert "not before earliest, at most 24 h after it" in props["latest"]["description"]
    missions = spec["components"]["schemas"]["FleetBody"]["properties"]["missions"]
    assert "id differs" in missions["description"]


def test_map_request_area_is_area_or_area_lonlat(spec: dict[str, Any], client: TestClient) -> None:
    schema = spec["components"]["schemas"]["MapRequest"]
    rule(schema, "area (map CRS) or area_lonlat (WGS 84), not both")
    v = validator(spec, "MapRequest")
    area, lonlat = [104100, 196400, 104150, 196450], [3.7, 51.0, 3.71, 51.01]
    for a, ll in itertools.product((MISSING, None, area), (MISSING, None, lonlat)):
        data = body({"area": a, "area_lonlat": ll})
        both = a not in (MISSING, None) and ll not in (MISSING, None)
        assert v.is_valid(data) == (not both), data
        r = client.post("/v1/maps", json=data)  # the route checks it: 422 naming area, or anything else
        refused = r.status_code == 422 and "not both" in r.json()["reason"]
        assert refused == both, (data, r.text)
        if both:
            assert r.json()["field"] == "area"


def test_map_request_tile_and_bands(spec: dict[str, Any], client: TestClient) -> None:
    schema = spec["components"]["schemas"]["MapRequest"]
    rule(schema, "a tile is at most 128 columns or a multiple of 128")
    rule(schema, "bands are built-in band ids")
    assert schema["properties"]["bands"]["uniqueItems"] is True
    assert schema["properties"]["tile"]["type"] == "integer"  # the rule is beside it: clients keep an int
    v = validator(spec, "MapRequest")
    for data, ok in (({"tile": 64}, True), ({"tile": 256}, True), ({"tile": 200}, False),
                     ({"bands": ["lte1800", "nr3500"]}, True), ({"bands": ["lte1800", "lte1800"]}, False),
                     ({"bands": ["wifi"]}, False), ({"area_lonlat": [3.7, 51.0, 3.71, 95.0]}, False)):
        assert v.is_valid(data) == ok, data
    for data, field in (({"tile": 200}, "body"), ({"bands": ["lte1800", "lte1800"]}, "bands"),
                        ({"bands": ["wifi"]}, "bands")):
        r = client.post("/v1/maps", json=data)
        assert r.status_code in (404, 422) and r.json()["field"] == field, r.text
    assert client.post("/v1/maps", json={"tile": 256}).status_code == 503  # past every check: Redis is down


# -- the multipart forms, the execute body, the query parameters -------------------------------------------


CITY_REASONS = ("give exactly one of", "a DTM goes with", "applies to an OSM extract only")


def test_create_city_form_states_its_sources(spec: dict[str, Any], client: TestClient) -> None:
    """Exactly one of dsm, footprints, osm; dtm with dsm or osm; bbox with osm: all 32 combinations,
    the schema's verdict the route's (a valid combination of junk files fails on the files instead)."""
    op = spec["paths"]["/v1/cities"]["post"]
    ref = op["requestBody"]["content"]["multipart/form-data"]["schema"]["$ref"]
    name = ref.rsplit("/", 1)[-1]
    form = spec["components"]["schemas"][name]
    assert len(rule(form, "exactly one of dsm")["oneOf"]) == 3
    rule(form, "a dtm goes with a dsm or an osm")
    rule(form, "bbox applies to an osm extract only")
    assert "exactly one of dsm, footprints and osm" in form["properties"]["osm"]["description"]
    assert "only with osm" in form["properties"]["bbox"]["description"]
    v = validator(spec, name)
    fields = ("dsm", "footprints", "osm", "dtm", "bbox")
    valid = 0
    for combo in itertools.product((False, True), repeat=len(fields)):
        given = [f for f, on in zip(fields, combo, strict=True) if on]
        data = {"sites": "id,x,y,height", **{f: ("0,0,1,1" if f == "bbox" else "junk") for f in given}}
        files = {"sites": ("s.csv", b"id,x,y,height\na,1,2,3\n")}
        files.update({f: (f, b"junk") for f in given if f != "bbox"})
        r = client.post("/v1/cities", files=files, data={"bbox": "0,0,1,1"} if "bbox" in given else {})
        assert r.status_code == 422, r.text
        refused = any(w in r.json()["reason"] for w in CITY_REASONS)
        assert v.is_valid(data) == (not refused), (given, r.json())
        valid += not refused
    assert valid == 1 + 2 + 4  # footprints; dsm (+ dtm); osm (+ dtm, bbox)


def test_other_forms_execute_and_query_parameters(spec: dict[str, Any]) -> None:
    comps = spec["components"]["schemas"]
    repair = comps[spec["paths"]["/v1/routes/repair"]["post"]["requestBody"]["content"][
        "multipart/form-data"]["schema"]["$ref"].rsplit("/", 1)[-1]]
    assert repair["properties"]["planner"]["enum"] == list(PLANNERS)
    assert re.fullmatch(repair["properties"]["map"]["pattern"].strip("^$"), "0123456789abcdef")
    city = comps[spec["paths"]["/v1/cities"]["post"]["requestBody"]["content"][
        "multipart/form-data"]["schema"]["$ref"].rsplit("/", 1)[-1]]
    assert (city["properties"]["sites_merge_m"]["minimum"], city["properties"]["sites_merge_m"]["maximum"]) \
        == (0, 500)
    execute = spec["paths"]["/v1/processes/{process_id}/execution"]["post"]
    ev = Draft202012Validator({**execute["requestBody"]["content"]["application/json"]["schema"],
                               "components": spec["components"]})
    assert ev.is_valid({"inputs": {}}) and ev.is_valid({"inputs": {}, "subscriber": None})
    assert not ev.is_valid({}) and not ev.is_valid({"inputs": 3})
    assert not ev.is_valid({"inputs": {}, "subscriber": {"nope": 1}})

    def param(path: str, name: str) -> dict[str, Any]:
        return next(p for p in spec["paths"][path]["get"]["parameters"] if p["name"] == name)

    point = "/v1/maps/{map_id}/point"
    assert "not with lon, lat" in param(point, "x")["description"]
    assert "not with x, y" in param(point, "lat")["description"]
    assert (param(point, "lon")["schema"]["minimum"], param(point, "lat")["schema"]["maximum"]) == (-180, 90)
    assert "not with amsl" in param("/v1/maps/{map_id}/slice.tif", "agl")["description"]
    assert "not with agl" in param("/v1/maps/{map_id}/slice.tif", "amsl")["description"]
    assert "but hillshade" in param("/v1/maps/{map_id}/tiles/{layer}/{z}/{x}/{y}.png", "band")["description"]


# -- the API key -------------------------------------------------------------------------------------------


def operations(spec: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """``(path, method, operation)`` of every operation of the document."""
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            yield path, method, op


def test_every_secured_operation_documents_401_and_403(spec: dict[str, Any]) -> None:
    secured = [op["operationId"] for _, _, op in operations(spec) if op.get("security")]
    assert {"list_cities", "list_maps", "list_jobs", "list_zone_sets", "list_planners", "list_formats",
            "list_processes", "landing_page", "conformance", "plan_path", "map_sites"} <= set(secured)
    open_ = {op["operationId"] for _, _, op in operations(spec) if not op.get("security")}
    assert open_ == {"healthz", "readyz", "prometheus"}
    for _, _, op in operations(spec):
        if op.get("security"):
            assert op["security"] == [{"APIKeyHeader": []}], op["operationId"]
            for status in ("401", "403"):
                content = op["responses"][status]["content"]
                assert list(content) == ["application/problem+json"], (op["operationId"], status)
                assert content["application/problem+json"]["schema"] == PROBLEM_REF


def test_secured_operations_answer_401_and_403(spec: dict[str, Any], client: TestClient) -> None:
    """In reality: every operation with the ``security`` refuses a request without a key (401) and one with
    a key that is not configured (403) as problem+json, before anything else; the others need no key."""
    for path, method, op in operations(spec):
        url = re.sub(r"\{[^}]+\}", "0", path)
        got = {}
        for status, headers in ((401, {"X-API-Key": ""}), (403, {"X-API-Key": "not-a-configured-key"})):
            r = client.request(method.upper(), url, headers=headers)
            got[status] = r.status_code
            if op.get("security"):
                assert r.status_code == status, (op["operationId"], r.status_code, r.text[:200])
                assert r.headers["content-type"] == "application/problem+json"
                assert r.json()["code"] == ("missing-api-key" if status == 401 else "invalid-api-key")
        if not op.get("security"):
            assert not {401, 403} & set(got.values()), (op["operationId"], got)


def test_every_json_post_has_an_example_that_its_schema_accepts(spec: dict[str, Any]) -> None:
    from services.api.openapi import EXAMPLES

    posts = {op["operationId"]: op for ops in spec["paths"].values() for m, op in ops.items() if m == "post"
             and "application/json" in op.get("requestBody", {}).get("content", {})}
    assert set(EXAMPLES) <= set(posts)
    for name, op in posts.items():
        body = op["requestBody"]["content"]["application/json"]
        if "example" not in body:
            assert name == "create_zone_set" or "examples" in body, name  # zones: its own example files
            continue
        schema = {**body["schema"], "components": spec["components"]}
        errors = list(Draft202012Validator(schema).iter_errors(body["example"]))
        assert not errors, (name, [e.message for e in errors[:3]])


def test_the_examples_map_is_the_one_make_run_builds() -> None:
    from covpath.demo import demo_city
    from covpath.specs import map_spec
    from services.api.openapi import DEMO_MAP

    s = Settings()
    demo = demo_city(s.demo_size, n_sites=s.demo_sites)
    assert map_spec(demo.city_id, demo.meta, s.demo_bands).map_id == DEMO_MAP
