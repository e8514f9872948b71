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
import numpy as np
import pytest
from e2e_support import API_KEY, MAP_REQUEST, SMALL, build, pair

from covpath.crs import to_lonlat
from covpath.demo import demo_city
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


def click_map(browser: Any, lon: float, lat: float) -> None:
    """Click the Leaflet map where it draws (lon, lat)."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    el = browser.find_element(By.ID, "map")
    px, py, w, h = js(browser, f"""(() => {{ const m = window.covpathLeaflet.map,
        p = m.latLngToContainerPoint([{lat}, {lon}]), s = m.getSize(); return [p.x, p.y, s.x, s.y]; }})()""")
    ox, oy = round(px - w / 2), round(py - h / 2)
    ActionChains(browser).move_to_element_with_offset(el, ox, oy).click().perform()


def lonlat(p: dict[str, float]) -> dict[str, float]:
    lon, lat = to_lonlat(31370, p["x"], p["y"])
    return {"lon": float(lon), "lat": float(lat)}


def tile_pixel(browser: Any, layer: str, lon: float, lat: float) -> list[int] | None:
    """RGBA of the loaded tile of ``layer`` ("base" or "data") drawn at (lon, lat), or None."""
    return js(browser, f"""(() => {{
        const lf = window.covpathLeaflet, p = lf.map.latLngToContainerPoint([{lat}, {lon}]);
        const box = lf.map.getContainer().getBoundingClientRect(), cx = box.left + p.x, cy = box.top + p.y;
        for (const t of Object.values(lf.{layer}._tiles)) {{  // the current zoom's loaded tiles
          const img = t.el, r = img.getBoundingClientRect();
          if (!t.current || !t.loaded || !img.naturalWidth) continue;
          if (cx < r.left || cx >= r.right || cy < r.top || cy >= r.bottom) continue;
          const c = document.createElement("canvas"); c.width = c.height = 1;
          const g = c.getContext("2d");
          const u = (cx - r.left) * img.naturalWidth / r.width;
          const v = (cy - r.top) * img.naturalHeight / r.height;
          g.drawImage(img, u, v, 1, 1, 0, 0, 1, 1);
          return Array.from(g.getImageData(0, 0, 1, 1).data);
        }}
        return null; }})()""")


def tiles_idle(browser: Any) -> bool:
    return bool(js(browser, "window.covpathState.busy === 0 && window.covpathLeaflet.data"
                            " && !window.covpathLeaflet.data.isLoading()"
                            " && !window.covpathLeaflet.base.isLoading()"))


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
                              " && window.covpathState.tilesLoaded > 0") and tiles_idle(page),
             60, "the map and its tiles")
    assert not page.find_element(By.ID, "error").is_displayed()
    assert js(page, "window.covpathState.sites.length") == 4
    # an omni map: sites without sector spokes
    spokes = "window.covpathLeaflet.sites.getLayers().filter(l => l instanceof L.Polyline).length"
    assert js(page, spokes) == 0
    assert js(page, "window.covpathLeaflet.sites.getLayers().length") == 4

    # the slider changes the data layer
    page.execute_script("const s = document.getElementById('agl'); s.value = 40;"
                        " s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));")
    wait_for(lambda: js(page, "window.covpathState.layer && window.covpathState.layer.agl === 40")
             and tiles_idle(page), 30, "the 40 m tiles")
    assert "at 40 m AGL" in page.find_element(By.ID, "legend").text

    start, goal = (lonlat(p) for p in pair(ui_map, 0.15))
    for p in (start, goal):
        click_map(page, p["lon"], p["lat"])
    st = js(page, "[window.covpathState.start, window.covpathState.goal]")
    for clicked, want in zip(st, (start, goal), strict=True):  # within ~2 m of the aimed point
        assert abs(clicked["lon"] - want["lon"]) < 3e-5, (clicked, want)
        assert abs(clicked["lat"] - want["lat"]) < 2e-5, (clicked, want)
    assert float(page.find_element(By.ID, "goal-lon").get_attribute("value")) == st[1]["lon"]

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
    assert state["profile"]["samples"] > 100 and state["profile"]["band"] == "lte1800"
    assert "Band lte1800" in page.find_element(By.ID, "metrics-caption").text

    rows = {r.get_attribute("data-planner"): r
            for r in page.find_elements(By.CSS_SELECTOR, "#metrics tbody tr")}
    assert sorted(rows) == sorted(TICKED)
    for p in state["paths"]:
        body = p["body"]
        assert body["start"]["lon"] == st[0]["lon"] and body["goal"]["lat"] == st[1]["lat"]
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
                         "outage_percent": fmt(100 * m["outage_probability"], 1),
                         "outage_lengths_m": outages, "length_m": fmt(m["length_m"], 1),
                         "handovers": str(m["handovers"])}, p["planner"]

    # the paths are on the map: the element drawn at the last planner's middle node (caa3d, drawn last
    # and on top) is its polyline, in its colour
    hit = js(page, """(() => { const s = window.covpathState, lf = window.covpathLeaflet;
        const c = s.paths[s.paths.length - 1].feature.geometry.coordinates;
        const q = c[Math.floor(c.length / 2)], p = lf.map.latLngToContainerPoint([q[1], q[0]]);
        const box = lf.map.getContainer().getBoundingClientRect();
        const el = document.elementFromPoint(box.left + p.x, box.top + p.y);
        return el ? [el.tagName, el.getAttribute("stroke")] : null; })()""")
    assert hit == ["path", "#1f77b4"], hit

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


def tallest_building(info: dict[str, Any]) -> tuple[dict[str, float], float, dict[str, float]]:
    """The highest DSM pixel of the map's area (centre, lon/lat), its height, and the nearest street pixel
    at least 3 m from any surface above the ground (from the same demo city, made here)."""
    from scipy import ndimage

    city = demo_city(SMALL["demo_size"], n_sites=SMALL["demo_sites"])
    assert city.city_id == info["city_id"]
    a = city.meta.area
    dsm = city.dsm[a.row0 : a.row1, a.col0 : a.col1]
    ground = city.ground[a.row0 : a.row1, a.col0 : a.col1]
    r, c = np.unravel_index(np.argmax(dsm), dsm.shape)
    open_air = ndimage.distance_transform_edt(dsm <= ground + 0.5) > 3
    rr, cc = np.nonzero(open_air)
    k = np.argmin((rr - r) ** 2 + (cc - c) ** 2)
    def at(i: int, j: int) -> dict[str, float]:
        x, y = city.grid_to_xy(j + a.col0, i + a.row0)
        return {"x": float(x), "y": float(y), **lonlat({"x": float(x), "y": float(y)})}
    return at(r, c), float(dsm[r, c]), at(rr[k], cc[k])


def set_layer(page: Any, layer: str, agl: int) -> None:
    page.execute_script(f"""const l = document.getElementById('layer-select'); l.value = '{layer}';
        const s = document.getElementById('agl'); s.value = {agl};
        s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));""")
    wait_for(lambda: js(page, f"window.covpathState.layer && window.covpathState.layer.agl === {agl}"
                              f" && window.covpathState.layer.layer === '{layer}'") and tiles_idle(page),
             30, f"the {layer} tiles at {agl} m")


def test_tiles_line_up_with_a_known_building(page: Any, ui_client: httpx.Client,
                                             ui_map: dict[str, Any]) -> None:
    """At 3 m above ground the SINR layer is clear inside the tallest building and, in the street beside
    it, shows the colour of the SINR the point query gives there; the relief is drawn under both."""
    tower, height, street = tallest_building(ui_map)
    assert height > 20
    set_layer(page, "sinr", 3)
    page.execute_script(f"window.covpathLeaflet.map.setView([{tower['lat']}, {tower['lon']}], 20,"
                        " {animate: false});")
    wait_for(lambda: tiles_idle(page) and tile_pixel(page, "data", tower["lon"], tower["lat"]) is not None,
             30, "the tiles at zoom 20")
    assert tile_pixel(page, "data", tower["lon"], tower["lat"])[3] == 0
    assert tile_pixel(page, "base", tower["lon"], tower["lat"])[3] == 255
    got = tile_pixel(page, "data", street["lon"], street["lat"])
    pt = ui_client.get(f"/v1/maps/{ui_map['map_id']}/point",
                       params={"band": "lte1800", "x": street["x"], "y": street["y"], "agl": 3}).json()
    want = js(page, f"sinrRgb({pt['sinr_db']})")
    assert got[3] == 255, (got, pt)
    assert max(abs(g - w) for g, w in zip(got[:3], want, strict=True)) <= 12, (got, want, pt)
    set_layer(page, "outage", 3)
    px = tile_pixel(page, "data", street["lon"], street["lat"])
    assert (px[3] == 255) == (pt["sinr_db"] <= -6), (px, pt)


def test_profile_shows_the_tallest_building_through_a_tower(page: Any, ui_map: dict[str, Any]) -> None:
    """A straight path across the tallest building: the profile is the full-resolution section, so its
    highest surface is the tower's roof, drawn dark up to that height and not above."""
    tower, height, _ = tallest_building(ui_map)
    ends = [lonlat({"x": tower["x"] + dx, "y": tower["y"] + 0.3}) for dx in (-60.0, 60.0)]
    for which, p in zip(("start", "goal"), ends, strict=True):
        page.execute_script(f"setPosition('{which}', {p['lat']}, {p['lon']});")
    for b in page.find_elements("css selector", "input[name=planner]"):
        if b.is_selected() != (b.get_attribute("value") == "straight"):
            b.click()
    page.find_element("id", "plan").click()
    wait_for(lambda: js(page, "!window.covpathState.planning && window.covpathState.profile.drawn.straight"),
             60, "the straight path's profile")
    prof = js(page, "window.covpathState.profile")
    assert abs(prof["surfaceMax"] - height) < 0.01, (prof["surfaceMax"], height)
    assert abs(prof["surfaceMaxAt"] - 60.0) < 2.0, prof["surfaceMaxAt"]
    f = prof["frame"]
    x = f["left"] + prof["surfaceMaxAt"] / f["length"] * f["width"]
    def colour(z: float) -> list[int]:
        y = f["top"] + (f["zhi"] - z) / (f["zhi"] - f["zlo"]) * f["height"]
        return js(page, f"Array.from(document.getElementById('profile-canvas').getContext('2d')"
                        f".getImageData({round(x)}, {round(y)}, 1, 1).data)")
    assert colour(height - 2.0)[:3] == [43, 43, 43]
    assert colour(height + 3.0)[:3] != [43, 43, 43]


