"""Liveness, readiness and Prometheus metrics (no API key needed)."""

from __future__ import annotations

import asyncio

import anyio
from fastapi import APIRouter, Depends, Response
from fastapi.responses import JSONResponse

from shadowmatch.core.wire import HEALTHZ_PATH, METRICS_PATH, READYZ_PATH
from shadowmatch.server.metrics import CONTENT_TYPE
from shadowmatch.server.openapi import responses
from shadowmatch.server.schemas import Health, Readiness
from shadowmatch.server.state import ServerState, get_state

__all__ = ["router"]

router = APIRouter(tags=["health"])


@router.get(HEALTHZ_PATH, operation_id="healthz", response_model=Health, summary="Liveness: the process answers",
            responses=responses("healthz"))
async def healthz() -> Health:
    return Health()


@router.get(
    READYZ_PATH, operation_id="readyz", response_model=Readiness,
    summary="Readiness: archives open and readable, their tiles verified",
    responses={**responses("readyz"), 503: {**responses("readyz")[503], "model": Readiness}},
)
async def readyz(st: ServerState = Depends(get_state)) -> Response:
    datasets = list(st.datasets)
    if st.settings.verify != "off":
        for ds in datasets:
            if not ds.verified:  # lazy mode: the first call verifies (in a thread; later calls wait on its lock)
                await anyio.to_thread.run_sync(ds.verify)
    # an archive kept elsewhere must answer now (one byte past the cache, within the remote timeout), whatever
    # SHADOWMATCH_VERIFY says: a replica whose origin is down answers every tile 503 and is not ready
    remote = [ds for ds in datasets if not ds.is_local]
    down = dict(zip([ds.id for ds in remote], await asyncio.gather(*(anyio.to_thread.run_sync(ds.probe) for ds in remote)),
                    strict=True))
    ok = bool(datasets) and all(ds.n_corrupt == 0 for ds in datasets) and not any(down.values())
    msg = None
    if not datasets:
        msg = "no archives configured (SHADOWMATCH_ARCHIVES or shadowmatch serve ARCHIVE...)"
    elif not ok:
        parts = []
        if any(d.n_corrupt for d in datasets):
            parts.append("corrupt tiles: " + ", ".join(f"{d.id} has {d.n_corrupt}" for d in datasets if d.n_corrupt))
        parts += [f"archive unavailable: {why}" for why in down.values() if why]
        msg = "; ".join(parts)
    body = Readiness(status="ready" if ok else "not_ready", datasets=[d.status() for d in datasets], message=msg)
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)


@router.get(
    METRICS_PATH, operation_id="metrics", summary="Prometheus metrics (text exposition format)",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                     "description": responses("metrics")[200]["description"]}},
)
async def metrics(st: ServerState = Depends(get_state)) -> Response:
    return Response(content=st.metrics.render(), media_type=CONTENT_TYPE)
