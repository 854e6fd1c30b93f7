# shadowmatch: a one-shot worker builds the archive into a shared volume, then the API serves it.
#   docker compose -f docker/compose.yaml up --build
#   curl http://127.0.0.1:8000/readyz
#   curl -I http://127.0.0.1:8080/v1/datasets/city/tiles/...   # through the caching proxy (X-Cache-Status)
# To build from a real model instead of the synthetic city, mount it and change build-archive's command, e.g.
#   command: ["shadowmatch", "build", "/models/city.gml", "-o", "/data/city.pmtiles", "--crs", "EPSG:2326"]
name: shadowmatch

services:
  build-archive:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: worker
    image: shadowmatch-worker:0.1.0
    command: ["shadowmatch", "build", "--synthetic", "--no-progress", "-o", "/data/city.pmtiles"]
    volumes:
      - archives:/data
    restart: "no"
    # a build holds the model in every worker process (one per CPU by default): ~100 MB each for the
    # synthetic city; raise it with the model, or lower --workers
    mem_limit: 2g
    memswap_limit: 2g

  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: api
    image: shadowmatch-api:0.1.0
    depends_on:
      build-archive:
        condition: service_completed_successfully
    environment:
      SHADOWMATCH_ARCHIVES: /data/city.pmtiles
      SHADOWMATCH_API_KEYS: ${SHADOWMATCH_API_KEYS:-}
      SHADOWMATCH_RATE_LIMIT_PER_S: "50"
      SHADOWMATCH_RATE_LIMIT_BURST: "100"
      # one server process per container (docs/deploy.md): run more api containers for more throughput
      SHADOWMATCH_WORKERS: "1"
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - archives:/data:ro
    read_only: true
    tmpfs:
      - /tmp
    restart: unless-stopped
    # one server process: the decoded-tile cache (SHADOWMATCH_CACHE_MB, 128), the remote block cache
    # (SHADOWMATCH_REMOTE_CACHE_MB) and a batch at the batch limit fit (docs/deploy.md sizes a replica)
    mem_limit: 1g
    memswap_limit: 1g

  # a caching proxy in front (docs/deploy.md): tiles from nginx's cache, everything else passed to the api
  cache:
    image: nginx:1.27-alpine
    depends_on:
      api:
        condition: service_healthy
    volumes:
      - ./nginx-cache.conf:/etc/nginx/conf.d/default.conf:ro
      - tile-cache:/var/cache/nginx
    ports:
      - "127.0.0.1:8080:8080"
    restart: unless-stopped
    mem_limit: 256m
    memswap_limit: 256m

volumes:
  archives: {}
  tile-cache: {}
