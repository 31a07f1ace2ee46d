"""The dodgeability oracle's reference motions: fixed, named, versioned sets of primitives.

A trial's ceiling ("could any motion of the robot have avoided this obstacle?") is only worth
comparing across commits if the motions tried do not change when the skill library does. So the
oracle (:mod:`aprebot_sim.oracle.feasibility`) never reads the live skill tables: it rolls out a
**reference set**, a JSON file in ``aprebot_sim/oracle/primitive_sets/NAME.json`` that holds every
primitive with its skill's phase table written out in full (time s, 12 joint targets rad, kp
N·m/rad, kd N·m·s/rad, as :class:`aprebot.robot.skill_tables.SkillPhase`). The config key
``feasibility.primitives`` names the set; every figure the oracle reports carries that name,
and an older set stays runnable after the skills are retrained (its tables are in its file).

A set holds three kinds of primitive, each started at the fork (the moment the obstacle became a
threat, plus a perception delay) from the robot's true state there:

- ``skill``: a skill × direction × intensity, started ``offset_s`` after the fork (until then the
  walking policy keeps the command it had at the fork); afterwards the walking policy stands;
- ``walk``: the walking policy's full-speed step, ``v_body`` (vx, vy) m/s in the body frame at
  the fork, held to the end of the rollout;
- ``stand``: a zero command from the fork on.

:func:`freeze_primitive_set` writes a new set from the skill library as it is now
(``aprebot train reference-set NAME``); :func:`load_primitive_set` reads one, checking its
sha256 against the one recorded in :data:`KNOWN_SETS` for the sets this package ships.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aprebot.robot.skill_tables import SkillCommand, SkillPhase, SkillPlan, plan_skill

__all__ = ["Primitive", "PrimitiveSet", "PrimitiveSetError", "load_primitive_set", "freeze_primitive_set",
           "primitive_sets_dir", "WALK_DIRECTIONS", "KNOWN_SETS"]

KINDS = ("skill", "walk", "stand")
#: The walking policy's full-speed step in 8 directions, (vx, vy) m/s body frame: the speed
#: envelope's corners and edges (1.5 m/s forward, 1.0 back and sideways).
WALK_DIRECTIONS: dict[str, tuple[float, float]] = {
    "front": (1.5, 0.0), "front_left": (1.0, 1.0), "left": (0.0, 1.0), "rear_left": (-1.0, 1.0),
    "rear": (-1.0, 0.0), "rear_right": (-1.0, -1.0), "right": (0.0, -1.0), "front_right": (1.0, -1.0),
}
#: sha256 of the sets shipped with the package: a shipped set whose file changed is refused (a
#: ceiling must not move silently). A new set is added here when it is frozen.
KNOWN_SETS: dict[str, str] = {
    "ref-v1": "f2bfe61f16cca4e72ead2d60e531022e2e8a024cb40710c92500dc8182a090d3",
    "ref-v2": "24b3d2b4316d3db3f853c8967d174832cf18fd8a6da7490538e8d093f7d71478",
}


class PrimitiveSetError(ValueError):
    """A reference set is unknown, unreadable, malformed or not the file it was frozen as."""


@dataclass(frozen=True)
class Primitive:
    """One reference motion (see the module's doc). ``plan`` is the frozen phase table of a
    ``skill`` primitive (None for the others)."""

    name: str
    kind: str
    skill: str | None = None
    direction: float = 1.0
    intensity: float = 1.0
    offset_s: float = 0.0
    v_body: tuple[float, float] = (0.0, 0.0)
    plan: SkillPlan | None = None

    def to_json(self) -> dict:
        out = {"name": self.name, "kind": self.kind}
        if self.kind == "skill":
            out.update(skill=self.skill, direction=self.direction, intensity=self.intensity, offset_s=self.offset_s,
                       phases=[[round(p.t_end_s, 6), [round(float(q), 6) for q in p.q_rad], round(p.kp, 6),
                                round(p.kd, 6)] for p in self.plan.phases])
        elif self.kind == "walk":
            out["v_body"] = list(self.v_body)
        return out


@dataclass(frozen=True)
class PrimitiveSet:
    """A named reference set: its primitives, description and the sha256 of its file."""

    name: str
    description: str
    primitives: tuple[Primitive, ...]
    sha256: str

    def __len__(self) -> int:
        return len(self.primitives)


def primitive_sets_dir() -> Path:
    """``aprebot_sim/oracle/primitive_sets`` (shipped with the package)."""
    return Path(__file__).resolve().parent / "primitive_sets"


def _set_path(name_or_path: str) -> Path:
    text = str(name_or_path)
    if text.endswith(".json") or "/" in text:
        return Path(text)
    return primitive_sets_dir() / f"{text}.json"


def load_primitive_set(name_or_path: str) -> PrimitiveSet:
    """The reference set named ``name_or_path`` (a shipped set's name, or a path to a ``.json``);
    :class:`PrimitiveSetError` naming the file and the field when it cannot be used."""
    path = _set_path(name_or_path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        known = sorted(p.stem for p in primitive_sets_dir().glob("*.json"))
        raise PrimitiveSetError(f"{path}: no such reference set ({exc.strerror}); shipped sets: "
                                f"{', '.join(known) or 'none'}") from None
    sha = hashlib.sha256(raw).hexdigest()
    expected = KNOWN_SETS.get(path.stem) if path.parent == primitive_sets_dir() else None
    if expected is not None and sha != expected:
        raise PrimitiveSetError(f"{path}: sha256 {sha[:12]}… differs from the frozen set's {expected[:12]}… "
                                "(a reference set never changes: freeze a new one under a new name)")
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError) as exc:
        raise PrimitiveSetError(f"{path}: not a JSON reference set ({str(exc)[:80]})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("primitives"), list) or not doc["primitives"]:
        raise PrimitiveSetError(f"{path}: 'primitives' must be a non-empty list")
    prims, names = [], set()
    for k, entry in enumerate(doc["primitives"]):
        where = f"{path}: primitives[{k}]"
        prim = _primitive(entry, where)
        if prim.name in names:
            raise PrimitiveSetError(f"{where}: name {prim.name!r} repeats")
        names.add(prim.name)
        prims.append(prim)
    return PrimitiveSet(str(doc.get("name", path.stem)), str(doc.get("description", "")), tuple(prims), sha)


def _number(entry: dict, key: str, where: str, lo: float, hi: float) -> float:
    v = entry.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
        raise PrimitiveSetError(f"{where}: '{key}' must be a number in [{lo}, {hi}], found {v!r}")
    return float(v)


def _primitive(entry, where: str) -> Primitive:
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or entry.get("kind") not in KINDS:
        raise PrimitiveSetError(f"{where}: needs a string 'name' and a 'kind' in {KINDS}")
    name, kind = entry["name"], entry["kind"]
    if kind == "stand":
        return Primitive(name, kind)
    if kind == "walk":
        v = entry.get("v_body")
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x)
                                                             and abs(x) <= 3.0 for x in v)):
            raise PrimitiveSetError(f"{where}: 'v_body' must be two numbers within ±3 m/s, found {v!r}")
        return Primitive(name, kind, v_body=(float(v[0]), float(v[1])))
    try:
        command = SkillCommand(str(entry.get("skill")), _number(entry, "direction", where, -1, 1),
                               _number(entry, "intensity", where, 0, 1))
    except ValueError as exc:
        raise PrimitiveSetError(f"{where}: {exc}") from None
    offset = _number(entry, "offset_s", where, 0.0, 2.0)
    phases = entry.get("phases")
    if not isinstance(phases, list) or not phases:
        raise PrimitiveSetError(f"{where}: 'phases' must be a non-empty list of [t_end_s, q_rad[12], kp, kd]")
    rows, t_prev = [], 0.0
    for j, ph in enumerate(phases):
        ok = isinstance(ph, list) and len(ph) == 4 and isinstance(ph[1], list) and len(ph[1]) == 12
        vals = np.array([ph[0], *ph[1], ph[2], ph[3]], dtype=float) if ok else None
        if vals is None or not np.all(np.isfinite(vals)) or vals[0] <= t_prev or vals[-2] < 0 or vals[-1] < 0:
            raise PrimitiveSetError(f"{where}: phases[{j}] must be [t_end_s (increasing), 12 joint targets rad, "
                                    f"kp >= 0, kd >= 0], found {str(ph)[:80]}")
        t_prev = float(vals[0])
        rows.append(SkillPhase(float(vals[0]), vals[1:13].copy(), float(vals[13]), float(vals[14])))
    return Primitive(name, kind, command.name, command.direction, command.intensity, offset,
                     plan=SkillPlan(command, tuple(rows)))


def _skill_name(skill: str, direction: float) -> str:
    if skill == "hop":
        return "hop_left" if direction > 0 else "hop_right"
    return skill


def freeze_primitive_set(name: str, *, skills: tuple[tuple[str, float], ...], intensities=(0.6, 1.0),
                         offsets_s=(0.0, 0.1, 0.2), walks: dict[str, tuple[float, float]] = WALK_DIRECTIONS,
                         params=None, description: str = "", out_dir: Path | None = None,
                         command: str = "") -> Path:
    """Write the reference set ``name``: each (skill, direction) of ``skills`` × ``intensities``
    × ``offsets_s`` with its phase table from ``params`` (the shipped skill tables by default),
    ``walks`` (name → (vx, vy) m/s body) and standing still. Refuses to overwrite a set."""
    path = (out_dir or primitive_sets_dir()) / f"{name}.json"
    if path.exists():
        raise PrimitiveSetError(f"{path}: the set exists and a reference set never changes; pick a new name")
    prims: list[Primitive] = []
    for skill, direction in skills:
        for a in intensities:
            plan = plan_skill(SkillCommand(skill, float(direction), float(a)), params)
            for off in offsets_s:
                prims.append(Primitive(f"{_skill_name(skill, direction)}_i{a:g}_t{off:g}", "skill", skill,
                                       float(direction), float(a), float(off), plan=plan))
    prims += [Primitive(f"walk_{k}", "walk", v_body=(float(v[0]), float(v[1]))) for k, v in walks.items()]
    prims.append(Primitive("stand", "stand"))
    doc = {"name": name, "description": description, "made_by": command,
           "primitives": [p.to_json() for p in prims]}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
    return path
