"""One way to fill a registry: a package lists its modules by name, one line each, and each module says what it
registers in a module-level name (``SCHEMES``, ``READERS``, ``READER``).

Adding a scheme, a model format or an observation format is then one new module plus its name in the package's
list: the registry imports the modules in that order, so the order of the list is the order of the registry.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from typing import Any

__all__ = ["registered"]


def registered(package: str, modules: Iterable[str], attribute: str) -> list[Any]:
    """What the modules ``package.m`` of ``modules`` register under ``attribute`` (one object or a tuple of them),
    in order. A module without it is a programming error, named in the ImportError."""
    out: list[Any] = []
    for m in modules:
        mod = importlib.import_module(f"{package}.{m}")
        try:
            found = getattr(mod, attribute)
        except AttributeError:
            raise ImportError(f"{package}.{m} is listed in the registry but defines no {attribute}") from None
        out.extend(found if isinstance(found, tuple) else (found,))
    return out
