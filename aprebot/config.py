"""The controller's configuration: schema, layered loading, validation and rendering.

Every parameter the controller reads is declared here (or by a later module through
:func:`register_section`) as an :class:`aprebot.params.Param` with its type, unit, range and a
one-line description. ``config/default.yaml`` holds a value for each of them and is loaded first;
overlay files (``--config FILE``) and ``--set dotted.key=value`` overrides follow, in that order.

Every problem found in any layer (unknown key or section, wrong type, out-of-range value, YAML
syntax, unsafe tag, missing file, cross-field constraint) is collected and raised together as one
:class:`ConfigError`, each message prefixed with ``FILE:LINE:COL`` or the ``--set`` text.

Units follow the key suffixes: ``_m`` metres, ``_s`` seconds, ``_m_s`` m/s, ``_rad`` radians,
``_rad_s`` rad/s, ``_1_s`` 1/s; ``[-]`` is dimensionless. :meth:`Config.param` gives the unit of
any key.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import yaml

from aprebot.params import Param, did_you_mean, describe_value
from aprebot.yamlpos import Located, ProblemsError, YamlFileError, display_path, load_yaml_file

__all__ = [
    "SCHEMA",
    "CONSTRAINTS",
    "Section",
    "Config",
    "ConfigError",
    "register_section",
    "load_config",
    "render_config",
    "render_defaults",
]


# --------------------------------------------------------------------------------------------
# Schema


@dataclass(frozen=True)
class Section:
    """A named group of parameters; ``params`` maps key name to :class:`Param` in file order."""

    name: str
    description: str
    params: dict[str, Param]


SCHEMA: dict[str, Section] = {}

_RESERVED = {"get", "has", "param", "source", "keys", "sections", "to_dict", "with_sets"}


def register_section(name: str, description: str, params: Sequence[Param]) -> None:
    """Add a section to :data:`SCHEMA`.

    Re-registering an identical section is a no-op; a different one under the same name raises
    ``ValueError``. Names must be identifiers and not clash with :class:`Config` methods; every
    parameter needs a valid default (it is what ``render_defaults`` writes).
    """
    if not name.isidentifier() or name.startswith("_") or name in _RESERVED:
        raise ValueError(f"section name {name!r} must be an identifier not in {sorted(_RESERVED)}")
    table: dict[str, Param] = {}
    for p in params:
        if not p.name.isidentifier() or p.name.startswith("_"):
            raise ValueError(f"{name}.{p.name}: key names must be identifiers")
        if p.name in table:
            raise ValueError(f"{name}.{p.name}: declared twice")
        problem = p.check(p.default)
        if problem:
            raise ValueError(f"{name}.{p.name}: default {problem}")
        table[p.name] = p
    section = Section(name, description, table)
    if name in SCHEMA:
        if SCHEMA[name] != section:
            raise ValueError(f"section '{name}' is already registered with different parameters")
        return
    SCHEMA[name] = section


def _f(name, default, unit, description, lo=None, hi=None, lo_open=False, hi_open=False):
    return Param(name, float, default, unit, description, lo, hi, lo_open, hi_open)


def _i(name, default, unit, description, lo=None, hi=None):
    return Param(name, int, default, unit, description, lo, hi)


def _v3(name, default, unit, description):
    """A list of three floats (an x, y, z or roll, pitch, yaw triple)."""
    return Param(name, list, list(default), unit, description, item_type=float, length=3)


register_section(
    "threat",
    "threat level of a track, Eq. 1 with closing speed c = max(0, -v_rel·d) (design.md §2)",
    [
        _f("alpha", 0.5, "-", "weight of the closing-speed term against the proximity prior", 0, 1),
        _f("gamma", 2.0, "-", "exponent of the proximity prior", lo=1),
        _f("r_safe_m", 1.0, "m", "proximity radius of the prior", lo=0, lo_open=True),
        _f("epsilon_m", 0.05, "m", "regulariser of the distance in Eq. 1", lo=0, lo_open=True),
        _f("ttc_epsilon_m_s", 0.001, "m/s",
           "regulariser of the closing speed in TTC = d/(c+eps)", lo=0, lo_open=True),
    ],
)
register_section(
    "beta",
    "β = g(T): blend of navigation and reflex commands, a = (1-β)·a_nav + β·a_reflex",
    [
        Param("schedule", str, "smoothstep", "-", "shape of g between the thresholds",
              choices=("smoothstep", "linear")),
        _f("threat_low", 0.25, "-", "threat at which β starts to rise from 0 (tuned in the simulator: see README)", lo=0),
        _f("threat_high", 0.6, "-", "threat at which β reaches 1", lo=0, lo_open=True),
    ],
)
register_section(
    "target",
    "target selection and switching hysteresis",
    [
        _f("engage_threat", 0.05, "-", "lowest LiDAR threat for a track to become the target", lo=0),
        _f("release_threat", 0.03, "-",
           "the target is released when its threat falls below this", lo=0),
        Param("switch_ticks", int, 3, "ticks",
              "ticks a challenger must hold a higher threat before the target switches", 1, 1000),
        _f("switch_margin", 0.1, "-",
           "relative margin the challenger's threat must exceed the target's by", lo=0),
    ],
)
register_section(
    "reorient",
    "active reorientation and camera tracking, ψ̇ = sat(k_ψ·[T^L_max − T^C]₊·wrap(φ − ψ))",
    [
        _f("k_psi", 6.0, "rad/s per rad", "yaw-rate gain per unit threat gap", lo=0, lo_open=True),
        _f("max_yaw_rate_rad_s", 2.0, "rad/s", "yaw-rate saturation", 0, 6, lo_open=True),
        _f("track_gain_1_s", 1.5, "1/s",
           "gain keeping the target centred while the camera has it", lo=0),
        _f("track_deadband_rad", 0.05, "rad",
           "bearing error under which tracking does not turn", lo=0),
        _f("heading_gain_1_s", 2.0, "1/s", "constant heading gain used when reorientation ignores "
           "threat (w/o threat ablation)", lo=0, lo_open=True),
    ],
)
register_section(
    "retreat",
    "navigation-based retreat, v = (k_r_min + (k_r_max − k_r_min)·g(T))·(p_R − p_O)/‖·‖",
    [
        _f("threat_on", 0.15, "-", "fused threat at which retreat engages", lo=0),
        _f("threat_off", 0.10, "-", "fused threat under which an engaged retreat stops", lo=0),
        _f("k_r_min_m_s", 0.3, "m/s", "retreat speed at β = 0", lo=0),
        _f("k_r_max_m_s", 1.0, "m/s", "retreat speed at β = 1", lo=0),
        _f("max_speed_m_s", 1.0, "m/s", "retreat speed limit", 0, 3, lo_open=True),
    ],
)
register_section(
    "reflex",
    "reflex evasion: the policy and its trigger",
    [
        Param("policy", str, "analytic_sidestep", "-",
              "reflex policy name (checked against the reflex registry)"),
        _f("trigger_beta", 0.3, "-",
           "β at which the reflex counts as triggered (behaviour 'reflex')", 0, 1),
        _f("max_speed_m_s", 1.0, "m/s",
           "reflex speed limit (the walking policy sidesteps at about 1 m/s)", 0, 3, lo_open=True),
        _f("away_fraction", 0.3, "-", "share of the reflex step directed away from the obstacle "
           "rather than sideways", 0, 1),
    ],
)
register_section(
    "ttc_rule",
    "the fixed time-to-contact rule of the 'w/o threat' ablation",
    [
        _f("engage_ttc_s", 5.0, "s", "TTC under which a track becomes the target", lo=0, lo_open=True),
        _f("retreat_ttc_s", 3.0, "s", "TTC under which the robot retreats", lo=0, lo_open=True),
        _f("retreat_off_ttc_s", 4.0, "s", "TTC over which an engaged retreat stops",
           lo=0, lo_open=True),
        _f("reflex_ttc_s", 1.0, "s", "TTC under which the reflex takes over (β = 1)",
           lo=0, lo_open=True),
        _f("retreat_speed_m_s", 0.5, "m/s", "fixed retreat speed", lo=0, lo_open=True),
    ],
)
register_section(
    "inputs",
    "sanity limits on perception inputs; bad tracks are dropped and logged",
    [
        _f("max_track_speed_m_s", 30.0, "m/s", "tracks faster than this are treated as corrupt",
           lo=0, lo_open=True),
        _f("max_track_range_m", 50.0, "m", "tracks farther than this are ignored",
           lo=0, lo_open=True),
    ],
)
register_section(
    "logging",
    "structured decision log (structlog)",
    [
        Param("level", str, "warning", "-", "lowest level written to the decision log",
              choices=("debug", "info", "warning", "error")),
        Param("json", bool, False, "-", "JSON lines instead of key=value text"),
    ],
)

# The robot, sensor, simulator and mission sections register themselves on import.
from aprebot import config_world as _config_world  # noqa: E402,F401  (needs register_section)
from aprebot import config_perception as _config_perception  # noqa: E402,F401
from aprebot import config_camera as _config_camera  # noqa: E402,F401

_OPS = {"<": operator.lt, "<=": operator.le}

#: Cross-field constraints ``(a, op, b)`` meaning ``a op b``, checked after all layers.
CONSTRAINTS: list[tuple[str, str, str]] = [
    ("beta.threat_low", "<", "beta.threat_high"),
    ("retreat.k_r_min_m_s", "<=", "retreat.k_r_max_m_s"),
    ("retreat.threat_off", "<=", "retreat.threat_on"),
    ("ttc_rule.retreat_ttc_s", "<=", "ttc_rule.retreat_off_ttc_s"),
    ("target.release_threat", "<=", "target.engage_threat"),
    ("ttc_rule.reflex_ttc_s", "<", "ttc_rule.retreat_ttc_s"),
    ("ttc_rule.retreat_ttc_s", "<=", "ttc_rule.engage_ttc_s"),
    ("lidar_tracking.ground_cut_m", "<", "lidar_tracking.roi_height_m"),
    ("lidar_tracking.radius_min_m", "<=", "lidar_tracking.radius_max_m"),
    ("lidar_tracking.dbscan_eps_m", "<", "lidar_tracking.max_cluster_size_m"),
]


# --------------------------------------------------------------------------------------------
# Errors


class ConfigError(ProblemsError):
    """All problems found while loading; ``messages`` lists them, ``str()`` joins them by lines."""


class _UnknownKey(KeyError):
    """KeyError whose ``str()`` is the plain message (KeyError's own repr-quotes it)."""

    def __str__(self) -> str:
        return str(self.args[0])


def _unknown_key_text(dotted: str, keys: Sequence[str]) -> str:
    return f"unknown key '{dotted}'{did_you_mean(dotted, list(keys))}"


# --------------------------------------------------------------------------------------------
# The loaded configuration


class _SectionView:
    """Read-only attribute view of one section: ``cfg.threat.alpha``."""

    __slots__ = ("_name", "_values")

    def __init__(self, name: str, values: Mapping[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", MappingProxyType(dict(values)))

    def __getattr__(self, key: str) -> Any:
        if key.startswith("__"):
            raise AttributeError(key)
        try:
            return self._values[key]
        except KeyError:
            dotted = [f"{self._name}.{k}" for k in self._values]
            raise AttributeError(_unknown_key_text(f"{self._name}.{key}", dotted)) from None

    def __getitem__(self, key: str) -> Any:
        try:
            return self._values[key]
        except KeyError:
            dotted = [f"{self._name}.{k}" for k in self._values]
            raise _UnknownKey(_unknown_key_text(f"{self._name}.{key}", dotted)) from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"config section '{self._name}' is read-only")

    def __contains__(self, key: object) -> bool:
        return key in self._values

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"<config {self._name}: {body}>"


class Config:
    """An immutable, validated configuration.

    Values are stored coerced by :meth:`Param.coerce` (floats as ``float`` even when written as
    integers, lists as tuples), in the units :meth:`param` declares. ``source(key)`` tells which
    layer set each value.
    """

    __slots__ = ("_params", "_values", "_sources", "_layers")

    def __init__(
        self,
        params: Mapping[str, Param],
        values: Mapping[str, Any],
        sources: Mapping[str, str],
        layers: Mapping[str, int],
    ):
        order = list(params)
        object.__setattr__(self, "_params", MappingProxyType(dict(params)))
        object.__setattr__(self, "_values", MappingProxyType({k: values[k] for k in order}))
        object.__setattr__(self, "_sources", MappingProxyType({k: sources[k] for k in order}))
        object.__setattr__(self, "_layers", MappingProxyType({k: layers[k] for k in order}))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Config is immutable; use with_sets() for a changed copy")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Config is immutable")

    def __reduce__(self):
        return (Config, (dict(self._params), dict(self._values), dict(self._sources),
                         dict(self._layers)))

    def _require(self, dotted: str) -> None:
        if dotted not in self._values:
            raise _UnknownKey(_unknown_key_text(dotted, list(self._values)))

    def get(self, dotted: str) -> Any:
        """The value of ``section.key``; an unknown key raises ``KeyError`` with a suggestion."""
        self._require(dotted)
        return self._values[dotted]

    def has(self, dotted: str) -> bool:
        """Whether ``section.key`` is a key of this configuration."""
        return dotted in self._values

    __contains__ = has

    def param(self, dotted: str) -> Param:
        """The declaration (type, unit, range, description) of ``section.key``."""
        self._require(dotted)
        return self._params[dotted]

    def source(self, dotted: str) -> str:
        """Where the value came from: ``FILE:LINE:COL`` or ``--set key=value``."""
        self._require(dotted)
        return self._sources[dotted]

    def keys(self) -> list[str]:
        """All dotted keys in schema order."""
        return list(self._values)

    def sections(self) -> list[str]:
        """Section names in schema order."""
        return list(dict.fromkeys(k.split(".", 1)[0] for k in self._values))

    def to_dict(self) -> dict:
        """Nested plain dict ``{section: {key: value}}``; tuples become lists."""
        out: dict[str, dict[str, Any]] = {}
        for dotted, value in self._values.items():
            section, key = dotted.split(".", 1)
            out.setdefault(section, {})[key] = list(value) if isinstance(value, tuple) else value
        return out

    def with_sets(self, sets: Sequence[str]) -> "Config":
        """A copy with ``dotted.key=value`` overrides applied (validated as in :func:`load_config`)."""
        builder = _Builder(dict(self._params))
        builder.values.update(self._values)
        builder.sources.update(self._sources)
        builder.layers.update(self._layers)
        builder.layer = max(self._layers.values(), default=0)
        for s in sets:
            builder.apply_set(s)
        return builder.finish()

    def __getattr__(self, section: str) -> _SectionView:
        if section.startswith("_"):
            raise AttributeError(section)
        prefix = section + "."
        values = {k[len(prefix):]: v for k, v in self._values.items() if k.startswith(prefix)}
        if not values:
            raise AttributeError(f"unknown section '{section}'{did_you_mean(section, self.sections())}")
        return _SectionView(section, values)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Config) and dict(self._values) == dict(other._values)

    def __hash__(self) -> int:
        return hash(tuple(self._values.items()))

    def __repr__(self) -> str:
        return f"<Config {len(self._values)} keys in {len(self.sections())} sections>"


