"""Shared fixtures: a small demo city and its built map (built once per test session)."""

from __future__ import annotations

import pytest

from covpath.bands import DEFAULT_BANDS
from covpath.city import City
from covpath.coverage import CoverageMap
from covpath.demo import demo_city
from covpath.store import Store
from covpath.volume import MapSpec


@pytest.fixture(scope="session")
def small_city() -> City:
    """A 300 m demo city with 4 sites (evaluation area: the central 200 m x 200 m)."""
    return demo_city(300, n_sites=4)


@pytest.fixture(scope="session")
def small_store(tmp_path_factory: pytest.TempPathFactory, small_city: City) -> Store:
    """A store holding ``small_city`` and its map of the three default bands."""
    store = Store(str(tmp_path_factory.mktemp("store")))
    store.put_city(small_city)
    spec = MapSpec(city_id=small_city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=small_city.meta.area)
    store.build_map(small_city, spec)
    return store


@pytest.fixture(scope="session")
def small_map(small_store: Store, small_city: City) -> CoverageMap:
    """The complete map of ``small_city`` (volumes load on first use and stay in memory)."""
    spec = MapSpec(city_id=small_city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=small_city.meta.area)
    return small_store.open_map(spec.map_id)
