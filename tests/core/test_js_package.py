"""The JavaScript decoder as an npm package: what ``npm pack`` puts in it, its fields, its own test vectors."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

from tests.support.make_vectors import JS_VECTORS_DIR, VECTORS_DIR
from tests.support.tooling import JS_DIR, need

PKG = JS_DIR / "tileformat"


def test_package_fields() -> None:
    pj = json.loads((PKG / "package.json").read_text())
    assert pj["license"] == "Apache-2.0" and (PKG / "LICENSE").read_text().lstrip().startswith("Apache License")
    assert "LICENSE" in pj["files"] and pj["sideEffects"] is False
    assert pj["repository"]["directory"] == "js/tileformat"
    assert all(re.match(r"^[\^~]", v) for v in pj["dependencies"].values()), pj["dependencies"]  # ranges, not pins
    assert pj["engines"]["node"] == ">=18"
    viewer = json.loads((JS_DIR / "viewer" / "package.json").read_text())
    assert viewer["engines"]["node"] == ">=18"  # the build's minimum (esbuild); docs/viewer.md says so too
    # links that work on npm too: no relative links out of the package
    assert not re.search(r"\]\((?!https?://)[^)]*\)", (PKG / "README.md").read_text())


def test_the_package_has_its_own_vectors_equal_to_the_shared_ones() -> None:
    shared = sorted(p.name for p in VECTORS_DIR.iterdir())
    assert sorted(p.name for p in JS_VECTORS_DIR.iterdir()) == shared
    for name in shared:
        assert (JS_VECTORS_DIR / name).read_bytes() == (VECTORS_DIR / name).read_bytes(), name
    test_js = (PKG / "test" / "vectors.test.js").read_text()
    assert "../../../" not in test_js


def test_npm_pack_contents() -> None:
    npm = shutil.which("npm")
    need("node", npm is not None, "npm is not installed")
    assert npm is not None
    r = subprocess.run([npm, "pack", "--dry-run", "--json", "--ignore-scripts"], cwd=PKG, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    files = {f["path"] for f in json.loads(r.stdout)[0]["files"]}
    assert {"LICENSE", "README.md", "package.json", "src/index.js", "src/index.d.ts"} <= files
    assert not any(f.startswith("test/") for f in files)
