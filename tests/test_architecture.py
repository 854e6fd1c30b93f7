"""The layout's rules (docs/architecture.md), checked on the source: which part may import which, no import
circles, no importing our own modules by name, a core without network I/O, and pyproject files that agree.

Parts and the direction of imports: tools → {client, server, worker} → core.
"""

from __future__ import annotations

import ast
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest

from shadowmatch.core.parts import DISTRIBUTION_OF, PART_OF
from tests.conftest import REPO

PARTS = ("core", "client", "server", "worker", "tools")
"""Folders of the distributions, each with its own pyproject.toml."""

PACKAGE_PART = PART_OF

MAY_IMPORT = {
    "core": {"core"},
    "client": {"client", "core"},
    "server": {"server", "core"},
    "worker": {"worker", "core"},
    "tools": set(PARTS),
}

NETWORK_MODULES = {"socket", "http", "urllib", "httpx", "requests", "aiohttp", "fsspec", "ssl", "asyncio"}


def _modules() -> dict[str, Path]:
    """Every module of ours: dotted name → file."""
    out: dict[str, Path] = {}
    for part in PARTS:
        for f in sorted((REPO / part / "shadowmatch").rglob("*.py")):
            rel = f.relative_to(REPO / part).with_suffix("")
            name = ".".join(rel.parts)
            if name.endswith(".__init__"):
                name = name[: -len(".__init__")]
            out[name] = f
    return out


MODULES = _modules()


def _part_of(module: str) -> str | None:
    for pkg, part in PACKAGE_PART.items():
        if module == pkg or module.startswith(pkg + "."):
            return part
    return None


REGISTRY_MODULE = "shadowmatch.core.registry"
"""The one module that imports by computed names: what a package's registry lists (``registered``)."""


def _registered_modules(call: ast.Call, module: str) -> list[str] | None:
    """The modules a ``registered(package, (names...), attribute)`` call imports, or None unless its package
    (``__name__`` or a literal) and its module names are literals."""
    if len(call.args) < 2:
        return None
    pkg_arg, mods_arg = call.args[0], call.args[1]
    if isinstance(pkg_arg, ast.Name) and pkg_arg.id == "__name__":
        pkg = module
    elif isinstance(pkg_arg, ast.Constant) and isinstance(pkg_arg.value, str):
        pkg = pkg_arg.value
    else:
        return None
    if not isinstance(mods_arg, ast.Tuple | ast.List) or not all(
            isinstance(e, ast.Constant) and isinstance(e.value, str) for e in mods_arg.elts):
        return None
    return [f"{pkg}.{e.value}" for e in mods_arg.elts]  # type: ignore[attr-defined]


