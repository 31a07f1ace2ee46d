"""Trial scenarios: YAML files in ``config/scenarios/`` that describe distributions of obstacle
scenes, sampled by seed into :class:`Trial` objects of :mod:`aprebot_sim.actors.obstacles`.

One scenario per file, named by its file stem and opening with a comment saying what it does::

    name: rear_human
    description: a person walks at the robot from its rear blind zone
    duration_s: 14.0
    robot: {yaw_deg: {uniform: [-180, 180]}}      # optional start pose (x_m, y_m, yaw_deg)
    obstacles:                                    # threats, the first one is the primary
      - {kind: human, direction_deg: {uniform: [150, 210]}, distance_m: 4.5, speed_m_s: 1.0}
    distractors: [...]                            # walk past, never closer than miss_m >= 2 m
    clutter: [...]                                # static boxes and walls

Every ball and stick comes with its :class:`aprebot_sim.actors.obstacles.Thrower`, a person standing
still where it is thrown or poked from (the entry's ``thrower: false`` leaves it out).

A value is a constant, ``{uniform: [lo, hi]}`` or ``{choice: [...], p: [...]}``; every key,
unit, physical range and default is in :data:`aprebot_sim.scenarios.schema.FIELDS` (``schema_table()``
prints it), and every problem of a file is reported at once as ``FILE:LINE:COL: field: message``
in one :class:`ScenarioError`. Placements are relative to the robot's start pose:
``direction_deg`` is the bearing of the obstacle's start from the robot's heading (0 front, 90
left, 180 rear, −90 right), ``distance_m`` its range. Sampling uses only
``numpy.random.default_rng(seed)``. ``suites.yaml`` in the same folder maps suite names to
lists of scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from aprebot.core.messages import DIRECTIONS  # the labels of direction_label, in report order
from aprebot.config.params import describe_value, did_you_mean
from aprebot.config.yamlpos import YamlFileError, display_path, load_yaml_file
from aprebot_sim.actors.obstacles import Ball, Human, Obstacle, Static, Stick, Thrower
from aprebot_sim.scenarios.schema import (
    CLUTTER_MIN_CLEARANCE_M, FIELDS, Dist, EntrySpec, Parser, ScenarioError, schema_table,
)

__all__ = [
    "DEFAULT_SCENARIO", "DEFAULT_SUITE", "SUITES_FILE", "CLUTTER_MIN_CLEARANCE_M", "FIELDS",
    "ScenarioError", "Dist",
    "EntrySpec", "ScenarioSpec", "ScenarioInfo", "RobotStart", "Trial", "Suite",
    "DIRECTIONS", "direction_label", "scenario_dir", "list_scenarios", "list_suites", "load_scenario",
    "load_suite", "schema_table",
]

DEFAULT_SCENARIO = "rear_human"  #: a rear approach: the robot must turn to see it
DEFAULT_SUITE = "paper"
SUITES_FILE = "suites.yaml"


# --------------------------------------------------------------------------------------------
# Scenarios and trials


def direction_label(bearing_rad: float) -> str:
    """'front' (−45°, 45°], 'left' (45°, 135°], 'rear' (135°, 225°], 'right' (225°, 315°]."""
    b = math.remainder(float(bearing_rad), 2 * math.pi)
    q = math.pi / 4
    if -q < b <= q:
        return "front"
    if q < b <= 3 * q:
        return "left"
    if -3 * q < b <= -q:
        return "right"
    return "rear"


class RobotStart(NamedTuple):
    """The robot's start pose in W: x, y (m) and yaw (rad, counter-clockwise from +x)."""

    x_m: float
    y_m: float
    yaw_rad: float


@dataclass
class Trial:
    """One sampled scene: obstacles are threats, then distractors, then clutter (ids from 1 in
    the scenario's order), then the throwers of its balls and sticks in the same order.

    ``direction`` labels where the primary threat starts relative to the robot's initial
    heading; ``sampled[id]`` holds the scenario values drawn for each obstacle (for a thrower,
    ``{"holds_id": id}``).
    """

    scenario: str
    seed: int
    duration_s: float
    robot_start: RobotStart
    obstacles: list[Obstacle]
    primary_id: int
    direction: str
    primary_bearing_rad: float
    sampled: dict[int, dict[str, Any]] = field(default_factory=dict)

    def obstacle(self, obstacle_id: int) -> Obstacle:
        for o in self.obstacles:
            if o.id == obstacle_id:
                return o
        raise KeyError(f"trial has no obstacle {obstacle_id} (ids: {[o.id for o in self.obstacles]})")

    @property
    def primary(self) -> Obstacle:
        return self.obstacle(self.primary_id)

    def to_json(self) -> dict:
        """The trial as plain JSON data: sampled values and the resulting obstacle parameters."""
        obstacles = []
        for o in self.obstacles:
            row = {"id": o.id, "kind": o.kind, "role": o.role, "sampled": self.sampled[o.id],
                   "params": o.to_json()}
            if hasattr(o, "aim_time_s"):
                row["aim_time_s"] = o.aim_time_s
            obstacles.append(row)
        return {"scenario": self.scenario, "seed": self.seed, "duration_s": self.duration_s,
                "robot_start": self.robot_start._asdict(), "primary_id": self.primary_id,
                "direction": self.direction, "primary_bearing_rad": self.primary_bearing_rad,
                "obstacles": obstacles}


