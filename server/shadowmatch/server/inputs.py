"""The one door for request bodies: JSON read and validated here, every failure a :class:`FieldError`.

A request body is input like any other, and whatever is wrong with it is the client's fault: a 4xx with
the project's JSON error body (``docs/api.md`` §Errors), never a 500. The failures that the standard
parsers do not raise as ``ValueError`` are folded in here, once, for every JSON body (``/v1/match``,
``/v1/match/batch``, the ``?config=`` query parameter):

- not JSON, not UTF-8 → ``body: is not valid JSON …``;
- nesting deeper than :data:`MAX_DEPTH` (``json`` raises ``RecursionError`` at about 1,000 levels) →
  ``body: nests deeper than 64 levels``;
- ``NaN``, ``Infinity``, ``-Infinity`` and numbers that overflow to infinity (``1e400``), anywhere in the
  body, are not JSON numbers (RFC 8259) → a 422 naming each one's path (``epoch.satellites[0].az_deg:
  must be a finite number``), whatever the field's type (also where the model would take any value);
- integers of more than :data:`MAX_INT_DIGITS` digits (Python refuses to parse more than 4,300 with a
  ``ValueError`` of its own) → a 422 naming the field;
- pydantic's ``ValidationError`` → the field errors (:func:`field_errors_from_pydantic`);
- any other exception a validator lets escape (``OverflowError`` from date arithmetic, ``TypeError``, …):
  a 422 on ``body`` (logged as a warning with its traceback: the validator should raise ``ValueError``).
"""

from __future__ import annotations

import json
import logging
import math
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from shadowmatch.server.errors import FieldError, field_errors_from_pydantic

__all__ = ["MAX_DEPTH", "MAX_INT_DIGITS", "parse_json", "read_model", "validate_model"]

log = logging.getLogger("shadowmatch.server")

M = TypeVar("M", bound=BaseModel)

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects a request body may have (ours need 6)."""
MAX_INT_DIGITS = 400
"""Longest integer literal (in digits) read; no field of ours holds one of more than 19."""

_MAX_FIELD_ERRORS = 20


class _Bad:
    """A JSON literal that is not a number we read: kept in place so that its path can be named."""

    __slots__ = ("why",)

    def __init__(self, why: str) -> None:
        self.why = why


_NON_FINITE = _Bad("must be a finite number (NaN and Infinity are not JSON numbers)")
_TOO_LONG = _Bad(f"must be an integer of at most {MAX_INT_DIGITS} digits")


class _Reader:
    """The hooks of one ``json.loads``: they keep what Python would not read as a :class:`_Bad` and note it."""

    def __init__(self) -> None:
        self.n_bad = 0

    def float(self, text: str) -> float | _Bad:
        v = float(text)
        if math.isfinite(v):
            return v
        self.n_bad += 1
        return _NON_FINITE

    def int(self, text: str) -> int | _Bad:
        if len(text) <= MAX_INT_DIGITS:
            return int(text)
        self.n_bad += 1
        return _TOO_LONG

    def constant(self, _name: str) -> _Bad:
        self.n_bad += 1
        return _NON_FINITE


def _join(base: str, part: str | int) -> str:
    if isinstance(part, int):
        return f"{base}[{part}]"
    return f"{base}.{part}" if base else part


def _too_deep(root: Any) -> bool:
    """True if arrays and objects nest deeper than :data:`MAX_DEPTH` (no recursion: a deep body must not
    exhaust the stack here either)."""
    stack: list[tuple[Any, int]] = [(root, 1)]
    while stack:
        v, depth = stack.pop()
        if depth > MAX_DEPTH:
            return True
        children = v.values() if isinstance(v, dict) else v
        stack.extend((x, depth + 1) for x in children if isinstance(x, dict | list))
    return False


def _bad_values(root: Any, base: str) -> list[dict[str, str]]:
    """``{"field", "message"}`` for every :class:`_Bad` literal, by its path in the body."""
    out: list[dict[str, str]] = []
    stack: list[tuple[Any, str]] = [(root, base)]
    while stack and len(out) < _MAX_FIELD_ERRORS:
        v, path = stack.pop()
        if isinstance(v, _Bad):
            out.append({"field": path or "body", "message": v.why})
        elif isinstance(v, dict | list):
            items = list(v.items() if isinstance(v, dict) else enumerate(v))
            stack.extend((x, _join(path, k)) for k, x in reversed(items))
    return out


def parse_json(body: bytes | str, *, field: str = "body") -> Any:
    """``body`` as JSON; :class:`FieldError` (422) naming ``field`` — or the offending value's path —
    for anything that is not a finite, reasonably shaped JSON document (see the module docstring)."""
    try:
        text = body.decode("utf-8") if isinstance(body, bytes | bytearray) else body
    except UnicodeDecodeError as exc:
        raise FieldError.one(field, f"is not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    rd = _Reader()
    try:
        data = json.loads(text, parse_float=rd.float, parse_int=rd.int, parse_constant=rd.constant)
    except json.JSONDecodeError as exc:
        raise FieldError.one(field, f"is not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise FieldError.one(field, f"nests deeper than {MAX_DEPTH} levels of arrays and objects") from None
    except ValueError as exc:  # e.g. an integer literal Python will not convert
        raise FieldError.one(field, f"is not valid JSON: {exc}") from None
    if isinstance(data, dict | list) and _too_deep(data):
        raise FieldError.one(field, f"nests deeper than {MAX_DEPTH} levels of arrays and objects")
    if rd.n_bad:
        raise FieldError(_bad_values(data, "" if field == "body" else field))
    return data


def validate_model(model: type[M], data: Any, *, prefix: tuple[str, ...] = ()) -> M:
    """``model.model_validate(data)``; every failure a :class:`FieldError` (fields named after ``prefix``)."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise FieldError(field_errors_from_pydantic(exc.errors(), prefix=prefix)) from None
    except Exception as exc:  # a validator that let something other than ValueError escape: still the input's
        log.warning("validating %s raised %s (a validator should raise ValueError)", model.__name__,
                    type(exc).__name__, exc_info=exc)
        where = ".".join(prefix) if prefix else "body"
        raise FieldError.one(where, f"is not valid: {type(exc).__name__}: {str(exc)[:200]}") from None


def read_model(model: type[M], body: bytes | str, *, field: str = "body", prefix: tuple[str, ...] = ()) -> M:
    """:func:`parse_json` then :func:`validate_model`: the one way a JSON request body becomes a model."""
    return validate_model(model, parse_json(body, field=field), prefix=prefix)
