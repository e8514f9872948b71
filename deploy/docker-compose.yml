# covpath: Redis (queues and job records, noeviction), a cache Redis (allkeys-lru), the API and N workers over
# one shared store volume.
#
#   docker compose -f deploy/docker-compose.yml up -d --build --scale worker=4
#   curl localhost:8000/readyz
#
# The entry points are those of `make run`: python -m services.api, python -m services.worker, and
# python -m services.run --build-demo (a one-shot job that builds the demo map through the API).
# Settings are COVPATH_* variables (docs/service.md); put secrets such as COVPATH_API_KEYS in a .env file.
name: covpath

x-covpath-env: &covpath-env
  COVPATH_REDIS_URL: redis://redis:6379/0
  COVPATH_CACHE_REDIS_URL: redis://redis-cache:6379/0
  COVPATH_STORE: /data/store
  COVPATH_API_KEYS: ${COVPATH_API_KEYS:-}
  COVPATH_LOG_LEVEL: INFO

x-covpath-image: &covpath-image
  image: covpath:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  volumes:
    - store:/data
  depends_on:
    redis:
      condition: service_healthy
    redis-cache:
      condition: service_healthy

services:
  redis:
    image: redis:7-alpine
    # noeviction: a full Redis refuses writes instead of silently dropping queued tasks or job records
    # (every covpath cache key has a TTL); AOF so queued tasks survive a Redis restart
    command: ["redis-server", "--maxmemory", "1gb", "--maxmemory-policy", "noeviction", "--appendonly", "yes"]
    restart: unless-stopped
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis-cache:
    image: redis:7-alpine
    # the path and query caches only: allkeys-lru, so a full cache drops its least recently used entries
    # by itself, never refusing a write; no persistence (a lost cache is replanned on demand)
    command: ["redis-server", "--maxmemory", "512mb", "--maxmemory-policy", "allkeys-lru", "--save", "",
              "--appendonly", "no"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  api:
    <<: *covpath-image
    command: ["python", "-m", "services.api"]
    environment:
      <<: *covpath-env
      COVPATH_HOST: 0.0.0.0
      COVPATH_PORT: "8000"
      COVPATH_API_WORKERS: "2"
      COVPATH_PATH_WAIT_S: "2.0"
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:
      test: ["CMD", "python", "-m", "services.healthcheck", "api"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

  worker:
    # no container_name and no ports, so `--scale worker=N` works
    <<: *covpath-image
    command: ["python", "-m", "services.worker"]
    environment:
      <<: *covpath-env
      COVPATH_WORKER_CONCURRENCY: "1"
      COVPATH_WORKER_THREADS: "1"
      COVPATH_WORKER_CACHE_BYTES: "1073741824"
      COVPATH_VISIBILITY_TIMEOUT_S: "3600"
    stop_grace_period: 60s
    healthcheck:
      test: ["CMD", "python", "-m", "services.healthcheck", "worker"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 30s

  demo:
    # one shot: builds the demo map through the API (a no-op when it is built), then exits
    <<: *covpath-image
    restart: "no"
    command: ["python", "-m", "services.run", "--build-demo", "http://api:8000"]
    environment:
      <<: *covpath-env
    depends_on:
      api:
        condition: service_healthy

volumes:
  store:
  redis-data:
