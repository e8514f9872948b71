"""The web page in headless Chromium against the real service: map, planning by clicks, downloads, errors.

Set ``COVPATH_UI_SCREENSHOT=docs/ui.png`` to save the page after planning (the README's screenshot).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from e2e_support import API_KEY, pair

from services.procs import Stack

PLANNERS = ["straight", "agl22", "caastar"]  # the page's default selection
TICKED = [*PLANNERS, "caa3d"]  # with caa3d ticked as well (drawn last)


def wait_for(fn: Callable[[], Any], timeout: float = 60.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def js(browser: Any, expr: str) -> Any:
    return browser.execute_script(f"return {expr};")


def click_canvas(browser: Any, px: float, py: float) -> None:
    """Click the map canvas at canvas pixel (px, py)."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    cv = browser.find_element(By.ID, "map-canvas")
    box = js(browser, "(() => { const c = document.getElementById('map-canvas'),"
                      " b = c.getBoundingClientRect(); return [b.width, b.height, c.width, c.height]; })()")
    ox = px * box[0] / box[2] - box[0] / 2
    oy = py * box[1] / box[3] - box[1] / 2
    ActionChains(browser).move_to_element_with_offset(cv, round(ox), round(oy)).click().perform()


def fmt(v: float | None, d: int) -> str:
    return "-" if v is None else f"{v:.{d}f}"


@pytest.fixture(scope="module")
def page(browser: Any, ui_stack: Stack, ui_map: dict[str, Any]) -> Any:
    browser.get(ui_stack.base_url + "/")
    browser.execute_script("localStorage.clear();")
    browser.get(ui_stack.base_url + "/")
    return browser


def test_static_files_served_without_a_key(ui_stack: Stack) -> None:
    r = httpx.get(ui_stack.base_url + "/")
    assert r.status_code == 200 and "covpath" in r.text and "/static/app.js" in r.text
    assert httpx.get(ui_stack.base_url + "/static/app.js").status_code == 200
    assert httpx.get(ui_stack.base_url + "/v1/ui/maps/0123456789abcdef/sites").status_code == 401


def test_without_a_key_the_page_says_so(page: Any) -> None:
    from selenium.webdriver.common.by import By

    err = page.find_element(By.ID, "error")
    wait_for(lambda: err.is_displayed(), 30, "the missing-key message")
    assert "An API key is required" in err.text
    assert "X-API-Key" in err.text and "{" not in err.text


