# fpmflow job service: FastAPI + uvicorn web process, solver worker processes, SQLite job store.
#
#   docker build -t fpmflow .
#   docker run --init -p 8000:8000 -v fpmflow-data:/data -v $PWD/tokens:/run/secrets/fpmflow-tokens:ro fpmflow
#   curl -H "Authorization: Bearer $TOKEN" http://127.0.0.1:8000/v1/jobs
#
# The container listens on 0.0.0.0, so it needs a tokens file ('<owner> <token> [admin]' a line;
# docs/service.md); without one it refuses to start (FPMFLOW_INSECURE_NO_AUTH=1 overrides).
#
# Settings come from FPMFLOW_* environment variables (docs/service.md), e.g.
#   docker run -e FPMFLOW_WORKERS=4 -e FPMFLOW_MAX_PARTICLES=500000 ...

FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/fpmflow/numba-cache

RUN groupadd --system --gid 10001 fpmflow \
 && useradd --system --uid 10001 --gid fpmflow --home-dir /opt/fpmflow --create-home --shell /usr/sbin/nologin fpmflow \
 && mkdir -p /data "$NUMBA_CACHE_DIR" \
 && chown fpmflow:fpmflow /data "$NUMBA_CACHE_DIR"

WORKDIR /opt/fpmflow/src

# Dependencies and the package itself (fpm_core + service, with the "service" extra).
COPY pyproject.toml README.md ./
COPY fpm_core ./fpm_core
COPY service ./service
# The versions are the ranges in pyproject.toml (pass a constraints file to pin them exactly).
# hadolint ignore=DL3013
RUN pip install --no-cache-dir ".[service]"

# Warm Numba's on-disk cache at build time, as the user that runs the service, so workers
# load compiled kernels instead of compiling them (Numba's cache is keyed to the CPU: on another
# one the workers compile at start, /healthz saying "phase": "compiling", into the same writable
# cache directory).
USER 10001:10001
RUN NUMBA_NUM_THREADS=1 python -m service.warmup

ENV FPMFLOW_HOST=0.0.0.0 \
    FPMFLOW_PORT=8000 \
    FPMFLOW_DATA_DIR=/data \
    FPMFLOW_TOKENS_FILE=/run/secrets/fpmflow-tokens \
    FPMFLOW_ALLOWED_HOSTS=*
VOLUME ["/data"]
EXPOSE 8000
WORKDIR /data

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]

# python -m service reads FPMFLOW_*; SIGTERM (docker stop) interrupts running jobs at their next
# step batch (they end "failed: interrupted by service shutdown", frames kept) and exits.
STOPSIGNAL SIGTERM
CMD ["python", "-m", "service"]