# --------------------------------------------------------------------------------------------
# Loading


def _number_hint(param: Param, value: Any) -> str:
    """PyYAML reads ``1e-3`` (no dot) as a string; say so when a number was wanted."""
    if param.type in (int, float) and isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return ""
        return f" (YAML reads {value} as a string; write it with a dot, e.g. 1.0e-3)"
    return ""


class _Builder:
    """Accumulates layers, values, sources and error messages for one load."""

    def __init__(self, params: dict[str, Param]):
        self.params = params
        self.sections: dict[str, list[str]] = {}
        for dotted in params:
            s, k = dotted.split(".", 1)
            self.sections.setdefault(s, []).append(k)
        self.values: dict[str, Any] = {}
        self.sources: dict[str, str] = {}
        self.layers: dict[str, int] = {}
        self.rejected: set[str] = set()
        self.errors: list[str] = []
        self.layer = -1

    def _set(self, dotted: str, raw: Any, where: str, prefix: str) -> None:
        param = self.params[dotted]
        problem = param.check(raw)
        if problem:
            self.errors.append(f"{prefix}: {dotted}: {problem}{_number_hint(param, raw)}")
            self.rejected.add(dotted)
            return
        self.values[dotted] = param.coerce(raw)
        self.sources[dotted] = where
        self.layers[dotted] = self.layer

    def apply_file(self, path: str | Path, base: bool) -> None:
        self.layer += 1
        shown = display_path(path)
        try:
            doc = load_yaml_file(shown)
        except YamlFileError as exc:
            self.errors.append(str(exc))
            if base:
                self.rejected.update(self.params)  # no "missing key" noise after a broken base
            return
        seen = self._apply_doc(doc, base)
        if base:
            for dotted, param in self.params.items():
                if dotted not in seen and dotted not in self.rejected:
                    self.errors.append(
                        f"{shown}: missing key '{dotted}' ([{param.unit}] {param.description})"
                    )

    def _apply_doc(self, doc: Located, base: bool) -> set[str]:
        seen: set[str] = set()
        data = doc.data
        if data is None and not base:
            return seen  # an overlay of only comments changes nothing
        if not isinstance(data, dict):
            found = "an empty document" if data is None else describe_value(data)
            self.errors.append(f"{doc.mark(())}: top level must be a mapping of sections, "
                               f"found {found}")
            self.rejected.update(self.params)
            return seen
        for sec, body in data.items():
            sec_name = str(sec)
            if sec_name not in self.sections:
                self.errors.append(f"{doc.key_mark((sec,))}: unknown section '{sec_name}'"
                                   f"{did_you_mean(sec_name, list(self.sections))}")
                continue
            if body is None:
                continue  # a section whose keys are all commented out
            if not isinstance(body, dict):
                self.errors.append(f"{doc.mark((sec,))}: section '{sec_name}' must be a mapping "
                                   f"of keys, found {describe_value(body)}")
                self.rejected.update(f"{sec_name}.{k}" for k in self.sections[sec_name])
                continue
            for key, raw in body.items():
                dotted = f"{sec_name}.{key}"
                if dotted not in self.params:
                    siblings = [f"{sec_name}.{k}" for k in self.sections[sec_name]]
                    hint = did_you_mean(dotted, siblings) or did_you_mean(dotted, list(self.params))
                    self.errors.append(f"{doc.key_mark((sec, key))}: unknown key '{dotted}'{hint}")
                    continue
                seen.add(dotted)
                mark = str(doc.mark((sec, key)))
                self._set(dotted, raw, mark, mark)
        return seen

    def apply_set(self, text: str) -> None:
        self.layer += 1
        prefix = f"--set {text}"
        key, eq, value_text = text.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not eq or not key or len(parts) < 2 or not all(parts):
            self.errors.append(f"{prefix}: expected dotted.key=value")
            return
        if key not in self.params:
            self.errors.append(f"{prefix}: {_unknown_key_text(key, list(self.params))}")
            return
        try:
            raw = yaml.safe_load(value_text)
        except yaml.YAMLError as exc:
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            self.errors.append(f"{prefix}: {key}: cannot read value {value_text!r} as YAML: "
                               f"{problem}")
            self.rejected.add(key)
            return
        self._set(key, raw, prefix, prefix)

    def _check_constraints(self) -> None:
        for a, op, b in CONSTRAINTS:
            if a not in self.params or b not in self.params:
                continue
            if {a, b} & self.rejected or a not in self.values or b not in self.values:
                continue  # already reported, or the effective value is unknown
            va, vb = self.values[a], self.values[b]
            if _OPS[op](va, vb):
                continue
            later = a if self.layers[a] > self.layers[b] else b

            def show(k: str, v: Any) -> str:
                shown = describe_value(v)
                return f"{k} ({shown})" if k == later else f"{k} ({shown}, from {self.sources[k]})"

            self.errors.append(f"{self.sources[later]}: {show(a, va)} must be {op} {show(b, vb)}")

    def finish(self) -> Config:
        self._check_constraints()
        if self.errors:
            raise ConfigError(self.errors)
        return Config(self.params, self.values, self.sources, self.layers)


