"""docker-compose and the Dockerfile, without a Docker engine: every command resolves to code that exists,
every environment variable is a known setting, the topology is what docs/design.md 1 asks for."""

from __future__ import annotations

import importlib.util
import re
import shlex
import warnings
from pathlib import Path
from typing import Any

import pytest
import yaml

from services.settings import Settings, env_names

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "deploy" / "docker-compose.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
REDIS_TOOLS = {"redis-server", "redis-cli"}


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text())


def assert_runs_our_code(argv: list[str], image: str) -> None:
    """``python -m pkg`` must name a module (a package with ``__main__``) of this repository."""
    if argv and argv[0] == "CMD":
        argv = argv[1:]
    if image.startswith("redis"):
        assert argv[0] in REDIS_TOOLS, argv
        return
    assert argv[:2] == ["python", "-m"], argv
    mod = argv[2]
    spec = importlib.util.find_spec(mod)
    assert spec is not None, f"{mod} does not exist"
    if spec.submodule_search_locations:  # a package: runnable only with a __main__
        assert importlib.util.find_spec(f"{mod}.__main__") is not None, f"{mod} has no __main__"
    origin = Path(spec.origin or "")
    assert ROOT in origin.resolve().parents, f"{mod} is not this repository's code: {origin}"


def test_every_command_resolves(compose: dict[str, Any]) -> None:
    for name, svc in compose["services"].items():
        image = svc.get("image", "")
        assert_runs_our_code(list(svc["command"]), image)
        assert "healthcheck" in svc or name == "demo", f"{name} has no health check"
        if "healthcheck" in svc:
            assert_runs_our_code(list(svc["healthcheck"]["test"]), image)


def test_dockerfile_entrypoints_resolve() -> None:
    text = DOCKERFILE.read_text()
    for m in re.finditer(r'^(?:CMD|HEALTHCHECK .*CMD) (\[.*\])', text, re.M):
        assert_runs_our_code(yaml.safe_load(m.group(1)), "covpath")
    for m in re.finditer(r"^COPY (\S+) ", text, re.M):
        assert (ROOT / m.group(1)).exists(), m.group(1)
    for m in re.finditer(r"COVPATH_[A-Z_]+", text):
        assert m.group(0) in env_names(), m.group(0)


def test_every_variable_is_a_setting(compose: dict[str, Any]) -> None:
    known = env_names()
    seen = set()
    for name, svc in compose["services"].items():
        env = svc.get("environment") or {}
        if name in ("redis", "redis-cache"):
            assert not env
            continue
        for var, value in env.items():
            assert var in known, f"{name}: {var} is not a setting"
            seen.add(var)
            if isinstance(value, str) and not value.startswith("${"):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # 0.0.0.0 without keys: the .env file sets them
                    Settings.model_validate({var[len("COVPATH_"):].lower(): value})  # a valid value
    assert {"COVPATH_REDIS_URL", "COVPATH_STORE"} <= seen


def test_topology(compose: dict[str, Any]) -> None:
    s = compose["services"]
    assert {"redis", "redis-cache", "api", "worker"} <= set(s)
    redis_cmd = shlex.join(s["redis"]["command"])
    assert "--maxmemory-policy noeviction" in redis_cmd  # queues and job records are never dropped
    assert "--maxmemory-policy allkeys-lru" in shlex.join(s["redis-cache"]["command"])  # caches drop theirs
    for name in ("api", "worker"):
        assert "store:/data" in s[name]["volumes"], name  # one store shared by the API and all workers
        assert s[name]["environment"]["COVPATH_STORE"].startswith("/data")
        assert s[name]["depends_on"]["redis"]["condition"] == "service_healthy"
        assert s[name]["environment"]["COVPATH_CACHE_REDIS_URL"].startswith("redis://redis-cache")
    assert "ports" not in s["worker"] and "container_name" not in s["worker"]  # --scale worker=N
    assert s["api"]["environment"]["COVPATH_HOST"] == "0.0.0.0"
    assert (ROOT / s["api"]["build"]["context"].replace("..", ".") / s["api"]["build"]["dockerfile"]).exists()
    assert "store" in compose["volumes"]
