"""The scenario file schema: keys, units, physical ranges and defaults (:data:`FIELDS`),
value distributions (:class:`Dist`) and the validating parser behind :mod:`aprebot_sim.scenarios.catalog`.

A value is a constant, ``{uniform: [lo, hi]}`` or ``{choice: [a, b, ...], p: [...]}`` (``p``
optional; an option of a number field may itself be a ``{uniform: [lo, hi]}``). The parser
collects every problem of a file as ``FILE:LINE:COL: field: message`` (positions from
:mod:`aprebot.config.yamlpos`), raised together as one :class:`ScenarioError`. Pure data: no mujoco.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from aprebot.config.params import REQUIRED, Param, describe_value, did_you_mean
from aprebot.config.yamlpos import Located, ProblemsError, display_path
from aprebot_sim.actors.obstacles import Human

__all__ = ["FIELDS", "CLUTTER_MIN_CLEARANCE_M", "ScenarioError", "Dist", "EntrySpec", "Parser",
           "schema_table"]

CLUTTER_MIN_CLEARANCE_M = 0.6  #: clutter never lies closer than this to the robot's start (m)


def _n(name, unit, lo, hi, desc, default=REQUIRED, lo_open=False):
    return Param(name, float, default, unit, desc, lo, hi, lo_open=lo_open)


def _b(name, desc, default=False):
    return Param(name, bool, default, "-", desc)


_DIR = _n("direction_deg", "deg", -360, 360, "bearing of the start from the robot's heading")
_START = _n("start_s", "s", 0, 60, "time it starts moving", 0.0)
_AIM = _n("aim_offset_m", "m", -1.5, 1.5, "lateral miss of the path (+ left of the line from "
          "the start to the robot, seen from the start)", 0.0)
_MISS = _n("miss_m", "m", 2.0, 20, "closest approach of the path to the robot's start")
_SIDE = Param("side", str, REQUIRED, "-", "side of the robot the path passes, seen from the "
              "start", choices=("left", "right"))
_THROWER = _b("thrower", "a person stands still where it is thrown or poked from, holding it until the "
              "release (aprebot_sim.actors.obstacles.Thrower)", True)
_KIND_FIELDS = {
    "human": [
        _DIR, _n("distance_m", "m", 1.0, 30, "distance of the start from the robot"), _START,
        _n("speed_m_s", "m/s", 0, 3, "walking speed", lo_open=True),
        _b("accelerate", "speeds up suddenly (over 0.3 s) on the way"),
        _n("speed_gain_m_s", "m/s", 0, 3, "speed added by the acceleration", 1.0, lo_open=True),
        _n("accel_distance_m", "m", 0, 20, "distance before the aim point where it speeds up "
           "(without a pause)", 2.5),
        _n("pause_s", "s", 0, 30, "how long it stands still pause_distance_m before the aim point (0: no "
           "pause); then it walks on, with accelerate at speed_m_s + speed_gain_m_s (a lunge)", 0.0),
        _n("pause_distance_m", "m", 0, 20, "distance before the aim point where it stops (with pause_s > 0)",
           2.0),
        _n("height_m", "m", 1.0, 2.2, "height", 1.7),
        _n("radius_m", "m", 0.1, 0.45, "radius of the body capsule", 0.25),
    ],
    "ball": [
        _DIR, _n("distance_m", "m", 1.0, 30, "distance of the launch point from the robot"),
        _START, _n("speed_m_s", "m/s", 1.0, 15, "horizontal speed"),
        _n("launch_height_m", "m", 0.2, 3.0, "height of the ball's centre at launch", 1.2),
        _n("aim_height_m", "m", 0.05, 2.0, "height of the centre passing the aim point", 0.3),
        _n("radius_m", "m", 0.03, 0.3, "ball radius", 0.11),
        _n("restitution", "-", 0, 0.95, "vertical restitution of a bounce", 0.6),
        _THROWER,
    ],
    "stick": [
        _DIR, _n("distance_m", "m", 0.3, 10, "distance of the tip's start from the robot"),
        _START, _n("speed_m_s", "m/s", 0, 5, "poking speed of the tip", lo_open=True),
        _n("height_m", "m", 0.05, 1.5, "height of the shaft (leg 0.15-0.3, body 0.3-0.45)"),
        _n("stroke_m", "m", 0, 1.5, "how far past the aim point the tip goes", 0.3),
        _b("retract", "pulls back to its start after 0.5 s at full stroke"),
        _n("length_m", "m", 0.3, 3.0, "shaft length", 1.2),
        _n("radius_m", "m", 0.005, 0.1, "shaft radius", 0.02),
        _THROWER,
    ],
}
_BOX_FIELDS = [
    _n("direction_deg", "deg", -360, 360, "bearing of the box centre from the robot's heading"),
    _n("distance_m", "m", 0.3, 50, "distance of the box centre from the robot"),
    _n("length_m", "m", 0.05, 30, "extent along its own x axis"),
    _n("width_m", "m", 0.02, 30, "extent along its own y axis"),
    _n("height_m", "m", 0.05, 10.0, "height (it stands on the floor; walls of a hall up to 10 m)"),
    _n("yaw_deg", "deg", -360, 360, "yaw of its x axis from the robot's heading", 0.0),
]
_ROBOT_FIELDS = [
    _n("x_m", "m", -100, 100, "start x in W", 0.0), _n("y_m", "m", -100, 100, "start y in W", 0.0),
    _n("yaw_deg", "deg", -360, 360, "start heading in W (0 = +x)", 0.0),
]


def _fields(role: str, kind: str) -> dict[str, Param]:
    if role == "clutter":
        return {p.name: p for p in _BOX_FIELDS}
    rows = list(_KIND_FIELDS[kind])
    rows[3:3] = [_AIM] if role == "threat" else [_MISS, _SIDE]
    return {p.name: p for p in rows}


#: Schema table: (section, kind) -> {key: Param with unit, physical range, default, description}.
FIELDS: dict[tuple[str, str], dict[str, Param]] = {
    ("robot", ""): {p.name: p for p in _ROBOT_FIELDS},
    **{(s, k): _fields(r, k) for s, r in (("obstacles", "threat"), ("distractors", "distractor"))
       for k in _KIND_FIELDS},
    ("clutter", "box"): _fields("clutter", "box"),
}
_SECTIONS = {"obstacles": "threat", "distractors": "distractor", "clutter": "clutter"}
_TOP_KEYS = ("name", "description", "duration_s", "robot", *_SECTIONS)
_DURATION = _n("duration_s", "s", 0, 120, "trial length", lo_open=True)


def schema_table() -> str:
    """The scenario schema as text: one line per key with unit, range, default, description."""
    lines = [f"{'section.kind':<18} {'key':<17} {'unit':<5} {'range / choices':<22} "
             f"{'default':<8} description"]
    for (section, kind), params in FIELDS.items():
        for p in params.values():
            default = "required" if p.default is REQUIRED else describe_value(p.default)
            rng = p.expected().removeprefix("a number in ").removeprefix("a ")
            lines.append(f"{section + ('.' + kind if kind else ''):<18} {p.name:<17} {p.unit:<5} {rng:<22} "
                         f"{default:<8} {p.description}")
    return "\n".join(lines)


class ScenarioError(ProblemsError):
    """Every problem found; ``messages`` lists them (``FILE:LINE:COL: field: message``)."""


# --------------------------------------------------------------------------------------------
# Distributions


@dataclass(frozen=True)
class Dist:
    """A constant (``kind`` "const", ``value``), ``uniform`` on [lo, hi], or a ``choice`` among
    ``options`` (each a Dist) with probabilities ``p`` (None: equal)."""

    kind: str
    value: Any = None
    lo: float = 0.0
    hi: float = 0.0
    options: tuple["Dist", ...] = ()
    p: tuple[float, ...] | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        if self.kind == "const":
            return self.value
        if self.kind == "uniform":
            return float(rng.uniform(self.lo, self.hi))
        i = int(rng.choice(len(self.options), p=None if self.p is None else list(self.p)))
        return self.options[i].sample(rng)

    def bounds(self) -> tuple[float, float]:
        """Smallest and largest value a number field can take."""
        if self.kind == "const":
            return float(self.value), float(self.value)
        if self.kind == "uniform":
            return self.lo, self.hi
        b = [o.bounds() for o in self.options]
        return min(lo for lo, _ in b), max(hi for _, hi in b)

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is one this distribution can produce."""
        if self.kind == "const":
            return value == self.value
        if self.kind == "uniform":
            return self.lo <= value <= self.hi
        return any(o.contains(value) for o in self.options)


