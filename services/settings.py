"""Settings of the service (API, worker, launcher), from environment variables.

One :class:`Settings` (pydantic-settings) for every process, so the API and the workers can never
disagree about where Redis and the store are. Every variable is ``COVPATH_<FIELD>`` (upper case);
``REDIS_URL`` is accepted as well as ``COVPATH_REDIS_URL`` and ``COVPATH_STORE`` is the variable the
``covpath`` CLI reads too. Lists are JSON (``'["k1", "k2"]'``) or comma-separated.

The table of all settings, with defaults, is in ``docs/service.md``; :func:`env_names` lists the
variables (the deployment test checks docker-compose against it).
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import AliasChoices, Field, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MiB = 1024 * 1024


class Settings(BaseSettings):
    """Configuration of the covpath service; see ``docs/service.md`` for the table."""

    model_config = SettingsConfigDict(env_prefix="COVPATH_", extra="ignore", frozen=True)

    # -- where things are ------------------------------------------------------------------------
    redis_url: str = Field(
        default="redis://127.0.0.1:6379/0",
        validation_alias=AliasChoices("COVPATH_REDIS_URL", "REDIS_URL"),
        description="Redis: Celery broker, job states, and the caches unless COVPATH_CACHE_REDIS_URL is set",
    )
    cache_redis_url: str = Field(
        default="", description="Redis for the path and query caches only (e.g. an allkeys-lru instance "
        "beside a noeviction main one); empty: the main Redis")
    store: str = Field(default="data/store", description="store root: a local folder or an fsspec URL (s3://)")
    store_options: dict[str, Any] = Field(
        default_factory=dict, description="fsspec storage options as JSON, e.g. an S3 endpoint_url"
    )

    # -- HTTP --------------------------------------------------------------------------------------
    host: str = Field(default="127.0.0.1", description="address uvicorn binds")
    port: Annotated[int, Field(ge=1, le=65535)] = 8000
    api_workers: Annotated[int, Field(ge=1, le=64, description="uvicorn worker processes")] = 1
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="accepted X-API-Key values; empty: no key required"
    )
    admin_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="API keys that see every tenant's cities, maps and jobs (also "
        "accepted where COVPATH_API_KEYS are)")
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="origins allowed to call the API from a browser (CORS), "
        "comma-separated, or '*'; empty: none")
    rate_limit_jobs_per_min: Annotated[int, Field(ge=0, description="new jobs (builds, plans, batches) a "
                                                  "client may submit per minute; 0: no limit")] = 120
    max_queue_depth: Annotated[int, Field(ge=0, description="tasks waiting in a queue beyond which new "
                                          "jobs are refused with 503 + Retry-After; 0: no limit")] = 10_000
    idempotency_ttl_s: Annotated[int, Field(ge=60, description="how long an Idempotency-Key names its "
                                            "job")] = 24 * 3600
    max_body_bytes: Annotated[int, Field(ge=1024)] = 1 * MiB
    max_upload_bytes: Annotated[int, Field(ge=1024)] = 64 * MiB
    max_batch: Annotated[int, Field(ge=1, le=100_000, description="requests per batch")] = 1000
    max_fleet: Annotated[int, Field(ge=1, le=500, description="missions per fleet job")] = 500
    path_wait_s: Annotated[float, Field(ge=0.0, le=60.0, description="sync wait for a new path")] = 2.0
    query_wait_s: Annotated[float, Field(gt=0.0, le=300.0, description="wait for a point/slice")] = 30.0

    # -- cost limits (each refused with 413 problem+json naming the field) ---------------------------
    max_dsm_pixels: Annotated[int, Field(ge=1, description="pixels of an uploaded DSM or DTM, natively "
                                         "and at 1 m")] = 25_000_000
    max_sites: Annotated[int, Field(ge=1, le=100_000, description="sites per uploaded city")] = 2000
    max_decompressed_bytes: Annotated[int, Field(ge=1, description="bytes a compressed OSM upload (.bz2, "
                                                 ".gz, PBF blocks) may decompress to")] = 512 * MiB
    max_cells: Annotated[int, Field(ge=1, le=32_767, description="cells per map (sites x sectors)")] = 6000
    max_map_voxels: Annotated[int, Field(ge=1, description="voxels per map, all bands")] = 20_000_000_000
    max_search_nodes: Annotated[int, Field(ge=1, description="estimated search nodes of one 3D plan "
                                           "(feasible corridor voxels / lattice_m^3)")] = 40_000_000
    plan_time_limit_s: Annotated[float, Field(gt=0.0, description="soft time limit of a plan or a "
                                              "point/slice query task")] = 60.0
    batch_time_limit_s: Annotated[float, Field(gt=0.0, description="soft time limit of a batch")] = 1800.0

    # -- Redis data ----------------------------------------------------------------------------------
    cache_ttl_s: Annotated[int, Field(ge=1)] = 7 * 24 * 3600
    cache_max_paths: Annotated[int, Field(ge=1, description="cached paths kept, oldest out (~27 KB "
                                          "each)")] = 10_000
    cache_max_queries: Annotated[int, Field(ge=1, description="cached point/slice answers kept, oldest "
                                            "out (a slice PNG is ~100 KB)")] = 2_000
    cache_max_bytes: Annotated[int, Field(ge=0, description="bytes each cache (paths, queries) keeps, "
                                          "oldest out; 0: a quarter of Redis' maxmemory (256 MiB without "
                                          "one)")] = 0
    job_ttl_s: Annotated[int, Field(ge=1)] = 7 * 24 * 3600

    # -- job callbacks (services/callbacks.py) --------------------------------------------------------
    callback_secret: str = Field(default="", description="HMAC-SHA256 key of the X-Covpath-Signature "
                                 "header of job callbacks; empty: callbacks are not signed")
    callback_timeout_s: Annotated[float, Field(gt=0.0, le=60.0, description="timeout of one callback "
                                               "call")] = 5.0
    callback_retries: Annotated[int, Field(ge=0, le=20, description="retries of a failed callback "
                                           "(backoff 1, 2, 4, ... s, at most 300 s)")] = 8
    callback_allow_private: bool = Field(default=False, description="allow callbacks to loopback and "
                                         "private addresses (tests; receivers inside the deployment)")

    # -- worker --------------------------------------------------------------------------------------
    worker_concurrency: Annotated[int, Field(ge=1, le=64, description="processes per worker")] = 1
    worker_threads: Annotated[int, Field(ge=1, le=256, description="numba threads per process")] = 1
    worker_queues: str = Field(default="plans,builds", description="queues a worker consumes")
    worker_cache_bytes: Annotated[
        int, Field(ge=0, description="bytes of decoded chunks kept per process")
    ] = 1024 * MiB
    visibility_timeout_s: Annotated[int, Field(ge=5)] = 3600
    build_stall_s: Annotated[int, Field(ge=5, description="a build with no tile written for this long "
                                                           "and no tile being computed (lease lapsed) "
                                                           "gets its missing tiles enqueued again")] = 30
    task_max_retries: Annotated[int, Field(ge=0, le=100)] = 8

    # -- built-in demo city ----------------------------------------------------------------------
    demo_size: Annotated[int, Field(ge=100, le=5000)] = 1500
    demo_sites: Annotated[int, Field(ge=1, le=200)] = 19
    demo_bands: str = Field(default="lte1800,nr3500,mmw28", description="bands `make run` builds")

    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"

    @field_validator("api_keys", "admin_keys", "cors_origins", mode="before")
    @classmethod
    def _split_keys(cls, v: Any, info: ValidationInfo) -> Any:
        if isinstance(v, str):
            text = v.strip()
            if text.startswith("["):
                v = json.loads(text)
            else:
                v = [k.strip() for k in text.split(",") if k.strip()]
                if text and not v:  # ',,,' would silently turn authentication off
                    raise ValueError(f"COVPATH_{str(info.field_name).upper()} is set but names nothing; "
                                     "unset it instead")
        return v

    @model_validator(mode="after")
    def _fail_fast(self) -> Settings:
        # Unsafe configurations are refused at start-up rather than discovered in production.
        short = [k for k in (*self.api_keys, *self.admin_keys) if len(k) < 16]
        if short:
            raise ValueError("every API key must have at least 16 characters")
        if self.admin_keys and not self.api_keys:
            raise ValueError("COVPATH_ADMIN_KEYS needs COVPATH_API_KEYS: without keys there are no tenants")
        if any(k != k.strip() or any(c.isspace() for c in k) for k in (*self.api_keys, *self.admin_keys)):
            raise ValueError("an API key must not contain white space")
        if self.host not in ("127.0.0.1", "localhost", "::1") and not self.api_keys:
            import warnings

            warnings.warn(f"the API listens on {self.host} without API keys", stacklevel=2)
        return self

    @property
    def cache_url(self) -> str:
        """The Redis of the caches."""
        return self.cache_redis_url or self.redis_url

    @property
    def queues(self) -> list[str]:
        return [q.strip() for q in self.worker_queues.split(",") if q.strip()]


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process (read once)."""
    return Settings()


def env_names() -> set[str]:
    """Every environment variable :class:`Settings` reads."""
    names: set[str] = set()
    prefix = Settings.model_config.get("env_prefix", "")
    for name, f in Settings.model_fields.items():
        alias = f.validation_alias
        if isinstance(alias, AliasChoices):
            names.update(str(a) for a in alias.choices)
        else:
            names.add(f"{prefix}{name}".upper())
    return names
