"""Which optional parts (extras: ``sim``, ``eval``, ``train``) of an installed distribution are
present: the one check behind dormant config sections and the commands that need an extra."""

from __future__ import annotations

import importlib.metadata
import re

__all__ = ["missing_requirements"]

_NAME = re.compile(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)")


def missing_requirements(extra: str, dist: importlib.metadata.Distribution | None = None) -> list[str]:
    """The requirements of ``dist``'s (default: aprebot's) ``extra`` that are not installed, by
    their distribution names; [] when all are (or the distribution itself is not installed,
    so its extras are unknown)."""
    if dist is None:
        try:
            dist = importlib.metadata.distribution("aprebot")
        except importlib.metadata.PackageNotFoundError:
            return []
    marker = re.compile(r"""extra\s*==\s*["']""" + re.escape(extra) + r"""["']""")
    missing = []
    for req in dist.requires or ():
        body, _, env = req.partition(";")
        m = _NAME.match(body)
        if not m or not marker.search(env):
            continue
        try:
            importlib.metadata.distribution(m.group(1))
        except importlib.metadata.PackageNotFoundError:
            missing.append(m.group(1))
    return missing
