"""covpath.specs: the one place where the command line and the API turn build options into a map; the two
front ends give the same map for the same options (the CLI's parser against the API over HTTP, on a real
Redis)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from covpath import bands, specs
from covpath.demo import demo_city
from covpath.errors import InvalidInput
from covpath.store import Store
from services import procs
from services.settings import Settings, get_settings


def test_defaults_and_areas() -> None:
    assert tuple(bands.DEFAULT_BANDS) == specs.DEFAULT_BANDS
    city = demo_city(300, 3)
    meta = city.meta
    assert specs.map_area(meta) == meta.area
    x0, y0 = meta.transform[2] + 60, meta.transform[5] - 240
    a = specs.map_area(meta, (x0, y0, x0 + 100, y0 + 120))
    assert a.shape == (120, 100)
    with pytest.raises(InvalidInput) as e:
        specs.map_area(meta, (x0, y0, x0 + 100, y0 + 120), (3.7, 51.0, 3.71, 51.01))
    assert e.value.field == "area"
    spec = specs.map_spec(city.city_id, meta, "nr3500, mmw28", resolution=2)
    assert [b.id for b in spec.bands] == ["nr3500", "mmw28"] and spec.area.shape[0] % 2 == 0
    assert specs.map_spec(city.city_id, meta, exact=True).far_field is None
    assert specs.demo_map_spec(300, 3).map_id == specs.map_spec(city.city_id, meta).map_id


def test_the_cli_and_the_api_make_the_same_map(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from covpath.cli import build_parser
    from covpath.cli.maps import map_spec_of
    from covpath.crs import to_lonlat
    from services.api.main import create_app

    store = Store(str(tmp_path / "store"))
    city = demo_city(300, 3)
    cid = store.put_city(city)
    x0, y0 = city.meta.transform[2] + 50, city.meta.transform[5] - 250
    lon0, lat0 = (float(v[0]) for v in to_lonlat(city.meta.crs_epsg, [x0], [y0]))
    lon1, lat1 = (float(v[0]) for v in to_lonlat(city.meta.crs_epsg, [x0 + 150], [y0 + 180]))
    port = procs.free_port()
    srv = procs.start_redis(port, tmp_path / "redis")
    monkeypatch.setenv("COVPATH_REDIS_URL", f"redis://127.0.0.1:{port}/0")  # the Celery producer's too
    get_settings.cache_clear()
    try:
        settings = Settings(redis_url=f"redis://127.0.0.1:{port}/0", store=str(tmp_path / "store"))
        cases = [
            ([], {}),
            (["--bands", "nr3500", "--antenna", "sector3"], {"bands": ["nr3500"], "antenna": "sector3"}),
            (["--bands", "lte1800,mmw28", "--resolution", "2", "--top-agl", "80", "--exact"],
             {"bands": ["lte1800", "mmw28"], "resolution_m": 2, "top_agl": 80, "exact": True}),
            (["--area", f"{x0},{y0},{x0 + 150},{y0 + 180}"], {"area": [x0, y0, x0 + 150, y0 + 180]}),
            (["--area-lonlat", f"{lon0},{lat0},{lon1},{lat1}"], {"area_lonlat": [lon0, lat0, lon1, lat1]}),
        ]
        with TestClient(create_app(settings)) as c:
            for argv, body in cases:
                args = build_parser().parse_args(["build-map", "--city", cid, *argv])
                cli = map_spec_of(city, args)
                r = c.post("/v1/maps", json={"city": cid, **body})
                assert r.status_code == 201, r.text
                assert r.json()["mapID"] == cli.map_id, (argv, body)
    finally:
        get_settings.cache_clear()
        srv.stop()
