"""Per-request context: the request id, readable from anywhere in the request's task and its threads."""

from __future__ import annotations

import re
import secrets
from contextvars import ContextVar

__all__ = ["REQUEST_ID_RE", "get_request_id", "new_request_id", "request_id_var"]

REQUEST_ID_RE = re.compile(r"^[A-Za-z0-9._:/-]{1,128}$")
"""An incoming ``X-Request-ID`` is kept only when it matches this (else a new id is made)."""

request_id_var: ContextVar[str | None] = ContextVar("shadowmatch_request_id", default=None)


def get_request_id() -> str | None:
    """The current request's id, or None outside a request."""
    return request_id_var.get()


def new_request_id() -> str:
    """A fresh random id: 16 hex characters."""
    return secrets.token_hex(8)