def _imports(path: Path, module: str) -> tuple[set[str], set[str], list[str]]:
    """(our modules imported anywhere in the file, third-party top-level names, dynamic imports of ours)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    ours: set[str] = set()
    other: set[str] = set()
    dynamic: list[str] = []
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]
        elif isinstance(node, ast.Call):
            fn = node.func
            fname = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else ""
            if fname in ("import_module", "__import__") and node.args and module != REGISTRY_MODULE:
                arg = node.args[0]
                if not (isinstance(arg, ast.Constant) and isinstance(arg.value, str)
                        and not arg.value.startswith("shadowmatch")):
                    dynamic.append(f"{path.relative_to(REPO)}:{node.lineno}")
            elif fname == "registered":
                # registered(package, ("module", ...), attribute): the registry's imports, by literal names only,
                # so that they are checked like any import
                listed = _registered_modules(node, module)
                if listed is None:
                    dynamic.append(f"{path.relative_to(REPO)}:{node.lineno}")
                else:
                    names = listed
        for n in names:
            if n == "shadowmatch" or n.startswith("shadowmatch."):
                # the deepest module of ours that the name refers to
                parts = n.split(".")
                while parts and ".".join(parts) not in MODULES:
                    parts.pop()
                if parts:
                    ours.add(".".join(parts))
            elif n:
                other.add(n.split(".")[0])
    ours.discard(module)
    return ours, other, dynamic


GRAPH: dict[str, set[str]] = {}
THIRD: dict[str, set[str]] = {}
DYNAMIC: list[str] = []
for _name, _path in MODULES.items():
    GRAPH[_name], THIRD[_name], _dyn = _imports(_path, _name)
    DYNAMIC.extend(_dyn)


def test_every_module_belongs_to_a_part() -> None:
    assert len(MODULES) > 60
    orphans = [m for m in MODULES if _part_of(m) is None and m != "shadowmatch"]
    assert not orphans, f"modules outside the known packages: {orphans}"


def test_imports_point_one_way() -> None:
    bad = []
    for mod, deps in GRAPH.items():
        src = _part_of(mod)
        assert src is not None
        for d in deps:
            dst = _part_of(d)
            if dst is not None and dst not in MAY_IMPORT[src]:
                bad.append(f"{mod} ({src}) imports {d} ({dst})")
    assert not bad, "imports against the layout:\n" + "\n".join(sorted(bad))


def test_no_private_imports_across_parts() -> None:
    """A part uses another part's public names only: no module of another part whose dotted name has a
    component starting with ``_`` (a package's own private modules are its business)."""
    bad = []
    for mod, deps in GRAPH.items():
        for d in deps:
            if _part_of(d) != _part_of(mod) and any(p.startswith("_") for p in d.split(".")):
                bad.append(f"{mod} ({_part_of(mod)}) imports {d} ({_part_of(d)})")
    assert not bad, "private modules imported across parts:\n" + "\n".join(sorted(bad))


def test_no_import_circles() -> None:
    """Tarjan's strongly connected components over every import (module level or inside functions): any
    component of more than one module is a circle. A package's ``__init__`` re-exporting its own modules
    is not a circle (those edges are left out)."""
    graph = {m: {d for d in deps if not m.startswith(d + ".") and not (d.startswith(m + ".") and MODULES[m].name == "__init__.py")}
             for m, deps in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not comps, f"import circles: {comps}"


def test_no_importing_our_modules_by_name() -> None:
    assert not DYNAMIC, f"importlib/__import__ of our own (or computed) module names at: {DYNAMIC}"


def test_core_does_no_network_io() -> None:
    bad = {m: sorted(THIRD[m] & NETWORK_MODULES) for m in MODULES if _part_of(m) == "core" and THIRD[m] & NETWORK_MODULES}
    assert not bad, f"the core imports network modules: {bad}"


def test_the_core_knows_no_checkout() -> None:
    """Nothing in the core computes paths from where its files lie (wrong inside an installed wheel), except
    its own package data through importlib.resources."""
    for m, f in MODULES.items():
        if _part_of(m) == "core":
            text = f.read_text(encoding="utf-8")
            assert "parents[" not in text and "REPO_ROOT" not in text, m


# --- the pyproject files -------------------------------------------------------------------------------


def _pyproject(folder: Path) -> dict:
    return tomllib.loads((folder / "pyproject.toml").read_text(encoding="utf-8"))


def _req_name(req: str) -> str:
    name = req.split(";")[0]
    for ch in "[<>=!~ @":
        name = name.split(ch)[0]
    return name.strip().lower().replace("_", "-")


ROOT = _pyproject(REPO)
SUBS = {p: _pyproject(REPO / p) for p in PARTS}


def test_one_version_everywhere() -> None:
    v = ROOT["project"]["version"]
    for part, pp in SUBS.items():
        assert pp["project"]["version"] == v, part
        for req in pp["project"].get("dependencies", []):
            if _req_name(req).startswith("shadowmatch"):
                assert req.endswith(f"=={v}"), f"{part}: {req} is not pinned to {v}"


@pytest.mark.parametrize("part", PARTS)
def test_part_depends_only_on_what_it_may_import(part: str) -> None:
    names = {d: PART_OF[pkg] for pkg, d in DISTRIBUTION_OF.items()}
    deps = {names[_req_name(r)] for r in SUBS[part]["project"].get("dependencies", [])
            if _req_name(r).startswith("shadowmatch")}
    assert deps <= MAY_IMPORT[part] - {part}, f"{part} depends on {deps}"


def test_root_installs_the_union_of_the_parts() -> None:
    root_deps = {_req_name(r) for r in ROOT["project"]["dependencies"]}
    for part, pp in SUBS.items():
        for r in pp["project"].get("dependencies", []):
            if not _req_name(r).startswith("shadowmatch"):
                assert _req_name(r) in root_deps, f"{part}'s dependency {r} is missing from the root pyproject"
    cmds: dict[str, str] = {}
    for pp in SUBS.values():
        cmds.update(pp["project"].get("entry-points", {}).get("shadowmatch.commands", {}))
    assert ROOT["project"]["entry-points"]["shadowmatch.commands"] == cmds
    pkgs = set(ROOT["tool"]["setuptools"]["packages"])
    assert pkgs == set(PACKAGE_PART), pkgs ^ set(PACKAGE_PART)
    for pkg, folder in ROOT["tool"]["setuptools"]["package-dir"].items():
        assert folder.split("/")[0] == PACKAGE_PART[pkg] and (REPO / folder / "__init__.py").exists(), pkg


def test_heavy_dependencies_stay_out_of_the_thin_parts() -> None:
    heavy = {"fastapi", "uvicorn", "trimesh", "numba", "matplotlib", "scipy", "pandas", "dask", "shapely", "pyproj"}
    for part in ("core", "client"):
        deps = {_req_name(r) for r in SUBS[part]["project"]["dependencies"]}
        assert not deps & heavy, f"{part} depends on {deps & heavy}"
    used: dict[str, set[str]] = defaultdict(set)
    for m in MODULES:
        if _part_of(m) in ("core", "client"):
            used[_part_of(m) or ""] |= THIRD[m]
    # heavy packages may appear only behind lazy imports inside functions of the core (pyproj in crs.py)
    assert not (used["client"] & heavy), used["client"] & heavy


TEST_MAY_IMPORT = {
    "core": {"core"},
    "client": {"client", "core", "server"},  # a live server is the client's test dependency
    "server": {"server", "core"},
    "worker": {"worker", "core"},
    "tools": set(PARTS),
}


@pytest.mark.parametrize("part", PARTS)
def test_each_parts_tests_run_on_its_own_install(part: str) -> None:
    """tests/<part> (and the tests/support modules it uses) import only what that part's install and its
    test extra bring."""
    files = sorted((REPO / "tests" / part).rglob("*.py")) + sorted((REPO / "tests" / "support").rglob("*.py"))
    bad = []
    for f in files:
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                dst = _part_of(n)
                if dst is not None and dst not in TEST_MAY_IMPORT[part]:
                    bad.append(f"{f.relative_to(REPO)}: {n}")
    assert not bad, "\n".join(bad)



SERVER_LIBS = ("uvicorn", "starlette")


def _private_server_imports(code: str, shown: str) -> list[str]:
    """Imports in ``code`` of uvicorn's or starlette's private names (a ``_name`` module or attribute) or of
    ``uvicorn.protocols`` (the HTTP protocol classes, which are uvicorn's implementation, not its API)."""
    bad = []
    for node in ast.walk(ast.parse(code, filename=shown)):
        found: list[str] = []
        if isinstance(node, ast.Import):
            found = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found = [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in SERVER_LIBS:
            found = [f"{node.value.id}.{node.attr}"]
        for name in found:
            parts = name.split(".")
            private = [p for p in parts[1:] if p.startswith("_") and not (p.startswith("__") and p.endswith("__"))]
            if parts[0] in SERVER_LIBS and (private
                                            or name.startswith("uvicorn.protocols")):
                bad.append(f"{shown}:{node.lineno}: {name}")
    return bad


def test_no_private_names_of_uvicorn_or_starlette() -> None:
    """Our code, tests and benchmarks use uvicorn and Starlette through their public API only: no ``_private``
    module or name, no ``uvicorn.protocols`` (a subclass of uvicorn's HTTP protocol broke on minor releases)."""
    files = [p for part in PARTS for p in sorted((REPO / part / "shadowmatch").rglob("*.py"))]
    files += sorted((REPO / "tests").rglob("*.py")) + sorted((REPO / "benchmarks").rglob("*.py"))
    bad = [b for f in files for b in _private_server_imports(f.read_text(encoding="utf-8"), str(f.relative_to(REPO)))]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("code, found", [
    ("from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol",
     "uvicorn.protocols.http.httptools_impl.HttpToolsProtocol"),
    ("import uvicorn.protocols.http.h11_impl", "uvicorn.protocols.http.h11_impl"),
    ("from starlette._utils import is_async_callable", "starlette._utils.is_async_callable"),
    ("from uvicorn.server import _ShutdownTrigger", "uvicorn.server._ShutdownTrigger"),
    ("import uvicorn\nuvicorn._private_thing", "uvicorn._private_thing"),
    ("from starlette.responses import Response", None),
    ("import uvicorn\nuvicorn.Config", None),
    ("import uvicorn\nuvicorn.__version__", None),
])
def test_private_server_imports_are_found(code: str, found: str | None) -> None:
    """The check above sees each kind of private import, and passes public ones."""
    bad = [b.split(": ", 1)[1] for b in _private_server_imports(code, "probe.py")]
    assert bad == ([] if found is None else [found]), bad
