"""Per-request context: the request id, readable from anywhere in the request's task and its threads."""

from __future__ import annotations

import os
import random
import re
from contextvars import ContextVar

__all__ = ["REQUEST_ID_RE", "get_request_id", "new_request_id", "request_id_var"]

REQUEST_ID_RE = re.compile(r"^[A-Za-z0-9._:/-]{1,128}$")
"""An incoming ``X-Request-ID`` is kept only when it matches this (else a new id is made)."""

request_id_var: ContextVar[str | None] = ContextVar("shadowmatch_request_id", default=None)


def get_request_id() -> str | None:
    """The current request's id, or None outside a request."""
    return request_id_var.get()


_ids = random.Random(os.urandom(16))
os.register_at_fork(after_in_child=lambda: _ids.seed(os.urandom(16)))  # a forked worker: its own sequence


def new_request_id() -> str:
    """A fresh random id: 16 hex characters (64 bits from a generator seeded per process from the OS's
    randomness: no system call per request, as ``secrets`` makes; ids are for telling requests apart, not
    secrets)."""
    return f"{_ids.getrandbits(64):016x}"