def test_plan_by_clicking(page: Any, ui_client: httpx.Client, ui_map: dict[str, Any],
                          downloads: Path) -> None:
    from selenium.webdriver.common.by import By

    page.find_element(By.ID, "api-key").send_keys(API_KEY)
    page.find_element(By.ID, "save-key").click()
    mid = ui_map["map_id"]
    wait_for(lambda: js(page, f"window.covpathState.map && window.covpathState.map.map_id === '{mid}'"
                              " && window.covpathState.image !== null && window.covpathState.busy === 0"),
             60, "the map and its slice")
    assert not page.find_element(By.ID, "error").is_displayed()
    rect = js(page, "window.covpathState.plotRect")
    assert rect["detected"], rect
    assert 300 < rect["w"] < 720 and 300 < rect["h"] < 620, rect
    assert js(page, "window.covpathState.sites.length") == 4

    # the slider changes the slice
    page.execute_script("const s = document.getElementById('agl'); s.value = 40;"
                        " s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));")
    wait_for(lambda: js(page, "window.covpathState.slice && window.covpathState.slice.agl === 40"
                              " && window.covpathState.busy === 0"), 30, "the 40 m slice")

    start, goal = pair(ui_map, 0.15)
    for p in (start, goal):
        px, py = js(page, f"toCanvas({p['x']}, {p['y']})")
        click_canvas(page, px, py)
    st = js(page, "[window.covpathState.start, window.covpathState.goal]")
    for clicked, want in zip(st, (start, goal), strict=True):  # within ~2 px of the aimed point
        assert abs(clicked["x"] - want["x"]) < 2.5 and abs(clicked["y"] - want["y"]) < 2.5, (clicked, want)
    assert float(page.find_element(By.ID, "goal-x").get_attribute("value")) == st[1]["x"]

    from covpath.planners import PLANNERS as REGISTRY

    boxes = page.find_elements(By.CSS_SELECTOR, "input[name=planner]")  # one per registered planner
    assert [b.get_attribute("value") for b in boxes] == list(REGISTRY)
    assert [b.get_attribute("value") for b in boxes if b.is_selected()] == PLANNERS
    page.find_element(By.CSS_SELECTOR, "input[name=planner][value=caa3d]").click()
    page.find_element(By.ID, "plan").click()
    wait_for(lambda: js(page, "!window.covpathState.planning"
                              " && Object.keys(window.covpathState.profile.drawn).length"
                              f" === {len(TICKED)}"), 90, "the planned paths")
    assert not page.find_element(By.ID, "error").is_displayed(), page.find_element(By.ID, "error").text
    state = js(page, "{paths: window.covpathState.paths.map(p => ({planner: p.planner, body: p.body})),"
                     " drawn: window.covpathState.drawn, profile: window.covpathState.profile}")
    assert [p["planner"] for p in state["paths"]] == TICKED
    assert state["profile"]["surfaceSamples"] > 0

    rows = {r.get_attribute("data-planner"): r
            for r in page.find_elements(By.CSS_SELECTOR, "#metrics tbody tr")}
    assert sorted(rows) == sorted(TICKED)
    for p in state["paths"]:
        body = p["body"]
        assert body["start"]["x"] == st[0]["x"] and body["goal"]["y"] == st[1]["y"]
        r = ui_client.post("/v1/paths", json=body)
        assert r.status_code == 200, r.text
        feat = r.json()
        m = feat["properties"]["metrics"]
        n = len(feat["geometry"]["coordinates"])
        assert state["drawn"][p["planner"]] == n and state["profile"]["drawn"][p["planner"]] == n
        cells = {td.get_attribute("data-metric"): td.text
                 for td in rows[p["planner"]].find_elements(By.CSS_SELECTOR, "td[data-metric]")}
        outages = ", ".join(f"{v:.1f}" for v in m["outage_lengths_m"]) or "none"
        assert cells == {"mean_sinr_db": fmt(m["mean_sinr_db"], 2),
                         "outage_probability": fmt(m["outage_probability"], 3),
                         "outage_lengths_m": outages, "length_m": fmt(m["length_m"], 1),
                         "handovers": str(m["handovers"])}, p["planner"]

    # the paths are on the map canvas: the last planner's colour (caa3d, #1f77b4) at its path's middle node
    mid_px = js(page, """(() => { const s = window.covpathState, p = s.paths[s.paths.length - 1];
        const c = p.feature.geometry.coordinates[Math.floor(p.feature.geometry.coordinates.length / 2)];
        const [x, y] = toCanvas(...lonlatToXY(c[0], c[1]));
        const g = document.getElementById('map-canvas').getContext('2d');
        const off = (s.paths.length - 1) / 2 * 3, out = [];
        for (let dx = -3; dx <= 3; dx++) for (let dy = -3; dy <= 3; dy++)
          out.push(Array.from(g.getImageData(Math.round(x + off + dx), Math.round(y + off + dy), 1, 1).data));
        return out; })()""")
    assert any(abs(q[0] - 31) < 8 and abs(q[1] - 119) < 8 and abs(q[2] - 180) < 8 for q in mid_px), mid_px

    shot = os.environ.get("COVPATH_UI_SCREENSHOT")
    if shot:
        Path(shot).parent.mkdir(parents=True, exist_ok=True)
        page.save_screenshot(shot)

    # download the caastar path as a QGroundControl mission
    rows["caastar"].find_element(By.CSS_SELECTOR, "button.download-plan").click()
    f = wait_for(lambda: [q for q in downloads.glob("*.plan")], 30, "the .plan download")[0]
    plan = json.loads(f.read_text())
    assert plan["fileType"] == "Plan" and len(plan["mission"]["items"]) >= 2
    body = next(p["body"] for p in state["paths"] if p["planner"] == "caastar")
    assert plan == ui_client.post("/v1/paths?format=plan", json=body).json()


