"""Evasive skills at the joint level: fast moves the walking policy cannot make, and the command
that asks for one.

A skill is a short open-loop joint-target trajectory with its own servo gains, played at the
control rate by the robot backend while the walking policy is paused, then handed back to it:

- ``hop``: a lateral hop, ``direction`` +1 to the robot's left (+y body), −1 to its right. All four
  legs push sideways (hip abduction) while extending, swing under the body in flight and land
  wide. ``intensity`` in [0, 1] scales the push (70–100 %: from standing 0.3–0.45 m at 0, 0.3 m
  reached in 0.34–0.36 s and about 0.45–0.5 m in all at 1; from a walking entry much less).
- ``crouch``: the base drops to ≤ 0.18 m (legs folded), holds, and stands up again; ``intensity``
  scales how long it holds (0.15–0.35 s).
- ``jump``: a vertical jump with the legs tucked in flight so the feet clear the ground by
  ≥ 0.15 m; ``intensity`` scales the push.
- ``backoff``: a hop backwards (−x body), ``intensity`` scales it.
- ``dash``: a bound forwards (+x body; the direction is ignored): the legs push back while
  extending, swing forward tucked in flight and push again; ``intensity`` scales the pushes
  (from standing about 0.2 m at 0, 0.36 m at 1, 0.35 m reached in 0.52 s).

The hop, the dash and the back-off make one or two strides (a second push when its time
``push2_t`` is at least 5 ms), each with its own gains.

Every skill ends in the standing pose at rest (:data:`STAND_POSE_RAD`) for the walking policy to
take over. The motors' torque–speed limit bounds what the servos deliver (in the simulator it is
modelled in MuJoCo; see ``aprebot_sim.world.go2.Go2Settings``), so the same table runs on a real Go2's
low-level interface: each row is (time s, joint targets rad, kp N·m/rad, kd N·m·s/rad).

Joint order is the policy's (FR, FL, RR, RL legs; hip, thigh, calf each). Hip abduction is a
rotation about the body x axis, positive moving the foot towards +y (body left) on every leg.

The command itself (:class:`~aprebot.core.skills.SkillCommand`) is robot-neutral and lives in
:mod:`aprebot.core.skills`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
from pathlib import Path

from aprebot.core.skills import SKILLS, SkillCommand, SkillError

__all__ = ["SKILLS", "SkillCommand", "SkillPlan", "SkillPhase", "plan_skill", "STAND_POSE_RAD", "SkillError", "SKILL_PARAMS",
           "default_skill_params", "shipped_skill_params", "skill_params_path", "MIN_PUSH2_S", "INTENSITY_FLOOR"]

#: The walking policy's standing pose (hip, thigh, calf per leg, policy order), rad.
STAND_POSE_RAD = np.array([0.0, 0.8, -1.5] * 4)
_FRONT = np.array([True, True, False, False])
_LEFT = np.array([False, True, False, True])


@dataclass(frozen=True)
class SkillPhase:
    """One phase: from the previous phase's end until ``t_end_s`` (s since the skill began) the
    servos track ``q_rad`` (12,) with gains ``kp`` N·m/rad and ``kd`` N·m·s/rad."""

    t_end_s: float
    q_rad: np.ndarray
    kp: float
    kd: float


@dataclass(frozen=True)
class SkillPlan:
    """A skill as a table of phases; :meth:`at` gives the servo setpoint at a time."""

    command: SkillCommand
    phases: tuple[SkillPhase, ...] = field(default_factory=tuple)

    @property
    def duration_s(self) -> float:
        """How long the skill owns the legs, s."""
        return self.phases[-1].t_end_s

    def at(self, t_s: float) -> SkillPhase:
        """The phase active ``t_s`` seconds after the skill began (the last one after its end)."""
        for ph in self.phases:
            if t_s < ph.t_end_s:
                return ph
        return self.phases[-1]

    def done(self, t_s: float) -> bool:
        return t_s >= self.duration_s


def _pose(hip, thigh, calf) -> np.ndarray:
    """Twelve joint targets from per-leg (4,) or common hip, thigh and calf angles, rad."""
    q = np.empty(12)
    q[0::3] = hip
    q[1::3] = thigh
    q[2::3] = calf
    return q


#: Each skill's parameters: name → (default, low, high). The defaults are hand-set (a parameter
#: added later defaults to what the table did before it existed, so an older ``skills.json``
#: still plays as it did); the shipped values (``aprebot/models/skills.json``) are optimised
#: offline by ``aprebot train skills`` (CMA-ES in the MuJoCo Go2 with the motor limits, over
#: randomised entry states and dynamics). Times are s, angles rad, gains N·m/rad and N·m·s/rad.
#: In ``hop`` "far" legs are those on the side away from the hop; ``push_thigh_rear_off`` is the
#: rear legs' thigh offset from ``push_thigh``. Every angle range stays inside the Go2's joint
#: limits (``aprebot.robot.go2.gate.JOINT_LIMITS_RAD``), every gain inside the gate's bounds.
_BOUND_SPEC = {  # the dash and the back-off: front/rear thighs, one or two strides
    "push_t": (0.10, 0.03, 0.16), "push_thigh_front": (0.35, -0.2, 1.8), "push_thigh_rear": (0.35, -0.2, 1.8),
    "push_calf": (-1.2, -2.2, -0.9), "push_kp": (60.0, 20.0, 150.0), "push_kd": (1.0, 0.3, 3.0),
    "swing_t": (0.12, 0.03, 0.2), "swing_thigh_front": (1.3, -0.2, 1.8), "swing_thigh_rear": (1.3, -0.2, 1.8),
    "swing_calf": (-2.05, -2.6, -1.2), "swing_kp": (40.0, 20.0, 100.0),
    "push2_t": (0.0, 0.0, 0.16), "swing2_t": (0.1, 0.03, 0.2),
    "land_t": (0.18, 0.06, 0.3), "land_thigh": (0.85, 0.5, 1.2), "land_calf": (-1.55, -2.0, -1.2),
    "land_kp": (40.0, 15.0, 80.0), "land_kd": (1.5, 0.5, 3.0),
}
SKILL_PARAMS: dict[str, dict[str, tuple[float, float, float]]] = {
    "hop": {
        "push_t": (0.114, 0.03, 0.16), "push_hip_far": (0.81, 0.0, 0.95), "push_hip_near": (0.45, 0.0, 0.95),
        "push_thigh": (0.70, 0.3, 1.2), "push_calf_far": (-1.16, -2.2, -0.9), "push_calf_near": (-1.38, -2.2, -0.9),
        "push_kp": (45.0, 20.0, 150.0), "push2_t": (0.06, 0.0, 0.16), "swing_t": (0.11, 0.03, 0.2),
        "swing_hip": (0.03, -0.3, 0.8), "swing_thigh": (1.08, 0.6, 1.5), "swing_calf": (-1.80, -2.6, -1.2),
        "land_t": (0.195, 0.06, 0.3), "land_hip": (-0.17, -0.3, 0.5), "land_kd": (1.52, 0.5, 3.0),
        "push_kd": (1.0, 0.3, 3.0), "push_thigh_rear_off": (0.0, -0.4, 0.4), "swing_kp": (40.0, 20.0, 100.0),
        "swing2_t": (0.07, 0.03, 0.2), "land_kp": (40.0, 15.0, 80.0),
    },
    "backoff": dict(_BOUND_SPEC),
    "crouch": {
        "drop_t": (0.12, 0.04, 0.25), "drop_thigh": (1.0, 0.8, 1.4), "drop_calf": (-2.0, -2.7, -1.7),
        "drop_kp": (30.0, 5.0, 120.0), "drop_kd": (1.0, 0.2, 3.0), "hold_thigh": (1.0, 0.8, 1.4),
        "hold_calf": (-2.0, -2.7, -1.7), "hold_kp": (50.0, 20.0, 100.0), "rise_t": (0.25, 0.12, 0.45),
    },
    "jump": {
        "load_t": (0.06, 0.0, 0.15), "load_thigh": (1.1, 0.8, 1.4), "load_calf": (-2.2, -2.6, -1.5),
        "thrust_t": (0.12, 0.05, 0.2), "thrust_thigh": (0.45, 0.0, 0.9), "thrust_calf": (-0.85, -1.5, -0.85),
        "thrust_kp": (80.0, 30.0, 150.0), "tuck_t": (0.16, 0.06, 0.3), "tuck_thigh": (1.3, 0.9, 1.6),
        "tuck_calf": (-2.6, -2.7, -1.8), "land_t": (0.21, 0.1, 0.35), "land_kp": (30.0, 15.0, 60.0),
        "land_kd": (1.5, 0.5, 3.0),
    },
    "dash": {**_BOUND_SPEC,
             "push_t": (0.09, 0.03, 0.16), "push_thigh_front": (1.05, -0.2, 1.8), "push_thigh_rear": (1.05, -0.2, 1.8),
             "push_calf": (-1.2, -2.2, -0.9), "push_kp": (80.0, 20.0, 150.0),
             "swing_t": (0.09, 0.03, 0.2), "swing_thigh_front": (0.5, -0.2, 1.8), "swing_thigh_rear": (0.5, -0.2, 1.8),
             "swing_calf": (-1.9, -2.6, -1.2), "push2_t": (0.08, 0.0, 0.16), "swing2_t": (0.09, 0.03, 0.2),
             "land_t": (0.16, 0.06, 0.3), "land_thigh": (0.75, 0.5, 1.2), "land_calf": (-1.5, -2.0, -1.2)},
}
#: The share of the full push a skill makes at intensity 0 (0.5 unless listed): the optimised hop
#: falls from standing when its push is cut below ~0.7 with the same timing (1 of 12 starts at 0.5,
#: none of 12 at 0.7), so its intensity scales 0.7–1.
INTENSITY_FLOOR = {"hop": 0.7}
#: The shortest second push that counts (s): below it the skill makes one stride.
MIN_PUSH2_S = 0.005
#: The last phase of every skill: settle into the standing pose for the walking policy (s).
SETTLE_S = 0.2
_LOADED: dict[str, dict[str, float]] = {}


def skill_params_path() -> Path:
    """``aprebot/models/skills.json`` (shipped with the package)."""
    return Path(__file__).resolve().parents[1] / "models" / "skills.json"


def default_skill_params() -> dict[str, dict[str, float]]:
    """The hand-set defaults of every skill's parameters."""
    return {k: {n: v[0] for n, v in spec.items()} for k, spec in SKILL_PARAMS.items()}


