"""Positioning from pseudoranges, in the core so that the server and the client can place phones' raw
measurements: broadcast navigation data (:mod:`.navdata`), satellite orbits and clocks (:mod:`.orbits`), the
corrections (:mod:`.corrections`), single point positioning (:mod:`.spp`) and the epoch builder that turns an
observation table into epochs (:mod:`.gnssrows`, :mod:`.gnssepochs`, :mod:`.obstable`, :mod:`.signalnoise`).

The names below are imported on first use (the package imports none of its modules by itself: a client that
needs one module does not pay for the others, and no import circle can form through here)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.core.gnss.navdata import Nav, read_nav
    from shadowmatch.core.gnss.spp import SppOptions, SppSolution, spp

__all__ = ["Nav", "SppOptions", "SppSolution", "read_nav", "spp"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "Nav" or name == "read_nav":
        from shadowmatch.core.gnss import navdata

        return getattr(navdata, name)
    if name in ("SppOptions", "SppSolution", "spp"):
        from shadowmatch.core.gnss import spp

        return getattr(spp, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
