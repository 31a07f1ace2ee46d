"""The ``KEY=VALUE[,KEY=VALUE...]`` text of a trial's perturbation specs (``--faults``,
``--dynamics``): one parser and the canonical text, shared by
:class:`aprebot_sim.sensors.faults.FaultSpec` and :class:`aprebot_sim.world.dynamics.DynamicsSpec`."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Callable

__all__ = ["parse_pairs", "SpecText"]


def parse_pairs(text: str, keys: tuple[str, ...], allowed: Callable[[str], str], error: type, flag: str,
                noun: str = "key") -> dict[str, float]:
    """``{key: value}`` of ``text`` (blank: empty). An empty entry, an unknown key (named a
    ``noun``), a missing '=', a key given twice, a value that is not a finite number each raise
    ``error`` with one line starting ``flag:`` naming the key and value (``allowed(key)``: its
    range in words). Ranges are the spec class's to check."""
    text = str(text).strip()
    vals: dict[str, float] = {}
    if not text:
        return vals
    for part in (p.strip() for p in text.split(",")):
        if not part:
            raise error(f"{flag}: empty entry in {text!r} (expected KEY=VALUE[,KEY=VALUE...])")
        key, sep, value = (s.strip() for s in part.partition("="))
        if key not in keys:
            raise error(f"{flag}: unknown {noun} {key!r}; known: {', '.join(keys)}")
        if not sep or not value:
            raise error(f"{flag}: {key} needs a value, as {key}=VALUE (allowed: {allowed(key)})")
        if key in vals:
            raise error(f"{flag}: {key} is given twice in {text!r}")
        try:
            number = float(value)
        except ValueError:
            raise error(f"{flag}: {key}={value!r} is not a number (allowed: {allowed(key)})") from None
        if not math.isfinite(number):
            raise error(f"{flag}: {key}={value} is not a finite number (allowed: {allowed(key)})")
        vals[key] = number
    return vals


class SpecText:
    """The canonical text of a frozen dataclass spec whose fields are its keys (defaults: none)."""

    def changed(self) -> dict:
        """The keys that differ from their defaults, with their values, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) != f.default}

    def to_text(self) -> str:
        """The canonical text of the changed keys (field order, ``%g`` values; '' for none):
        ``parse(s.to_text()) == s`` up to ``%g`` rounding."""
        return ",".join(f"{k}={v:g}" for k, v in self.changed().items())

    def slug(self) -> str:
        """A filesystem-safe tag of :meth:`to_text` (for folder names)."""
        return self.to_text().replace(",", "_").replace("=", "")
