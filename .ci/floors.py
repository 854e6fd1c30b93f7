"""Print pip constraints pinning every ``>=`` lower bound that the given parts declare, with their extras:
``python .ci/floors.py core 'client[test]' 'server[test,remote]' > floors.txt``, then
``pip install -c floors.txt -e ./core -e './client[test]' …``. CI installs the server and the client at these
floors and runs their tests (.ci/run): a declared range is a promise that its lowest version works, so each
floor must be a version that exists (``>=4`` of a package whose first 4.x is 4.0.1 is not one). A name
declared with two floors gets the higher."""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*>=\s*([0-9][0-9A-Za-z.]*)\s*(?:,.*)?$")


def floors(parts: list[str]) -> dict[str, str]:
    """``parts``: folder names, each with the extras to include (``server[test,remote]``)."""
    out: dict[str, str] = {}
    for spec in parts:
        part, _, extras = spec.partition("[")
        project = tomllib.loads((REPO / part / "pyproject.toml").read_text())["project"]
        reqs = list(project.get("dependencies", []))
        for extra in extras.rstrip("]").split(","):
            if extra:
                reqs += project.get("optional-dependencies", {})[extra]
        for req in reqs:
            m = _REQ.match(req.split(";")[0])
            if m is None:
                continue
            name = re.sub(r"[-_.]+", "-", m.group(1)).lower()
            version = m.group(3)
            if name not in out or _key(version) > _key(out[name]):
                out[name] = version
    return out


def _key(v: str) -> tuple[int, ...]:
    return tuple(int(p) for p in re.findall(r"\d+", v))


if __name__ == "__main__":
    for name, version in sorted(floors(sys.argv[1:] or ["core", "client[test]", "server[test,remote]"]).items()):
        print(f"{name}=={version}")
