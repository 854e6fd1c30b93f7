"""Android raw measurements in a request → epochs for the matcher, with the server's navigation data.

``POST /v1/match`` (``raw``) and ``/v1/match/batch`` (``raw_epochs``) take Android's ``GnssClock`` +
``GnssMeasurement`` fields (:class:`shadowmatch.core.obs.rawgnss.RawEpoch`). Here they become
:class:`~shadowmatch.core.obs.observations.Epoch` objects exactly as a GnssLogger file or a RINEX file does in
the CLI (:func:`shadowmatch.core.obs.rawgnss.raw_epochs_to_epochs`: pseudoranges, broadcast orbits and clocks,
group delay, Klobuchar, Saastamoinen, Sagnac, our SPP fix), with the navigation data of the
:class:`~shadowmatch.server.navstore.NavStore` and, optionally, the request's own (``nav_rinex``).

Every way this can fail is the request's: no navigation data at all, a ``nav_rinex`` that is not a
navigation file or is too large, an epoch that no valid ephemeris covers (each named, with the span the
server holds), no measurement with a pseudorange — a 422 naming the field.
"""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import Request

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import Nav, merge_navs, nav_from_text
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.obs.rawgnss import RawEpoch, ephemeris_gaps, raw_epochs_to_epochs, raw_table
from shadowmatch.server.errors import FieldError
from shadowmatch.server.navstore import NavStore

__all__ = ["nav_store", "raw_to_epochs"]

_MAX_LISTED = 20


def nav_store(request: Request) -> NavStore:
    """The app's :class:`NavStore` (``create_app`` sets one, empty without ``SHADOWMATCH_NAV``)."""
    store: NavStore = request.app.state.navstore
    return store


def _request_nav(text: str, max_bytes: int) -> Nav:
    n = len(text.encode("utf-8", errors="replace"))
    if n > max_bytes:
        raise FieldError.one("nav_rinex", f"at most {max_bytes} bytes of navigation data per request on this server "
                                          f"(SHADOWMATCH_MAX_NAV_REQUEST_BYTES), got {n}")
    try:
        return nav_from_text(text, "nav_rinex")
    except ObservationError as exc:
        raise FieldError.one("nav_rinex", f"is not a usable RINEX navigation file: {exc}") from None


def raw_to_epochs(
    raw: Sequence[RawEpoch],
    store: NavStore,
    nav_text: str | None,
    *,
    field: str,
    indices: Sequence[int] | None = None,
    max_nav_bytes: int,
    stats: ReadStats | None = None,
) -> list[Epoch]:
    """One :class:`Epoch` per raw epoch (in order; an epoch without a position gets none and matches to no
    fix). ``field`` names the request's raw field (``'raw'``, ``'raw_epochs'``); ``indices`` each epoch's
    index in it (after a time window). Raises :class:`FieldError` (422) as the module docstring says."""
    navs = [n for n in (store.nav(), _request_nav(nav_text, max_nav_bytes) if nav_text is not None else None)
            if n is not None]
    if not navs:
        raise FieldError.one(field, "raw measurements need broadcast navigation data and this server holds none "
                                    "(it was started without --nav / SHADOWMATCH_NAV): send the RINEX navigation "
                                    "file of the day as nav_rinex")
    nav = merge_navs(navs)
    idx = list(indices) if indices is not None else list(range(len(raw)))
    st = stats if stats is not None else ReadStats()
    table = raw_table(raw, source="request", stats=st)
    gaps = ephemeris_gaps(table, nav)
    if gaps:
        bad = []
        for k, n_meas, n_eph in gaps[:_MAX_LISTED]:
            where = field if field == "raw" else f"{field}[{idx[k]}]"
            bad.append({"field": where, "message": (
                f"no valid broadcast ephemeris covers this epoch ({raw[k].clock.utc():%Y-%m-%dT%H:%M:%SZ}): "
                f"{n_eph} of its {n_meas} signals have one; the navigation data holds {nav.span_text()}")})
        raise FieldError(bad)
    try:
        return raw_epochs_to_epochs(raw, nav, stats=st, source="request", keep_empty=True, table=table)
    except ObservationError as exc:
        raise FieldError.one(field, str(exc)) from None
