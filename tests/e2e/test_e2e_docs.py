"""docs/integration.md's examples, run in order against the session stack, and the README's first request: the
guides cannot drift."""

from __future__ import annotations

import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
from e2e_support import API_KEY, SESSION_SETTINGS, pair

from covpath.crs import to_lonlat
from services.callbacks import signature

DOC = Path(__file__).resolve().parents[2] / "docs" / "integration.md"


def test_the_integration_guide_runs(client: httpx.Client, built: dict[str, Any], stack) -> None:  # noqa: ANN001
    calls: list[tuple[str, dict[str, str], bytes]] = []

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:  # noqa: N802
            body = self.rfile.read(int(self.headers["Content-Length"]))
            calls.append((self.path, dict(self.headers), body))
            self.send_response(204)
            self.end_headers()

        def log_message(self, *args: Any) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    s, g = pair(built, 0.31)
    lon, lat = to_lonlat(31370, [s["x"], g["x"]], [s["y"], g["y"]])
    ns: dict[str, Any] = {"BASE": str(client.base_url), "KEY": API_KEY, "MAP": built["map_id"],
                          "START": {"lon": float(lon[0]), "lat": float(lat[0])},
                          "GOAL": {"lon": float(lon[1]), "lat": float(lat[1])},
                          "RECEIVER": f"http://127.0.0.1:{server.server_address[1]}"}
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 7
    try:
        for k, code in enumerate(blocks):
            exec(compile(code, f"{DOC.name}[block {k}]", "exec"), ns)  # noqa: S102 - our own documentation
        # the callback example: its receiver got the signed call, and the guide's verify() accepts it
        deadline = time.monotonic() + 60
        while not calls and time.monotonic() < deadline:
            time.sleep(0.05)
        if calls:  # none when the path was already planned (answered 200, no job)
            path, headers, body = calls[0]
            assert path == "/done" and ns["verify"](body, headers["X-Covpath-Signature"],
                                                    str(SESSION_SETTINGS["callback_secret"]))
        good = signature(b"x", "k")
        assert ns["verify"](b"x", good, "k") and not ns["verify"](b"y", good, "k")
        assert "intent" in ns  # the EGM96 grid ships with covpath: the intent example got its 200
    finally:
        server.shutdown()


README = DOC.parents[1] / "README.md"


def _readme_request() -> dict[str, Any]:
    """The body of the README's first request (its curl ``-d '...'``)."""
    import json

    block = README.read_text().split("## A first request", 1)[1].split("```console", 1)[1].split("```", 1)[0]
    command = block.split("\n{", 1)[0]
    return json.loads(command.split("-d '", 1)[1].rsplit("'", 1)[0].replace("\n", " "))


def test_the_readmes_first_request_is_for_make_runs_map(client: httpx.Client, built: dict[str, Any]) -> None:
    from covpath.demo import demo_city
    from covpath.specs import map_spec
    from services.settings import Settings

    req = _readme_request()
    s = Settings()  # make run's defaults: the demo city it builds, with its bands
    city = demo_city(s.demo_size, n_sites=s.demo_sites)
    spec = map_spec(city.city_id, city.meta, s.demo_bands)
    assert req["map"] == spec.map_id and req["band"] in [b.id for b in spec.bands]
    a, t = spec.area, city.meta.transform
    for end in (req["start"], req["goal"]):  # inside the map's area, as printed
        assert t[2] + a.col0 < end["x"] < t[2] + a.col1 and t[5] - a.row1 < end["y"] < t[5] - a.row0, end
    # the same request, on the session's (smaller) demo map: its fields are what the API takes
    start, goal = pair(built)
    live = {**req, "map": built["map_id"], "band": built["bands"][0]["id"],
            "start": {**start, "agl": req["start"]["agl"]}, "goal": goal}
    r = client.post("/v1/paths", json=live)
    assert r.status_code == 200, r.text
    assert {"mean_sinr_db", "outage_probability", "length_m"} <= set(r.json()["properties"]["metrics"])
    assert client.post("/v1/paths?format=plan", json=live).headers["content-disposition"].endswith(
        f'filename="{req["planner"]}-{live["band"]}.plan"')


def test_the_service_guides_session_is_make_runs() -> None:
    """docs/service.md's worked session, as printed, is against `make run`'s demo map: every map id is
    its id, and every position is inside its area but the one its error example puts outside."""
    from covpath.demo import demo_city
    from covpath.specs import map_spec
    from services.settings import Settings

    text = (DOC.parent / "service.md").read_text()
    session = text.split("## A worked session", 1)[1].split("\n## ", 1)[0]
    s = Settings()
    city = demo_city(s.demo_size, n_sites=s.demo_sites)
    spec = map_spec(city.city_id, city.meta, s.demo_bands)
    ids = set(re.findall(r"/v1/maps/([0-9a-f]{16})", session)) | set(re.findall(r'"map": "([0-9a-f]{16})"',
                                                                              session))
    assert ids == {spec.map_id}
    a, t = spec.area, city.meta.transform
    xy = [(float(x), float(y)) for x, y in re.findall(r'"x": (\d+), "y": (\d+)', session)]
    xy += [(float(x), float(y)) for x, y in re.findall(r"x=(\d+)&y=(\d+)", session)]
    x0, x1, y0, y1 = t[2] + a.col0, t[2] + a.col1, t[5] - a.row1, t[5] - a.row0
    outside = [p for p in xy if not (x0 < p[0] < x1 and y0 < p[1] < y1)]
    assert len(xy) >= 4 and len(outside) == 1 and f"({outside[0][0]}, {outside[0][1]}) is outside" in session
