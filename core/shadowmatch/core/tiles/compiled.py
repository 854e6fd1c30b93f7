"""The optional compiled kernels of the tile codec: numba modules next to this one, imported on first use.

numba is not a dependency of the core (it comes with the worker, the full install and the server image). A kernels
module (``_runpredict_kernels``, ``_envelope_kernels``) imports numba at its top, so importing it fails without
numba; :func:`kernels` then gives None and the caller takes its numpy path, which computes the same values.
``SHADOWMATCH_DECODER=numpy`` in the environment turns the compiled paths off (read at every call: tests switch it).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from types import ModuleType

__all__ = ["kernels"]


def kernels(load: Callable[[], ModuleType]) -> ModuleType | None:
    """The compiled kernels module that ``load`` imports (once), or None (numba missing, or
    ``SHADOWMATCH_DECODER=numpy``)."""
    if os.environ.get("SHADOWMATCH_DECODER", "").lower() == "numpy":
        return None
    return _load(load)


@functools.cache
def _load(load: Callable[[], ModuleType]) -> ModuleType | None:
    try:
        return load()
    except ImportError:  # numba is not installed
        return None
