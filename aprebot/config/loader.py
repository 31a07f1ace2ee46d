"""Loading a configuration: the defaults files, overlay files and ``--set`` overrides, validated.

:func:`load_config` reads ``config/default.yaml`` (and the defaults file of each installed wing,
such as ``config/sim.yaml``), then each overlay, then each ``--set``; every problem of every layer
is collected and raised together as one :class:`ConfigError`.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence


from aprebot.config.params import Param, did_you_mean, describe_value
from aprebot.config.schema import (_OPS, CONSTRAINTS, DEFAULTS_FILE, MOVED_KEYS, RENAMED, SCHEMA, defaults_files,
                                   discover, dormant_keys, flat_schema, renamed_text, unknown_key_text)
from aprebot.config.sections import UnknownKey, section_object
from aprebot.config.yamlpos import (Located, ProblemsError, YamlFileError, display_path, load_yaml_file,
                                    load_yaml_text)

__all__ = ["Config", "ConfigError", "load_config"]


# --------------------------------------------------------------------------------------------
# Errors


class ConfigError(ProblemsError):
    """All problems found while loading; ``messages`` lists them, ``str()`` joins them by lines."""


# --------------------------------------------------------------------------------------------
# The loaded configuration


class Config:
    """An immutable, validated configuration.

    Values are stored coerced by :meth:`Param.coerce` (floats as ``float`` even when written as
    integers, lists as tuples), in the units :meth:`param` declares. ``source(key)`` tells which
    layer set each value. ``cfg.<section>`` is the section's typed, frozen settings object
    (:mod:`aprebot.config.sections`): ``cfg.threat.alpha``.
    """

    __slots__ = ("_params", "_values", "_sources", "_layers", "_sections")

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
        by_section: dict[str, dict[str, Param]] = {}
        for dotted, param in self._params.items():
            by_section.setdefault(dotted.split(".", 1)[0], {})[dotted.split(".", 1)[1]] = param
        sections = {name: section_object(name, table, {k: self._values[f"{name}.{k}"] for k in table})
                    for name, table in by_section.items()}
        object.__setattr__(self, "_sections", MappingProxyType(sections))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Config is immutable; use with_sets() for a changed copy")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Config is immutable")

    def __reduce__(self):
        return (Config, (dict(self._params), dict(self._values), dict(self._sources),
                         dict(self._layers)))

    def _require(self, dotted: str) -> None:
        if dotted not in self._values:
            raise UnknownKey(unknown_key_text(dotted, list(self._values)))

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
        return list(self._sections)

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

    def with_values(self, values: Mapping[str, Any], source: str) -> "Config":
        """A copy with the dotted keys of ``values`` set to those values (already typed, e.g. a tree
        node's parameters), each checked by its :class:`Param`, their source ``source``; ``self``
        when every value is already the one it holds. :class:`ConfigError` names a bad key or value."""
        problems = []
        changed: dict[str, Any] = {}
        for dotted, value in values.items():
            if dotted not in self._params:
                problems.append(f"{source}: {unknown_key_text(dotted, list(self._params))}")
                continue
            try:
                coerced = self._params[dotted].coerce(value)
            except ValueError as exc:
                problems.append(f"{source}: {dotted}: {exc}")
                continue
            if coerced != self._values[dotted]:
                changed[dotted] = coerced
        if problems:
            raise ConfigError(problems)
        if not changed:
            return self
        layer = max(self._layers.values(), default=0) + 1
        return Config(self._params, {**self._values, **changed},
                      {**self._sources, **{k: source for k in changed}}, {**self._layers, **{k: layer for k in changed}})

    def __getattr__(self, section: str) -> Any:
        if section.startswith("_"):
            raise AttributeError(section)
        try:
            return self._sections[section]
        except KeyError:
            raise AttributeError(f"unknown section '{section}'{did_you_mean(section, self.sections())}") from None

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

    def __init__(self, params: dict[str, Param], dormant: frozenset[str] = frozenset()):
        self.params = params
        self.dormant = dormant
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
        if dotted in self.dormant:
            return  # checked, but a wing that is not installed reads nothing
        self.values[dotted] = param.coerce(raw)
        self.sources[dotted] = where
        self.layers[dotted] = self.layer

    def apply_file(self, path: str | Path, base: bool, owned: Sequence[str] = ()) -> None:
        """One file; a ``base`` (defaults) file must hold every key of ``owned``."""
        self.layer += 1
        shown = display_path(path)
        try:
            doc = load_yaml_file(shown)
        except YamlFileError as exc:
            self.errors.append(str(exc))
            if base:
                self.rejected.update(owned)  # no "missing key" noise after a broken base
            return
        seen = self._apply_doc(doc, base)
        if base:
            for dotted in owned:
                if dotted not in seen and dotted not in self.rejected:
                    param = self.params[dotted]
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
            self.rejected.update(k for k in self.params if k not in self.dormant)
            return seen
        for sec, body in data.items():
            sec_name = str(sec)
            if sec_name not in self.sections and isinstance(body, dict) and any(
                    f"{sec_name}.{key}" in RENAMED for key in body):
                for key in body:  # a section that is gone: each renamed key names its new name
                    dotted = f"{sec_name}.{key}"
                    text = renamed_text(dotted) if dotted in RENAMED else f"unknown key '{dotted}'"
                    self.errors.append(f"{doc.key_mark((sec, key))}: {text}")
                continue
            if sec_name not in self.sections:
                moved = sorted({v.split(".")[0] for k, v in MOVED_KEYS.items() if k.startswith(f"{sec_name}.")})
                hint = (f": its keys moved to the section '{moved[0]}' (one speed envelope for the simulator and the "
                        "robot)" if moved else did_you_mean(sec_name, list(self.sections)))
                self.errors.append(f"{doc.key_mark((sec,))}: unknown section '{sec_name}'{hint}")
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
                    known = dotted in MOVED_KEYS or dotted in RENAMED
                    text = unknown_key_text(dotted, []) if known else f"unknown key '{dotted}'{hint}"
                    self.errors.append(f"{doc.key_mark((sec, key))}: {text}")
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
            self.errors.append(f"{prefix}: {unknown_key_text(key, list(self.params))}")
            return
        try:  # the loader of files (bounded: no aliases), not yaml.safe_load
            raw = load_yaml_text(value_text, "--set").data
        except YamlFileError as exc:
            problem = exc.message.removeprefix("YAML error: ")
            self.errors.append(f"{prefix}: {key}: cannot read value {value_text!r} as YAML: "
                               f"{problem}")
            self.rejected.add(key)
            return
        self._set(key, raw, prefix, prefix)

    def _check_constraints(self) -> None:
        for a, op, b in CONSTRAINTS:
            if a not in self.params or b not in self.params or {a, b} & self.dormant:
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
        live = {k: p for k, p in self.params.items() if k not in self.dormant}
        return Config(live, self.values, self.sources, self.layers)


def _owned_keys(defaults: str) -> list[str]:
    """The active dotted keys whose values ``config/<defaults>`` must hold."""
    dormant = dormant_keys()
    return [f"{s.name}.{k}" for s in SCHEMA.values() for k in s.keys_in(defaults)
            if f"{s.name}.{k}" not in dormant]


def load_config(
    files: Sequence[str | Path] = (),
    sets: Sequence[str] = (),
    base: str | Path | None = None,
) -> Config:
    """Load the defaults, then each overlay file, then each ``--set``.

    The defaults are ``base`` (default ``config/default.yaml``) for the runtime's keys, then the
    defaults file beside it of each installed wing (``config/sim.yaml``, the simulator's keys);
    each must define every key it owns, while overlays may be partial. ``sets`` are
    ``dotted.key=value`` strings whose value is read as YAML (as the files are). All problems of
    all layers are raised together as one :class:`ConfigError`.
    """
    from aprebot.paths import config_dir

    discover()
    if isinstance(files, (str, Path)):
        files = [files]
    if isinstance(sets, str):
        sets = [sets]
    builder = _Builder(flat_schema(), dormant_keys())
    for name in defaults_files():
        path = base if name == DEFAULTS_FILE and base is not None else config_dir() / name
        builder.apply_file(path, base=True, owned=_owned_keys(name))
    for f in files:
        builder.apply_file(f, base=False)
    for s in sets:
        builder.apply_set(s)
    return builder.finish()