def _const(param: Param, value: Any) -> Dist:
    return Dist("const", float(value) if param.type is float else value)


# --------------------------------------------------------------------------------------------
# Parsing


def _label(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


@dataclass(frozen=True)
class EntrySpec:
    """One obstacle description: ``role`` threat/distractor/clutter, ``kind`` (human, ball,
    stick, box), every field's :class:`Dist` in schema order, and where it stands (``label``
    like ``obstacles[0]``, ``where`` ``FILE:LINE:COL``)."""

    role: str
    kind: str
    fields: dict[str, Dist]
    label: str
    where: str


class Parser:
    """One file: walks it, collects every problem, builds the entries."""

    def __init__(self, loc: Located):
        self.loc = loc
        self.errors: list[str] = []

    def err(self, path: tuple, message: str, key: bool = False, at: tuple | None = None) -> None:
        """Report ``message`` for the field at ``path``, marked there (or at ``at``)."""
        where = at if at is not None else path
        mark = self.loc.key_mark(where) if key else self.loc.mark(where)
        self.errors.append(f"{mark}: {_label(path)}: {message}" if path else f"{mark}: {message}")

    def missing(self, container: tuple, key: str, what: str) -> None:
        self.err(container + (key,), f"missing ({what})", at=container)

    def unknown(self, path: tuple, allowed: Sequence[str], what: str = "", hint: str = "") -> None:
        hint = did_you_mean(str(path[-1]), list(allowed)) or hint
        self.err(path, f"unknown key{what}{hint} (allowed: {', '.join(allowed)})", key=True)

    def field_set(self, params: dict[str, Param], raw: dict, path: tuple,
                  what: str = "", hint=lambda key: "") -> dict[str, Dist] | None:
        """Every field of a mapping as a Dist in schema order (defaults filled in); None on error."""
        out: dict[str, Dist | None] = {}
        for key, value in raw.items():
            if key == "kind" and what:
                continue
            if key not in params:
                self.unknown(path + (key,), (["kind"] if what else []) + list(params), what, hint(key))
                continue
            out[key] = self.dist(params[key], value, path + (key,))
        for name, p in params.items():
            if name not in out:
                if p.default is REQUIRED:
                    self.missing(path, name, f"[{p.unit}] {p.description}")
                out[name] = None if p.default is REQUIRED else _const(p, p.default)
        return None if any(d is None for d in out.values()) else {n: out[n] for n in params}

    def dist(self, param: Param, raw: Any, path: tuple, nested: bool = False) -> Dist | None:
        if not isinstance(raw, dict):
            if isinstance(raw, list):
                self.err(path, "expected a constant, {uniform: [lo, hi]} or {choice: [...]}, "
                               f"found {describe_value(raw)}")
                return None
            problem = param.check(raw)
            if problem:
                hint = ""
                if param.type is float and isinstance(raw, str) and _NUMBER_TEXT.fullmatch(raw):
                    hint = f" (YAML reads {raw} as a string; write it with a dot, e.g. 1.0e-3)"
                self.err(path, problem + hint)
                return None
            return _const(param, raw)
        kinds = [k for k in ("uniform", "choice") if k in raw]
        if len(kinds) != 1 or (nested and kinds != ["uniform"]):
            what = ("an option of a choice is a constant or {uniform: [lo, hi]}" if nested else
                    "a distribution is {uniform: [lo, hi]} or {choice: [...]}")
            keys = ", ".join(str(k) for k in raw) or "none"
            self.err(path, f"{what}, found keys {keys}")
            return None
        allowed = ("uniform",) if kinds == ["uniform"] else ("choice", "p")
        ok = True
        for k in raw:
            if k not in allowed:
                self.err(path + (k,), f"unknown distribution key '{k}' (allowed with "
                                      f"{kinds[0]}: {', '.join(allowed)})", key=True)
                ok = False
        if kinds == ["uniform"]:
            return self._uniform(param, raw["uniform"], path + ("uniform",)) if ok else None
        return self._choice(param, raw, path) if ok else None

    def _uniform(self, param: Param, raw: Any, path: tuple) -> Dist | None:
        if param.type is not float:
            kind = "true/false" if param.type is bool else "words"
            self.err(path, f"uniform needs a number field; for {kind} write {{choice: [...]}}")
            return None
        if not isinstance(raw, list) or len(raw) != 2:
            self.err(path, f"uniform takes [lo, hi], found {describe_value(raw)}")
            return None
        good = True
        for i, v in enumerate(raw):
            problem = param.check(v)
            if problem:
                self.err(path + (i,), problem)
                good = False
        if good and raw[0] > raw[1]:
            self.err(path, f"uniform needs lo <= hi, found [{raw[0]}, {raw[1]}]")
            good = False
        return Dist("uniform", lo=float(raw[0]), hi=float(raw[1])) if good else None

    def _choice(self, param: Param, raw: dict, path: tuple) -> Dist | None:
        items = raw["choice"]
        if not isinstance(items, list) or not items:
            self.err(path + ("choice",), f"choice takes a non-empty list, found {describe_value(items)}")
            return None
        options = [self.dist(param, v, path + ("choice", i), nested=True) if isinstance(v, dict)
                   else self.dist(param, v, path + ("choice", i)) for i, v in enumerate(items)]
        p = raw.get("p")
        if p is not None:
            nums = isinstance(p, list) and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                and x >= 0 for x in p)
            if not nums or len(p) != len(items):
                self.err(path + ("p",), f"p takes {len(items)} non-negative numbers (one per "
                                        f"choice), found {describe_value(p)}")
                return None
            if abs(sum(p) - 1.0) > 1e-6:
                self.err(path + ("p",), f"p must sum to 1, found {sum(p):g}")
                return None
            p = tuple(float(x) for x in p)
        if any(o is None for o in options):
            return None
        return Dist("choice", options=tuple(options), p=p)

    def entry(self, section: str, i: int, raw: Any) -> EntrySpec | None:
        role, path = _SECTIONS[section], (section, i)
        if not isinstance(raw, dict):
            self.err(path, f"expected a mapping with a 'kind', found {describe_value(raw)}")
            return None
        kinds = ("box",) if role == "clutter" else tuple(_KIND_FIELDS)
        kind = raw.get("kind")
        if kind not in kinds:
            found = "nothing" if kind is None else describe_value(kind)
            self.err(path + ("kind",), f"expected one of {', '.join(kinds)}, found {found}"
                     f"{did_you_mean(str(kind), kinds) if isinstance(kind, str) else ''}")
            return None
        fields = self.field_set(_fields(role, kind), raw, path, f" for a {role} {kind}",
                                lambda key: _ROLE_HINTS.get((role, key), ""))
        if fields is None:
            return None
        spec = EntrySpec(role, kind, fields, _label(path), str(self.loc.mark(path)))
        self.cross_check(spec, path)
        return spec

    def cross_check(self, e: EntrySpec, path: tuple) -> None:
        f = {k: d.bounds() for k, d in e.fields.items() if k not in ("side", "accelerate", "retract", "thrower")}
        if e.role != "clutter":
            off = f["miss_m"][1] if e.role == "distractor" else max(map(abs, f["aim_offset_m"]))
            if off >= f["distance_m"][0]:
                key = "miss_m" if e.role == "distractor" else "aim_offset_m"
                self.err(path + (key,), f"must stay below distance_m (smallest {f['distance_m'][0]:g} m),"
                                        f" found up to {off:g} m")
        if e.kind == "human" and f["pause_s"][1] > 0:
            self._check_pause(e, f, path)
        if e.kind == "ball":
            for key in ("launch_height_m", "aim_height_m"):
                if f[key][0] < f["radius_m"][1]:
                    self.err(path + (key,), f"must be at least radius_m (up to {f['radius_m'][1]:g} m: "
                                            f"the ball would be under the floor), found {f[key][0]:g} m")
        if e.kind == "box":
            clear = _box_worst_clearance(f)
            if clear < CLUTTER_MIN_CLEARANCE_M:
                self.err(path, f"the box can come within {max(clear, 0):.2f} m of the robot's start "
                               f"(needs >= {CLUTTER_MIN_CLEARANCE_M} m); move it out or shrink it")

    def _check_pause(self, e: EntrySpec, f: dict[str, tuple[float, float]], path: tuple) -> None:
        """The stop must lie on the way in, after the person has reached full speed: its path to
        the aim point, less pause_distance_m, must cover the walk's ramp-up and the slow-down
        (speed_m_s · ramp_s between them, ramp_s of :class:`aprebot_sim.actors.obstacles.Human`)."""
        d_lo = f["distance_m"][0]
        off = f["miss_m"][1] if e.role == "distractor" else max(map(abs, f["aim_offset_m"]))
        if off >= d_lo:
            return  # reported above
        room = math.sqrt(d_lo * d_lo - off * off) - f["pause_distance_m"][1]
        need = f["speed_m_s"][1] * _HUMAN_RAMP_S
        if room < need:
            self.err(path + ("pause_distance_m",),
                     f"leaves {room:.2f} m of path before the stop (distance_m from {d_lo:g} m); walking at up to "
                     f"{f['speed_m_s'][1]:g} m/s needs {need:.2f} m to speed up and slow down: start farther "
                     f"out or stop closer to the aim point")

    def run(self, stem: str) -> tuple | None:
        """(name, description, file, duration_s, robot fields, entries), or None on error."""
        data = self.loc.data
        if not isinstance(data, dict):
            found = "an empty file" if data is None else describe_value(data)
            self.err((), f"a scenario file must be a mapping (name, description, duration_s, "
                         f"obstacles, ...), found {found}")
            return None
        for key in data:
            if key not in _TOP_KEYS:
                self.unknown((key,), _TOP_KEYS)
        name, desc, duration = data.get("name"), data.get("description"), data.get("duration_s")
        if "name" not in data:
            self.missing((), "name", f"the scenario's name, '{stem}' for this file")
        elif not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", name):
            self.err(("name",), "expected a name of lower-case letters, digits and _, found "
                                f"{describe_value(name)}")
        elif name != stem:
            self.err(("name",), f"'{name}' must match the file name '{stem}'")
        if "description" not in data:
            self.missing((), "description", "one line saying what the scenario does")
        elif not isinstance(desc, str) or not desc.strip():
            self.err(("description",), f"expected a one-line string, found {describe_value(desc)}")
        if "duration_s" not in data:
            self.missing((), "duration_s", f"[s] {_DURATION.description}")
        elif _DURATION.check(duration):
            self.err(("duration_s",), _DURATION.check(duration))
        robot = data.get("robot") or {}
        if not isinstance(robot, dict):
            self.err(("robot",), f"expected a mapping of x_m, y_m, yaw_deg, found {describe_value(robot)}")
        robot = self.field_set(FIELDS[("robot", "")], robot, ("robot",)) if isinstance(robot, dict) else None
        entries: list[EntrySpec | None] = []
        for section in _SECTIONS:
            items = data.get(section)
            if items is None and section != "obstacles":
                continue
            if section not in data:
                self.missing((), section, "a list of threats, the first one the primary")
                continue
            if not isinstance(items, list) or (section == "obstacles" and not items):
                what = "a non-empty list" if section == "obstacles" else "a list"
                self.err((section,), f"expected {what} of obstacles, found {describe_value(items)}")
                continue
            entries += [self.entry(section, i, raw) for i, raw in enumerate(items)]
        if self.errors or robot is None or any(e is None for e in entries):
            return None
        return name, desc.strip(), self.loc.file, float(duration), robot, tuple(entries)

_HUMAN_RAMP_S = Human.ramp_s  # s: a walk's speed-up and slow-down (each covers speed·ramp/2)
_TO_DISTRACTORS = " (miss_m and side are for distractors; a threat takes aim_offset_m)"
_ROLE_HINTS = {("threat", "miss_m"): _TO_DISTRACTORS, ("threat", "side"): _TO_DISTRACTORS,
               ("distractor", "aim_offset_m"): " (a distractor passes at miss_m on a side; "
                                               "aim_offset_m is for threats)"}
_NUMBER_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _box_worst_clearance(f: dict[str, tuple[float, float]]) -> float:
    """Smallest distance (m) from the robot's start to a box over the field ranges."""
    d, hl, hw = f["distance_m"][0], f["length_m"][1] / 2, f["width_m"][1] / 2
    lo = math.radians(f["yaw_deg"][0] - f["direction_deg"][1])
    hi = math.radians(f["yaw_deg"][1] - f["direction_deg"][0])
    angles = np.linspace(lo, min(hi, lo + 2 * math.pi), 361)
    lx, ly = np.abs(d * np.cos(angles)), np.abs(d * np.sin(angles))
    return float(np.min(np.hypot(np.maximum(lx - hl, 0), np.maximum(ly - hw, 0))))