def test_a_band_switch_clears_the_old_results(page: Any) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    assert js(page, "window.covpathState.paths.length") > 0
    Select(page.find_element(By.ID, "band-select")).select_by_value("mmw28")
    wait_for(lambda: js(page, "window.covpathState.layer && window.covpathState.layer.band === 'mmw28'")
             and tiles_idle(page), 30, "the mmw28 tiles")
    assert js(page, "window.covpathState.paths.length") == 0
    assert js(page, "window.covpathLeaflet.paths.getLayers().length") == 0
    assert js(page, "Object.keys(window.covpathState.profile.drawn).length") == 0
    assert page.find_elements(By.CSS_SELECTOR, "#metrics tbody tr") == []
    assert page.find_element(By.ID, "metrics-caption").text == "No paths yet."
    page.find_element(By.ID, "plan").click()
    wait_for(lambda: js(page, "!window.covpathState.planning && window.covpathState.profile.drawn.straight"),
             60, "the mmw28 path")
    assert "Band mmw28" in page.find_element(By.ID, "metrics-caption").text
    assert js(page, "window.covpathState.profile.band") == "mmw28"
    assert js(page, "window.covpathState.paths[0].body.band") == "mmw28"


def test_bad_request_is_a_readable_message(page: Any, ui_map: dict[str, Any]) -> None:
    from selenium.webdriver.common.by import By

    w = ui_map["bounds"]["bbox_lonlat"][0]
    box = page.find_element(By.ID, "start-lon")
    box.clear()
    box.send_keys(f"{w - 0.005:.6f}")
    page.find_element(By.ID, "plan").click()
    err = page.find_element(By.ID, "error")
    wait_for(lambda: err.is_displayed(), 60, "the error message")
    wait_for(lambda: js(page, "!window.covpathState.planning"), 60, "planning to end")
    text = err.text
    assert "Position outside the map" in text and "field: start" in text, text
    assert "is outside the map's area" in text and "{" not in text, text
    assert js(page, "window.covpathState.lastError.status") == 422


