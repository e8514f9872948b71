"""The web page in headless Chromium against the real service: map, planning by clicks, downloads, errors,
the map's readouts and legends, what people type, the layout on a phone and a desktop, and that nothing
is fetched from another host.

Set ``COVPATH_UI_SCREENSHOT=docs/ui.png`` to save the page after planning (the README's screenshot).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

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
          if (!t.current || !t.loaded || !(img.naturalWidth || img.width)) continue;
          if (cx < r.left || cx >= r.right || cy < r.top || cy >= r.bottom) continue;
          const c = document.createElement("canvas"); c.width = c.height = 1;
          const g = c.getContext("2d");
          const u = (cx - r.left) * (img.naturalWidth || img.width) / r.width;  // <img> or <canvas>
          const v = (cy - r.top) * (img.naturalHeight || img.height) / r.height;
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


def rect(browser: Any, selector: str) -> dict[str, float]:
    return js(browser, f"document.querySelector({json.dumps(selector)}).getBoundingClientRect().toJSON()")


def no_sideways_scroll(browser: Any) -> bool:
    return bool(js(browser, "document.scrollingElement.scrollWidth <= window.innerWidth"))


def in_viewport(browser: Any, r: dict[str, float]) -> bool:
    w, h = js(browser, "[window.innerWidth, window.innerHeight]")
    return (r["width"] > 0 and r["left"] >= -0.5 and r["right"] <= w + 0.5
            and r["top"] >= -0.5 and r["bottom"] <= h + 0.5)


def open_menu(browser: Any, row: Any) -> Any:
    """Open the download menu of a metrics table row; returns the menu's list."""
    from selenium.webdriver.common.by import By

    summary = row.find_element(By.CSS_SELECTOR, "details.dl-menu > summary")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'});", summary)
    summary.click()
    menu = row.find_element(By.CSS_SELECTOR, "details.dl-menu .dl-list")
    wait_for(menu.is_displayed, 5, "the download menu")
    return menu