def shipped_skill_params() -> dict[str, dict[str, float]]:
    """The optimised parameters from ``skills.json`` (read once), each skill's defaults where the
    file lacks it; a missing or unreadable file falls back to the defaults (logged once)."""
    if not _LOADED:
        params = default_skill_params()
        path = skill_params_path()
        try:
            from aprebot.core.model_hash import check_model_hash

            check_model_hash(path, ValueError, required=True)  # its sha256 is in skills.md
            params = _checked_params(json.loads(path.read_text())["params"], params)
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
            from aprebot.core.log import get_logger

            get_logger("aprebot.skills").warning("skill_params_fallback", path=str(path), reason=str(exc),
                                                 action="hand-set defaults")
        _LOADED.update(params)
    return _LOADED


def _checked_params(shipped, defaults: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """``defaults`` updated with the file's ``params``, every value a number inside its search
    range (:data:`SKILL_PARAMS`); ValueError/TypeError otherwise (the whole file is then unused)."""
    if not isinstance(shipped, dict) or not all(isinstance(v, dict) for v in shipped.values()):
        raise TypeError("'params' must map each skill to an object of numbers")
    out = {k: dict(v) for k, v in defaults.items()}
    for skill, values in shipped.items():
        for name, raw in values.items():
            if skill in out and name in out[skill]:
                if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                    raise TypeError(f"{skill}.{name} must be a number, found {str(raw)[:40]}")
                _, low, high = SKILL_PARAMS[skill][name]
                if not low <= raw <= high:  # NaN fails too
                    raise ValueError(f"{skill}.{name} = {raw} is outside its range {low}..{high}")
                out[skill][name] = float(raw)
    return out


def _hop(p: dict, direction: float, a: float) -> tuple[SkillPhase, ...]:
    s = 1.0 if direction >= 0 else -1.0
    far = _LEFT if s < 0 else ~_LEFT  # legs on the side away from the hop
    st = STAND_POSE_RAD.reshape(4, 3)
    # the feet sweep away from the hop (the ground pushes the body over), swing under the body
    # towards it in the air, and (when push2_t counts) push and swing again: two strides
    thigh = p["push_thigh"] + np.where(_FRONT, 0.0, p["push_thigh_rear_off"])
    push = _pose(-s * a * np.where(far, p["push_hip_far"], p["push_hip_near"]),
                 st[:, 1] + a * (thigh - st[:, 1]),
                 st[:, 2] + a * (np.where(far, p["push_calf_far"], p["push_calf_near"]) - st[:, 2]))
    swing = _pose(s * a * p["swing_hip"], p["swing_thigh"], p["swing_calf"])
    return _strides(p, push, swing, _pose(s * a * p["land_hip"], 0.8, -1.5))


def _bound(p: dict, a: float) -> tuple[SkillPhase, ...]:
    """The dash and the back-off: all four legs push (front and rear thighs apart), swing
    tucked, push again when ``push2_t`` counts, and land; which way it goes is in the angles."""
    st = STAND_POSE_RAD.reshape(4, 3)
    thigh = np.where(_FRONT, p["push_thigh_front"], p["push_thigh_rear"])
    push = _pose(0.0, st[:, 1] + a * (thigh - st[:, 1]), st[:, 2] + a * (p["push_calf"] - st[:, 2]))
    swing = _pose(0.0, np.where(_FRONT, p["swing_thigh_front"], p["swing_thigh_rear"]), p["swing_calf"])
    return _strides(p, push, swing, _pose(0.0, p["land_thigh"], p["land_calf"]))


def _strides(p: dict, push: np.ndarray, swing: np.ndarray, land: np.ndarray) -> tuple[SkillPhase, ...]:
    """The phases of a hop or a bound: push, swing, a second push and swing when ``push2_t``
    counts, land, settle into the standing pose (targets rad, gains from ``p``)."""
    t = p["push_t"]
    phases = [SkillPhase(t, push, p["push_kp"], p["push_kd"])]
    t += p["swing_t"]
    phases.append(SkillPhase(t, swing, p["swing_kp"], 1.0))
    if p["push2_t"] >= MIN_PUSH2_S:
        t += p["push2_t"]
        phases.append(SkillPhase(t, push, p["push_kp"], p["push_kd"]))
        t += p["swing2_t"]
        phases.append(SkillPhase(t, swing, p["swing_kp"], 1.0))
    t += p["land_t"]
    phases.append(SkillPhase(t, land, p["land_kp"], p["land_kd"]))
    phases.append(SkillPhase(t + SETTLE_S, STAND_POSE_RAD.copy(), 30.0, 1.0))
    return tuple(phases)


def _backoff(p: dict, direction: float, a: float) -> tuple[SkillPhase, ...]:
    return _bound(p, a)


def _dash(p: dict, direction: float, a: float) -> tuple[SkillPhase, ...]:
    return _bound(p, a)


def _crouch(p: dict, direction: float, a: float) -> tuple[SkillPhase, ...]:
    t1 = p["drop_t"]
    t2 = t1 + 0.15 + 0.20 * a  # the hold
    t3 = t2 + p["rise_t"]
    return (
        SkillPhase(t1, _pose(0.0, p["drop_thigh"], p["drop_calf"]), p["drop_kp"], p["drop_kd"]),
        SkillPhase(t2, _pose(0.0, p["hold_thigh"], p["hold_calf"]), p["hold_kp"], 1.2),
        SkillPhase(t3, _pose(0.0, 0.95, -1.85), 40.0, 1.2),
        SkillPhase(t3 + SETTLE_S, STAND_POSE_RAD.copy(), 30.0, 1.0),
    )


def _jump(p: dict, direction: float, a: float) -> tuple[SkillPhase, ...]:
    t1 = p["load_t"]
    t2 = t1 + p["thrust_t"] * (0.6 + 0.4 * a)
    t3 = t2 + p["tuck_t"]
    t4 = t3 + p["land_t"]
    phases = [
        SkillPhase(t2, _pose(0.0, p["thrust_thigh"], p["thrust_calf"]), p["thrust_kp"], 0.5),
        SkillPhase(t3, _pose(0.0, p["tuck_thigh"], p["tuck_calf"]), 40.0, 1.0),
        SkillPhase(t4, _pose(0.0, 0.85, -1.6), p["land_kp"], p["land_kd"]),
        SkillPhase(t4 + SETTLE_S, STAND_POSE_RAD.copy(), 30.0, 1.0),
    ]
    if t1 > 0.0:
        phases.insert(0, SkillPhase(t1, _pose(0.0, p["load_thigh"], p["load_calf"]), 40.0, 1.0))
    return tuple(phases)


_BUILDERS = {"hop": _hop, "crouch": _crouch, "jump": _jump, "backoff": _backoff, "dash": _dash}


def plan_skill(command: SkillCommand, params: dict[str, dict[str, float]] | None = None) -> SkillPlan:
    """The phase table of ``command`` with ``params`` (skill → name → value; the shipped,
    optimised ones by default). The skill's intensity in [0, 1] scales its push between
    :data:`INTENSITY_FLOOR` of it (intensity 0; half unless listed there) and full (1)."""
    table = (params or shipped_skill_params())[command.name]
    floor = INTENSITY_FLOOR.get(command.name, 0.5)
    a = floor + (1.0 - floor) * float(command.intensity)
    return SkillPlan(command, _BUILDERS[command.name](table, float(command.direction), a))