def test_zones_drawn_planned_around_and_a_mission_checked(page: Any, ui_client: httpx.Client,
                                                         ui_map: dict[str, Any], tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    mid = ui_map["map_id"]
    Select(page.find_element(By.ID, "map-select")).select_by_value(mid)
    ready = f"window.covpathState.map.map_id === '{mid}' && window.covpathState.busy === 0"
    wait_for(lambda: js(page, ready), 30, "the map")
    s, g = pair(ui_map, 0.15)
    a, b = lonlat(s), lonlat(g)
    mx, my = (s["x"] + g["x"]) / 2, (s["y"] + g["y"]) / 2
    corners = ((-15, -15), (15, -15), (15, 15), (-15, 15), (-15, -15))
    ring = [lonlat({"x": mx + dx, "y": my + dy}) for dx, dy in corners]
    zones = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": "stadium", "restriction": "PROHIBITED", "upper_m": 300},
         "geometry": {"type": "Polygon", "coordinates": [[[p["lon"], p["lat"]] for p in ring]]}},
        {"type": "Feature", "properties": {"id": "fair", "restriction": "REQ_AUTHORISATION",
                                           "start": "2030-01-01T00:00:00Z", "end": "2030-01-02T00:00:00Z"},
         "geometry": {"type": "Polygon", "coordinates": [[[p["lon"] + 0.001, p["lat"]] for p in ring]]}}]}
    (tmp_path / "zones.geojson").write_text(json.dumps(zones))
    page.find_element(By.ID, "zones-file").send_keys(str(tmp_path / "zones.geojson"))
    page.find_element(By.ID, "upload-zones").click()
    wait_for(lambda: js(page, "window.covpathState.zones && window.covpathState.zones.drawn === 2"), 30,
             "the zones drawn")
    assert not page.find_element(By.ID, "error").is_displayed(), page.find_element(By.ID, "error").text
    assert js(page, "window.covpathState.zones.active") == 2  # no departure: every zone counts
    page.execute_script("const d = document.getElementById('departure'); d.value = '2026-06-01T10:00';"
                        " d.dispatchEvent(new Event('change'));")
    wait_for(lambda: js(page, "window.covpathState.zones.active === 1"), 30, "the fair faded out in 2026")
    assert "prohibited" in page.find_element(By.ID, "zones-legend").text
    # plan caastar between the two ends: around the stadium
    ends = {"start-lon": a["lon"], "start-lat": a["lat"], "goal-lon": b["lon"], "goal-lat": b["lat"]}
    page.execute_script(f"""for (const [k, v] of Object.entries({json.dumps(ends)})) {{
        const e = document.getElementById(k); e.value = v; e.dispatchEvent(new Event('change')); }}
        document.querySelectorAll('input[name=planner]').forEach(
          e => {{ e.checked = e.value === 'caastar'; }});""")
    page.find_element(By.ID, "plan").click()
    wait_for(lambda: js(page, "!window.covpathState.planning && window.covpathState.paths.length === 1"), 60,
             "the plan")
    air = js(page, "window.covpathState.paths[0].metrics.airspace")
    assert air["violations"] == 0 and air["route"] and len(air["zones"]) == 1
    # a straight mission across the stadium, 40 m above home: one geozone violation in the table
    line = {"type": "Feature", "properties": {"altitude_reference": "home"},
            "geometry": {"type": "LineString",
                         "coordinates": [[a["lon"], a["lat"], 40], [b["lon"], b["lat"], 40]]}}
    (tmp_path / "survey.geojson").write_text(json.dumps(line))
    page.find_element(By.ID, "mission-file").send_keys(str(tmp_path / "survey.geojson"))
    page.find_element(By.ID, "check-mission").click()
    wait_for(lambda: js(page, "window.covpathState.check && window.covpathState.busy === 0"), 60, "the check")
    assert js(page, "window.covpathState.check.violations") >= 1
    rows = page.find_elements(By.CSS_SELECTOR, "#violations tbody tr")
    assert any("stadium" in r.text for r in rows)
    assert "violation span" in page.find_element(By.ID, "check-status").text
    page.find_element(By.ID, "repair-mission").click()
    wait_for(lambda: "repaired" in page.find_element(By.ID, "check-status").text, 90, "the repair")
    assert js(page, "window.covpathState.check.violations") == 0
    assert js(page, "window.covpathState.lastDownload").startswith("repaired-caa3d-")


