# syntax=docker/dockerfile:1
# shadowmatch images. Build from the repository root:
#   docker build -f docker/Dockerfile --target api -t shadowmatch-api .
#   docker build -f docker/Dockerfile --target worker -t shadowmatch-worker .
# Stages: builder (wheels: the api's from core/ + server/, the worker's from core/ + worker/), worker-venv and
# api-venv (each installs its wheels into /opt/venv from the builder's wheels only: no compilers, no index; then
# drops pip), worker (builds archives) and api (serves them; last stage, so the default target), which copy only
# /opt/venv: no layer of theirs holds a wheel. The viewer and /docs assets are committed in the server's package
# (server/shadowmatch/server/static, docs/viewer.md): no Node.js stage. The api image holds no worker dependency
# (numba, trimesh, shapely, dask, scipy, ...).
#
# The base is pinned by digest (docs/deploy.md says how to refresh and check the pin). CI, which cannot pull from
# a registry, builds a Debian bookworm base with mmdebstrap and passes it in (.ci/container):
#   podman build --build-arg BASE=localhost/shadowmatch-base:bookworm --build-arg REVISION=$(git rev-parse HEAD) .
# Any base works that has python3 with venv, useradd and groupadd.
ARG BASE=python:3.11-slim@sha256:a630a63cdb314e2d138a2fca3e375e319e8568346ffafac5b980f888630ac4f1
ARG VERSION=0.1.0
ARG REVISION=unknown

FROM ${BASE} AS builder
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
WORKDIR /src
COPY core ./core
COPY server ./server
COPY worker ./worker
RUN test -f server/shadowmatch/server/static/viewer/viewer.js \
    && python3 -m venv /opt/build \
    && /opt/build/bin/pip wheel --wheel-dir /wheels/api ./core ./server \
    && /opt/build/bin/pip wheel --wheel-dir /wheels/worker "./core[crs]" ./worker

FROM ${BASE} AS worker-venv
COPY --from=builder /wheels/worker /wheels
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch-worker==0.1.0" \
    && /opt/venv/bin/pip uninstall --yes --quiet pip

FROM ${BASE} AS api-venv
COPY --from=builder /wheels/api /wheels
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch-server==0.1.0" \
    && /opt/venv/bin/pip uninstall --yes --quiet pip setuptools

FROM ${BASE} AS worker
ARG BASE
ARG VERSION
ARG REVISION
LABEL org.opencontainers.image.title="shadowmatch-worker" \
      org.opencontainers.image.description="GNSS shadow matching: builds skymask archives (PMTiles) from 3D city models" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.licenses="Apache-2.0" \
      org.opencontainers.image.vendor="shadowmatch developers" \
      org.opencontainers.image.documentation="https://example.invalid/shadowmatch/docs" \
      org.opencontainers.image.base.name="${BASE}"
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=worker-venv /opt/venv /opt/venv
WORKDIR /data
USER 10001:10001
CMD ["shadowmatch", "build", "--synthetic", "--no-progress", "-o", "/data/city.pmtiles"]

FROM ${BASE} AS api
ARG BASE
ARG VERSION
ARG REVISION
LABEL org.opencontainers.image.title="shadowmatch-api" \
      org.opencontainers.image.description="GNSS shadow matching: serves skymask tiles, the viewer and /v1/match over HTTP" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.licenses="Apache-2.0" \
      org.opencontainers.image.vendor="shadowmatch developers" \
      org.opencontainers.image.documentation="https://example.invalid/shadowmatch/docs" \
      org.opencontainers.image.base.name="${BASE}"
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=api-venv /opt/venv /opt/venv
# Settings (docs/api.md): archives, bind address and port; override at run time with -e. One worker process
# per container (docs/deploy.md): scale containers, not processes.
ENV SHADOWMATCH_ARCHIVES=/data/city.pmtiles \
    SHADOWMATCH_HOST=0.0.0.0 \
    SHADOWMATCH_PORT=8000 \
    SHADOWMATCH_WORKERS=1 \
    SHADOWMATCH_LOG_FORMAT=json
WORKDIR /data
USER 10001:10001
EXPOSE 8000
# /readyz, not /healthz: it fails while the archives cannot be read (a corrupt tile, an origin that is down),
# when every tile would be a 503; it reads an archive kept elsewhere within SHADOWMATCH_REMOTE_TIMEOUT_S
HEALTHCHECK --interval=30s --timeout=15s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('SHADOWMATCH_PORT', '8000') + '/readyz', timeout=14)"]
CMD ["shadowmatch", "serve"]
