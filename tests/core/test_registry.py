"""The registries: a package lists its modules by name, one line each, and each module names what it registers.
So a new scheme, model format or observation format is one file plus one line, and a module that defines
registrable objects but is missing from its package's list is caught here."""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path

import pytest

from shadowmatch.core.registry import registered


def defining(package: str, attribute: str) -> set[str]:
    """The modules of ``package`` that define ``attribute`` at top level as something to register (not the
    registry's own dict, which other modules import)."""
    pkg = importlib.import_module(package)
    mods = {m.name: importlib.import_module(f"{package}.{m.name}") for m in pkgutil.iter_modules(pkg.__path__)}
    return {name for name, mod in mods.items()
            if hasattr(mod, attribute) and not isinstance(getattr(mod, attribute), dict)}


def test_every_scheme_module_is_registered() -> None:
    from shadowmatch.core.match.schemes import SCHEMES

    mods = defining("shadowmatch.core.match.schemes", "SCHEMES")
    assert mods == {"discrete", "probabilistic"}
    owners = {type(s).__module__.rsplit(".", 1)[1] for s in SCHEMES.values()}
    assert owners == mods
    assert list(SCHEMES) == ["ss22", "ss23", "ss32", "ss33", "prob", "gn"]


def test_every_observation_reader_module_is_registered() -> None:
    from shadowmatch.core.obs.readers import READERS

    mods = defining("shadowmatch.core.obs.readers", "READER")
    assert {type(r).__module__.rsplit(".", 1)[1] for r in READERS.values()} == mods


def _package(tmp_path: Path, name: str, files: dict[str, str]) -> str:
    root = tmp_path / name
    root.mkdir()
    (root / "__init__.py").write_text("")
    for mod, text in files.items():
        (root / f"{mod}.py").write_text(text)
    sys.path.insert(0, str(tmp_path))
    return name


def test_one_file_and_one_line_register_in_list_order(tmp_path: Path) -> None:
    pkg = _package(tmp_path, "sm_registry_example", {
        "one": "READERS = ('a', 'b')\n",  # a tuple registers each of its items
        "two": "READERS = 'c'\n",  # one object registers itself
    })
    try:
        assert registered(pkg, ("two", "one"), "READERS") == ["c", "a", "b"]
    finally:
        sys.path.remove(str(tmp_path))


def test_a_listed_module_without_the_attribute_is_named(tmp_path: Path) -> None:
    pkg = _package(tmp_path, "sm_registry_missing", {"empty": "X = 1\n"})
    try:
        with pytest.raises(ImportError, match=r"sm_registry_missing\.empty .* defines no READERS"):
            registered(pkg, ("empty",), "READERS")
    finally:
        sys.path.remove(str(tmp_path))
