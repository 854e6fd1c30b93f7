# syntax=docker/dockerfile:1
# shadowmatch images. Build from the repository root:
#   docker build -f docker/Dockerfile --target api -t shadowmatch-api .
#   docker build -f docker/Dockerfile --target worker -t shadowmatch-worker .
# Stages: builder (wheels of shadowmatch and every dependency), worker (builds archives), api (serves them; last
# stage, so the default target). Runtime stages install from the builder's wheels only: no compilers, no index.

FROM python:3.11-slim AS builder
ENV PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY client ./client
COPY server ./server
COPY worker ./worker
RUN pip wheel --no-cache-dir --wheel-dir /wheels ".[server,worker]"

FROM python:3.11-slim AS worker
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=builder /wheels /wheels
RUN pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch[worker]==0.1.0" \
    && rm -rf /wheels
WORKDIR /data
USER 10001:10001
CMD ["shadowmatch", "build", "--synthetic", "--no-progress", "-o", "/data/city.pmtiles"]

FROM python:3.11-slim AS api
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=builder /wheels /wheels
RUN pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch[server]==0.1.0" \
    && rm -rf /wheels
# Settings (docs/api.md): archives, bind address and port; override at run time with -e.
ENV SHADOWMATCH_ARCHIVES=/data/city.pmtiles \
    SHADOWMATCH_HOST=0.0.0.0 \
    SHADOWMATCH_PORT=8000 \
    SHADOWMATCH_WORKERS=1 \
    SHADOWMATCH_LOG_FORMAT=json
WORKDIR /data
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('SHADOWMATCH_PORT', '8000') + '/healthz', timeout=4)"]
CMD ["shadowmatch", "serve"]