def move_to(browser: Any, lon: float, lat: float) -> None:
    """Rest the pointer over the map where it draws (lon, lat)."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    el = browser.find_element(By.ID, "map")
    px, py, w, h = js(browser, f"""(() => {{ const m = window.covpathLeaflet.map,
        p = m.latLngToContainerPoint([{lat}, {lon}]), s = m.getSize(); return [p.x, p.y, s.x, s.y]; }})()""")
    ActionChains(browser).move_to_element_with_offset(el, round(px - w / 2), round(py - h / 2)).perform()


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


def test_favicon_and_docs_pages_served_from_here(ui_stack: Stack) -> None:
    """The site icon is served (no 404 in every browser tab); the page and the docs pages may load from
    this server only (their Content-Security-Policy), ReDoc with the guard that keeps its logo offline."""
    base = ui_stack.base_url
    r = httpx.get(base + "/favicon.ico")
    assert r.status_code == 200 and r.headers["content-type"] == "image/x-icon", r.headers
    assert r.content[:4] == b"\x00\x00\x01\x00"  # an ICO file
    svg = httpx.get(base + "/static/favicon.svg")
    assert svg.status_code == 200 and svg.text.lstrip().startswith("<svg")
    for path in ("/", "/docs", "/redoc"):
        r = httpx.get(base + path)
        csp = r.headers.get("content-security-policy", "")
        assert r.status_code == 200 and "default-src 'self'" in csp, path
        assert "img-src 'self' data: blob:" in csp, path
        assert "https://" not in csp and "favicon" in r.text, path
    redoc = httpx.get(base + "/redoc").text
    assert redoc.index("/static/offline.js") < redoc.index("redoc.standalone.js")
    assert '"validatorUrl": null' in httpx.get(base + "/docs").text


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

    # download the caastar path as a QGroundControl mission, from the row's one download menu of every format
    formats = [f["extension"] for f in ui_client.get("/v1/formats").json()["formats"]]
    for r in rows.values():
        assert len(r.find_elements(By.CSS_SELECTOR, "details.dl-menu")) == 1
    menu = open_menu(page, rows["caastar"])
    assert [b.text.split()[-1] for b in menu.find_elements(By.CSS_SELECTOR, "button")] == formats
    menu.find_element(By.CSS_SELECTOR, "button.download-plan").click()
    f = wait_for(lambda: [q for q in downloads.glob("*.plan")], 30, "the .plan download")[0]
    assert f.name == "caastar-lte1800.plan" and js(page, "window.covpathState.lastDownload") == f.name
    assert not menu.is_displayed()  # the menu closes once a format is picked
    plan = json.loads(f.read_text())
    assert plan["fileType"] == "Plan" and len(plan["mission"]["items"]) >= 2
    body = next(p["body"] for p in state["paths"] if p["planner"] == "caastar")
    assert plan == ui_client.post("/v1/paths?format=plan", json=body).json()


def test_map_readout_legends_and_picking_a_path_out(page: Any, ui_client: httpx.Client,
                                                   ui_map: dict[str, Any]) -> None:
    """The map has a scale bar and labelled sites; the pointer resting on it shows the SINR and serving cell
    there (the point query's); the SINR colours spread over the values in view, or the server's fixed
    scale; the serving layer has a legend; hovering a table row picks its path out (the paper's planners
    that share a ground track are dashed apart); a click outside the map's area is refused at once."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    mid = ui_map["map_id"]
    assert js(page, "window.covpathState.paths.length") == len(TICKED)
    page.execute_script("document.getElementById('map').scrollIntoView({block: 'start'});")
    scale = page.find_element(By.CSS_SELECTOR, ".leaflet-control-scale-line")
    assert scale.text.endswith((" m", " km")), scale.text
    labels = js(page, "[...document.querySelectorAll('.leaflet-tooltip.site-label')].map(e => e.textContent)")
    assert sorted(labels) == sorted(s["id"] for s in js(page, "window.covpathState.sites"))

    # the colour scale: spread over the values in view (the 40 m layer of the last test), or fixed
    colour = js(page, "window.covpathState.colour")
    lo, hi = colour["range"]
    assert colour["mode"] == "spread" and -10 <= lo < hi <= 30 and hi - lo < 40, colour
    legend = page.find_element(By.ID, "legend").text
    assert f"≤ {lo} dB" in legend and f"≥ {hi} dB" in legend and "spread" in legend, legend
    page.execute_script("const s = document.getElementById('scale-select'); s.value = 'fixed';"
                        " s.dispatchEvent(new Event('change'));")
    assert js(page, "sinrRange()") == [-10, 30] and "fixed" in page.find_element(By.ID, "legend").text
    page.execute_script("const s = document.getElementById('scale-select'); s.value = 'spread';"
                        " s.dispatchEvent(new Event('change'));")
    assert js(page, "window.covpathState.colour.range") == [lo, hi]

    # what is under the pointer, once it rests
    start = js(page, "window.covpathState.start")
    page.execute_script("window.covpathState.readout = null;")
    move_to(page, start["lon"], start["lat"])
    got = wait_for(lambda: js(page, "window.covpathState.readout"), 20, "the readout")
    assert abs(got["lon"] - start["lon"]) < 3e-5 and abs(got["lat"] - start["lat"]) < 2e-5, (got, start)
    want = ui_client.get(f"/v1/maps/{mid}/point", params={"band": "lte1800", "lon": got["lon"],
                                                          "lat": got["lat"], "agl": 40}).json()
    assert got["sinr_db"] == want["sinr_db"] and got["serving_cell"] == want["serving_cell"], (got, want)
    text = page.find_element(By.ID, "readout").text
    assert f"SINR {want['sinr_db']:.1f} dB" in text and f"serving {want['serving_cell']}" in text, text

    # hovering a row picks its path out, on the map and in the profile; agl22 is dashed, straight is not
    lines = "window.covpathLeaflet.lines"
    assert js(page, f"{lines}.agl22.line.options.dashArray")
    assert not js(page, f"{lines}.straight.line.options.dashArray")
    row = page.find_element(By.CSS_SELECTOR, "#metrics tbody tr[data-planner=agl22]")
    page.execute_script("arguments[0].scrollIntoView({block: 'center'});", row)
    ActionChains(page).move_to_element(row).perform()
    wait_for(lambda: js(page, "window.covpathState.highlight") == "agl22", 5, "agl22 picked out")
    assert js(page, f"{lines}.agl22.line.options.opacity") == 1
    assert js(page, f"{lines}.straight.line.options.opacity") < 0.5
    assert "hl" in row.get_attribute("class")
    assert page.find_element(By.CSS_SELECTOR, "#profile-legend .item.hl").text == "agl22"
    ActionChains(page).move_to_element(page.find_element(By.TAG_NAME, "h1")).perform()
    wait_for(lambda: js(page, "window.covpathState.highlight") is None, 5, "no path picked out")

    # the serving layer's legend: each cell in its colour
    page.execute_script("document.getElementById('map').scrollIntoView({block: 'start'});")
    set_layer(page, "serving", 40)
    legend = page.find_element(By.ID, "legend")
    cells = ui_map["cells"]
    assert all(c in legend.text for c in cells), legend.text
    assert len(legend.find_elements(By.CSS_SELECTOR, ".cell .swatch")) == len(cells)
    set_layer(page, "sinr", 40)

    # a click outside the map's area: refused on the spot, the start and goal unchanged
    ends = "[window.covpathState.start, window.covpathState.goal, window.covpathState.clickNext]"
    before = js(page, ends)
    w, s, e, n = ui_map["bounds"]["bbox_lonlat"]
    click_map(page, w - (e - w) * 0.1, (s + n) / 2)
    refused = wait_for(lambda: js(page, "window.covpathState.refused"), 5, "the refusal")
    assert "Outside the map's area" in refused["message"]
    popup = page.find_element(By.CSS_SELECTOR, ".leaflet-popup.refused")
    wait_for(popup.is_displayed, 5, "the popup")  # it fades in
    assert "dashed outline" in popup.text
    assert js(page, ends) == before
    page.execute_script("window.covpathLeaflet.map.closePopup();")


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
    assert "Position outside the map" in text and "Start (lon 3.7" in text, text
    assert "is outside the map's area" in text and "{" not in text, text
    for server_word in ("field:", "(x, y)", "start.", "start:"):  # the server's names, not the page's
        assert server_word not in text, text
    assert js(page, "window.covpathState.lastError.status") == 422
    assert "invalid" in box.get_attribute("class")  # the box named is marked
    assert in_viewport(page, rect(page, "#error")), rect(page, "#error")


def test_coordinates_are_read_as_people_type_them(page: Any, ui_map: dict[str, Any]) -> None:
    """A decimal comma, degrees-minutes-seconds with hemisphere letters; what the page cannot read is
    named next to its box in the page's words, and nothing is sent."""
    from selenium.webdriver.common.by import By

    cases = {"3,72": 3.72, "-3,5": -3.5, "3° 43' 12\" E": 3.72, "3°43′12″E": 3.72, "3 43 12 E": 3.72,
             "W 3": -3.0, " 3.72 ": 3.72}
    for text, want in cases.items():
        assert js(page, f"parseAngle({json.dumps(text)}, 'lon')") == {"value": want}, text
    for text, want in {"51°04'N": 51 + 4 / 60, "N 51 4 30": 51.075, "51,0752": 51.0752}.items():
        assert abs(js(page, f"parseAngle({json.dumps(text)}, 'lat').value") - want) < 1e-6, text
    bad = {"51°04'N": "not N", "abc": "not a number", "3°61'": "minutes", "181": "between"}
    for text, why in bad.items():
        got = js(page, f"parseAngle({json.dumps(text)}, 'lon')")
        assert "error" in got and why in got["error"] and "longitude" in got["error"], (text, got)

    s, _g = pair(ui_map, 0.15)
    p = lonlat(s)
    deg = int(p["lat"])
    minutes = (p["lat"] - deg) * 60
    dms = f"{deg}°{int(minutes):02d}'{(minutes - int(minutes)) * 60:.3f}\"N"
    for box_id, text in (("start-lon", f"{p['lon']:.6f}".replace(".", ",")), ("start-lat", dms)):
        box = page.find_element(By.ID, box_id)
        box.clear()
        box.send_keys(text)
    page.find_element(By.ID, "start-agl").click()  # leaving the box reads it
    got = wait_for(lambda: js(page, "window.covpathState.start"), 5, "the typed start")
    assert abs(got["lon"] - p["lon"]) < 1e-6 and abs(got["lat"] - p["lat"]) < 1e-6, (got, p)
    assert page.find_element(By.ID, "start-lon").get_attribute("value") == str(got["lon"])

    box = page.find_element(By.ID, "start-lat")
    box.clear()
    box.send_keys("51°04'Q")
    page.find_element(By.ID, "plan").click()
    err = page.find_element(By.ID, "error")
    wait_for(err.is_displayed, 10, "the message")
    assert 'Start lat: "51°04\'Q" is not a latitude' in err.text and "N or S" in err.text, err.text
    assert "invalid" in box.get_attribute("class")
    assert js(page, "window.covpathState.lastError.status") is None  # the page said so; nothing was sent
    assert js(page, "document.getElementById('error').previousElementSibling.id") == "plan-actions"
    page.execute_script(f"setPosition('start', {p['lat']}, {p['lon']}); clearError();")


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
    """On a phone-sized window nothing overflows sideways (the profile scrolls inside its box), the map
    loads its tiles and the planning panel is whole on screen."""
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
        for el in ("map", "plan-panel", "plan", "start-lon", "goal-agl", "metrics-wrap", "profile-wrap"):
            r = js(page, f"document.getElementById('{el}').getBoundingClientRect().toJSON()")
            assert r["left"] >= 0 and r["right"] <= js(page, "window.innerWidth") + 0.5, (el, r)
        assert js(page, "document.getElementById('map').getBoundingClientRect().width") > 300
        page.find_element(By.ID, "plan").click()  # clickable: nothing covers it
    finally:
        page.set_window_size(size["width"], size["height"])


@pytest.mark.parametrize("size", [(360, 800), (1400, 1000)], ids=["360x800", "1400x1000"])
def test_the_page_fits_and_errors_show_where_they_happen(page: Any, ui_map: dict[str, Any],
                                                          size: tuple[int, int]) -> None:
    """After Plan at a phone's and a desktop's width: no sideways scroll, the table is not clipped and has
    one download menu per row that opens on screen, the profile keeps its size and 12 px type (scrolling in
    its own box); after a failing Plan the message is on screen, next to the button."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    old = page.get_window_size()
    try:
        page.set_window_size(*size)
        page.refresh()
        wait_for(lambda: js(page, "window.covpathState.ready && window.covpathState.tilesLoaded > 0")
                 and tiles_idle(page), 60, f"the page at {size}")
        Select(page.find_element(By.ID, "map-select")).select_by_value(ui_map["map_id"])  # not a later build
        shown = f"window.covpathState.map.map_id === '{ui_map['map_id']}'"
        wait_for(lambda: js(page, shown) and tiles_idle(page), 30, "the map")
        assert no_sideways_scroll(page), js(page, "[document.scrollingElement.scrollWidth, innerWidth]")
        for which, p in zip(("start", "goal"), (lonlat(q) for q in pair(ui_map, 0.15)), strict=True):
            page.execute_script(f"setPosition('{which}', {p['lat']}, {p['lon']});")
        page.find_element(By.ID, "plan").click()
        planned = ("!window.covpathState.planning && window.covpathState.profile.samples > 0"
                   f" && window.covpathState.paths.length === {len(PLANNERS)}")
        wait_for(lambda: js(page, planned), 90, "the paths")
        assert not page.find_element(By.ID, "error").is_displayed(), page.find_element(By.ID, "error").text
        assert no_sideways_scroll(page), js(page, "[document.scrollingElement.scrollWidth, innerWidth]")

        # the table: not clipped, one row per path of at most ~3 lines, each with one download menu
        fit = js(page, """(() => { const w = document.getElementById('metrics-wrap'),
            t = document.getElementById('metrics'); return [t.scrollWidth, w.clientWidth]; })()""")
        assert fit[0] <= fit[1] + 0.5, fit
        wrap, table = rect(page, "#metrics-wrap"), rect(page, "#metrics")
        assert wrap["left"] - 0.5 <= table["left"] and table["right"] <= wrap["right"] + 0.5, (wrap, table)
        assert table["right"] <= js(page, "window.innerWidth"), table
        rows = page.find_elements(By.CSS_SELECTOR, "#metrics tbody tr")
        assert len(rows) == len(PLANNERS)
        for r in rows:
            assert r.rect["height"] < 140, (r.get_attribute("data-planner"), r.rect)
            assert len(r.find_elements(By.CSS_SELECTOR, "details.dl-menu")) == 1
        open_menu(page, rows[-1])
        box = rect(page, "#metrics tbody tr:last-child .dl-list")
        assert in_viewport(page, box), box
        assert no_sideways_scroll(page)
        page.find_element(By.TAG_NAME, "body").send_keys("\ue00c")  # Escape closes it
        wait_for(lambda: not js(page, "document.querySelector('details.dl-menu[open]')"), 5, "menu closed")

        # the profile: drawn at its own size in CSS px (never squeezed), its box on screen
        prof = js(page, """(() => { const c = document.getElementById('profile-canvas'),
            w = document.getElementById('profile-wrap'), p = window.covpathState.profile;
            return {css: c.getBoundingClientRect().width, px: c.width, dpr: devicePixelRatio,
                    wrap: w.clientWidth, scroll: w.scrollWidth, font: p.fontPx}; })()""")
        assert prof["css"] >= 560 and abs(prof["px"] - prof["css"] * prof["dpr"]) <= 1, prof
        assert prof["font"] >= 12 and prof["scroll"] >= min(prof["css"], prof["wrap"]), prof
        assert rect(page, "#profile-wrap")["right"] <= js(page, "window.innerWidth") + 0.5

        # a failing Plan: the message is next to the button, on screen
        page.execute_script("window.scrollTo(0, 0);")
        w = ui_map["bounds"]["bbox_lonlat"][0]
        page.execute_script(f"const b = document.getElementById('start-lon'); b.value = '{w - 0.005:.6f}';"
                            " b.dispatchEvent(new Event('change'));")
        page.find_element(By.ID, "plan").click()
        err = page.find_element(By.ID, "error")
        wait_for(lambda: err.is_displayed() and js(page, "!window.covpathState.planning"), 60, "the message")
        assert "is outside the map's area" in err.text, err.text
        assert js(page, "document.getElementById('error').previousElementSibling.id") == "plan-actions"
        assert in_viewport(page, rect(page, "#error")), (rect(page, "#error"), size)
        assert no_sideways_scroll(page)
    finally:
        page.set_window_size(old["width"], old["height"])


def test_no_request_leaves_the_server(page: Any, ui_stack: Stack) -> None:
    """The page, /docs and /redoc load everything from this server: no resource the browser fetched (its
    performance entries) is on another host, ReDoc's sidebar logo included."""
    here = urlsplit(ui_stack.base_url).netloc
    ready = {"/": "window.covpathState && window.covpathState.ready && window.covpathState.tilesLoaded > 0",
             "/docs": "document.querySelectorAll('.opblock').length > 0",
             "/redoc": "document.body.innerText.includes('API docs by Redocly')"}
    try:
        for path, cond in ready.items():
            page.get(ui_stack.base_url + path)
            wait_for(lambda cond=cond: js(page, cond), 60, f"{path} drawn")
            time.sleep(1.0)  # what it fetches once drawn (images, fonts)
            names = js(page, "performance.getEntriesByType('navigation').concat("
                             "performance.getEntriesByType('resource')).map(e => e.name)")
            elsewhere = [n for n in names
                         if urlsplit(n).scheme in ("http", "https") and urlsplit(n).netloc != here]
            assert len(names) > 1 and not elsewhere, (path, elsewhere)
            foreign = js(page, "[...document.querySelectorAll('img, link, script')]"
                               ".map(e => e.src || e.href || '')"
                               ".filter(u => /^https?:/.test(u) && new URL(u).host !== location.host)")
            assert not foreign, (path, foreign)
    finally:
        page.get(ui_stack.base_url + "/")