def test_a_fleet_with_its_time_slider(page: Any, ui_map: dict[str, Any], tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    s, g = pair(ui_map, 0.15)
    a, b = lonlat(s), lonlat(g)
    t0 = "2026-06-01T10:00:00Z"
    fleet = {"band": "lte1800", "departure_step_s": 30, "missions": [
        {"id": "north", "start": a, "goal": b, "earliest": t0, "latest": "2026-06-01T10:10:00Z",
         "priority": 1},
        {"id": "south", "start": b, "goal": a, "earliest": t0, "latest": "2026-06-01T10:10:00Z"}]}
    (tmp_path / "fleet.json").write_text(json.dumps(fleet))
    page.find_element(By.ID, "fleet-file").send_keys(str(tmp_path / "fleet.json"))
    page.find_element(By.ID, "plan-fleet").click()
    wait_for(lambda: js(page, "window.covpathState.fleet && window.covpathState.busy === 0"), 90, "the fleet")
    assert not page.find_element(By.ID, "error").is_displayed(), page.find_element(By.ID, "error").text
    summary = js(page, "window.covpathState.fleet.summary")
    assert summary["planned"] == 2 and summary["conflicts"] == 0
    assert "2 of 2 missions planned" in page.find_element(By.ID, "fleet-status").text
    page.execute_script("const s = document.getElementById('fleet-time'); s.value = 30;"
                        " s.dispatchEvent(new Event('input'));")
    assert js(page, "window.covpathState.fleet.airborne") >= 1
    assert "airborne" in page.find_element(By.ID, "fleet-clock").text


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


def test_sector_marks_only_on_sector3_maps(page: Any, ui_client: httpx.Client) -> None:
    from selenium.webdriver.support.ui import Select

    info = build(ui_client, {**MAP_REQUEST, "bands": ["lte1800"], "antenna": "sector3"})
    page.execute_script("loadMaps();")
    listed = "window.covpathState.maps.map(m => m.map_id)"
    wait_for(lambda: js(page, "window.covpathState.busy === 0") and info["map_id"] in js(page, listed),
             30, "the map list")
    Select(page.find_element("id", "map-select")).select_by_value(info["map_id"])
    wait_for(lambda: js(page, f"window.covpathState.map.map_id === '{info['map_id']}'") and tiles_idle(page),
             30, "the sector3 map")
    spokes = "window.covpathLeaflet.sites.getLayers().filter(l => l instanceof L.Polyline).length"
    assert js(page, spokes) == 3 * 4


@pytest.mark.parametrize("width", [390, 360])
def test_the_page_works_on_a_phone(page: Any, ui_map: dict[str, Any], width: int) -> None:
    """On a phone-sized window nothing overflows sideways (the metrics table scrolls inside its box), the
    map loads its tiles and the planning panel is whole on screen."""
    from selenium.webdriver.common.by import By

    size = page.get_window_size()
    try:
        page.set_window_size(width, 900)
        page.refresh()
        wait_for(lambda: js(page, "window.covpathState.ready && window.covpathState.tilesLoaded > 0")
                 and tiles_idle(page), 60, f"the page at {width} px")
        assert js(page, "window.innerWidth") <= width
        assert js(page, "document.documentElement.scrollWidth <= window.innerWidth"), \
            js(page, "[document.documentElement.scrollWidth, window.innerWidth]")
        for el in ("map", "plan-panel", "plan", "start-lon", "goal-agl", "metrics-wrap", "profile-canvas"):
            r = js(page, f"document.getElementById('{el}').getBoundingClientRect().toJSON()")
            assert r["left"] >= 0 and r["right"] <= js(page, "window.innerWidth") + 0.5, (el, r)
        assert js(page, "document.getElementById('map').getBoundingClientRect().width") > 300
        page.find_element(By.ID, "plan").click()  # clickable: nothing covers it
    finally:
        page.set_window_size(size["width"], size["height"])
