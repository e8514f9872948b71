"""Probe: bad and costly requests against a real service, by category; every answer must be a 4xx
problem+json naming a field (or a 503 with Retry-After), never a 5xx otherwise.

Starts a stack (Redis, one worker, the API with an API key) on a small demo city, builds a map, then
sends each category's requests with ``httpx`` and counts the answers by status. ``--write`` replaces the
``## Bad input`` section of bench/RESULTS.md.

    python bench/probe_errors.py [--write]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from _results import machine, publish  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.procs import Stack  # noqa: E402

SECTION = "## Bad input (bench/probe_errors.py)"
KEY = "probe-key-0123456789abcdef"
J = {"Content-Type": "application/json"}


def tif(n: int, crs: str = "EPSG:31370") -> bytes:
    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin

    with MemoryFile() as mem:
        with mem.open(driver="GTiff", height=n, width=n, count=1, dtype="float32", crs=crs,
                      transform=from_origin(100000.0, 200000.0 + n, 1.0, 1.0)) as dst:
            dst.write(np.full((1, n, n), 10.0, np.float32))
        return mem.read()


def _fc(props: dict[str, Any] | None = None, geom: Any = None) -> bytes:
    import json

    ring = [[3.72, 51.05], [3.721, 51.05], [3.721, 51.051], [3.72, 51.05]]
    g = {"type": "Polygon", "coordinates": [ring]} if geom is None else geom
    return json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props or {}, "geometry": g}]}).encode()


def bad_zone_files() -> list[bytes]:
    """22 kinds of bad geozone files (GeoJSON, ED-269, F3548)."""
    import json

    corners = [{"lng": 3.72, "lat": 51.05}, {"lng": 3.73, "lat": 51.05}, {"lng": 3.73, "lat": 51.06}]
    vol = {"volume": {"outline_polygon": {"vertices": corners},
                      "altitude_lower": {"value": 0, "reference": "W84", "units": "M"},
                      "altitude_upper": {"value": 120, "reference": "W84", "units": "M"}},
           "time_start": {"value": "2026-06-01T10:00:00Z", "format": "RFC3339"},
           "time_end": {"value": "2026-06-01T11:00:00Z", "format": "RFC3339"}}

    def f3548(**change: Any) -> bytes:
        v = json.loads(json.dumps(vol))
        for k, val in change.items():
            v["volume"][k] = val
        return json.dumps({"volumes": [v], "off_nominal_volumes": [], "priority": 0}).encode()

    ed = {"title": "t", "features": [{"identifier": "Z1", "country": "BEL", "name": "z", "type": "COMMON",
                                      "restriction": "PROHIBITED", "zoneAuthority": [{}],
                                      "geometry": [{"uomDimensions": "M", "lowerLimit": 0,
                                                    "lowerVerticalReference": "AGL", "upperLimit": 120,
                                                    "upperVerticalReference": "AGL",
                                                    "horizontalProjection": {"type": "Circle",
                                                                             "center": [3.72, 51.05],
                                                                             "radius": -5}}]}]}
    return [
        b"", b"not json", b"[1, 2]", b'{"type": "FeatureCollection", "features": []}',
        _fc({"upper_m": "high"}), _fc({"lower_m": 100, "upper_m": 50}), _fc({"restriction": "MAYBE"}),
        _fc({"reference": "FL"}), _fc({"start": "yesterday"}),
        _fc({"start": "2026-06-02T00:00:00Z", "end": "2026-06-01T00:00:00Z"}),
        _fc(geom={"type": "Polygon", "coordinates": [[[3.72, 51.05], [3.73, 51.05], [3.72, 51.06]]]}),
        _fc(geom={"type": "Polygon", "coordinates": [[[200, 51], [201, 51], [201, 52], [200, 51]]]}),
        _fc(geom={"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}),
        _fc(geom={"type": "LineString", "coordinates": [[3.72, 51.05], [3.73, 51.05]]}),
        _fc(geom={"type": "Point", "coordinates": [3.72, 51.05]}),
        b'{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": '
        b'{"type": "Polygon", "coordinates": [[[3.72, NaN], [3.73, 51.0], [3.72, 51.1], [3.72, NaN]]]}}]}',
        json.dumps(ed).encode(), f3548(altitude_lower={"value": 0, "reference": "FL", "units": "M"}),
        f3548(outline_polygon={"vertices": [{"lng": 3.72, "lat": 51.05}]}),
        json.dumps([{**vol, "time_end": {"value": "2026-06-01T09:00:00Z", "format": "RFC3339"}}]).encode(),
        b"[" * 5000 + b"]" * 5000, "\u00e9\ud800".encode("utf-8", "surrogatepass"),
    ]


def bad_mission_files() -> list[tuple[str, bytes]]:
    """22 kinds of bad mission files (QGC, ArduPilot, WPML, KML, GPX, GeoJSON)."""
    import io
    import zipfile

    bomb = io.BytesIO()
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("wpmz/waylines.wpml", b"<kml>" + b" " * 20_000_000 + b"</kml>")
    empty_zip = io.BytesIO()
    with zipfile.ZipFile(empty_zip, "w") as z:
        z.writestr("readme.txt", b"hi")
    item = '{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, %s, %s, %s]}'
    plan = '{"fileType": "Plan", "mission": {"items": [%s, %s]}}'
    return [
        ("m.plan", b"{not json"), ("m.plan", b'{"fileType": "Nope"}'),
        ("m.plan", (plan % (item % (95, 3.7, 30), item % (51, 3.7, 30))).encode()),
        ("m.plan", (plan % (item % (51, 3.7, "null"), item % ('"x"', 3.7, 30))).encode()),
        ("m.plan", b'{"fileType": "Plan", "mission": {"items": "many"}}'),
        ("m.waypoints", b"QGC WPL 110\n0\t1"), ("m.waypoints", b"QGC WPL 999\n"),
        ("m.waypoints", b"QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tlat\tlon\t10\t1\n"),
        ("m.kmz", b"PK\x03\x04garbage"), ("m.kmz", bomb.getvalue()), ("m.kmz", empty_zip.getvalue()),
        ("m.kml", b'<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY a "aaaa">]><kml>&a;</kml>'),
        ("m.kml", b"<kml><Placemark><LineString><coordinates></coordinates></LineString></Placemark></kml>"),
        ("m.kml", b"<kml><Placemark><LineString><coordinates>3.7,51.0,10"),
        ("m.gpx", b"<gpx><trk></trk></gpx>"),
        ("m.gpx", b'<gpx><trk><trkseg><trkpt lat="99" lon="3.7"/></trkseg></trk></gpx>'),
        ("m.geojson", b'{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": []}}'),
        ("m.geojson", b'{"type": "LineString", "coordinates": [[3.7, 51.0, 10]]}'),
        ("m.geojson", b'{"type": "LineString", "coordinates": [[3.7, 51.0], [3.7]]}'),
        ("m.bin", bytes(range(256)) * 4), ("m.txt", b""), ("m.svg", b"<svg></svg>"),
    ]


def categories(info: dict[str, Any]) -> dict[str, list[tuple[str, str, dict[str, Any]]]]:
    """``{category: [(method, url, httpx kwargs), ...]}``."""
    mid = info["map_id"]
    x0, y0, x1, y1 = info["bounds"]["bbox"]
    s, g = {"x": x0 + 20, "y": y0 + 20}, {"x": x1 - 20, "y": y1 - 20}
    path = {"map": mid, "band": "lte1800", "planner": "caastar", "start": s, "goal": g}
    bad_ids = ["..", "%2e%2e", "%00", "a" * 300, "ABCDEF0123456789", "0123456789abcde", "demo2", "x y",
               "%ff", "0123456789abcdefg"]
    out: dict[str, list[tuple[str, str, dict[str, Any]]]] = {
        "ids (cities, maps, jobs)": [
            *(("GET", f"/v1/cities/{i}", {}) for i in bad_ids),
            *(("GET", f"/v1/maps/{i}", {}) for i in bad_ids),
            *(("GET", f"/v1/jobs/{i}", {}) for i in bad_ids),
            *(("POST", "/v1/maps", {"json": {"city": i}}) for i in bad_ids),
            *(("POST", "/v1/paths", {"json": {**path, "map": i}}) for i in bad_ids),
        ],
        "non-finite and out-of-range numbers": [
            *(("POST", "/v1/maps", {"content": f'{{"area": [{v}, 0, 10, 10]}}', "headers": J})
              for v in ("Infinity", "-Infinity", "NaN", "1e400")),
            *(("POST", "/v1/maps", {"content": f'{{"top_agl": {v}}}', "headers": J})
              for v in ("Infinity", "NaN", "-5", "1e9")),
            *(("POST", "/v1/paths", {"content": f'{{"map": "{mid}", "band": "lte1800", "start": '
                                                f'{{"x": {v}, "y": 1}}, "goal": {{"x": 1, "y": 2}}}}',
                                     "headers": J}) for v in ("Infinity", "NaN", "1e400")),
            *(("GET", f"/v1/maps/{mid}/point?band=lte1800&x={s['x']}&y={s['y']}&agl={v}", {})
              for v in ("nan", "inf", "-1", "1e6")),
            *(("POST", "/v1/paths", {"json": {**path, "start": {"lon": v, "lat": 51}}}) for v in (200, -181)),
        ],
        "malformed bodies": [
            ("POST", "/v1/paths", {"content": b"{not json", "headers": J}),
            ("POST", "/v1/paths", {"content": b'{"map": "\xff\xfe"}', "headers": J}),
            ("POST", "/v1/paths", {"content": b"[" * 3000 + b"]" * 3000, "headers": J}),
            ("POST", "/v1/maps", {"content": b'{"top_agl": 1' + b"0" * 5000 + b"}", "headers": J}),
            ("POST", "/v1/paths", {"content": b"", "headers": J}),
            ("POST", "/v1/paths", {"content": b"[]", "headers": J}),
            ("POST", "/v1/paths", {"json": {**path, "extra": 1, "params": {"bogus": 1}}}),
            ("POST", "/v1/cities", {"files": {"sites": ("s.csv", b"id,x\n1,2\n")}}),
            ("POST", "/v1/cities", {"files": {"dsm": ("d.tif", b"not a tiff"), "sites": ("s.csv", b"x")}}),
        ],
        "unknown names": [
            ("POST", "/v1/paths", {"json": {**path, "planner": "dijkstra"}}),
            ("POST", "/v1/paths?format=dxf", {"json": path}),
            ("POST", "/v1/paths", {"json": {**path, "band": "lte900"}}),
            ("POST", "/v1/maps", {"json": {"bands": ["lte900"]}}),
            ("POST", "/v1/maps", {"json": {"antenna": "yagi"}}),
            ("GET", "/v1/no-such-route", {}),
            ("DELETE", "/v1/maps", {}),
        ],
        "positions": [
            ("POST", "/v1/paths", {"json": {**path, "start": {"x": 0, "y": 0}}}),
            ("POST", "/v1/paths", {"json": {**path, "start": {"x": s["x"]}}}),
            ("POST", "/v1/paths", {"json": {**path, "start": {**s, "agl": 600}}}),
            ("POST", "/v1/paths", {"json": {**path, "start": {**s, "agl": 1, "z": 3}}}),
            ("POST", "/v1/paths", {"json": {**path, "start": {**s, "lon": 3.7, "lat": 51}}}),
        ],
        "cost limits": [
            ("POST", "/v1/paths", {"content": b" " * 2_000_000, "headers": J}),
            ("POST", "/v1/paths", {"content": (b" " * 1000 for _ in range(2000)), "headers": J}),
            ("POST", "/v1/paths/batch", {"json": {"requests": [path] * 1001}}),
            ("POST", "/v1/maps", {"json": {"antenna": "sector3", "area": None, "top_agl": 500,
                                           "bands": ["lte1800", "nr3500", "mmw28"]}}),
            ("POST", "/v1/paths", {"json": {**path, "planner": "caa3d",
                                            "params": {"lattice_m": 1, "corridor_width_m": 2000}}}),
            ("POST", "/v1/cities", {"files": {"dsm": ("d.tif", tif(200)), "sites": (
                "s.csv", "id,x,y,height\n" + "".join(f"s{k},{100050 + k % 90},200050,20\n"
                                                     for k in range(2500)))}}),
        ],
        "city uploads": [
            *(("POST", "/v1/cities", {"files": {"dsm": ("d.tif", tif(60)), "sites": ("s.csv", body)},
                                      "data": data}) for body, data in (
                (b"id,x,y,height\na,1,zz,20\nb,2,3,-5\na,4,5,20\n", {}),  # every problem listed
                (b"tower,east,ant_h\nT,100010,20\n", {}),  # no y
                (b"id,x,y,height\na,100010,200010,20\n", {"sites_columns": "heigth=h"}),
                (b"id,x,y,height\na,100010,200010,20\n", {"sites_operator": "two-ninety"}),
                (b"id,x,y,height\na,100010,200010,20\n", {"sites_merge_m": "-5"}),
                (b"id,x,y,height\na,100010,200010,20\n", {"sites_format": "xml"}),
                (b"LTE,206,1,1,11,0,4.0,50.0,100,5,1,0,0,0\nLTE,206,10,1,12,0,4.0,50.0,100,5,1,0,0,0\n", {}),
            )),
            ("POST", "/v1/cities", {"files": {"dsm": ("d.tif", tif(60, "EPSG:2263")),
                                              "sites": ("s.csv", b"id,x,y,height\na,1,2,20\n")}}),
            ("POST", "/v1/cities", {"files": {"osm": ("c.osm.pbf", b"not osm"),
                                              "sites": ("s.csv", b"id,x,y,height\na,1,2,20\n")}}),
            ("POST", "/v1/cities", {"files": {"osm": ("c.osm", b'<osm version="0.6"></osm>'),
                                              "sites": ("s.csv", b"id,x,y,height\na,1,2,20\n")}}),
            ("POST", "/v1/cities", {"files": {"osm": ("c.osm", b'<osm version="0.6"></osm>'),
                                              "sites": ("s.csv", b"id,x,y,height\na,1,2,20\n")},
                                    "data": {"bbox": "25,61,24,60"}}),
            ("POST", "/v1/cities", {"files": {"dsm": ("d.tif", tif(60)), "osm": ("c.osm", b"<osm/>"),
                                              "sites": ("s.csv", b"id,x,y,height\na,1,2,20\n")}}),
            ("POST", "/v1/maps", {"json": {"area_lonlat": [200, 0, 201, 1]}}),
        ],
        "queries (profile, slice, tiles)": [
            *(("GET", f"/v1/maps/{mid}/tiles/{t}.png{q}", {}) for t, q in (
                ("sinr/99/0/0", "?band=lte1800"), ("sinr/3/8/0", "?band=lte1800"),
                ("sinr/3/0/-1", "?band=lte1800"),
                ("sinr/3/0/0", ""), ("sinr/3/0/0", "?band=lte900"), ("terrain/3/0/0", ""),
                ("sinr/a/0/0", "?band=lte1800"), ("sinr/3/0/0", "?band=lte1800&agl=nan"),
                ("sinr/3/0/0", "?band=lte1800&agl=900"), ("hillshade/3/0/99999999999999999999", ""))),
            *(("GET", f"/v1/maps/{mid}/profile?band=lte1800&{q}", {}) for q in (
                "from=1,2", "from=1,2&to=a,b", f"from={s['x']},{s['y']}&to=1e9,1e9",
                f"from={s['x']},{s['y']}&to=nan,1", "from=200,100&to=201,100&lonlat=true")),
            ("GET", f"/v1/maps/{mid}/slice.tif?band=lte1800&agl=30&amsl=40", {}),
            ("GET", f"/v1/maps/{mid}/slice.tif?band=lte1800&amsl=1e9", {}),
        ],
        "zone files (POST /v1/zones)": [("POST", "/v1/zones", {"content": body, "headers": J})
                                        for body in bad_zone_files()],
        "mission files (POST /v1/routes/check)": [
            ("POST", "/v1/routes/check", {"files": {"file": (name, body)},
                                          "data": {"map": mid, "band": "lte1800"}})
            for name, body in bad_mission_files()],
        "auth": [
            ("GET", "/v1/cities", {"headers": {"X-API-Key": ""}}),
            ("GET", "/v1/cities", {"headers": {"X-API-Key": "wrong-key-but-long-enough"}}),
            ("GET", "/v1/cities", {"headers": {"X-API-Key": KEY.upper()}}),
            ("POST", "/v1/paths", {"headers": {"X-API-Key": "x" * 300}, "json": path}),
        ],
    }
    return out


def bombs() -> list[tuple[str, str, dict[str, Any], str]]:
    """Compressed bombs and costly uploads: ``(name, url, request kwargs, field expected)``."""
    import bz2
    import gzip
    import io
    import zipfile

    from rasterio.io import MemoryFile
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    sites = ("s.csv", b"id,x,y,height\na,100010,200010,20\n")
    spaces = bz2.compress(b" " * (64 << 20), 9)  # 64 MiB of spaces; 64 streams: 4 GiB
    zeros = gzip.compress(b"\0" * (64 << 20), 9)
    with MemoryFile() as mem:  # 10^8 pixels, deflate, one tile written (a sparse GeoTIFF)
        with mem.open(driver="GTiff", height=10_000, width=10_000, count=1, dtype="float32", crs="EPSG:31370",
                      transform=from_origin(100000.0, 210000.0, 1.0, 1.0), tiled=True, blockxsize=512,
                      blockysize=512, compress="deflate", sparse_ok=True) as dst:
            dst.write(np.full((1, 512, 512), 10.0, np.float32), window=Window(0, 0, 512, 512))
        sparse = mem.read()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("wpmz/template.kml", b" " * (1 << 30))  # 1 GiB member
    kmz = buf.getvalue()
    rows = b"id,x,y,height\n" + b"".join(b"s%d,%d,200010,20\n" % (k, 100000 + k % 1000) for k in range(10**6))
    return [
        (f"OSM .osm.bz2, {len(spaces) * 64 // 1024} KB -> 4 GiB", "/v1/cities",
         {"files": {"osm": ("c.osm.bz2", spaces * 64), "sites": sites}}, "osm"),
        (f"OSM .osm.gz, {len(zeros) * 16 // 1024} KB -> 1 GiB", "/v1/cities",
         {"files": {"osm": ("c.osm.gz", zeros * 16), "sites": sites}}, "osm"),
        (f"DSM GeoTIFF, deflate, 10^8 px, {len(sparse) // 1024} KB", "/v1/cities",
         {"files": {"dsm": ("d.tif", sparse), "sites": sites}}, "dsm"),
        (f"DJI KMZ mission, {len(kmz) // 1024} KB -> 1 GiB", "/v1/routes/check",
         {"files": {"file": ("m.kmz", kmz)}, "data": {"band": "lte1800"}}, "file"),
        (f"sites CSV, 10^6 rows, {len(rows) >> 20} MB", "/v1/cities",
         {"files": {"dsm": ("d.tif", tif(200)), "sites": ("s.csv", rows)}}, "sites"),
        ("batch of 100 000 empty requests", "/v1/paths/batch", {"json": {"requests": [{}] * 100_000}},
         "requests"),
    ]


def _rss_peak_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0


def probe_bombs(c: httpx.Client, base_url: str, api_pid: int, mid: str) -> list[dict[str, Any]]:
    """Each bomb once, with ``/healthz`` polled every 10 ms meanwhile: status, field, seconds, the API's
    peak RSS growth and the ``/healthz`` latencies."""
    import threading
    import time

    out = []
    for name, url, kw, field in bombs():
        if url == "/v1/routes/check":
            kw = {**kw, "data": {**kw["data"], "map": mid}}
        lat: list[float] = []
        done = threading.Event()

        def poll(done: threading.Event = done, lat: list[float] = lat) -> None:
            with httpx.Client(base_url=base_url, timeout=60) as h:
                while not done.is_set():
                    t0 = time.perf_counter()
                    h.get("/healthz")
                    lat.append(time.perf_counter() - t0)
                    time.sleep(0.01)

        rss0 = _rss_peak_kb(api_pid)
        t = threading.Thread(target=poll)
        t.start()
        t0 = time.perf_counter()
        resp = c.post(url, **kw)
        dt = time.perf_counter() - t0
        done.set()
        t.join()
        lat.sort()
        body = resp.json() if resp.headers.get("content-type", "").endswith("json") else {}
        out.append({"name": name, "status": resp.status_code, "field": body.get("field"), "expected": field,
                    "s": dt, "rss_mb": (_rss_peak_kb(api_pid) - rss0) / 1024,
                    "healthz_p99_ms": 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else 0.0,
                    "healthz_n": len(lat)})
        print(out[-1], flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="covpath-probe-") as tmp:
        stack = Stack(Path(tmp), workers=1, demo_size=400, demo_sites=4, api_keys=KEY, log_level="WARNING",
                      max_cells=10, max_map_voxels=10**7, max_search_nodes=10**6)
        try:
            stack.start()
            with httpx.Client(base_url=stack.base_url, timeout=60, headers={"X-API-Key": KEY}) as c:
                r = c.post("/v1/maps", json={"bands": ["lte1800"]})
                job = r.json()
                while job.get("status") not in ("successful", "failed") and "map_id" not in job:
                    job = c.get(f"/v1/jobs/{job['jobID']}").json()
                mid = job.get("mapID") or job.get("map_id")
                info = c.get(f"/v1/maps/{mid}").json()
                total_5xx = 0
                for cat, reqs in categories(info).items():
                    counts: Counter[int] = Counter()
                    unnamed = 0
                    for method, url, kw in reqs:
                        if "X-API-Key" in kw.get("headers", {}):  # the probe's own key, not the client's
                            with httpx.Client(base_url=stack.base_url, timeout=60) as bare:
                                resp = bare.request(method, url, **kw)
                        else:
                            resp = c.request(method, url, **kw)
                        counts[resp.status_code] += 1
                        if resp.status_code >= 400:
                            ok = resp.headers.get("content-type", "").startswith("application/problem+json")
                            named = ok and resp.json().get("field")
                            if not ok or (resp.status_code in (400, 413, 422) and not named):
                                unnamed += 1
                    n5 = sum(v for k, v in counts.items() if k >= 500 and k != 503)
                    total_5xx += n5
                    rows.append((cat, sum(counts.values()), dict(sorted(counts.items())), n5, unnamed))
                    print(cat, dict(sorted(counts.items())), "5xx:", n5, "no field:", unnamed, flush=True)
                booms = probe_bombs(c, stack.base_url, stack.api.pid, mid)
        finally:
            stack.stop()
    md = "\n".join([
        f"Machine: {machine()}. A real stack (Redis, one worker, the API with an API key) on a 400 m demo "
        "city; limits lowered where a category needs them (max_cells 10, max_map_voxels 1e7, "
        "max_search_nodes 1e6). Every 4xx is problem+json; the last column counts 400/413/422 answers "
        "without a field.", "",
        "| category | requests | answers by status | 5xx | 4xx without problem+json or field |",
        "|---|---|---|---|---|",
        *(f"| {c} | {n} | {s} | {n5} | {u} |" for c, n, s, n5, u in rows),
        "", f"Total: {sum(r[1] for r in rows)} requests, {sum(r[3] for r in rows)} 5xx.",
        "", "Bombs and costly uploads, each sent once while another client polls `/healthz` every 10 ms "
        "(targets: 413 naming the field in <= 1 s, API peak RSS +<= 100 MB, `/healthz` p99 <= 50 ms):", "",
        "| input | answer | field | seconds | API peak RSS growth (MB) | /healthz p99 (ms, n) |",
        "|---|---|---|---|---|---|",
        *(f"| {b['name']} | {b['status']} | {b['field']} | {b['s']:.2f} | {b['rss_mb']:.0f} | "
          f"{b['healthz_p99_ms']:.1f} ({b['healthz_n']}) |" for b in booms),
    ])
    return publish(SECTION, md, args.write)


if __name__ == "__main__":
    raise SystemExit(main())