@dataclass(frozen=True)
class ScenarioSpec:
    """A validated scenario file: a distribution over trials; ``sample(seed)`` draws one."""

    name: str
    description: str
    path: str
    duration_s: float
    robot: dict[str, Dist]
    entries: tuple[EntrySpec, ...]

    def sample(self, seed: int) -> Trial:
        """The trial for ``seed`` (an integer >= 0); the same seed always gives the same trial."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, found {seed!r}")
        rng = np.random.default_rng(int(seed))
        r = {k: d.sample(rng) for k, d in self.robot.items()}
        start = RobotStart(r["x_m"], r["y_m"], math.radians(r["yaw_deg"]))
        obstacles, sampled = [], {}
        for i, e in enumerate(self.entries, start=1):
            values = {k: d.sample(rng) for k, d in e.fields.items()}
            obstacles.append(_build(e, values, i, start))
            sampled[i] = values
        held = [o for o in obstacles if isinstance(o, (Ball, Stick)) and sampled[o.id]["thrower"]]
        for oid, o in enumerate(held, start=len(obstacles) + 1):
            obstacles.append(Thrower.holding(o, oid))
            sampled[oid] = {"holds_id": o.id}
        bearing = math.radians(sampled[1]["direction_deg"])
        return Trial(self.name, int(seed), self.duration_s, start, obstacles, 1,
                     direction_label(bearing), math.remainder(bearing, 2 * math.pi), sampled)


def _build(e: EntrySpec, v: dict[str, Any], oid: int, robot: RobotStart) -> Obstacle:
    """The obstacle for one entry's sampled values, placed relative to the robot's start."""
    phi = robot.yaw_rad + math.radians(v["direction_deg"])
    d = v["distance_m"]
    sx, sy = robot.x_m + d * math.cos(phi), robot.y_m + d * math.sin(phi)
    if e.role == "clutter":
        return Static(id=oid, role="clutter", center_m=(sx, sy, v["height_m"] / 2),
                      size_m=(v["length_m"], v["width_m"], v["height_m"]),
                      yaw_rad=robot.yaw_rad + math.radians(v["yaw_deg"]))
    offset = v["aim_offset_m"] if e.role == "threat" else v["miss_m"] * (1 if v["side"] == "left" else -1)
    # The path from the start passes its closest point to the robot, `offset` to the left.
    alpha = math.asin(offset / d)
    heading = phi + math.pi + alpha
    reach = d * math.cos(alpha)
    aim = (sx + reach * math.cos(heading), sy + reach * math.sin(heading))
    common = dict(id=oid, role=e.role, start_s=v["start_s"], radius_m=v["radius_m"])
    if e.kind == "human":
        h = Human(**common, start_xy_m=(sx, sy), aim_xy_m=aim, speed_m_s=v["speed_m_s"],
                  height_m=v["height_m"])
        if v["pause_s"] > 0:  # stop pause_distance_m short of the aim, then walk on (a lunge)
            lunge = dict(resume_speed_m_s=v["speed_m_s"] + v["speed_gain_m_s"],
                         resume_ramp_s=h.accel_ramp_s) if v["accelerate"] else {}
            return Human(**common, start_xy_m=(sx, sy), aim_xy_m=aim, speed_m_s=v["speed_m_s"],
                         height_m=v["height_m"], pause_s=v["pause_s"],
                         pause_at_m=h.path_to_aim_m - v["pause_distance_m"], **lunge)
        if not v["accelerate"]:
            return h
        t_acc = h.profile.time_at(max(h.path_to_aim_m - v["accel_distance_m"], 0.0))
        return Human(**common, start_xy_m=(sx, sy), aim_xy_m=aim, speed_m_s=v["speed_m_s"],
                     height_m=v["height_m"], accel_s=t_acc,
                     speed2_m_s=v["speed_m_s"] + v["speed_gain_m_s"])
    if e.kind == "ball":
        return Ball(**common, start_m=(sx, sy, v["launch_height_m"]),
                    aim_m=(aim[0], aim[1], v["aim_height_m"]), speed_m_s=v["speed_m_s"],
                    restitution=v["restitution"])
    return Stick(**common, start_xy_m=(sx, sy), aim_xy_m=aim, height_m=v["height_m"],
                 speed_m_s=v["speed_m_s"], stroke_m=v["stroke_m"], retract=v["retract"],
                 length_m=v["length_m"])


# --------------------------------------------------------------------------------------------
# Files, names and suites


@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    description: str
    path: Path


def scenario_dir() -> Path:
    """The shipped ``config/scenarios`` folder (checkout, ``$APREBOT_HOME`` or installed share)."""
    from aprebot.paths import config_dir

    return config_dir() / "scenarios"


def _paths(directory: str | Path | None) -> dict[str, Path]:
    root = Path(directory) if directory is not None else scenario_dir()
    if not root.is_dir():
        raise ScenarioError([f"{display_path(root)}: scenario folder not found"])
    return {p.stem: p for p in sorted(root.glob("*.yaml")) if p.name != SUITES_FILE}


def _load_file(path: Path) -> ScenarioSpec:
    try:
        loc = load_yaml_file(display_path(path))
    except YamlFileError as exc:
        raise ScenarioError([str(exc)]) from None
    parser = Parser(loc)
    parsed = parser.run(path.stem)
    if parser.errors or parsed is None:
        raise ScenarioError(parser.errors)
    return ScenarioSpec(*parsed)


def load_scenario(name_or_path: str | Path, directory: str | Path | None = None) -> ScenarioSpec:
    """A scenario by name (a file stem in ``directory``, default :func:`scenario_dir`) or by
    path to a ``.yaml`` file; raises :class:`ScenarioError` with every problem."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith((".yaml", ".yml")) or "/" in text:
        return _load_file(Path(name_or_path))
    paths = _paths(directory)
    if text not in paths:
        raise ScenarioError([f"unknown scenario '{text}'{did_you_mean(text, list(paths))}; "
                             f"available: {', '.join(paths) or 'none'}"])
    return _load_file(paths[text])