def _flat_schema() -> dict[str, Param]:
    return {f"{s.name}.{k}": p for s in SCHEMA.values() for k, p in s.params.items()}


def load_config(
    files: Sequence[str | Path] = (),
    sets: Sequence[str] = (),
    base: str | Path | None = None,
) -> Config:
    """Load ``base`` (default ``config/default.yaml``), then each overlay file, then each ``--set``.

    The base must define every schema key; overlays may be partial. ``sets`` are
    ``dotted.key=value`` strings whose value is read with ``yaml.safe_load``. All problems of all
    layers are raised together as one :class:`ConfigError`.
    """
    if isinstance(files, (str, Path)):
        files = [files]
    if isinstance(sets, str):
        sets = [sets]
    if base is None:
        from aprebot.paths import default_config_path

        base = default_config_path()
    builder = _Builder(_flat_schema())
    builder.apply_file(base, base=True)
    for f in files:
        builder.apply_file(f, base=False)
    for s in sets:
        builder.apply_set(s)
    return builder.finish()


# --------------------------------------------------------------------------------------------
# Rendering


def _scalar(value: Any) -> str:
    """One value as YAML flow text that reads back to the same value."""
    if isinstance(value, tuple):
        value = list(value)
    text = yaml.safe_dump(value, default_flow_style=True, allow_unicode=True, width=10_000)
    return text.removesuffix("\n").removesuffix("\n...").strip()


