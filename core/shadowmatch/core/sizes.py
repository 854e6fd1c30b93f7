"""Byte counts as people read them, in progress lines and summaries."""

from __future__ import annotations

__all__ = ["mb"]


def mb(n_bytes: int | float) -> str:
    """Bytes as a short human string: ``"12.3 MB"``, or ``"45.6 kB"`` below 1 MB (decimal units)."""
    return f"{n_bytes / 1e6:.1f} MB" if n_bytes >= 1e6 else f"{n_bytes / 1e3:.1f} kB"
