# covpath service image: the API and the workers run from the same image (docker-compose picks the command).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib

# proj-data: the EGM96 geoid grid (heights above the WGS 84 ellipsoid in GeoJSON and ASTM F3548 intents)
RUN apt-get update && apt-get install -y --no-install-recommends proj-data && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml ./
COPY shared ./shared
COPY services ./services
RUN pip install --upgrade pip && pip install '.[service]' \
    && useradd --uid 10001 --create-home covpath \
    && mkdir -p /data && chown covpath /data

USER covpath
# numba's cache of the kernels (NUMBA_CACHE_DIR), so that the first build or plan of a container loads them
# rather than compiling them (~70 s on 2 cores); a host with another CPU compiles them again
RUN covpath warm-up
ENV COVPATH_STORE=/data/store \
    COVPATH_HOST=0.0.0.0 \
    COVPATH_PORT=8000
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=5s --retries=6 CMD ["python", "-m", "services.healthcheck", "api"]
CMD ["python", "-m", "services.api"]