_COMMENT_COLUMN = 41  #: where the comments of a rendered config start


def _render(rows_by_section: list[tuple[Section, list[tuple[str, str]]]], header: list[str]) -> str:
    lines = list(header)
    # comments line up in one column, except after the rare key whose value is too long for it
    width = max((len(kv) for _, rows in rows_by_section for kv, _ in rows if len(kv) <= _COMMENT_COLUMN - 2),
                default=0) + 2
    for section, rows in rows_by_section:
        lines += ["", f"# {section.description}", f"{section.name}:"]
        lines += [f"{kv.ljust(width)}{'' if len(kv) < width else '  '}# {comment}".rstrip() for kv, comment in rows]
    return "\n".join(lines) + "\n"


def render_config(cfg: Config) -> str:
    """YAML text of the effective config; each key line ends ``# [unit] description (from SRC)``."""
    groups: list[tuple[Section, list[tuple[str, str]]]] = []
    for name in cfg.sections():
        rows = []
        for dotted in cfg.keys():
            if not dotted.startswith(name + "."):
                continue
            p = cfg.param(dotted)
            kv = f"  {dotted.split('.', 1)[1]}: {_scalar(cfg.get(dotted))}"
            rows.append((kv, f"[{p.unit}] {p.description} (from {cfg.source(dotted)})"))
        section = SCHEMA.get(name) or Section(name, "", {})
        groups.append((section, rows))
    return _render(groups, ["# effective APREBot configuration (aprebot config show)"])


_DEFAULTS_HEADER = [
    "# APREBot controller configuration: every parameter the controller reads, with its unit.",
    "#",
    "# This file is loaded and validated at start: every key must be present here, and an",
    "# unknown key, a wrong type or an out-of-range value is refused with FILE:LINE:COL.",
    "# Do not edit it to tune a run; override instead, later layers winning:",
    "#   aprebot ... --config mine.yaml          # a partial file with only the keys you change",
    "#   aprebot ... --set threat.alpha=0.4      # one key, the value read as YAML",
    "# Each line reads `key: value  # [unit] description`; [-] means dimensionless.",
]


def render_defaults() -> str:
    """The text of ``config/default.yaml`` generated from :data:`SCHEMA` and the declared defaults."""
    groups = []
    for section in SCHEMA.values():
        rows = [(f"  {k}: {_scalar(p.default)}", f"[{p.unit}] {p.description}")
                for k, p in section.params.items()]
        groups.append((section, rows))
    return _render(groups, _DEFAULTS_HEADER)
