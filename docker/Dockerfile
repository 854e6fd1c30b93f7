# syntax=docker/dockerfile:1
# shadowmatch images. Build from the repository root:
#   docker build -f docker/Dockerfile --target api -t shadowmatch-api .
#   docker build -f docker/Dockerfile --target worker -t shadowmatch-worker .
# Stages: viewer (npm: the web viewer and the /docs assets), builder (wheels: the api's from core/ + server/, the
# worker's from core/ + worker/), worker (builds archives), api (serves them; last stage, so the default target).
# Runtime stages install from the builder's wheels only (no compilers, no index) into /opt/venv, then drop pip; the
# api image holds no worker dependency (numba, trimesh, shapely, dask, scipy, ...).
#
# Bases are pinned by digest (docs/deploy.md says how to refresh the pins). CI, which cannot pull from a
# registry, builds Debian bookworm bases with mmdebstrap and passes them in (.ci/container):
#   podman build --build-arg BASE=localhost/shadowmatch-base:bookworm --build-arg NODE_BASE=... .
# Any base works that has python3 with venv (BASE) or node >= 18 with npm (NODE_BASE), useradd and groupadd.
ARG BASE=python:3.11-slim@sha256:a630a63cdb314e2d138a2fca3e375e319e8568346ffafac5b980f888630ac4f1
ARG NODE_BASE=node:20-bookworm-slim@sha256:2cf067cfed83d5ea958367df9f966191a942351a2df77d6f0193e162b5febfc0

FROM ${NODE_BASE} AS viewer
WORKDIR /src/js
COPY js/package.json js/package-lock.json ./
COPY js/tileformat/package.json tileformat/
COPY js/viewer/package.json viewer/
# --ignore-scripts: nothing the build needs runs at install (esbuild's binary comes as a package)
RUN npm ci --ignore-scripts --no-audit --no-fund
COPY js/ ./
RUN node viewer/build.mjs --out /static

FROM ${BASE} AS builder
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
WORKDIR /src
COPY core ./core
COPY server ./server
COPY worker ./worker
COPY --from=viewer /static ./server/shadowmatch/server/static
RUN python3 -m venv /opt/build \
    && /opt/build/bin/pip wheel --wheel-dir /wheels/api ./core ./server \
    && /opt/build/bin/pip wheel --wheel-dir /wheels/worker "./core[crs]" ./worker

FROM ${BASE} AS worker
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=builder /wheels/worker /wheels
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch-worker==0.1.0" \
    && /opt/venv/bin/pip uninstall --yes --quiet pip \
    && rm -rf /wheels
WORKDIR /data
USER 10001:10001
CMD ["shadowmatch", "build", "--synthetic", "--no-progress", "-o", "/data/city.pmtiles"]

FROM ${BASE} AS api
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH
RUN groupadd --system --gid 10001 shadowmatch \
    && useradd --system --uid 10001 --gid shadowmatch --home-dir /nonexistent --no-create-home \
       --shell /usr/sbin/nologin shadowmatch \
    && mkdir /data \
    && chown shadowmatch:shadowmatch /data
COPY --from=builder /wheels/api /wheels
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --no-index --find-links=/wheels "shadowmatch-server==0.1.0" \
    && /opt/venv/bin/pip uninstall --yes --quiet pip setuptools \
    && rm -rf /wheels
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
