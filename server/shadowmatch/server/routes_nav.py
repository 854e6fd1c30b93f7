"""The broadcast navigation files the server holds (:mod:`shadowmatch.server.navstore`): a list, and each
file as stored, so that a device (the SDK's nav cache) can form the same pseudoranges and orbits offline."""

from __future__ import annotations

import hashlib
from typing import Annotated

import anyio
from fastapi import APIRouter, Depends, Path, Request, Response
from starlette.exceptions import HTTPException

from shadowmatch.core.wire import ETAG_HEADER, IF_NONE_MATCH_HEADER, NAV_FILE_PATH, NAV_PATH
from shadowmatch.server.conventions import cached_json, etag_matches, if_none_match_of
from shadowmatch.server.openapi import responses
from shadowmatch.server.rawinput import nav_store
from shadowmatch.server.routes_datasets import base_url
from shadowmatch.server.schemas import NavFileInfo, NavList
from shadowmatch.server.state import ServerState, get_state, guard

__all__ = ["router"]

router = APIRouter(tags=["navigation"], dependencies=[Depends(guard)])

NavName = Annotated[str, Path(max_length=255, description="file name, as GET /v1/nav lists it")]


@router.get(NAV_PATH, operation_id="list_nav", response_model=NavList, responses=responses("list_nav"),
            summary="The broadcast navigation files raw measurements are matched with")
async def list_nav(request: Request, st: ServerState = Depends(get_state)) -> Response:
    store = nav_store(request)
    files = await anyio.to_thread.run_sync(store.files)  # a due rescan parses new files: off the event loop
    nav = await anyio.to_thread.run_sync(store.nav)
    base = base_url(request, st)
    body = NavList(
        files=[NavFileInfo(**f.summary(), url=f"{base}{NAV_FILE_PATH.format(name=f.name)}")  # type: ignore[arg-type]
               for f in files],
        coverage=nav.span_text() if nav is not None else "no navigation data (start the server with --nav)",
    )
    return cached_json(request, body.model_dump(mode="json"), max_age_s=st.settings.metadata_max_age_s)


@router.get(NAV_FILE_PATH, operation_id="get_nav_file", response_class=Response, responses=responses("get_nav_file"),
            summary="One broadcast navigation file, as stored (RINEX; gzip or Unix compress if so stored)")
async def get_nav_file(name: NavName, request: Request, st: ServerState = Depends(get_state)) -> Response:
    store = nav_store(request)
    f = await anyio.to_thread.run_sync(store.file, name)
    if f is None:
        names = ", ".join(x.name for x in store.files()[:10]) or "none"
        raise HTTPException(404, f"no navigation file {name!r}; this server holds: {names}")
    try:
        data = await anyio.to_thread.run_sync(f.path.read_bytes)
    except OSError:
        raise HTTPException(404, f"navigation file {name!r} is gone (removed since the last scan)") from None
    etag = f'"{hashlib.sha256(data).hexdigest()[:32]}"'
    headers = {ETAG_HEADER: etag, "Cache-Control": f"public, max-age={st.settings.metadata_max_age_s}"}
    if etag_matches(if_none_match_of(request.headers.getlist(IF_NONE_MATCH_HEADER)), etag):
        return Response(status_code=304, headers=headers)
    return Response(content=data, media_type="application/octet-stream", headers=headers)
