"""Where the shipped ``config/`` and ``trees/`` folders are.

Looked up in order: ``$APREBOT_HOME`` (a folder holding ``config/`` and ``trees/``), the source
checkout this package runs from (``pip install -e .``), then ``<prefix>/share/aprebot`` (a plain
``pip install .``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["project_home", "config_dir", "trees_dir", "default_config_path", "default_tree_path"]


def _candidates() -> list[Path]:
    out = []
    env = os.environ.get("APREBOT_HOME")
    if env:
        out.append(Path(env))
    out.append(Path(__file__).resolve().parents[1])
    out.append(Path(sys.prefix) / "share" / "aprebot")
    return out


def project_home() -> Path:
    """The first candidate folder that holds ``config/default.yaml``; the checkout otherwise."""
    for c in _candidates():
        if (c / "config" / "default.yaml").is_file():
            return c
    return Path(__file__).resolve().parents[1]


def config_dir() -> Path:
    return project_home() / "config"


def trees_dir() -> Path:
    return project_home() / "trees"


def default_config_path() -> Path:
    return config_dir() / "default.yaml"


def default_tree_path() -> Path:
    return trees_dir() / "aprebot.yaml"
