"""The project's parts: which distribution brings each top-level package of the ``shadowmatch`` namespace. The CLI
names the distribution to install when a subcommand's module is missing, ``shadowmatch --version`` lists the
parts installed, and the architecture tests check the imports between parts against it."""

from __future__ import annotations

__all__ = ["DISTRIBUTION_OF", "PART_OF", "distribution_of"]

DISTRIBUTION_OF: dict[str, str] = {
    "shadowmatch.core": "shadowmatch-core",
    "shadowmatch.cli": "shadowmatch-core",
    "shadowmatch.client": "shadowmatch-client",
    "shadowmatch.server": "shadowmatch-server",
    "shadowmatch.worker": "shadowmatch-worker",
    "shadowmatch.gnss": "shadowmatch-tools",
    "shadowmatch.evaluation": "shadowmatch-tools",
    "shadowmatch.tools": "shadowmatch-tools",
}
"""Top-level package → the distribution (``pip install`` name) that brings it."""

PART_OF: dict[str, str] = {pkg: dist.removeprefix("shadowmatch-") for pkg, dist in DISTRIBUTION_OF.items()}
"""Top-level package → its part (the repository folder: core, client, server, worker, tools)."""


def distribution_of(module: str) -> str | None:
    """The distribution that brings ``module`` (a dotted name), or None if it is not one of ours."""
    return next((d for pkg, d in DISTRIBUTION_OF.items() if module == pkg or module.startswith(pkg + ".")), None)
