"""Typed section objects: ``cfg.threat`` is a frozen dataclass generated from the section's
:class:`aprebot.config.params.Param` declarations.

One class is generated per section (and per set of its keys that is loaded: a section spread
over a runtime file and a dormant wing's file holds only the runtime's keys), named after it
(``threat`` gives ``ThreatSettings``), its docstring the section's description, one field per
key in schema order, typed by ``Param.type`` (lists as tuples). Each field's metadata holds its
``Param`` (unit, range, description). Instances are immutable, hashable and picklable, and
``dataclasses.replace(cfg.threat, alpha=0.3)`` gives a changed copy (not validated: the loader
validates, ``Config.with_sets`` for a validated copy). Besides attributes, ``section[key]`` and
``key in section`` work; an unknown key raises with a did-you-mean.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from aprebot.config.params import Param
from aprebot.config.schema import SCHEMA, unknown_key_text

__all__ = ["section_class", "section_object", "is_section"]

_ANNOTATIONS = {float: float, int: int, bool: bool, str: str}

#: Generated classes by (section, ((key, type, item type), ...), description).
_CLASSES: dict[tuple, type] = {}


class UnknownKey(KeyError):
    """KeyError whose ``str()`` is the plain message (KeyError's own repr-quotes it)."""

    def __str__(self) -> str:
        return str(self.args[0])


def _class_name(section: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in section.split("_")) + "Settings"


def _annotation(param: Param) -> Any:
    if param.type is list:
        return tuple[_ANNOTATIONS.get(param.item_type, Any), ...]
    return _ANNOTATIONS.get(param.type, Any)


class _SectionBase:
    """Methods every generated section class shares (see the module docstring)."""

    __slots__ = ()
    _section: str = ""

    def __getattr__(self, key: str) -> Any:
        if key.startswith("__"):
            raise AttributeError(key)
        raise AttributeError(self._unknown(key))

    def __getitem__(self, key: str) -> Any:
        if key in self.__dataclass_fields__:
            return getattr(self, key)
        raise UnknownKey(self._unknown(key))

    def __contains__(self, key: object) -> bool:
        return key in self.__dataclass_fields__

    def _unknown(self, key: str) -> str:
        dotted = [f"{self._section}.{k}" for k in self.__dataclass_fields__]
        return unknown_key_text(f"{self._section}.{key}", dotted)

    def __reduce__(self):
        spec = tuple((f.name, f.metadata["param"]) for f in dataclasses.fields(self))
        return (_rebuild, (self._section, self.__doc__, spec, tuple(getattr(self, k) for k, _ in spec)))


def section_class(section: str, params: Mapping[str, Param], description: str | None = None) -> type:
    """The frozen dataclass of ``section`` holding the keys ``params`` (key name to Param, in
    order); generated once per section and set of keys. ``description`` defaults to the
    section's in the schema."""
    if description is None:
        known = SCHEMA.get(section)
        description = known.description if known is not None else f"The '{section}' settings."
    ident = (section, tuple((k, p.type, p.item_type) for k, p in params.items()), description)
    cls = _CLASSES.get(ident)
    if cls is None:
        fields = [(k, _annotation(p), dataclasses.field(metadata={"param": p})) for k, p in params.items()]
        cls = dataclasses.make_dataclass(_class_name(section), fields, bases=(_SectionBase,), frozen=True,
                                         slots=True, namespace={"_section": section})
        cls.__doc__ = description
        cls.__module__ = __name__
        _CLASSES[ident] = cls
    return cls


def section_object(section: str, params: Mapping[str, Param], values: Mapping[str, Any]) -> Any:
    """An instance of :func:`section_class` holding ``values`` (key name to value)."""
    return section_class(section, params)(**{k: values[k] for k in params})


def is_section(obj: Any) -> bool:
    """Whether ``obj`` is a generated section object."""
    return isinstance(obj, _SectionBase)


def _rebuild(section: str, description: str, spec: tuple, values: tuple) -> Any:
    params = dict(spec)
    return section_class(section, params, description)(*values)
