"""The configuration machinery: schema, layered loading, validation and rendering.

Every parameter is declared by the package that owns it (its ``settings`` module, found through
the ``aprebot.config`` entry points, see :mod:`aprebot.config.schema`) as an
:class:`aprebot.config.params.Param` with its type, unit, range and a one-line description.
``config/default.yaml`` holds a value for each runtime parameter and ``config/sim.yaml`` for each
simulator parameter; they are loaded first, then overlay files (``--config FILE``) and
``--set dotted.key=value`` overrides, in that order.

Every problem found in any layer (unknown key or section, wrong type, out-of-range value, YAML
syntax, unsafe tag, missing file, cross-field constraint, a renamed key: see
:func:`register_renamed`) is collected and raised together as one :class:`ConfigError`, each
message prefixed with ``FILE:LINE:COL`` or the ``--set`` text.

``cfg.<section>`` is a typed, frozen dataclass generated from the section's declarations
(:mod:`aprebot.config.sections`): components read their settings from it directly
(``cfg.fapp.gate_m``), and tests change them with ``cfg.with_sets([...])`` (validated) or
``dataclasses.replace(cfg.fapp, gate_m=0.5)``.

Units follow the key suffixes: ``_m`` metres, ``_s`` seconds, ``_m_s`` m/s, ``_rad`` radians,
``_rad_s`` rad/s, ``_1_s`` 1/s; ``[-]`` is dimensionless. :meth:`Config.param` gives the unit of
any key.
"""

from __future__ import annotations

from aprebot.config.loader import Config, ConfigError, load_config
from aprebot.config.render import render_config, render_defaults
from aprebot.config.schema import (
    CONSTRAINTS,
    RENAMED,
    SCHEMA,
    Section,
    defaults_files,
    discover,
    register_constraints,
    register_renamed,
    register_section,
)

__all__ = [
    "SCHEMA",
    "CONSTRAINTS",
    "RENAMED",
    "Section",
    "Config",
    "ConfigError",
    "register_section",
    "register_constraints",
    "register_renamed",
    "load_config",
    "render_config",
    "render_defaults",
    "defaults_files",
    "write_defaults",
]


def write_defaults() -> list[str]:
    """Rewrite every defaults file of ``config/`` from the schema; the paths written."""
    from aprebot.paths import config_dir

    written = []
    for name in defaults_files():
        path = config_dir() / name
        path.write_text(render_defaults(name), encoding="utf-8")
        written.append(str(path))
    return written


discover()  # the sections of every installed package register now
