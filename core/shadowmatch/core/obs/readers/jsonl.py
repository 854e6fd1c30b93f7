"""JSON Lines of :class:`~shadowmatch.core.obs.observations.Epoch` (``docs/observations.md``): the reader of the
registry, and :func:`read_jsonl` / :func:`write_jsonl` themselves."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.readers.base import ReadOptions

if TYPE_CHECKING:
    from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = ["READER", "JsonlReader", "read_jsonl", "write_jsonl"]


def write_jsonl(epochs: Iterable[Epoch], path: str | Path) -> int:
    """Write epochs as JSON Lines (UTF-8, one ``Epoch`` per line); returns how many were written."""
    n = 0
    p = Path(path)
    with p.open("w", encoding="utf-8", newline="\n") as fh:
        for e in epochs:
            fh.write(e.model_dump_json(exclude_none=False))
            fh.write("\n")
            n += 1
    return n


def read_jsonl(path: str | Path, *, stats: ReadStats | None = None, strict: bool = True) -> list[Epoch]:
    """Epochs from a JSON Lines file. Blank lines are ignored.

    ``strict`` (default): a line that is not a valid ``Epoch`` raises :class:`ObservationError` naming the
    file, line and problem. ``strict=False``: such lines are skipped and counted in ``stats``.
    """
    from pydantic import ValidationError

    from shadowmatch.core.obs.observations import Epoch, ReadStats

    p = Path(path)
    st = stats if stats is not None else ReadStats()
    out: list[Epoch] = []
    try:
        fh = p.open("r", encoding="utf-8")
    except OSError as exc:
        raise ObservationError(f"{p}: cannot read JSON Lines file: {exc}") from exc
    with fh:
        for ln, line in enumerate(fh, 1):
            st.lines += 1
            if not line.strip():
                continue
            try:
                out.append(Epoch.model_validate_json(line))
                st.records += 1
            except (ValidationError, ValueError) as exc:
                if strict:
                    first = exc.errors()[0] if isinstance(exc, ValidationError) else {"msg": str(exc), "loc": ()}
                    where = ".".join(str(x) for x in first.get("loc", ())) or "line"
                    raise ObservationError(
                        f"{p} line {ln}: not a valid epoch: {where}: {first.get('msg')}"
                    ) from exc
                st.skip("bad_epoch")
    st.epochs += len(out)
    return out


class JsonlReader:
    """JSON Lines epochs: the first line is a JSON object with ``utc``."""

    name = "jsonl"
    title = "JSON Lines epochs"
    needs_nav = False
    uses_nav = False
    options: frozenset[str] = frozenset()

    def sniff(self, head: bytes, path: Path) -> bool:
        stripped = head.lstrip()
        if stripped[:1] != b"{":
            return False
        try:
            obj = json.loads(stripped.split(b"\n", 1)[0])
        except ValueError:
            return False
        return isinstance(obj, dict) and "utc" in obj

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        return read_jsonl(path, stats=stats)


READER = JsonlReader()
