"""Why epochs have no fix, in a few lines: reasons that differ only in their numbers are one group.

``no candidates within 23.4 m of the initial fix …`` and ``… within 31 m …`` are the same reason; the summary
says ``no candidates within 23.4–31 m of the initial fix … (2)``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

__all__ = ["group_reasons"]

_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", re.I)


def group_reasons(reasons: Iterable[str | None]) -> dict[str, int]:
    """Reason → count, with reasons that differ only in their numbers merged (each number shown as the range
    of the group's values); ordered by count, most frequent first."""
    groups: dict[str, list[list[float]]] = {}
    texts: dict[str, list[str]] = {}
    for r in reasons:
        text = (r or "no reason given").strip()
        key = _NUMBER.sub("\0", text)
        nums = [float(m) for m in _NUMBER.findall(text)]
        groups.setdefault(key, []).append(nums)
        texts.setdefault(key, []).append(text)
    out: dict[str, int] = {}
    for key, rows in groups.items():
        if len({texts[key][i] for i in range(len(rows))}) == 1:
            label = texts[key][0]
        else:
            parts = key.split("\0")
            label = parts[0]
            for i, tail in enumerate(parts[1:]):
                vals = [row[i] for row in rows if i < len(row)]
                lo, hi = min(vals), max(vals)
                label += f"{lo:g}" if lo == hi else f"{lo:g}–{hi:g}"
                label += tail
        out[label] = len(rows)
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))