def test_bad_request_is_a_readable_message(page: Any, ui_map: dict[str, Any]) -> None:
    from selenium.webdriver.common.by import By

    x0 = ui_map["bounds"]["bbox"][0]
    box = page.find_element(By.ID, "start-x")
    box.clear()
    box.send_keys(str(x0 - 300))
    page.find_element(By.ID, "plan").click()
    err = page.find_element(By.ID, "error")
    wait_for(lambda: err.is_displayed(), 60, "the error message")
    wait_for(lambda: js(page, "!window.covpathState.planning"), 60, "planning to end")
    text = err.text
    assert "Position outside the map" in text and "field: start" in text, text
    assert "is outside the map's area" in text and "{" not in text, text
    assert js(page, "window.covpathState.lastError.status") == 422


def test_upload_a_city_and_watch_its_build(page: Any, ui_client: httpx.Client, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    x0, y0 = 104_000.0, 196_000.0
    crs = {"type": "name", "properties": {"name": "EPSG:31370"}}
    blocks = {"type": "FeatureCollection", "crs": crs, "features": [
        {"type": "Feature", "properties": {"height": h},
         "geometry": {"type": "Polygon", "coordinates": [[[x, y], [x + 20, y], [x + 20, y + 20], [x, y + 20],
                                                          [x, y]]]}}
        for x, y, h in ((x0 + 30, y0 + 30, 12.0), (x0 + 80, y0 + 60, 25.0))]}
    sites = {"type": "FeatureCollection", "crs": crs, "features": [
        {"type": "Feature", "properties": {"id": "A", "height": 25},
         "geometry": {"type": "Point", "coordinates": [x0 + 60, y0 + 50]}}]}
    (tmp_path / "blocks.geojson").write_text(json.dumps(blocks))
    (tmp_path / "sites.geojson").write_text(json.dumps(sites))
    form = page.find_element(By.ID, "city-form")
    name = form.find_element(By.NAME, "name")
    name.clear()
    name.send_keys("ui-blocks")
    form.find_element(By.NAME, "crs_epsg").send_keys("31370")
    form.find_element(By.NAME, "footprints").send_keys(str(tmp_path / "blocks.geojson"))
    form.find_element(By.NAME, "sites").send_keys(str(tmp_path / "sites.geojson"))
    page.find_element(By.ID, "upload-city").click()
    status = page.find_element(By.ID, "build-status")
    wait_for(lambda: "stored as" in status.text, 30, "the upload")
    assert not page.find_element(By.ID, "error").is_displayed(), page.find_element(By.ID, "error").text
    cid = status.text.rsplit(" ", 1)[-1]
    assert ui_client.get(f"/v1/cities/{cid}").json()["name"] == "ui-blocks"
    assert page.find_element(By.ID, "city-select").get_attribute("value") == cid

    bands = page.find_element(By.ID, "build-bands")
    bands.clear()
    bands.send_keys("lte1800")
    page.find_element(By.ID, "build").click()
    seen: list[int] = []

    def done() -> bool:
        job = js(page, "window.covpathState.job")
        if job:
            seen.append(job["progress"])
        return bool(job) and job["status"] == "successful" and js(page, "window.covpathState.busy === 0")

    wait_for(done, 90, "the build")
    assert seen[-1] == 100 and seen == sorted(seen)
    assert "successful 100 %" in status.text
    new = js(page, "window.covpathState.map.map_id")
    listed = {m["map_id"]: m for m in ui_client.get("/v1/maps").json()["maps"]}
    assert listed[new]["city_id"] == cid and listed[new]["bands"] == ["lte1800"]
    assert page.find_element(By.ID, "map-select").get_attribute("value") == new
    assert js(page, "window.covpathState.sites.map(s => s.id)") == ["A"]