def list_scenarios(directory: str | Path | None = None) -> list[ScenarioInfo]:
    """Every scenario file, by name; a broken file raises :class:`ScenarioError` (all at once)."""
    out, errors = [], []
    for name, path in _paths(directory).items():
        try:
            spec = _load_file(path)
        except ScenarioError as exc:
            errors += exc.messages
            continue
        out.append(ScenarioInfo(name, spec.description, path))
    if errors:
        raise ScenarioError(errors)
    return out


@dataclass(frozen=True)
class Suite:
    """A named list of scenarios; trial ``i`` runs scenario ``i mod n`` with seed ``base + i``."""

    name: str
    description: str
    scenarios: tuple[ScenarioSpec, ...]

    def __len__(self) -> int:
        return len(self.scenarios)

    def trial(self, index: int, base_seed: int = 0) -> Trial:
        """Trial ``index`` (>= 0) of a campaign seeded ``base_seed``: scenario ``index mod n``
        sampled with seed ``base_seed + index``."""
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"trial index must be an integer >= 0, found {index!r}")
        return self.scenarios[index % len(self.scenarios)].sample(base_seed + int(index))


def _read_suites(directory: str | Path | None) -> dict[str, tuple[str, list[str]]]:
    paths = _paths(directory)
    root = Path(directory) if directory is not None else scenario_dir()
    try:
        loc = load_yaml_file(display_path(root / SUITES_FILE))
    except YamlFileError as exc:
        raise ScenarioError([str(exc)]) from None
    p = Parser(loc)
    out: dict[str, tuple[str, list[str]]] = {}
    if not isinstance(loc.data, dict) or not loc.data:
        p.err((), "expected a mapping of suite name -> {description, scenarios}, found "
                  f"{describe_value(loc.data) if loc.data is not None else 'an empty file'}")
        raise ScenarioError(p.errors)
    for name, body in loc.data.items():
        if not isinstance(body, dict):
            p.err((name,), f"expected {{description: ..., scenarios: [...]}}, found {describe_value(body)}")
            continue
        for key in body:
            if key not in ("description", "scenarios"):
                p.unknown((name, key), ("description", "scenarios"))
        desc, items = body.get("description", ""), body.get("scenarios")
        if not isinstance(desc, str):
            p.err((name, "description"), f"expected a string, found {describe_value(desc)}")
        if not isinstance(items, list) or not items:
            p.err((name, "scenarios") if "scenarios" in body else (name,),
                  f"expected a non-empty list of scenario names, found "
                  f"{'nothing' if items is None else describe_value(items)}")
            continue
        for i, s in enumerate(items):
            if not isinstance(s, str) or s not in paths:
                p.err((name, "scenarios", i), f"unknown scenario {describe_value(s)}"
                      f"{did_you_mean(str(s), list(paths))}; available: {', '.join(paths)}")
            elif items.index(s) != i:
                p.err((name, "scenarios", i), f"'{s}' is listed twice (a suite is balanced)")
        out[str(name)] = (desc if isinstance(desc, str) else "", list(items))
    if p.errors:
        raise ScenarioError(p.errors)
    return out


def list_suites(directory: str | Path | None = None) -> dict[str, list[str]]:
    """Suite name -> its scenario names, from ``suites.yaml`` (validated)."""
    return {k: v[1] for k, v in _read_suites(directory).items()}


def load_suite(name: str, directory: str | Path | None = None) -> Suite:
    """The suite ``name`` with its scenarios loaded; an unknown name lists the suites."""
    suites = _read_suites(directory)
    if name not in suites:
        raise ScenarioError([f"unknown suite '{name}'{did_you_mean(str(name), list(suites))}; "
                             f"available: {', '.join(suites)}"])
    desc, names = suites[name]
    return Suite(name, desc, tuple(load_scenario(n, directory) for n in names))
