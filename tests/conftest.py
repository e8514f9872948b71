"""Shared fixtures: a small demo city and its built map (built once per test session)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from debian_support import find_egm96, find_llvm19

from covpath.bands import DEFAULT_BANDS
from covpath.city import City
from covpath.coverage import CoverageMap
from covpath.demo import demo_city
from covpath.store import Store
from covpath.volume import MapSpec

JIT_CACHE_TEST = "test_bits_do_not_depend_on_whether_the_kernels_were_compiled_or_loaded"
_FRESH = pytest.StashKey[tuple[subprocess.Popen, str]]()


@pytest.hookimpl(trylast=True)  # after -k and -m have deselected what they deselect
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Start the second process of tests/core/test_volume.py's JIT-cache test as soon as that test is
    collected: it compiles the SINR kernels afresh (~45 s of one core) while the other tests run."""
    if any(item.name == JIT_CACHE_TEST for item in items):
        cache = tempfile.mkdtemp(prefix="covpath-fresh-numba-")
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        code = "from test_volume import _tile_digest; print(_tile_digest())"
        proc = subprocess.Popen([sys.executable, "-c", code], cwd=Path(__file__).parent / "core", env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        config.stash[_FRESH] = (proc, cache)


def pytest_unconfigure(config: pytest.Config) -> None:
    started = config.stash.get(_FRESH, None)
    if started is not None:
        started[0].kill()
        started[0].communicate()
        shutil.rmtree(started[1], ignore_errors=True)


@pytest.fixture
def fresh_compile(request: pytest.FixtureRequest) -> subprocess.Popen | None:
    """The process started by :func:`pytest_collection_modifyitems` that computes
    ``test_volume._tile_digest()`` with kernels compiled afresh (an empty numba cache), or None."""
    started = request.config.stash.get(_FRESH, None)
    return None if started is None else started[0]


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


@pytest.fixture(scope="session")
def egm96_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    """:func:`find_egm96`, or a skip saying why."""
    found = find_egm96(tmp_path_factory.getbasetemp() / "proj-data")
    if found is None:
        pytest.skip("no EGM96 grid: Debian's proj-data is not installed and cannot be downloaded here")
    return found


@pytest.fixture
def with_geoid(egm96_dir: str, monkeypatch: pytest.MonkeyPatch) -> str:
    """The EGM96 grid found through ``COVPATH_GEOID_DIR`` for the duration of a test."""
    monkeypatch.setenv("COVPATH_GEOID_DIR", egm96_dir)
    return egm96_dir


@pytest.fixture
def without_geoid(monkeypatch: pytest.MonkeyPatch) -> None:
    """No EGM96 grid anywhere for the duration of a test."""
    from covpath import geoid

    monkeypatch.delenv("COVPATH_GEOID_DIR", raising=False)
    monkeypatch.setattr(geoid, "_candidates", lambda: [])


@pytest.fixture(scope="session")
def llvm19(tmp_path_factory: pytest.TempPathFactory) -> str:
    """libLLVM 19 for Sionna RT's CPU backend (``DRJIT_LIBLLVM_PATH`` set for the session), or a skip
    saying why. The ``raytrace`` extra is installed by ``make test``."""
    import importlib.util
    import os

    if importlib.util.find_spec("sionna") is None or importlib.util.find_spec("mitsuba") is None:
        pytest.skip("the raytrace extra (sionna-rt) is not installed: pip install 'covpath[raytrace]'")
    found = find_llvm19(tmp_path_factory.getbasetemp() / "libllvm19")
    if found is None:
        pytest.skip("no libLLVM 19: Debian's libllvm19 is not installed and cannot be downloaded here")
    os.environ["DRJIT_LIBLLVM_PATH"] = found
    return found
